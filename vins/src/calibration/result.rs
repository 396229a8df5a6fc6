//! What a calibration returns.

use factorgraph::lie::Se3;
use nalgebra::Vector2;

/// One view of the calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewResult {
    /// View number from the corner file.
    pub view: usize,
    /// `T_cb`: the board in the camera frame (`p_c = R_cb p_b + t_cb`).
    pub camera_from_board: Se3,
    /// Per corner `(corner id, residual uv_model − uv_detected)` in pixels.
    pub residuals: Vec<(usize, Vector2<f64>)>,
    /// RMS reprojection error of the view, `√(Σ‖r‖²/n)` (px).
    pub rms_px: f64,
}

/// Result of a calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationResult {
    /// CamOdoCal model name.
    pub model: &'static str,
    /// Names of the intrinsics.
    pub intrinsic_names: Vec<&'static str>,
    /// Estimated intrinsics.
    pub intrinsics: Vec<f64>,
    /// Standard deviations `√(σ̂² C_ii)` of the intrinsics (empty if not requested, `+∞` if
    /// the covariance is rank deficient), with
    /// `C = (JᵀJ)⁻¹` over all parameters and `σ̂² = Σr²/(m − n)`.
    pub std_devs: Vec<f64>,
    /// Per-view results.
    pub views: Vec<ViewResult>,
    /// RMS reprojection error `√(Σ‖r‖²/N)` over all `N` corners (OpenCV's definition), px.
    pub rms_px: f64,
    /// RMS of the closed-form start (distortion zero), px.
    pub initial_rms_px: f64,
    /// Residual variance `σ̂² = Σr²/(m − n)` (px²), `m` residuals, `n` parameters.
    pub residual_variance: f64,
    /// Why the covariance could not be computed (then every standard deviation is `+∞`),
    /// e.g. a rank-deficient Jacobian when an intrinsic is not observable from the views.
    pub covariance_note: Option<String>,
    /// Number of corners used.
    pub num_observations: usize,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// The solver's termination message.
    pub termination: String,
    /// Wall time of the joint refinement (s), without initialisation and covariance.
    pub solve_time_s: f64,
    /// Wall time of everything: initialisation, refinement, covariance (s).
    pub total_time_s: f64,
}
