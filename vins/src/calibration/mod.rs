//! Camera calibration from views of a planar chessboard, on the project's solver.
//!
//! # Pipeline ([`calibrate`])
//!
//! 1. **Closed-form start** ([`zhang`]): the DLT homography of every view (board plane → pixels),
//!    Zhang's linear solution for `fx, fy, cx, cy` (zero skew), then the pose `T_cb` of every
//!    view by planar PnP ([`planar_pnp`](crate::geometry::planar_pnp())).
//! 2. **Joint refinement**: one intrinsics block (any model of [`crate::camera`], distortion
//!    started at zero) and one `[ω, t]` block per view; one [`ReprojectionFactor`] per corner,
//!    `r = π(R(ω) X_b + t; θ) − uv` (pixels), differentiated with jets (analytic Jacobians for the
//!    pinhole radial-tangential model: [`RadtanReprojection`]); minimised by
//!    Levenberg–Marquardt in [`solvers::solve`].
//! 3. **Uncertainty**: `C = (JᵀJ)⁻¹` over all `n` parameters ([`solvers::Covariance`]) scaled by
//!    the residual variance `σ̂² = Σr²/(m − n)` over the `m = 2N` residuals of `N` corners:
//!    `std(θ_i) = √(σ̂² C_ii)` — OpenCV's `calibrateCameraExtended` definition.
//!
//! The reported RMS is OpenCV's: `√(Σ‖r‖²/N)` over corners.
//!
//! Corners come from a [`CornerFile`] (`image_size W H`, `board COLS ROWS SQUARE`,
//! `VIEW CORNER_ID U V` rows).

mod calibrate;
mod corners;
mod error;
mod factor;
mod options;
mod radtan_reprojection;
mod result;
pub mod zhang;

pub use calibrate::{calibrate, calibrate_kind};
pub use corners::{Board, Corner, CornerFile, ViewCorners};
pub use error::CalibrationError;
pub use factor::{CalibrationModel, ReprojectionFactor};
pub use options::{CalibrationModelKind, CalibrationOptions};
pub use radtan_reprojection::RadtanReprojection;
pub use result::{CalibrationResult, ViewResult};
pub use zhang::zhang_intrinsics;
