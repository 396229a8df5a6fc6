//! The EuRoC MAV (ASL) folder layout.
//!
//! ```text
//! <root>/mav0/imu0/data.csv                        #timestamp (ns),w_RS_S_x,y,z (rad/s),a_RS_S_x,y,z (m/s²)
//! <root>/mav0/imu0/sensor.yaml                     noise densities
//! <root>/mav0/state_groundtruth_estimate0/data.csv #timestamp,p (3),q (w,x,y,z),v (3),b_w (3),b_a (3)
//! <root>/mav0/cam0/data.csv                        #timestamp (ns),filename
//! <root>/mav0/cam0/sensor.yaml                     T_BS, intrinsics, distortion, resolution, rate
//! <root>/mav0/features0/data.csv                   #timestamp (ns),feature_id,u,v (px),x,y (normalised),vx,vy (1/s)
//! ```
//!
//! `features0/` is this project's extension for feature tracks (the simulator writes it; a
//! front end may write it for recorded images). Times are converted to seconds relative to the
//! first IMU timestamp (or the first timestamp found) so that `f64` keeps sub-µs resolution.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use factorgraph::lie::Se3;
use factors::imu::{ImuBias, ImuNoise, ImuSample, ImuState, Timestamp};
use factors::vision::PinholeCamera;
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector2, Vector3};

use super::{
    CameraCalibration, CameraFrame, DatasetError, FeatureObservation, GroundTruthState, Sequence,
};

fn io_error(path: &Path, source: std::io::Error) -> DatasetError {
    DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn parse_error(path: &Path, line: usize, message: impl Into<String>) -> DatasetError {
    DatasetError::Parse {
        path: path.to_path_buf(),
        line,
        message: message.into(),
    }
}

/// One CSV data row: the timestamp and the remaining fields as numbers.
struct Row {
    t_ns: i64,
    values: Vec<f64>,
}

/// Reads a EuRoC CSV (comment lines start with `#`); `Ok(None)` if the file does not exist.
/// Non-numeric trailing fields (file names) are skipped.
fn read_csv(path: &Path, min_values: usize) -> Result<Option<Vec<Row>>, DatasetError> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut fields = line.split(',').map(str::trim);
        let t_ns = fields
            .next()
            .and_then(|f| f.parse::<i64>().ok())
            .ok_or_else(|| parse_error(path, i + 1, "bad timestamp"))?;
        let values: Vec<f64> = fields.filter_map(|f| f.parse::<f64>().ok()).collect();
        if values.len() < min_values {
            return Err(parse_error(
                path,
                i + 1,
                format!("expected {min_values} numbers, found {}", values.len()),
            ));
        }
        rows.push(Row { t_ns, values });
    }
    Ok(Some(rows))
}

/// The numbers of `key: [a, b, …]` or, for a nested matrix, of the `data: [...]` list following
/// `key:` (possibly over several lines); `key: value` gives one number.
fn yaml_numbers(text: &str, key: &str) -> Option<Vec<f64>> {
    let start = text
        .lines()
        .scan(0usize, |offset, line| {
            let here = *offset;
            *offset += line.len() + 1;
            Some((here, line))
        })
        .find(|(_, line)| {
            let l = line.trim_start();
            !l.starts_with('#')
                && l.starts_with(key)
                && l[key.len()..].trim_start().starts_with(':')
        })
        .map(|(offset, line)| offset + line.find(key).unwrap_or(0) + key.len())?;
    let rest = &text[start..];
    let rest = rest.trim_start().strip_prefix(':')?;
    let first_line = rest.lines().next().unwrap_or("");
    let first = first_line.split('#').next().unwrap_or("").trim();
    let body = if first.is_empty() {
        // Nested: find "data:" and its bracketed list.
        let data = rest.find("data:")?;
        let open = rest[data..].find('[')? + data;
        let close = rest[open..].find(']')? + open;
        &rest[open + 1..close]
    } else if first.starts_with('[') {
        let open = rest.find('[')?;
        let close = rest[open..].find(']')? + open;
        &rest[open + 1..close]
    } else {
        first
    };
    let numbers: Vec<f64> = body
        .split([',', ' ', '\n', '\r', '\t'])
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()?;
    (!numbers.is_empty()).then_some(numbers)
}

fn read_imu_noise(path: &Path) -> Result<Option<ImuNoise>, DatasetError> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
    let get = |key: &str| yaml_numbers(&text, key).and_then(|v| v.first().copied());
    Ok(
        match (
            get("accelerometer_noise_density"),
            get("gyroscope_noise_density"),
            get("accelerometer_random_walk"),
            get("gyroscope_random_walk"),
        ) {
            (Some(a), Some(g), Some(wa), Some(wg)) => Some(ImuNoise {
                accel_noise_density: a,
                gyro_noise_density: g,
                accel_random_walk: wa,
                gyro_random_walk: wg,
            }),
            _ => None,
        },
    )
}

/// `T_BS` from the 16 row-major numbers of a 4×4 homogeneous matrix (the rotation block is
/// projected onto SO(3), so rounding in the file is harmless).
fn se3_from_rows(m: &[f64]) -> Se3 {
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Se3::new(q, Vector3::new(m[3], m[7], m[11]))
}

fn read_camera(path: &Path) -> Result<Option<CameraCalibration>, DatasetError> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
    let (Some(t_bs), Some(k)) = (
        yaml_numbers(&text, "T_BS"),
        yaml_numbers(&text, "intrinsics"),
    ) else {
        return Ok(None);
    };
    if t_bs.len() < 12 || k.len() < 4 {
        return Err(parse_error(
            path,
            0,
            "T_BS needs 16 and intrinsics 4 numbers",
        ));
    }
    let d = yaml_numbers(&text, "distortion_coefficients").unwrap_or_default();
    let res = yaml_numbers(&text, "resolution").unwrap_or_default();
    Ok(Some(CameraCalibration {
        camera: PinholeCamera::new(k[0], k[1], k[2], k[3]),
        distortion: std::array::from_fn(|i| d.get(i).copied().unwrap_or(0.0)),
        resolution: [
            res.first().copied().unwrap_or(0.0) as u32,
            res.get(1).copied().unwrap_or(0.0) as u32,
        ],
        t_bc: se3_from_rows(&t_bs),
        rate_hz: yaml_numbers(&text, "rate_hz")
            .and_then(|v| v.first().copied())
            .unwrap_or(0.0),
    }))
}

/// Reads a sequence in the EuRoC layout under `root` (the folder containing `mav0/`).
///
/// `imu0/data.csv` is required; ground truth, images, feature tracks and the sensor files are
/// read when present.
pub fn read_euroc(root: &Path) -> Result<Sequence, DatasetError> {
    let mav = root.join("mav0");
    let imu_path = mav.join("imu0/data.csv");
    let imu_rows = read_csv(&imu_path, 6)?
        .ok_or_else(|| io_error(&imu_path, std::io::ErrorKind::NotFound.into()))?;
    let gt_rows =
        read_csv(&mav.join("state_groundtruth_estimate0/data.csv"), 16)?.unwrap_or_default();
    let cam_rows = read_csv(&mav.join("cam0/data.csv"), 0)?.unwrap_or_default();
    let feature_rows = read_csv(&mav.join("features0/data.csv"), 7)?.unwrap_or_default();
    let origin = imu_rows.first().map_or(0, |r| r.t_ns);
    let sec = |t: i64| (t - origin) as f64 * 1e-9;

    let imu = imu_rows
        .iter()
        .map(|r| {
            let v = &r.values;
            ImuSample {
                time: Timestamp::from_nanos(r.t_ns - origin),
                accel: Vector3::new(v[3], v[4], v[5]),
                gyro: Vector3::new(v[0], v[1], v[2]),
            }
        })
        .collect();
    let ground_truth = gt_rows
        .iter()
        .map(|r| {
            let v = &r.values;
            GroundTruthState {
                t: sec(r.t_ns),
                state: ImuState::new(
                    Se3::new(
                        UnitQuaternion::from_quaternion(Quaternion::new(v[3], v[4], v[5], v[6])),
                        Vector3::new(v[0], v[1], v[2]),
                    ),
                    Vector3::new(v[7], v[8], v[9]),
                    ImuBias {
                        accel: Vector3::new(v[13], v[14], v[15]),
                        gyro: Vector3::new(v[10], v[11], v[12]),
                    },
                ),
            }
        })
        .collect();
    let frame_times = cam_rows.iter().map(|r| sec(r.t_ns)).collect();
    let mut frames: Vec<CameraFrame> = Vec::new();
    let mut last_t = None;
    for r in &feature_rows {
        let v = &r.values;
        if last_t != Some(r.t_ns) {
            frames.push(CameraFrame {
                t: sec(r.t_ns),
                observations: Vec::new(),
            });
            last_t = Some(r.t_ns);
        }
        if let Some(frame) = frames.last_mut() {
            frame.observations.push(FeatureObservation {
                feature_id: v[0] as u64,
                uv: Vector2::new(v[1], v[2]),
                point: Vector3::new(v[3], v[4], 1.0),
                velocity: Vector2::new(v[5], v[6]),
            });
        }
    }
    Ok(Sequence {
        time_origin_ns: origin,
        imu,
        ground_truth,
        frame_times,
        frames,
        camera: read_camera(&mav.join("cam0/sensor.yaml"))?,
        imu_noise: read_imu_noise(&mav.join("imu0/sensor.yaml"))?,
    })
}

fn write_file(path: PathBuf, text: &str) -> Result<(), DatasetError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_error(dir, e))?;
    }
    std::fs::write(&path, text).map_err(|e| io_error(&path, e))
}

/// Writes `sequence` in the EuRoC layout under `root` (creating `root/mav0/...`). Timestamps
/// are `time_origin_ns + round(t·10⁹)`; numbers are written with 17 significant digits.
pub fn write_euroc(root: &Path, sequence: &Sequence) -> Result<(), DatasetError> {
    let mav = root.join("mav0");
    let ns = |t: f64| sequence.time_origin_ns + (t * 1e9).round() as i64;
    let mut s = String::from(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],\
         a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n",
    );
    for m in &sequence.imu {
        let _ = writeln!(
            s,
            "{},{:e},{:e},{:e},{:e},{:e},{:e}",
            sequence.time_origin_ns + m.time.as_nanos(),
            m.gyro.x,
            m.gyro.y,
            m.gyro.z,
            m.accel.x,
            m.accel.y,
            m.accel.z
        );
    }
    write_file(mav.join("imu0/data.csv"), &s)?;
    if let Some(n) = &sequence.imu_noise {
        let yaml = format!(
            "%YAML:1.0\nsensor_type: imu\ncomment: written by vins::dataset\nT_BS:\n  cols: 4\n  rows: 4\n  \
             data: [1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n         0.0, 0.0, 1.0, 0.0,\n         \
             0.0, 0.0, 0.0, 1.0]\nrate_hz: {}\n\ngyroscope_noise_density: {:e}\ngyroscope_random_walk: {:e}\n\
             accelerometer_noise_density: {:e}\naccelerometer_random_walk: {:e}\n",
            imu_rate(&sequence.imu),
            n.gyro_noise_density,
            n.gyro_random_walk,
            n.accel_noise_density,
            n.accel_random_walk
        );
        write_file(mav.join("imu0/sensor.yaml"), &yaml)?;
    }
    if !sequence.ground_truth.is_empty() {
        let mut s = String::from(
            "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], \
             q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], \
             b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], \
             b_a_RS_S_z [m s^-2]\n",
        );
        for g in &sequence.ground_truth {
            let x = &g.state;
            let q = x.t_wb.rotation.quaternion();
            let _ = write!(s, "{}", ns(g.t));
            for v in [
                x.t_wb.translation.x,
                x.t_wb.translation.y,
                x.t_wb.translation.z,
                q.w,
                q.i,
                q.j,
                q.k,
                x.v_wb.x,
                x.v_wb.y,
                x.v_wb.z,
                x.bias.gyro.x,
                x.bias.gyro.y,
                x.bias.gyro.z,
                x.bias.accel.x,
                x.bias.accel.y,
                x.bias.accel.z,
            ] {
                let _ = write!(s, ",{v:e}");
            }
            s.push('\n');
        }
        write_file(mav.join("state_groundtruth_estimate0/data.csv"), &s)?;
    }
    if !sequence.frame_times.is_empty() {
        let mut s = String::from("#timestamp [ns],filename\n");
        for t in &sequence.frame_times {
            let _ = writeln!(s, "{0},{0}.png", ns(*t));
        }
        write_file(mav.join("cam0/data.csv"), &s)?;
    }
    if let Some(c) = &sequence.camera {
        let m = c.t_bc.to_isometry().to_homogeneous();
        let mut rows = String::new();
        for r in 0..4 {
            let _ = write!(
                rows,
                "{}{:e}, {:e}, {:e}, {:e}{}",
                if r == 0 { "" } else { "         " },
                m[(r, 0)],
                m[(r, 1)],
                m[(r, 2)],
                m[(r, 3)],
                if r == 3 { "" } else { ",\n" }
            );
        }
        let k = &c.camera;
        let d = &c.distortion;
        let yaml = format!(
            "%YAML:1.0\nsensor_type: camera\ncomment: written by vins::dataset\nT_BS:\n  cols: 4\n  rows: 4\n  \
             data: [{rows}]\nrate_hz: {}\nresolution: [{}, {}]\ncamera_model: pinhole\n\
             intrinsics: [{:e}, {:e}, {:e}, {:e}]\ndistortion_model: radial-tangential\n\
             distortion_coefficients: [{:e}, {:e}, {:e}, {:e}]\n",
            c.rate_hz, c.resolution[0], c.resolution[1], k.fx, k.fy, k.cx, k.cy, d[0], d[1], d[2], d[3]
        );
        write_file(mav.join("cam0/sensor.yaml"), &yaml)?;
    }
    if !sequence.frames.is_empty() {
        let mut s = String::from(
            "#timestamp [ns],feature_id,u [px],v [px],x [],y [],velocity_x [s^-1],velocity_y [s^-1]\n",
        );
        for f in &sequence.frames {
            for o in &f.observations {
                let _ = writeln!(
                    s,
                    "{},{},{:e},{:e},{:e},{:e},{:e},{:e}",
                    ns(f.t),
                    o.feature_id,
                    o.uv.x,
                    o.uv.y,
                    o.point.x / o.point.z,
                    o.point.y / o.point.z,
                    o.velocity.x,
                    o.velocity.y
                );
            }
        }
        write_file(mav.join("features0/data.csv"), &s)?;
    }
    Ok(())
}

/// The nominal rate of an IMU stream (Hz) (0 for fewer than two samples).
fn imu_rate(imu: &[ImuSample]) -> f64 {
    match (imu.first(), imu.last()) {
        (Some(a), Some(b)) if imu.len() > 1 && b.time > a.time => {
            ((imu.len() - 1) as f64 / b.time.seconds_since(a.time)).round()
        }
        _ => 0.0,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn dataset_yaml_numbers() {
        let text = "T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 2.0,\n 3.0]\nrate_hz: 20 # c\n\
                    intrinsics: [458.6, 457.3, 367.2, 248.4] #fu, fv\n";
        assert_eq!(yaml_numbers(text, "T_BS"), Some(vec![1.0, 2.0, 3.0]));
        assert_eq!(yaml_numbers(text, "rate_hz"), Some(vec![20.0]));
        assert_eq!(
            yaml_numbers(text, "intrinsics"),
            Some(vec![458.6, 457.3, 367.2, 248.4])
        );
        assert_eq!(yaml_numbers(text, "missing"), None);
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn dataset_reads_recorded_euroc_micro() {
        let root = factorgraph::testing::shared_data("vio/euroc_V1_01_easy_micro");
        let seq = read_euroc(&root).unwrap();
        assert_eq!(seq.imu.len(), 29120);
        assert_eq!(seq.ground_truth.len(), 2895);
        assert_eq!(seq.frame_times.len(), 95);
        assert!(seq.frames.is_empty());
        assert_eq!(seq.time_origin_ns, 1403715273262142976);
        let noise = seq.imu_noise.unwrap();
        assert_eq!(noise, ImuNoise::euroc());
        let cam = seq.camera.unwrap();
        assert_eq!(
            cam.camera,
            PinholeCamera::new(458.654, 457.296, 367.215, 248.375)
        );
        assert_eq!(cam.resolution, [752, 480]);
        assert!(
            (cam.t_bc.translation
                - Vector3::new(-0.0216401454975, -0.064676986768, 0.00981073058949))
            .norm()
                < 1e-12
        );
        assert!((cam.distortion[0] + 0.28340811).abs() < 1e-12);
        let g0 = &seq.ground_truth[0].state;
        assert!(
            (g0.bias.gyro.z - 0.0770299).abs() < 1e-12
                && (g0.bias.accel.x + 0.0180115).abs() < 1e-12
        );
        assert_eq!(seq.imu[1].time.as_nanos(), 4_999_936);
    }
}
