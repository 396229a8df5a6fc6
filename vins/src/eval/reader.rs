//! Reading trajectory files in any [`TrajectoryFormat`], detected or forced.
//!
//! Empty lines and lines starting with `#` are skipped; a first line that does not start with a
//! number is taken as a header. Quaternions are normalised (a zero or non-finite one is an error);
//! KITTI rotation matrices are projected onto SO(3). EuRoC nanosecond stamps are converted to
//! seconds from their integer value (no loss beyond `f64` itself).

use std::path::Path;

use factorgraph::lie::Se3;
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

use super::error::EvalError;
use super::format::TrajectoryFormat;
use super::trajectory::Trajectory;

/// Reads a trajectory file; `format = None` detects it (see [`TrajectoryFormat::detect`]).
pub fn read_trajectory(
    path: &Path,
    format: Option<TrajectoryFormat>,
) -> Result<Trajectory, EvalError> {
    let text = std::fs::read_to_string(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_trajectory(&text, format, path)
}

/// Detects the format of `text` (named `path` in errors).
pub fn detect_format(text: &str, path: &Path) -> Result<TrajectoryFormat, EvalError> {
    let mut header = None;
    for line in text.lines() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if line.starts_with('#') || !starts_with_number(line) {
            if header.is_none() {
                header = Some(line);
            }
            continue;
        }
        return TrajectoryFormat::detect(header, line).map_err(|reason| EvalError::UnknownFormat {
            path: path.to_path_buf(),
            reason,
        });
    }
    Err(EvalError::UnknownFormat {
        path: path.to_path_buf(),
        reason: "no data rows".into(),
    })
}

/// Parses trajectory text (named `path` in errors); `format = None` detects it.
pub fn parse_trajectory(
    text: &str,
    format: Option<TrajectoryFormat>,
    path: &Path,
) -> Result<Trajectory, EvalError> {
    let format = match format {
        Some(f) => f,
        None => detect_format(text, path)?,
    };
    let mut timestamps = Vec::new();
    let mut poses = Vec::new();
    let mut values: Vec<&str> = Vec::with_capacity(20);
    let mut seen_data = false;
    for (index, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !seen_data && !starts_with_number(line) {
            // A header without '#', e.g. "timestamp,p_x,…".
            seen_data = true;
            continue;
        }
        seen_data = true;
        let err = |message: String| EvalError::Parse {
            path: path.to_path_buf(),
            line: index + 1,
            message,
        };
        values.clear();
        if format.is_csv() {
            values.extend(line.split(',').map(str::trim));
        } else {
            values.extend(line.split_whitespace());
        }
        if values.len() != format.columns() {
            return Err(err(format!(
                "expected {} columns for {format}, found {}",
                format.columns(),
                values.len()
            )));
        }
        let number = |k: usize| -> Result<f64, EvalError> {
            let v: f64 = values[k]
                .parse()
                .map_err(|_| err(format!("column {}: {:?} is not a number", k + 1, values[k])))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!(
                    "column {}: {:?} is not finite",
                    k + 1,
                    values[k]
                )))
            }
        };
        let (t, pose) = match format {
            TrajectoryFormat::Tum | TrajectoryFormat::OpenVinsCovariance => {
                let q = quaternion(number(7)?, number(4)?, number(5)?, number(6)?).map_err(err)?;
                let p = Vector3::new(number(1)?, number(2)?, number(3)?);
                (number(0)?, Se3::new(q, p))
            }
            TrajectoryFormat::RpgWithId => {
                let q = quaternion(number(8)?, number(5)?, number(6)?, number(7)?).map_err(err)?;
                let p = Vector3::new(number(2)?, number(3)?, number(4)?);
                (number(1)?, Se3::new(q, p))
            }
            TrajectoryFormat::EurocGroundTruth | TrajectoryFormat::EurocPose => {
                let t = nanoseconds_to_seconds(values[0])
                    .ok_or_else(|| err(format!("column 1: {:?} is not a time in ns", values[0])))?;
                let q = quaternion(number(4)?, number(5)?, number(6)?, number(7)?).map_err(err)?;
                let p = Vector3::new(number(1)?, number(2)?, number(3)?);
                (t, Se3::new(q, p))
            }
            TrajectoryFormat::Kitti => {
                let mut m = [0.0; 12];
                for (k, v) in m.iter_mut().enumerate() {
                    *v = number(k)?;
                }
                let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
                if (r.determinant() - 1.0).abs() > 0.1 {
                    return Err(err(format!(
                        "rotation block has determinant {:.3}, not a rotation",
                        r.determinant()
                    )));
                }
                let rot = Rotation3::from_matrix(&r);
                let p = Vector3::new(m[3], m[7], m[11]);
                (
                    poses.len() as f64,
                    Se3::new(UnitQuaternion::from_rotation_matrix(&rot), p),
                )
            }
        };
        timestamps.push(t);
        poses.push(pose);
    }
    if poses.is_empty() {
        return Err(EvalError::Parse {
            path: path.to_path_buf(),
            line: text.lines().count().max(1),
            message: "no poses".into(),
        });
    }
    Ok(Trajectory {
        timestamps,
        poses,
        indexed: format == TrajectoryFormat::Kitti,
    })
}

fn starts_with_number(line: &str) -> bool {
    line.chars()
        .next()
        .is_some_and(|c| c.is_ascii_digit() || c == '-' || c == '+' || c == '.')
}

/// A unit quaternion from `w, x, y, z`, normalised; an error when its norm is not usable.
fn quaternion(w: f64, x: f64, y: f64, z: f64) -> Result<UnitQuaternion<f64>, String> {
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !(n > 1e-6) || !n.is_finite() {
        return Err(format!(
            "quaternion ({x}, {y}, {z}, {w}) (xyzw) has norm {n}"
        ));
    }
    Ok(UnitQuaternion::new_normalize(q))
}

/// An integer nanosecond stamp (or a decimal one) to seconds.
fn nanoseconds_to_seconds(s: &str) -> Option<f64> {
    if let Ok(ns) = s.parse::<i64>() {
        let secs = ns.div_euclid(1_000_000_000);
        let rest = ns.rem_euclid(1_000_000_000);
        return Some(secs as f64 + rest as f64 * 1e-9);
    }
    s.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .map(|v| v * 1e-9)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Trajectory, EvalError> {
        parse_trajectory(text, None, Path::new("mem.txt"))
    }

    #[test]
    fn reads_tum_with_header() {
        let t =
            parse("# time x y z qx qy qz qw\n1.5 1 2 3 0 0 0 2\n\n2.5 1 2 4 0 0 1 0\n").unwrap();
        assert_eq!(t.timestamps, vec![1.5, 2.5]);
        assert_eq!(t.poses[0].translation, Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(t.poses[0].rotation, UnitQuaternion::identity());
        assert!((t.poses[1].rotation.angle() - std::f64::consts::PI).abs() < 1e-12);
        assert!(!t.indexed);
    }

    #[test]
    fn reads_euroc_nanoseconds_and_wxyz() {
        let text = "#time(ns),px,py,pz,qw,qx,qy,qz,vx,vy,vz,bwx,bwy,bwz,bax,bay,baz\n\
                    1403715273262142976,0.8,2.1,0.9,0,1,0,0,0,0,0,0,0,0,0,0,0\n";
        let t = parse(text).unwrap();
        assert!((t.timestamps[0] - 1_403_715_273.262_143).abs() < 1e-6);
        let q = t.poses[0].rotation.quaternion();
        assert_eq!((q.w, q.i), (0.0, 1.0));
        let pose = parse("timestamp,x,y,z,qw,qx,qy,qz\n1000000000, 1, 2, 3, 1, 0, 0, 0\n").unwrap();
        assert_eq!(pose.timestamps, vec![1.0]);
    }

    #[test]
    fn reads_kitti_rpg_and_openvins() {
        let k = parse("1 0 0 5 0 1 0 6 0 0 1 7\n0 -1 0 1 1 0 0 2 0 0 1 3\n").unwrap();
        assert!(k.indexed);
        assert_eq!(k.timestamps, vec![0.0, 1.0]);
        assert_eq!(k.poses[0].translation, Vector3::new(5.0, 6.0, 7.0));
        assert!((k.poses[1].rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let r = parse("# id timestamp tx ty tz qx qy qz qw\n7 2.0 1 1 1 0 0 0 1\n").unwrap();
        assert_eq!(r.timestamps, vec![2.0]);
        let ov = format!("3.0 1 2 3 0 0 0 1 {}\n", ["0.01"; 12].join(" "));
        assert_eq!(parse(&ov).unwrap().poses[0].translation.z, 3.0);
    }

    #[test]
    fn malformed_rows_name_file_and_line() {
        let e = parse("# h\n1 0 0 0 0 0 0 1\n2 0 0 x 0 0 0 1\n").unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("mem.txt:3:"), "{msg}");
        assert!(msg.contains("\"x\""), "{msg}");
        let e = parse("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n").unwrap_err();
        assert!(
            e.to_string().starts_with("mem.txt:2: expected 8 columns"),
            "{e}"
        );
        let e = parse("1 0 0 0 0 0 0 0\n").unwrap_err();
        assert!(e.to_string().contains("norm"), "{e}");
        let e = parse("1 0 0 nan 0 0 0 1\n").unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
        assert!(matches!(
            parse("# only a header\n"),
            Err(EvalError::UnknownFormat { .. })
        ));
        assert!(matches!(
            parse("1 2 3\n"),
            Err(EvalError::UnknownFormat { .. })
        ));
        let forced = parse_trajectory(
            "1 0 0 0 0 0 0 1\n",
            Some(TrajectoryFormat::Kitti),
            Path::new("f"),
        );
        assert!(forced
            .unwrap_err()
            .to_string()
            .contains("expected 12 columns"));
        let e = parse("2 0 0 0 0 2 0 0 0 0 1 0\n").unwrap_err();
        assert!(e.to_string().contains("determinant"), "{e}");
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let e = read_trajectory(Path::new("/nonexistent/traj.txt"), None).unwrap_err();
        assert!(matches!(e, EvalError::Io { .. }));
    }
}
