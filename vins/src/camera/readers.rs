//! Readers of camera calibration files: VINS-Mono / CamOdoCal camera YAML, EuRoC
//! `sensor.yaml`, Kalibr `camchain.yaml`. Malformed files are [`CameraError::Parse`] with the
//! file and line.

use super::scaramuzza::{INV_POLY_SIZE, POLY_SIZE};
use super::yaml::{self, YamlError, YamlNode};
use super::{Camera, CameraError, KannalaBrandt, Mei, PinholeRadtan, Scaramuzza};
use factorgraph::lie::Se3;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::path::Path;

fn read_text(path: &Path) -> Result<String, CameraError> {
    std::fs::read_to_string(path).map_err(|e| CameraError::Io {
        file: path.display().to_string(),
        message: e.to_string(),
    })
}

fn parse_error(file: &str, e: YamlError) -> CameraError {
    CameraError::Parse {
        file: file.to_string(),
        line: e.line,
        message: e.message,
    }
}

fn at(file: &str, line: usize, message: impl Into<String>) -> CameraError {
    CameraError::Parse {
        file: file.to_string(),
        line,
        message: message.into(),
    }
}

/// Reads a VINS-Mono / CamOdoCal camera file (`model_type: PINHOLE | KANNALA_BRANDT | MEI |
/// scaramuzza`, `image_width`, `image_height`, `projection_parameters`,
/// `distortion_parameters`, `mirror_parameters`; for `scaramuzza` (any case)
/// `poly_parameters: {p0 … p4}`, `inv_poly_parameters: {p0 … p19}` (missing high-order
/// coefficients are zero, as CamOdoCal reads them) and `affine_parameters: {ac, ad, ae, cx,
/// cy}`); other keys of a VINS-Mono config are ignored.
pub fn read_camera_yaml(path: impl AsRef<Path>) -> Result<Camera, CameraError> {
    let path = path.as_ref();
    parse_camera_yaml(&read_text(path)?, &path.display().to_string())
}

/// [`read_camera_yaml`] on text; `file` names it in errors.
pub fn parse_camera_yaml(text: &str, file: &str) -> Result<Camera, CameraError> {
    let e = |err| parse_error(file, err);
    let doc = yaml::parse(text).map_err(e)?;
    let model_node = doc.require("model_type").map_err(e)?;
    let model = model_node.as_str().map_err(e)?;
    let size = (
        doc.require("image_width").map_err(e)?.as_u32().map_err(e)?,
        doc.require("image_height")
            .map_err(e)?
            .as_u32()
            .map_err(e)?,
    );
    let values = |section: &str, keys: &[&str]| -> Result<Vec<f64>, CameraError> {
        let node = doc.require(section).map_err(e)?;
        keys.iter()
            .map(|k| node.require(k).and_then(YamlNode::as_f64).map_err(e))
            .collect()
    };
    let invalid = |err: CameraError| at(file, model_node.line, err.to_string());
    let camera = match model {
        "PINHOLE" => {
            let p = values("projection_parameters", &["fx", "fy", "cx", "cy"])?;
            let d = values("distortion_parameters", &["k1", "k2", "p1", "p2"])?;
            let k3 = match doc.get("distortion_parameters").and_then(|n| n.get("k3")) {
                Some(n) => n.as_f64().map_err(e)?,
                None => 0.0,
            };
            Camera::PinholeRadtan(
                PinholeRadtan::new(p[0], p[1], p[2], p[3], [d[0], d[1], d[2], d[3], k3], size)
                    .map_err(invalid)?,
            )
        }
        "KANNALA_BRANDT" => {
            let p = values(
                "projection_parameters",
                &["k2", "k3", "k4", "k5", "mu", "mv", "u0", "v0"],
            )?;
            Camera::KannalaBrandt(
                KannalaBrandt::new(p[4], p[5], p[6], p[7], [p[0], p[1], p[2], p[3]], size)
                    .map_err(invalid)?,
            )
        }
        "MEI" => {
            let xi = values("mirror_parameters", &["xi"])?;
            let d = values("distortion_parameters", &["k1", "k2", "p1", "p2"])?;
            let p = values("projection_parameters", &["gamma1", "gamma2", "u0", "v0"])?;
            Camera::Mei(
                Mei::new(
                    xi[0],
                    [d[0], d[1], d[2], d[3]],
                    p[0],
                    p[1],
                    p[2],
                    p[3],
                    size,
                )
                .map_err(invalid)?,
            )
        }
        m if m.eq_ignore_ascii_case("scaramuzza") => {
            let keys: Vec<String> = (0..INV_POLY_SIZE).map(|i| format!("p{i}")).collect();
            let p = values(
                "poly_parameters",
                &keys[..POLY_SIZE]
                    .iter()
                    .map(String::as_str)
                    .collect::<Vec<_>>(),
            )?;
            let inv_node = doc.require("inv_poly_parameters").map_err(e)?;
            let mut inv = [0.0; INV_POLY_SIZE];
            for (key, value) in inv_node.entries() {
                let Some(i) = keys.iter().position(|k| k == key) else {
                    return Err(at(
                        file,
                        value.line,
                        format!(
                            "unexpected key `{key}` in inv_poly_parameters (p0 … p{})",
                            INV_POLY_SIZE - 1
                        ),
                    ));
                };
                inv[i] = value.as_f64().map_err(e)?;
            }
            if inv_node.entries().is_empty() {
                return Err(at(
                    file,
                    inv_node.line,
                    "inv_poly_parameters needs coefficients p0 …",
                ));
            }
            let a = values("affine_parameters", &["ac", "ad", "ae", "cx", "cy"])?;
            let mut poly = [0.0; POLY_SIZE];
            poly.copy_from_slice(&p);
            Camera::Scaramuzza(
                Scaramuzza::new([a[0], a[1], a[2]], (a[3], a[4]), inv, poly, size)
                    .map_err(invalid)?,
            )
        }
        other => {
            return Err(at(
                file,
                model_node.line,
                format!(
                    "unsupported model_type `{other}` (PINHOLE, KANNALA_BRANDT, MEI, scaramuzza)"
                ),
            ))
        }
    };
    Ok(camera)
}

/// An EuRoC camera `sensor.yaml`.
#[derive(Debug, Clone, PartialEq)]
pub struct EurocCameraSensor {
    /// The camera.
    pub camera: Camera,
    /// `T_BS`: the sensor (camera) frame in the body (IMU) frame, `p_b = R_bs p_s + t_bs`.
    pub body_from_sensor: Se3,
    /// `rate_hz`.
    pub rate_hz: f64,
}

/// A 4×4 row-major rigid transform as [`Se3`]; the rotation must be orthonormal to 1e-6.
fn se3_from_rows(data: &[f64], file: &str, line: usize) -> Result<Se3, CameraError> {
    if data.len() != 16 {
        return Err(at(
            file,
            line,
            format!("expected a 4x4 matrix, got {} values", data.len()),
        ));
    }
    let r = Matrix3::new(
        data[0], data[1], data[2], data[4], data[5], data[6], data[8], data[9], data[10],
    );
    let t = Vector3::new(data[3], data[7], data[11]);
    let orth = (r.transpose() * r - Matrix3::identity()).abs().max();
    if orth > 1e-6 || r.determinant() < 0.0 {
        return Err(at(file, line, "rotation part is not a rotation"));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Ok(Se3::new(rotation, t))
}

/// Reads EuRoC's camera `sensor.yaml` (`camera_model: pinhole`, `distortion_model:
/// radial-tangential | equidistant`, `intrinsics: [fu, fv, cu, cv]`,
/// `distortion_coefficients`, `resolution`, `T_BS`).
pub fn read_euroc_sensor_yaml(path: impl AsRef<Path>) -> Result<EurocCameraSensor, CameraError> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let text = read_text(path)?;
    let e = |err| parse_error(&file, err);
    let doc = yaml::parse(&text).map_err(e)?;
    let model = doc.require("camera_model").map_err(e)?;
    if model.as_str().map_err(e)? != "pinhole" {
        return Err(at(
            &file,
            model.line,
            "only camera_model: pinhole is supported",
        ));
    }
    let intr_node = doc.require("intrinsics").map_err(e)?;
    let intr = intr_node.as_f64_vec().map_err(e)?;
    let res_node = doc.require("resolution").map_err(e)?;
    let res = res_node.as_f64_vec().map_err(e)?;
    let dist_node = doc.require("distortion_coefficients").map_err(e)?;
    let dist = dist_node.as_f64_vec().map_err(e)?;
    let dist_model = doc.require("distortion_model").map_err(e)?;
    if intr.len() != 4 {
        return Err(at(&file, intr_node.line, "intrinsics needs 4 values"));
    }
    if res.len() != 2 || res.iter().any(|v| *v < 0.0 || v.fract() != 0.0) {
        return Err(at(&file, res_node.line, "resolution needs 2 integers"));
    }
    let size = (res[0] as u32, res[1] as u32);
    let camera = camera_from_kalibr_like(
        &file,
        "pinhole",
        dist_model.as_str().map_err(e)?,
        dist_model.line,
        &intr,
        &dist,
        dist_node.line,
        size,
    )?;
    let tbs = doc.require("T_BS").map_err(e)?;
    let (rows, cols, data) = tbs.as_opencv_matrix().map_err(e)?;
    if rows != 4 || cols != 4 {
        return Err(at(&file, tbs.line, "T_BS must be 4x4"));
    }
    let body_from_sensor = se3_from_rows(&data, &file, tbs.line)?;
    let rate_hz = match doc.get("rate_hz") {
        Some(n) => n.as_f64().map_err(e)?,
        None => 0.0,
    };
    Ok(EurocCameraSensor {
        camera,
        body_from_sensor,
        rate_hz,
    })
}

/// A camera of a Kalibr `camchain.yaml`.
#[derive(Debug, Clone, PartialEq)]
pub struct KalibrCamera {
    /// The key (`cam0`, `cam1`, …).
    pub name: String,
    /// The camera.
    pub camera: Camera,
    /// `T_cam_imu` (`p_c = R_ci p_i + t_ci`), if present.
    pub cam_from_imu: Option<Se3>,
    /// `rostopic`, if present.
    pub rostopic: Option<String>,
}

/// Builds a camera from Kalibr's / EuRoC's `(camera_model, distortion_model)` pair:
/// `pinhole + radtan` (or `radial-tangential`), `pinhole + equidistant` (Kannala–Brandt),
/// `omni + radtan` (MEI, intrinsics `[xi, fu, fv, pu, pv]`).
fn camera_from_kalibr_like(
    file: &str,
    camera_model: &str,
    distortion_model: &str,
    line: usize,
    intr: &[f64],
    dist: &[f64],
    dist_line: usize,
    size: (u32, u32),
) -> Result<Camera, CameraError> {
    let need = |n: usize, what: &str, l: usize, v: &[f64]| {
        if v.len() == n {
            Ok(())
        } else {
            Err(at(
                file,
                l,
                format!("{what} needs {n} values, got {}", v.len()),
            ))
        }
    };
    let invalid = |err: CameraError| at(file, line, err.to_string());
    match (camera_model, distortion_model) {
        ("pinhole", "radtan" | "radial-tangential") => {
            need(4, "intrinsics", line, intr)?;
            if dist.len() != 4 && dist.len() != 5 {
                return Err(at(file, dist_line, "radtan distortion needs 4 or 5 values"));
            }
            let k3 = dist.get(4).copied().unwrap_or(0.0);
            Ok(Camera::PinholeRadtan(
                PinholeRadtan::new(
                    intr[0],
                    intr[1],
                    intr[2],
                    intr[3],
                    [dist[0], dist[1], dist[2], dist[3], k3],
                    size,
                )
                .map_err(invalid)?,
            ))
        }
        ("pinhole", "equidistant" | "equi") => {
            need(4, "intrinsics", line, intr)?;
            need(4, "distortion", dist_line, dist)?;
            Ok(Camera::KannalaBrandt(
                KannalaBrandt::new(
                    intr[0],
                    intr[1],
                    intr[2],
                    intr[3],
                    [dist[0], dist[1], dist[2], dist[3]],
                    size,
                )
                .map_err(invalid)?,
            ))
        }
        ("omni", "radtan" | "radial-tangential") => {
            need(5, "intrinsics", line, intr)?;
            need(4, "distortion", dist_line, dist)?;
            Ok(Camera::Mei(
                Mei::new(
                    intr[0],
                    [dist[0], dist[1], dist[2], dist[3]],
                    intr[1],
                    intr[2],
                    intr[3],
                    intr[4],
                    size,
                )
                .map_err(invalid)?,
            ))
        }
        (c, d) => Err(at(
            file,
            line,
            format!("unsupported camera/distortion model `{c}`/`{d}`"),
        )),
    }
}

/// Reads Kalibr's `camchain.yaml`: one entry per `camN` key with `camera_model`
/// (`pinhole`, `omni`), `distortion_model` (`radtan`, `equidistant`), `intrinsics`,
/// `distortion_coeffs`, `resolution`, optional `T_cam_imu` and `rostopic`.
pub fn read_kalibr_camchain(path: impl AsRef<Path>) -> Result<Vec<KalibrCamera>, CameraError> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let text = read_text(path)?;
    let e = |err| parse_error(&file, err);
    let doc = yaml::parse(&text).map_err(e)?;
    let mut cameras = Vec::new();
    for (name, node) in doc.entries() {
        let cm = node.require("camera_model").map_err(e)?;
        let dm = node.require("distortion_model").map_err(e)?;
        let intr = node.require("intrinsics").map_err(e)?;
        let dist = node.require("distortion_coeffs").map_err(e)?;
        let res_node = node.require("resolution").map_err(e)?;
        let res = res_node.as_f64_vec().map_err(e)?;
        if res.len() != 2 || res.iter().any(|v| *v < 0.0 || v.fract() != 0.0) {
            return Err(at(&file, res_node.line, "resolution needs 2 integers"));
        }
        let camera = camera_from_kalibr_like(
            &file,
            cm.as_str().map_err(e)?,
            dm.as_str().map_err(e)?,
            intr.line,
            &intr.as_f64_vec().map_err(e)?,
            &dist.as_f64_vec().map_err(e)?,
            dist.line,
            (res[0] as u32, res[1] as u32),
        )?;
        let cam_from_imu = match node.get("T_cam_imu") {
            Some(t) => {
                let (rows, data) = t.as_f64_rows().map_err(e)?;
                if rows != 4 {
                    return Err(at(&file, t.line, "T_cam_imu must be 4x4"));
                }
                Some(se3_from_rows(&data, &file, t.line)?)
            }
            None => None,
        };
        let rostopic = match node.get("rostopic") {
            Some(t) => Some(t.as_str().map_err(e)?.to_string()),
            None => None,
        };
        cameras.push(KalibrCamera {
            name: name.clone(),
            camera,
            cam_from_imu,
            rostopic,
        });
    }
    if cameras.is_empty() {
        return Err(at(&file, 1, "no camera in the file"));
    }
    Ok(cameras)
}
