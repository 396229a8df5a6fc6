//! Reading VINS-Mono's own configuration files (`euroc_config.yaml`, OpenCV YAML with a
//! `%YAML:1.0` header and `!!opencv-matrix` extrinsics) into an [`EstimatorConfig`].
//!
//! Every top-level key of the file ends in exactly one of three lists:
//!
//! - **used**: it sets a field of [`EstimatorConfig`] (`acc_n`, `gyr_n`, `acc_w`, `gyr_w`,
//!   `g_norm`, `estimate_extrinsic`, `extrinsicRotation`, `extrinsicTranslation`, `estimate_td`,
//!   `td`, `max_solver_time`, `max_num_iterations`, `keyframe_parallax`, `focal_length`,
//!   `image_width`, `image_height`, and this project's own field names such as `window_size` or
//!   `pixel_sigma`), or the rate frames are handed to the estimator at (`freq`, returned as
//!   [`VinsMonoConfig::publish_rate_hz`] for [`PublishRate`](crate::frontend::PublishRate));
//! - **not used by the estimator**: a key VINS-Mono reads for another part (ROS topics and
//!   output paths, the camera model — parsed here with [`parse_camera_yaml`] and returned —, the
//!   feature tracker, loop closure, visualisation, rolling shutter);
//! - **unknown**: anything else. Unknown keys are listed, never silently ignored.
//!
//! Frames: `extrinsicRotation` / `extrinsicTranslation` are VINS-Mono's `imu^R_cam`,
//! `imu^T_cam`, i.e. the camera-to-body extrinsic `T_bc` (`p_b = R_bc p_c + p_bc`). With
//! `estimate_extrinsic: 2` (extrinsic unknown) the matrices may be absent; `T_bc` then starts at
//! the identity, as in VINS-Mono.
//!
//! VINS-Mono has no `focal_length` key (its `FOCAL_LENGTH` is the constant 460); the default is
//! kept unless the file sets one.

use std::path::Path;

use factorgraph::lie::Se3;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use thiserror::Error;

use super::config::{EstimatorConfig, ExtrinsicMode};
use crate::camera::yaml::{self, YamlError, YamlNode};
use crate::camera::{parse_camera_yaml, Camera, CameraError};

/// Why a VINS-Mono configuration could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: {message}")]
    Io {
        /// The file.
        file: String,
        /// The operating system's message.
        message: String,
    },
    /// A syntax error, a missing key or a value of the wrong type or range.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file (`<string>` for text parsed from memory).
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong and what is expected.
        message: String,
    },
}

/// Which part of VINS-Mono a key configures, for keys the estimator does not use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigPart {
    /// ROS topics and output paths.
    RosAndPaths,
    /// The camera model (returned as [`VinsMonoConfig::camera`]).
    Camera,
    /// The image feature tracker.
    FeatureTracker,
    /// Loop closure and the pose graph.
    LoopClosure,
    /// RViz visualisation.
    Visualization,
    /// Rolling-shutter compensation (not modelled: the estimator assumes a global shutter).
    RollingShutter,
}

impl ConfigPart {
    /// Short description, for logs.
    pub fn name(self) -> &'static str {
        match self {
            ConfigPart::RosAndPaths => "ROS topics / paths",
            ConfigPart::Camera => "camera model",
            ConfigPart::FeatureTracker => "feature tracker",
            ConfigPart::LoopClosure => "loop closure",
            ConfigPart::Visualization => "visualisation",
            ConfigPart::RollingShutter => "rolling shutter (not modelled)",
        }
    }
}

/// A top-level key of the file with its line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigKey {
    /// The key.
    pub key: String,
    /// 1-based line.
    pub line: usize,
}

/// Everything read from a VINS-Mono configuration file.
#[derive(Debug, Clone, PartialEq)]
pub struct VinsMonoConfig {
    /// The estimator's configuration: [`EstimatorConfig::default`] overwritten by the file.
    pub config: EstimatorConfig,
    /// The camera model (`model_type`, `projection_parameters`, …), if the file has one.
    pub camera: Option<Camera>,
    /// VINS-Mono's `freq` (Hz), if the file has it: its feature tracker tracks every image but
    /// hands frames to the estimator at this rate (10 in VINS-Mono's EuRoC files; 0: every
    /// frame). The estimator does not gate frames itself; a runner applies it with
    /// [`PublishRate`](crate::frontend::PublishRate).
    pub publish_rate_hz: Option<f64>,
    /// Keys that set a field of the configuration (or [`publish_rate_hz`](Self::publish_rate_hz)).
    pub used: Vec<ConfigKey>,
    /// Keys VINS-Mono reads for other parts, with the part.
    pub not_used: Vec<(ConfigKey, ConfigPart)>,
    /// Keys nobody knows: typos, or options of another VINS version.
    pub unknown: Vec<ConfigKey>,
    /// Remarks on values the estimator cannot honour (e.g. `rolling_shutter: 1`).
    pub warnings: Vec<String>,
}

/// Reads a VINS-Mono configuration file: the [`EstimatorConfig`] and the unknown keys (the
/// contract of the estimator; [`read_vins_mono_config_full`] returns everything).
pub fn read_vins_mono_config(path: &Path) -> Result<(EstimatorConfig, Vec<String>), ConfigError> {
    let full = read_vins_mono_config_full(path)?;
    Ok((
        full.config,
        full.unknown.into_iter().map(|k| k.key).collect(),
    ))
}

/// Reads a VINS-Mono configuration file with the used, not-used and unknown keys and the
/// camera model.
pub fn read_vins_mono_config_full(path: &Path) -> Result<VinsMonoConfig, ConfigError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        file: file.clone(),
        message: e.to_string(),
    })?;
    parse_vins_mono_config(&text, &file)
}

/// Keys VINS-Mono (and VINS-Fusion) read for parts other than the estimator.
const NOT_USED: &[(&str, ConfigPart)] = &[
    ("imu_topic", ConfigPart::RosAndPaths),
    ("image_topic", ConfigPart::RosAndPaths),
    ("output_path", ConfigPart::RosAndPaths),
    ("vins_folder", ConfigPart::RosAndPaths),
    ("model_type", ConfigPart::Camera),
    ("camera_name", ConfigPart::Camera),
    ("distortion_parameters", ConfigPart::Camera),
    ("projection_parameters", ConfigPart::Camera),
    ("mirror_parameters", ConfigPart::Camera),
    ("max_cnt", ConfigPart::FeatureTracker),
    ("min_dist", ConfigPart::FeatureTracker),
    ("F_threshold", ConfigPart::FeatureTracker),
    ("show_track", ConfigPart::FeatureTracker),
    ("equalize", ConfigPart::FeatureTracker),
    ("fisheye", ConfigPart::FeatureTracker),
    ("fisheye_mask", ConfigPart::FeatureTracker),
    ("loop_closure", ConfigPart::LoopClosure),
    ("load_previous_pose_graph", ConfigPart::LoopClosure),
    ("fast_relocalization", ConfigPart::LoopClosure),
    ("pose_graph_save_path", ConfigPart::LoopClosure),
    ("skip_cnt", ConfigPart::LoopClosure),
    ("skip_dis", ConfigPart::LoopClosure),
    ("save_image", ConfigPart::Visualization),
    ("visualize_imu_forward", ConfigPart::Visualization),
    ("visualize_camera_size", ConfigPart::Visualization),
    ("rolling_shutter", ConfigPart::RollingShutter),
    ("rolling_shutter_tr", ConfigPart::RollingShutter),
];

fn yaml_error(file: &str, e: YamlError) -> ConfigError {
    ConfigError::Parse {
        file: file.to_string(),
        line: e.line,
        message: e.message,
    }
}

fn at(file: &str, line: usize, message: impl Into<String>) -> ConfigError {
    ConfigError::Parse {
        file: file.to_string(),
        line,
        message: message.into(),
    }
}

/// A scalar read as a number; an error names the key and the expected range.
fn number(file: &str, key: &str, node: &YamlNode) -> Result<f64, ConfigError> {
    node.as_f64()
        .map_err(|e| at(file, e.line, format!("`{key}`: {}", e.message)))
}

fn positive(file: &str, key: &str, node: &YamlNode) -> Result<f64, ConfigError> {
    let v = number(file, key, node)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(at(file, node.line, format!("`{key}` must be > 0, got {v}")))
    }
}

fn non_negative(file: &str, key: &str, node: &YamlNode) -> Result<f64, ConfigError> {
    let v = number(file, key, node)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(at(
            file,
            node.line,
            format!("`{key}` must be >= 0, got {v}"),
        ))
    }
}

fn count(file: &str, key: &str, node: &YamlNode) -> Result<usize, ConfigError> {
    let v = number(file, key, node)?;
    if v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64 {
        Ok(v as usize)
    } else {
        Err(at(
            file,
            node.line,
            format!("`{key}` must be a non-negative integer, got {v}"),
        ))
    }
}

/// `0`/`1` (VINS-Mono's flags) or `true`/`false`.
fn flag(file: &str, key: &str, node: &YamlNode) -> Result<bool, ConfigError> {
    let s = node
        .as_str()
        .map_err(|e| at(file, e.line, format!("`{key}`: {}", e.message)))?;
    match s.trim() {
        "0" | "false" => Ok(false),
        "1" | "true" => Ok(true),
        other => Err(at(
            file,
            node.line,
            format!("`{key}` must be 0 or 1, got `{other}`"),
        )),
    }
}

fn matrix(
    file: &str,
    key: &str,
    node: &YamlNode,
    rows: usize,
    cols: usize,
) -> Result<Vec<f64>, ConfigError> {
    let (r, c, data) = node
        .as_opencv_matrix()
        .map_err(|e| at(file, e.line, format!("`{key}`: {}", e.message)))?;
    if (r, c) != (rows, cols) {
        return Err(at(
            file,
            node.line,
            format!("`{key}` must be a {rows}x{cols} matrix, got {r}x{c}"),
        ));
    }
    Ok(data)
}

/// Parses the text of a VINS-Mono configuration; `file` names it in errors.
pub fn parse_vins_mono_config(text: &str, file: &str) -> Result<VinsMonoConfig, ConfigError> {
    let doc = yaml::parse(text).map_err(|e| yaml_error(file, e))?;
    let mut config = EstimatorConfig::default();
    let mut used = Vec::new();
    let mut not_used = Vec::new();
    let mut unknown = Vec::new();
    let mut warnings = Vec::new();
    let mut rotation: Option<(Matrix3<f64>, usize)> = None;
    let mut translation: Option<Vector3<f64>> = None;
    let mut extrinsic_line = None;
    let mut publish_rate_hz = None;
    let c = &mut config;
    for (key, node) in doc.entries() {
        let f = file;
        let k = key.as_str();
        let known = match k {
            "acc_n" => {
                c.acc_n = positive(f, k, node)?;
                true
            }
            "gyr_n" => {
                c.gyr_n = positive(f, k, node)?;
                true
            }
            "acc_w" => {
                c.acc_w = positive(f, k, node)?;
                true
            }
            "gyr_w" => {
                c.gyr_w = positive(f, k, node)?;
                true
            }
            "g_norm" => {
                c.g_norm = positive(f, k, node)?;
                true
            }
            "estimate_extrinsic" => {
                c.extrinsic_mode = match count(f, k, node)? {
                    0 => ExtrinsicMode::Fixed,
                    1 => ExtrinsicMode::Refine,
                    2 => ExtrinsicMode::Calibrate,
                    v => {
                        return Err(at(
                            f,
                            node.line,
                            format!("`estimate_extrinsic` must be 0, 1 or 2, got {v}"),
                        ))
                    }
                };
                extrinsic_line = Some(node.line);
                true
            }
            "extrinsicRotation" => {
                let d = matrix(f, k, node, 3, 3)?;
                rotation = Some((Matrix3::from_row_slice(&d), node.line));
                true
            }
            "extrinsicTranslation" => {
                let d = matrix(f, k, node, 3, 1)?;
                translation = Some(Vector3::new(d[0], d[1], d[2]));
                true
            }
            "estimate_td" => {
                c.estimate_td = flag(f, k, node)?;
                true
            }
            "td" => {
                c.td = number(f, k, node)?;
                true
            }
            "max_solver_time" => {
                c.max_solver_time = positive(f, k, node)?;
                true
            }
            "max_num_iterations" => {
                c.max_num_iterations = count(f, k, node)?;
                true
            }
            "keyframe_parallax" => {
                c.keyframe_parallax = positive(f, k, node)?;
                true
            }
            "focal_length" => {
                c.focal_length = positive(f, k, node)?;
                true
            }
            "image_width" => {
                c.image_size[0] = count(f, k, node)? as u32;
                true
            }
            "image_height" => {
                c.image_size[1] = count(f, k, node)? as u32;
                true
            }
            "freq" => {
                publish_rate_hz = Some(non_negative(f, k, node)?);
                true
            }
            _ => project_key(c, f, k, node)?,
        };
        let entry = ConfigKey {
            key: key.clone(),
            line: node.line,
        };
        if known {
            used.push(entry);
        } else if let Some((_, part)) = NOT_USED.iter().find(|(n, _)| *n == k) {
            if k == "rolling_shutter" && flag(f, k, node)? {
                warnings.push(format!(
                    "{f}:{}: rolling_shutter: 1 is not modelled; the estimator assumes a global \
                     shutter",
                    node.line
                ));
            }
            not_used.push((entry, *part));
        } else {
            unknown.push(entry);
        }
    }
    match (config.extrinsic_mode, rotation, translation) {
        (_, Some((r, line)), Some(p)) => {
            let orth = (r.transpose() * r - Matrix3::identity()).abs().max();
            if orth > 1e-6 || r.determinant() < 0.0 {
                return Err(at(
                    file,
                    line,
                    format!("`extrinsicRotation` is not a rotation (|RᵀR − I| = {orth:e})"),
                ));
            }
            config.t_bc = Se3::new(
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
                p,
            );
        }
        (ExtrinsicMode::Calibrate, None, None) => config.t_bc = Se3::identity(),
        (mode, r, p) => {
            let missing = match (r.is_some(), p.is_some()) {
                (false, false) => "`extrinsicRotation` and `extrinsicTranslation` are",
                (false, true) => "`extrinsicRotation` is",
                _ => "`extrinsicTranslation` is",
            };
            return Err(at(
                file,
                extrinsic_line.unwrap_or(1),
                format!(
                    "{missing} missing; `estimate_extrinsic: {}` needs both (or use \
                     `estimate_extrinsic: 2` to calibrate the rotation online)",
                    match mode {
                        ExtrinsicMode::Fixed => 0,
                        ExtrinsicMode::Refine => 1,
                        ExtrinsicMode::Calibrate => 2,
                    }
                ),
            ));
        }
    }
    let camera = if doc.get("model_type").is_some() {
        Some(parse_camera_yaml(text, file).map_err(|e| match e {
            CameraError::Parse {
                file,
                line,
                message,
            } => ConfigError::Parse {
                file,
                line,
                message,
            },
            other => at(file, 1, other.to_string()),
        })?)
    } else {
        None
    };
    Ok(VinsMonoConfig {
        config,
        camera,
        publish_rate_hz,
        used,
        not_used,
        unknown,
        warnings,
    })
}

/// This project's own [`EstimatorConfig`] field names (scalars only), so that a file can also
/// set what VINS-Mono hard-codes. Returns whether `key` is one of them.
fn project_key(
    c: &mut EstimatorConfig,
    f: &str,
    k: &str,
    node: &YamlNode,
) -> Result<bool, ConfigError> {
    match k {
        "window_size" => c.window_size = count(f, k, node)?.max(1),
        "pixel_sigma" => c.pixel_sigma = positive(f, k, node)?,
        "min_track_length" => c.min_track_length = count(f, k, node)?,
        "max_window_features" => c.max_window_features = count(f, k, node)?,
        "outlier_reprojection_px" => c.outlier_reprojection_px = positive(f, k, node)?,
        "initial_depth" => c.initial_depth = positive(f, k, node)?,
        "num_threads" => c.num_threads = count(f, k, node)?.max(1),
        "min_excitation" => c.min_excitation = non_negative(f, k, node)?,
        "init_min_correspondences" => c.init_min_correspondences = count(f, k, node)?,
        "init_min_parallax" => c.init_min_parallax = non_negative(f, k, node)?,
        "init_retry_interval" => c.init_retry_interval = non_negative(f, k, node)?,
        "static_initialization" => c.static_initialization = flag(f, k, node)?,
        "failure_min_features" => c.failure_min_features = count(f, k, node)?,
        "failure_max_translation" => c.failure_max_translation = positive(f, k, node)?,
        "failure_max_rotation_deg" => c.failure_max_rotation_deg = positive(f, k, node)?,
        "failure_max_bias_accel" => c.failure_max_bias_accel = positive(f, k, node)?,
        "failure_max_bias_gyro" => c.failure_max_bias_gyro = positive(f, k, node)?,
        "failure_max_extrinsic_change" => c.failure_max_extrinsic_change = positive(f, k, node)?,
        "motion_only_ba" => c.motion_only_ba = flag(f, k, node)?,
        _ => return Ok(false),
    }
    Ok(true)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::camera::CameraModel;

    fn shared(name: &str) -> std::path::PathBuf {
        factorgraph::testing::shared_data("vio/vins_mono_config").join(name)
    }

    fn keys(k: &[ConfigKey]) -> Vec<&str> {
        k.iter().map(|k| k.key.as_str()).collect()
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn config_yaml_reads_vins_mono_euroc_config() {
        let r = read_vins_mono_config_full(&shared("euroc_config.yaml")).unwrap();
        let d = EstimatorConfig::default();
        // The defaults are VINS-Mono's EuRoC file, so every value agrees.
        assert_eq!(r.config.acc_n, 0.08);
        assert_eq!(r.config.gyr_w, 2.0e-6);
        assert_eq!(r.config.g_norm, 9.81007);
        assert_eq!(r.config.max_num_iterations, 8);
        assert_eq!(r.config.extrinsic_mode, ExtrinsicMode::Fixed);
        assert!(!r.config.estimate_td);
        assert_eq!(r.config.image_size, [752, 480]);
        assert_eq!(r.publish_rate_hz, Some(10.0));
        assert!((r.config.t_bc.translation - d.t_bc.translation).norm() < 1e-15);
        assert!(r.config.t_bc.rotation.angle_to(&d.t_bc.rotation) < 1e-9);
        assert!(r.unknown.is_empty(), "unknown: {:?}", r.unknown);
        assert!(r.warnings.is_empty());
        let used = keys(&r.used);
        for k in [
            "acc_n",
            "extrinsicRotation",
            "extrinsicTranslation",
            "keyframe_parallax",
            "td",
            "image_width",
            "freq",
        ] {
            assert!(used.contains(&k), "{k} not used");
        }
        let not_used: Vec<&str> = r.not_used.iter().map(|(k, _)| k.key.as_str()).collect();
        for k in [
            "imu_topic",
            "max_cnt",
            "loop_closure",
            "rolling_shutter",
            "model_type",
        ] {
            assert!(not_used.contains(&k), "{k} not listed as not used");
        }
        assert_eq!(
            r.used.len() + r.not_used.len(),
            doc_key_count(&shared("euroc_config.yaml"))
        );
        let cam = r.camera.unwrap();
        assert_eq!(cam.model_name(), "PINHOLE");
        assert!((cam.intrinsics()[0] - 461.6).abs() < 1e-9);
        let line = r.used.iter().find(|k| k.key == "acc_n").unwrap().line;
        assert_eq!(line, 59);
    }

    fn doc_key_count(path: &Path) -> usize {
        let text = std::fs::read_to_string(path).unwrap();
        yaml::parse(&text).unwrap().entries().len()
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn config_yaml_reads_no_extrinsic_and_tum_configs() {
        let (c, unknown) =
            read_vins_mono_config(&shared("euroc_config_no_extrinsic.yaml")).unwrap();
        assert_eq!(c.extrinsic_mode, ExtrinsicMode::Calibrate);
        assert_eq!(c.t_bc, Se3::identity());
        assert_eq!(c.acc_w, 0.0002);
        assert!(unknown.is_empty());

        let r = read_vins_mono_config_full(&shared("tum_config.yaml")).unwrap();
        assert_eq!(r.config.g_norm, 9.80766);
        assert_eq!(r.config.image_size, [512, 512]);
        assert_eq!(r.config.extrinsic_mode, ExtrinsicMode::Fixed);
        assert!((r.config.t_bc.translation.x - 4.451_191_711_394_08e-2).abs() < 1e-15);
        assert_eq!(r.camera.unwrap().model_name(), "KANNALA_BRANDT");
        assert!(r.unknown.is_empty());
    }

    const MINIMAL: &str = "%YAML:1.0\nacc_n: 0.1\ngyr_n: 0.01\nestimate_extrinsic: 2\n";

    #[test]
    fn config_yaml_lists_unknown_keys_and_project_keys() {
        let text = format!("{MINIMAL}window_size: 7\nacc_nn: 3\nfancy:\n  a: 1\n");
        let r = parse_vins_mono_config(&text, "x.yaml").unwrap();
        assert_eq!(r.config.acc_n, 0.1);
        assert_eq!(r.config.window_size, 7);
        assert_eq!(keys(&r.unknown), ["acc_nn", "fancy"]);
        assert_eq!(r.unknown[0].line, 6);
        assert!(r.camera.is_none());
    }

    #[test]
    fn config_yaml_errors_name_file_and_line() {
        let bad = |text: &str| {
            parse_vins_mono_config(text, "c.yaml")
                .unwrap_err()
                .to_string()
        };
        let e = bad(&format!("{MINIMAL}g_norm: -9.8\n"));
        assert!(e.starts_with("c.yaml:5:") && e.contains("g_norm"), "{e}");
        let e = bad(&format!("{MINIMAL}td: abc\n"));
        assert!(e.starts_with("c.yaml:5:") && e.contains("td"), "{e}");
        let e = bad("%YAML:1.0\nestimate_extrinsic: 0\n");
        assert!(e.starts_with("c.yaml:2:") && e.contains("missing"), "{e}");
        let e = bad("%YAML:1.0\nestimate_extrinsic: 3\n");
        assert!(e.contains("0, 1 or 2"), "{e}");
        let e = bad(
            "%YAML:1.0\nestimate_extrinsic: 1\nextrinsicRotation: !!opencv-matrix\n   rows: 3\n   \
             cols: 3\n   dt: d\n   data: [1,0,0, 0,2,0, 0,0,1]\nextrinsicTranslation: \
             !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [0,0,0]\n",
        );
        // A block value reports the line of its first entry (`rows:`).
        assert!(
            e.starts_with("c.yaml:4:") && e.contains("not a rotation"),
            "{e}"
        );
        let e = bad(&format!("{MINIMAL}estimate_td: 2\n"));
        assert!(e.contains("0 or 1"), "{e}");
        let e = bad(&format!("{MINIMAL}  bad indent: 1\n"));
        assert!(e.starts_with("c.yaml:5:"), "{e}");
        let e = read_vins_mono_config(Path::new("/nonexistent/c.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/nonexistent/c.yaml:"), "{e}");
    }

    #[test]
    fn config_yaml_warns_about_rolling_shutter() {
        let r =
            parse_vins_mono_config(&format!("{MINIMAL}rolling_shutter: 1\n"), "r.yaml").unwrap();
        assert_eq!(r.warnings.len(), 1);
        assert!(r.warnings[0].starts_with("r.yaml:5:"));
    }
}
