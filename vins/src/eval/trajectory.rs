//! A timestamped sequence of body poses `T_wb` (body in world).
//!
//! Each pose is a [`Se3`] `T_wb = (q_wb, p_wb)`: it maps a point in the body frame `b` to the
//! world frame `w` of that trajectory (`p_w = R_wb p_b + p_wb`). The reference and the estimate
//! have their own world frames; [`align`](super::alignment::align) finds the transform between them.

use factorgraph::lie::Se3;
use nalgebra::Vector3;

use super::error::EvalError;

/// A trajectory: timestamps (s) and poses `T_wb`, in time order.
///
/// Formats without stamps (KITTI) get the pose index as the stamp and `indexed = true`;
/// such trajectories are associated by index.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// Time of each pose (s).
    pub timestamps: Vec<f64>,
    /// `T_wb` of each pose.
    pub poses: Vec<Se3>,
    /// `true` when the file carried no stamps (the stamps are the indices).
    pub indexed: bool,
}

impl Trajectory {
    /// A stamped trajectory. Errors when the lengths differ or a stamp or pose is not finite.
    pub fn new(timestamps: Vec<f64>, poses: Vec<Se3>) -> Result<Self, EvalError> {
        let t = Self {
            timestamps,
            poses,
            indexed: false,
        };
        t.validate()?;
        Ok(t)
    }

    /// A trajectory without stamps (stamp `i` = index `i`).
    pub fn from_poses(poses: Vec<Se3>) -> Self {
        Self {
            timestamps: (0..poses.len()).map(|i| i as f64).collect(),
            poses,
            indexed: true,
        }
    }

    /// Checks that the stamps and poses are parallel and finite.
    pub fn validate(&self) -> Result<(), EvalError> {
        if self.timestamps.len() != self.poses.len() {
            return Err(EvalError::InvalidTrajectory(format!(
                "{} stamps for {} poses",
                self.timestamps.len(),
                self.poses.len()
            )));
        }
        for (i, (t, p)) in self.timestamps.iter().zip(&self.poses).enumerate() {
            let q = p.rotation.quaternion();
            if !t.is_finite()
                || !p.translation.iter().all(|v| v.is_finite())
                || !q.coords.iter().all(|v| v.is_finite())
            {
                return Err(EvalError::InvalidTrajectory(format!(
                    "pose {i} has a non-finite value"
                )));
            }
        }
        Ok(())
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// `true` when there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Whether the stamps are non-decreasing.
    pub fn is_sorted(&self) -> bool {
        self.timestamps.windows(2).all(|w| w[0] <= w[1])
    }

    /// The positions `p_wb`.
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(|p| p.translation).collect()
    }

    /// `d_i = Σ_{k<i} |p_{k+1} − p_k|`: the distance travelled from the first pose (m), `d_0 = 0`.
    pub fn accumulated_distances(&self) -> Vec<f64> {
        let mut d = Vec::with_capacity(self.len());
        let mut sum = 0.0;
        for (i, p) in self.poses.iter().enumerate() {
            if i > 0 {
                sum += (p.translation - self.poses[i - 1].translation).norm();
            }
            d.push(sum);
        }
        d
    }

    /// Path length `Σ |p_{k+1} − p_k|` (m).
    pub fn path_length(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].translation - w[0].translation).norm())
            .sum()
    }

    /// `t_last − t_first` (s); 0 for fewer than two poses.
    pub fn duration(&self) -> f64 {
        match (self.timestamps.first(), self.timestamps.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// The poses at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> Trajectory {
        Trajectory {
            timestamps: indices.iter().map(|&i| self.timestamps[i]).collect(),
            poses: indices.iter().map(|&i| self.poses[i]).collect(),
            indexed: self.indexed,
        }
    }

    /// The first `n` poses (all of them when `n ≥ len`).
    pub fn head(&self, n: usize) -> Trajectory {
        let n = n.min(self.len());
        Trajectory {
            timestamps: self.timestamps[..n].to_vec(),
            poses: self.poses[..n].to_vec(),
            indexed: self.indexed,
        }
    }
}

/// In the non-decreasing `distances`, the first index `j ≥ from` whose value is closest to
/// `target`, or `None` when `from` is out of range. (Ties and plateaus resolve to the lowest
/// index, as numpy's `argmin` does.)
pub(crate) fn nearest_distance_index(distances: &[f64], from: usize, target: f64) -> Option<usize> {
    let tail = distances.get(from..)?;
    if tail.is_empty() {
        return None;
    }
    let k = tail.partition_point(|&d| d < target);
    let best_value = if k == 0 {
        tail[0]
    } else if k == tail.len() || (tail[k - 1] - target).abs() <= (tail[k] - target).abs() {
        tail[k - 1]
    } else {
        return Some(from + k);
    };
    Some(from + tail.partition_point(|&d| d < best_value))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn at(x: f64, y: f64) -> Se3 {
        Se3::new(UnitQuaternion::identity(), Vector3::new(x, y, 0.0))
    }

    #[test]
    fn path_length_and_distances() {
        let t = Trajectory::new(
            vec![0.0, 1.0, 3.0],
            vec![at(0.0, 0.0), at(3.0, 4.0), at(3.0, 5.0)],
        )
        .unwrap();
        assert_eq!(t.path_length(), 6.0);
        assert_eq!(t.accumulated_distances(), vec![0.0, 5.0, 6.0]);
        assert_eq!(t.duration(), 3.0);
        assert!(t.is_sorted());
        assert_eq!(t.select(&[2, 0]).timestamps, vec![3.0, 0.0]);
        assert_eq!(t.head(10).len(), 3);
    }

    #[test]
    fn nearest_distance_prefers_the_first_index() {
        let d = [0.0, 1.0, 1.0, 1.0, 2.0, 3.5];
        assert_eq!(nearest_distance_index(&d, 0, 1.2), Some(1));
        assert_eq!(nearest_distance_index(&d, 2, 1.2), Some(2));
        assert_eq!(nearest_distance_index(&d, 0, 1.5), Some(1)); // tie → lower
        assert_eq!(nearest_distance_index(&d, 0, 1.6), Some(4));
        assert_eq!(nearest_distance_index(&d, 0, 9.0), Some(5));
        assert_eq!(nearest_distance_index(&d, 0, -1.0), Some(0));
        assert_eq!(nearest_distance_index(&d, 6, 1.0), None);
    }

    #[test]
    fn rejects_bad_input() {
        assert!(Trajectory::new(vec![0.0], vec![]).is_err());
        assert!(Trajectory::new(vec![f64::NAN], vec![at(0.0, 0.0)]).is_err());
        let k = Trajectory::from_poses(vec![at(0.0, 0.0), at(1.0, 0.0)]);
        assert!(k.indexed);
        assert_eq!(k.timestamps, vec![0.0, 1.0]);
    }
}
