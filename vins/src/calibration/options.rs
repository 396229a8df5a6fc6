//! Options of [`calibrate`](super::calibrate()).

use super::CalibrationError;
use serde::{Deserialize, Serialize};
use solvers::LinearSolverKind;

/// The camera model to calibrate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum CalibrationModelKind {
    /// Pinhole with OpenCV's five radial-tangential coefficients (`pinhole-radtan`).
    #[default]
    PinholeRadtan,
    /// Kannala–Brandt equidistant fisheye (`kannala-brandt`).
    KannalaBrandt,
    /// MEI unified projection (`mei`).
    Mei,
}

impl CalibrationModelKind {
    /// The command-line name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::PinholeRadtan => "pinhole-radtan",
            Self::KannalaBrandt => "kannala-brandt",
            Self::Mei => "mei",
        }
    }
}

impl std::str::FromStr for CalibrationModelKind {
    type Err = CalibrationError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pinhole-radtan" | "pinhole" => Ok(Self::PinholeRadtan),
            "kannala-brandt" | "equidistant" => Ok(Self::KannalaBrandt),
            "mei" => Ok(Self::Mei),
            other => Err(CalibrationError::InvalidOption(format!(
                "unknown model `{other}` (pinhole-radtan, kannala-brandt, mei)"
            ))),
        }
    }
}

/// Options of the joint refinement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CalibrationOptions {
    /// Maximum Levenberg–Marquardt iterations (default 100).
    pub max_iterations: usize,
    /// Relative cost decrease that ends the solve (default 1e-12).
    pub function_tolerance: f64,
    /// Relative step size that ends the solve (default 1e-10).
    pub parameter_tolerance: f64,
    /// Max-norm of the gradient that ends the solve (default 1e-10).
    pub gradient_tolerance: f64,
    /// Linear solver (default dense Schur: the `6·views` pose unknowns are eliminated view by
    /// view, leaving the intrinsics; on OpenCV's 13 views 30 % fewer instructions per
    /// iteration than dense normal Cholesky of all `9 + 6·views` unknowns).
    pub linear_solver: LinearSolverKind,
    /// Minimum corners for a view to be used (default 6).
    pub min_corners_per_view: usize,
    /// Compute standard deviations (default `true`).
    pub covariance: bool,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            function_tolerance: 1e-12,
            parameter_tolerance: 1e-10,
            gradient_tolerance: 1e-10,
            linear_solver: LinearSolverKind::DenseSchur,
            min_corners_per_view: 6,
            covariance: true,
        }
    }
}

impl CalibrationOptions {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        if self.max_iterations == 0 {
            return Err(CalibrationError::InvalidOption(
                "max_iterations must be > 0".into(),
            ));
        }
        if self.min_corners_per_view < 4 {
            return Err(CalibrationError::InvalidOption(
                "min_corners_per_view must be >= 4".into(),
            ));
        }
        for (name, v) in [
            ("function_tolerance", self.function_tolerance),
            ("parameter_tolerance", self.parameter_tolerance),
            ("gradient_tolerance", self.gradient_tolerance),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(CalibrationError::InvalidOption(format!(
                    "{name} must be finite and >= 0"
                )));
            }
        }
        Ok(())
    }
}
