//! Sequences of IMU samples, ground truth and feature tracks, and their EuRoC (ASL) folder
//! layout ([`read_euroc`], [`write_euroc`]), shared by recorded and simulated data.

mod euroc;

/// The per-image tracks (their home is [`crate::types`]).
pub use crate::types::{CameraFrame, FeatureObservation};
pub use euroc::{read_euroc, write_euroc};

use std::path::PathBuf;

use factorgraph::lie::Se3;
use factors::imu::{ImuNoise, ImuSample, ImuState};
use factors::vision::PinholeCamera;

/// A ground-truth state `T_wb`, `v_wb` and the IMU biases at time `t` (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruthState {
    /// Time (s) relative to the sequence's time origin.
    pub t: f64,
    /// The state (pose, velocity, biases).
    pub state: ImuState,
}

/// Camera calibration as in EuRoC's `cam0/sensor.yaml`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraCalibration {
    /// Pinhole intrinsics.
    pub camera: PinholeCamera,
    /// Radial-tangential distortion `[k1, k2, p1, p2]`.
    pub distortion: [f64; 4],
    /// Image `[width, height]` (px).
    pub resolution: [u32; 2],
    /// Camera-to-body extrinsic `T_bc` (EuRoC's `T_BS`).
    pub t_bc: Se3,
    /// Frame rate (Hz).
    pub rate_hz: f64,
}

/// A visual-inertial sequence: what a runner consumes, from a recording or the simulator.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sequence {
    /// Absolute time (ns) of `t = 0` (EuRoC timestamps are `time_origin_ns + t·10⁹`).
    pub time_origin_ns: i64,
    /// IMU samples, increasing time.
    pub imu: Vec<ImuSample>,
    /// Ground truth (may be empty).
    pub ground_truth: Vec<GroundTruthState>,
    /// Image times (s) (`cam0/data.csv`).
    pub frame_times: Vec<f64>,
    /// Feature tracks per image (`features0/data.csv`; empty for a recording without tracks).
    pub frames: Vec<CameraFrame>,
    /// Camera calibration, if known.
    pub camera: Option<CameraCalibration>,
    /// IMU noise densities, if known (`imu0/sensor.yaml`).
    pub imu_noise: Option<ImuNoise>,
}

/// Errors reading or writing a dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file's content could not be parsed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when not line-specific).
        line: usize,
        /// What went wrong.
        message: String,
    },
}
