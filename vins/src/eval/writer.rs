//! Writing trajectories in the formats [`read_trajectory`](super::reader::read_trajectory) reads.
//!
//! Numbers are written with Rust's shortest round-trip representation, so that reading a written
//! file gives back the same values (EuRoC stamps are rounded to whole nanoseconds).
//! [`EurocGroundTruth`](TrajectoryFormat::EurocGroundTruth) needs velocities and biases that a
//! [`Trajectory`] does not carry and is refused; write [`EurocPose`](TrajectoryFormat::EurocPose).

use std::fmt::Write as _;
use std::path::Path;

use super::error::EvalError;
use super::format::TrajectoryFormat;
use super::trajectory::Trajectory;

/// The text of `trajectory` in `format`, with a header comment (none for KITTI).
pub fn format_trajectory(
    trajectory: &Trajectory,
    format: TrajectoryFormat,
) -> Result<String, EvalError> {
    let mut out = String::with_capacity(trajectory.len() * 96);
    match format {
        TrajectoryFormat::Tum => out.push_str("# timestamp tx ty tz qx qy qz qw\n"),
        TrajectoryFormat::RpgWithId => out.push_str("# id timestamp tx ty tz qx qy qz qw\n"),
        TrajectoryFormat::OpenVinsCovariance => out.push_str(
            "# timestamp(s) tx ty tz qx qy qz qw Pr11 Pr12 Pr13 Pr22 Pr23 Pr33 Pt11 Pt12 Pt13 Pt22 Pt23 Pt33\n",
        ),
        TrajectoryFormat::EurocPose => out.push_str(
            "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n",
        ),
        TrajectoryFormat::EurocGroundTruth => {
            return Err(EvalError::UnsupportedWrite {
                format: "euroc-gt",
                reason: "a trajectory has no velocities or biases; write euroc-pose instead",
            })
        }
        TrajectoryFormat::Kitti => {}
    }
    for (i, (t, pose)) in trajectory
        .timestamps
        .iter()
        .zip(&trajectory.poses)
        .enumerate()
    {
        let p = pose.translation;
        let q = pose.rotation.quaternion();
        let _ = match format {
            TrajectoryFormat::Tum => writeln!(
                out,
                "{t} {} {} {} {} {} {} {}",
                p.x, p.y, p.z, q.i, q.j, q.k, q.w
            ),
            TrajectoryFormat::RpgWithId => writeln!(
                out,
                "{i} {t} {} {} {} {} {} {} {}",
                p.x, p.y, p.z, q.i, q.j, q.k, q.w
            ),
            TrajectoryFormat::OpenVinsCovariance => writeln!(
                out,
                "{t} {} {} {} {} {} {} {} 0 0 0 0 0 0 0 0 0 0 0 0",
                p.x, p.y, p.z, q.i, q.j, q.k, q.w
            ),
            TrajectoryFormat::EurocPose => writeln!(
                out,
                "{},{},{},{},{},{},{},{}",
                seconds_to_nanoseconds(*t),
                p.x,
                p.y,
                p.z,
                q.w,
                q.i,
                q.j,
                q.k
            ),
            TrajectoryFormat::Kitti => {
                let r = pose.rotation.to_rotation_matrix();
                let m = r.matrix();
                writeln!(
                    out,
                    "{} {} {} {} {} {} {} {} {} {} {} {}",
                    m[(0, 0)],
                    m[(0, 1)],
                    m[(0, 2)],
                    p.x,
                    m[(1, 0)],
                    m[(1, 1)],
                    m[(1, 2)],
                    p.y,
                    m[(2, 0)],
                    m[(2, 1)],
                    m[(2, 2)],
                    p.z
                )
            }
            TrajectoryFormat::EurocGroundTruth => Ok(()),
        };
    }
    Ok(out)
}

/// Writes `trajectory` to `path` in `format`.
pub fn write_trajectory(
    path: &Path,
    trajectory: &Trajectory,
    format: TrajectoryFormat,
) -> Result<(), EvalError> {
    let text = format_trajectory(trajectory, format)?;
    std::fs::write(path, text).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Seconds to whole nanoseconds, `round(t · 10⁹)` computed from the integer and fractional parts.
fn seconds_to_nanoseconds(t: f64) -> i64 {
    let whole = t.floor();
    whole as i64 * 1_000_000_000 + ((t - whole) * 1e9).round() as i64
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::super::reader::parse_trajectory;
    use super::*;
    use factorgraph::lie::Se3;
    use nalgebra::Vector6;

    fn sample() -> Trajectory {
        let poses = (0..5)
            .map(|i| {
                let f = i as f64;
                Se3::exp(&Vector6::new(0.3 * f, -0.1, 2.0, 0.1 * f, 0.2, -0.3 * f))
            })
            .collect();
        Trajectory::new(
            vec![
                1403715273.25,
                1403715273.3,
                1403715273.35,
                1403715273.4,
                1403715273.45,
            ],
            poses,
        )
        .unwrap()
    }

    #[test]
    fn every_writable_format_round_trips() {
        let t = sample();
        for format in TrajectoryFormat::ALL {
            let Ok(text) = format_trajectory(&t, format) else {
                assert_eq!(format, TrajectoryFormat::EurocGroundTruth);
                continue;
            };
            let back = parse_trajectory(&text, None, Path::new("w")).unwrap();
            assert_eq!(back.len(), t.len(), "{format}");
            for (a, b) in back.poses.iter().zip(&t.poses) {
                assert!((a.translation - b.translation).norm() < 1e-12, "{format}");
                assert!(a.rotation.angle_to(&b.rotation) < 1e-9, "{format}");
            }
            if format == TrajectoryFormat::Kitti {
                assert!(back.indexed);
            } else {
                for (a, b) in back.timestamps.iter().zip(&t.timestamps) {
                    assert!((a - b).abs() < 1e-6, "{format}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn nanoseconds_are_exact() {
        assert_eq!(seconds_to_nanoseconds(1.5), 1_500_000_000);
        // f64 seconds near 1.4e9 resolve about 0.24 µs.
        let ns = seconds_to_nanoseconds(1_403_715_273.262_143);
        assert!((ns - 1403715273262142976).abs() < 500, "{ns}");
    }
}
