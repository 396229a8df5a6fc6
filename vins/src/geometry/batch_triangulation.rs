//! Triangulation of many tracks at once: each track lists the cameras (indices into a pose
//! slice) that observed it and the bearings, and is triangulated independently with
//! [`triangulate`] (parallax and depth checks, optional refinement).

use super::error::{GeometryError, Result};
use super::triangulation::{triangulate, TriangulatedPoint, TriangulationOptions};
use factorgraph::lie::Se3;
use nalgebra::Vector3;

/// One observation of a track: the camera index into the pose slice and the bearing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackObservation {
    /// Index of the camera `T_cw` in the pose slice.
    pub camera: usize,
    /// Bearing (or normalised coordinates) in that camera.
    pub bearing: Vector3<f64>,
}

/// Triangulates every track against `poses_cw` (`T_cw`); one result per track, in order.
/// A track with an out-of-range camera index is [`GeometryError::InvalidInput`]; the other
/// errors are those of [`triangulate`].
pub fn triangulate_tracks(
    poses_cw: &[Se3],
    tracks: &[Vec<TrackObservation>],
    options: &TriangulationOptions,
) -> Vec<Result<TriangulatedPoint>> {
    tracks
        .iter()
        .map(|track| {
            let mut poses = Vec::with_capacity(track.len());
            let mut bearings = Vec::with_capacity(track.len());
            for o in track {
                let pose = poses_cw
                    .get(o.camera)
                    .ok_or(GeometryError::InvalidInput("camera index out of range"))?;
                poses.push(*pose);
                bearings.push(o.bearing);
            }
            triangulate(&poses, &bearings, options)
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn triangulates_each_track_and_reports_bad_ones() {
        let poses: Vec<Se3> = (0..3)
            .map(|i| {
                Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(-0.5 * i as f64, 0.0, 0.0))
            })
            .collect();
        let points = [Vector3::new(0.3, -0.2, 4.0), Vector3::new(-1.0, 0.5, 7.0)];
        let mut tracks: Vec<Vec<TrackObservation>> = points
            .iter()
            .map(|x| {
                (0..3)
                    .map(|c| TrackObservation {
                        camera: c,
                        bearing: poses[c].transform_point(x),
                    })
                    .collect()
            })
            .collect();
        tracks.push(vec![
            TrackObservation {
                camera: 0,
                bearing: Vector3::z(),
            },
            TrackObservation {
                camera: 7,
                bearing: Vector3::z(),
            },
        ]);
        let res = triangulate_tracks(&poses, &tracks, &TriangulationOptions::default());
        assert_eq!(res.len(), 3);
        for (r, x) in res.iter().zip(&points) {
            assert!((r.as_ref().unwrap().point - x).norm() < 1e-9);
        }
        assert!(matches!(res[2], Err(GeometryError::InvalidInput(_))));
    }
}
