//! The estimator's configuration: one plain struct with EuRoC defaults, serialisable with serde.
//!
//! Field names follow VINS-Mono's `euroc_config.yaml` where a key exists there (`acc_n`,
//! `keyframe_parallax`, `max_solver_time`, …), so a VINS-Mono user recognises them; the reader of
//! VINS-Mono's own YAML files lives next to this file.

use factorgraph::lie::Se3;
use factors::imu::ImuNoise;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// How the camera–IMU extrinsic `T_bc` is treated (VINS-Mono's `estimate_extrinsic`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum ExtrinsicMode {
    /// `0`: the given `T_bc` is exact and held constant.
    #[default]
    Fixed,
    /// `1`: the given `T_bc` is an initial guess, refined in the window.
    Refine,
    /// `2`: unknown; the rotation is calibrated online from relative rotations before
    /// initialisation, then refined in the window.
    Calibrate,
}

/// Robust loss on the visual residuals.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum VisualLoss {
    /// Cauchy with the given scale (in units of the whitened residual; VINS-Mono: 1.0).
    Cauchy(f64),
    /// Huber with the given scale (in units of the whitened residual).
    Huber(f64),
    /// No robust loss.
    None,
}

/// Everything the estimator needs to know about the sensors and its own budget.
///
/// `Default` is VINS-Mono's `euroc_config.yaml` (EuRoC cam0 + ADIS16448, window of 10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EstimatorConfig {
    // --- camera ---------------------------------------------------------------------------
    /// Image `[width, height]` (px).
    pub image_size: [u32; 2],
    /// Focal length (px) used to express pixel thresholds and the visual noise on the
    /// normalised plane (VINS-Mono's `FOCAL_LENGTH`, 460).
    pub focal_length: f64,
    /// Standard deviation of a feature measurement (px at `focal_length`; VINS-Mono: 1.5).
    pub pixel_sigma: f64,
    /// Count the anchor observation's noise in every projection residual. The anchored
    /// inverse-depth factor (VINS-Mono's) takes a feature's first observation `m_0` as exact, so
    /// the residual of each other observation carries the noise of `m_0` as well as its own,
    /// covariance `σ²(I + T Tᵀ)` with `T` the transfer of the anchor ray (`≈ I` between nearby
    /// frames). On: the residuals are weighted with `2σ²` (sqrt information `f / (√2 σ)`);
    /// off (default, VINS-Mono): with `σ²`. Measured on the simulator (8 s, truth
    /// initialisation): NEES of the latest pose 13.8 → 6.2 (χ²₆ mean 6).
    pub count_anchor_noise: bool,
    /// Camera-to-body extrinsic `T_bc` (VINS-Mono's `extrinsicRotation` / `extrinsicTranslation`,
    /// camera frame to IMU frame).
    pub t_bc: Se3,
    /// How `t_bc` is treated.
    pub extrinsic_mode: ExtrinsicMode,
    /// Standard deviations `[σ_p (m), σ_θ (deg)]` of the configured `t_bc` when it is estimated
    /// ([`ExtrinsicMode::Refine`] / [`ExtrinsicMode::Calibrate`]): a Gaussian prior on the
    /// extrinsic block at its initial value. Without it the first windows after initialisation,
    /// which observe the extrinsic translation only weakly, can move it by metres.
    pub extrinsic_prior_sigma: [f64; 2],
    /// Estimate the camera–IMU time offset online (`estimate_td`).
    pub estimate_td: bool,
    /// Initial time offset (s): image clock + `td` = IMU clock (`td`).
    pub td: f64,

    // --- IMU ------------------------------------------------------------------------------
    /// Accelerometer white-noise density (m/s²/√Hz) (`acc_n`).
    pub acc_n: f64,
    /// Gyroscope white-noise density (rad/s/√Hz) (`gyr_n`).
    pub gyr_n: f64,
    /// Accelerometer bias random walk (m/s³/√Hz) (`acc_w`).
    pub acc_w: f64,
    /// Gyroscope bias random walk (rad/s²/√Hz) (`gyr_w`).
    pub gyr_w: f64,
    /// Gravity magnitude (m/s²) (`g_norm`).
    pub g_norm: f64,
    /// The IMU's continuous-time noise densities (Kalibr's `imu.yaml`, EuRoC's
    /// `imu0/sensor.yaml`: `accelerometer_noise_density` σ_a (m/s²/√Hz), … `gyroscope_random_walk`
    /// σ_bg (rad/s²/√Hz)). When set they define the preintegration covariance (discretised with
    /// each sample's Δt) and `acc_n`, `gyr_n`, `acc_w`, `gyr_w` are not used.
    ///
    /// VINS-Mono's values are per-sample standard deviations at 200 Hz (see
    /// [`ImuNoise::from_vins_mono`]); its `acc_w = 4e-5`, `gyr_w = 2e-6` amount to bias random
    /// walks of σ_ba = 2.8e-6 m/s³/√Hz and σ_bg = 1.4e-7 rad/s²/√Hz, about 1000× and 140× below the
    /// ADIS16448's calibrated 3e-3 and 1.9e-5: the window and its prior then hold the biases
    /// almost constant for the whole run and cannot follow the real accelerometer bias, which
    /// drifts by ~0.1 m/s² over tens of seconds on V1_01 (its ground truth's `b_a`).
    pub imu_noise: Option<ImuNoise>,

    // --- window and solver ------------------------------------------------------------------
    /// Number of keyframes in the sliding window, the latest frame not counted (VINS-Mono:
    /// `WINDOW_SIZE` = 10).
    pub window_size: usize,
    /// Average parallax (px at `focal_length`) above which the second-newest frame is a
    /// keyframe (`keyframe_parallax`).
    pub keyframe_parallax: f64,
    /// Wall-time budget of one window solve (s) (`max_solver_time`).
    pub max_solver_time: f64,
    /// Iteration budget of one window solve (`max_num_iterations`).
    pub max_num_iterations: usize,
    /// Robust loss on the visual residuals.
    pub visual_loss: VisualLoss,
    /// Minimum number of observations of a feature before it enters the window optimisation
    /// (VINS-Mono: 2, and a first observation before the last two frames).
    pub min_track_length: usize,
    /// Largest number of features in one window optimisation, the longest tracks first (VINS-Mono
    /// bounds them in its front end, `max_cnt` = 150 tracked features; 0: no bound).
    pub max_window_features: usize,
    /// Reprojection error (px at `focal_length`) above which a feature is removed after the
    /// solve (VINS-Mono: 3).
    pub outlier_reprojection_px: f64,
    /// Initial depth (m) of a feature that cannot be triangulated (VINS-Mono: 5).
    pub initial_depth: f64,
    /// Number of solver threads (1: deterministic and what the speed targets assume).
    pub num_threads: usize,

    // --- initialisation -----------------------------------------------------------------------
    /// Standard deviation of the accelerometer (m/s²) over the window below which the platform
    /// counts as not excited enough to initialise (VINS-Mono: 0.25).
    pub min_excitation: f64,
    /// Minimum number of correspondences between the reference frame and the latest frame for
    /// the vision-only SfM (VINS-Mono: 20, at an average parallax of 30 px).
    pub init_min_correspondences: usize,
    /// Minimum average parallax (px at `focal_length`) between the SfM reference frame and the
    /// latest frame (VINS-Mono: 30).
    pub init_min_parallax: f64,
    /// Seconds between initialisation attempts (VINS-Mono: 0.1).
    pub init_retry_interval: f64,
    /// Initialise gravity direction and gyroscope bias from a static start (beyond VINS-Mono).
    pub static_initialization: bool,

    // --- failure detection -----------------------------------------------------------------------
    /// Fewer tracked features in the latest frame than this is a failure (VINS-Mono counts it
    /// but does not reset; 0 disables).
    pub failure_min_features: usize,
    /// Position jump (m) between consecutive outputs that counts as a failure (VINS-Mono: 5).
    pub failure_max_translation: f64,
    /// Rotation jump (deg) between consecutive outputs that counts as a failure (VINS-Mono: 50).
    pub failure_max_rotation_deg: f64,
    /// Accelerometer-bias norm (m/s²) that counts as a failure (VINS-Mono: 2.5).
    pub failure_max_bias_accel: f64,
    /// Gyroscope-bias norm (rad/s) that counts as a failure (VINS-Mono: 1.0).
    pub failure_max_bias_gyro: f64,
    /// Extrinsic change (m) that counts as a failure when the extrinsic is estimated.
    pub failure_max_extrinsic_change: f64,

    /// Fraction of the window's established features (those already consistent with an earlier
    /// solved window) removed as outliers after one solve above which the window counts as
    /// inconsistent, a failure (beyond VINS-Mono, which keeps tracking; 0 disables). Needs at
    /// least 20 established features in the solve.
    pub failure_max_outlier_fraction: f64,

    /// After each window solve, move the window back so that its oldest frame keeps the yaw
    /// and position it had before the solve (VINS-Mono's `double2vector`; see
    /// [`gauge_correction`](super::gauge_correction)). Off by default: here the oldest pose is
    /// held constant until the first marginal prior, which then holds the gauge, so the
    /// re-anchoring moves the window against the prior; on V1_01 with simulated tracks
    /// (3–21 s, `--truth-init`, 1 s solver budget) it raised the ATE from 0.032 m to 0.042 m and
    /// the scale error from 0.29 % to 2.4 %.
    pub reanchor_gauge: bool,

    // --- outputs ---------------------------------------------------------------------------
    /// Run the lean motion-only visual-inertial BA of the newest frame at camera rate
    /// ([`FrameResult::motion_only_state`](super::FrameResult::motion_only_state)).
    pub motion_only_ba: bool,
    /// Compute the covariance of the newest pose from the window after each solve
    /// ([`FrameResult::pose_covariance`](super::FrameResult::pose_covariance); costs one sparse
    /// factorisation of the window per frame).
    pub report_covariance: bool,
}

impl EstimatorConfig {
    /// The extrinsic rotation `q_bc` (camera to body).
    pub fn q_bc(&self) -> UnitQuaternion<f64> {
        self.t_bc.rotation
    }

    /// The extrinsic translation `p_bc` (camera origin in the body frame).
    pub fn p_bc(&self) -> Vector3<f64> {
        self.t_bc.translation
    }

    /// The gravity vector in the world frame, `[0, 0, −g_norm]` (z up).
    pub fn gravity(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -self.g_norm)
    }

    /// The continuous-time noise densities the preintegration uses: [`imu_noise`](Self::imu_noise)
    /// when set, else VINS-Mono's `acc_n, gyr_n, acc_w, gyr_w` converted at the sample period
    /// `imu_dt` (s) ([`ImuNoise::from_vins_mono`]).
    pub fn imu_noise_densities(&self, imu_dt: f64) -> ImuNoise {
        self.imu_noise.unwrap_or_else(|| {
            ImuNoise::from_vins_mono(self.acc_n, self.gyr_n, self.acc_w, self.gyr_w, imu_dt)
        })
    }

    /// The standard deviation of a feature on the normalised image plane (`pixel_sigma /
    /// focal_length`).
    pub fn normalized_sigma(&self) -> f64 {
        self.pixel_sigma / self.focal_length
    }
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        // VINS-Mono's euroc_config.yaml: imu^R_cam and imu^T_cam of EuRoC cam0.
        let r_bc = Matrix3::new(
            0.0148655429818,
            -0.999880929698,
            0.00414029679422,
            0.999557249008,
            0.0149672133247,
            0.025715529948,
            -0.0257744366974,
            0.00375618835797,
            0.999660727178,
        );
        let t_bc = Se3::new(
            UnitQuaternion::from_matrix(&r_bc),
            Vector3::new(-0.0216401454975, -0.064676986768, 0.00981073058949),
        );
        Self {
            image_size: [752, 480],
            focal_length: 460.0,
            pixel_sigma: 1.5,
            count_anchor_noise: false,
            t_bc,
            extrinsic_mode: ExtrinsicMode::Fixed,
            extrinsic_prior_sigma: [0.1, 5.0],
            estimate_td: false,
            td: 0.0,
            acc_n: 0.08,
            gyr_n: 0.004,
            acc_w: 0.00004,
            gyr_w: 2.0e-6,
            g_norm: 9.81007,
            imu_noise: None,
            window_size: 10,
            keyframe_parallax: 10.0,
            max_solver_time: 0.04,
            max_num_iterations: 8,
            visual_loss: VisualLoss::Cauchy(1.0),
            min_track_length: 2,
            max_window_features: 150,
            outlier_reprojection_px: 3.0,
            initial_depth: 5.0,
            num_threads: 1,
            min_excitation: 0.25,
            init_min_correspondences: 20,
            init_min_parallax: 30.0,
            init_retry_interval: 0.1,
            static_initialization: true,
            failure_min_features: 0,
            failure_max_translation: 5.0,
            failure_max_rotation_deg: 50.0,
            failure_max_bias_accel: 2.5,
            failure_max_bias_gyro: 1.0,
            failure_max_extrinsic_change: 0.5,
            failure_max_outlier_fraction: 0.3,
            reanchor_gauge: false,
            motion_only_ba: false,
            report_covariance: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_extrinsic_is_a_rotation_close_to_vins_mono_matrix() {
        let c = EstimatorConfig::default();
        let r = c.q_bc().to_rotation_matrix();
        assert!((r.matrix()[(0, 1)] + 0.999880929698).abs() < 1e-6);
        assert!((c.gravity().z + 9.81007).abs() < 1e-12);
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = EstimatorConfig::default();
        let s = serde_json::to_string(&c).unwrap();
        let back: EstimatorConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
    }
}
