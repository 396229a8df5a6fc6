//! The reprojection factor of calibration: a board corner observed in one view, with the
//! camera's intrinsics estimated.
//!
//! ```text
//! r = π(R(ω) X_b + t; θ) − uv          (2 residuals, pixels)
//! ```
//!
//! Blocks: the intrinsics `θ` ([`ProjectionModel::NUM_INTRINSICS`], Euclidean) and the view
//! pose `T_cb = [ω, t]` (board in camera: rotation vector `ω`, translation `t`, as OpenCV's
//! `rvec`/`tvec`; 6, Euclidean). Jacobians are forward-mode jets of the model's one generic
//! projection ([`ProjectionModel::project_generic`]), gradient-checked in the tests.

use crate::camera::{KannalaBrandt, Mei, PinholeRadtan, ProjectionModel, Scaramuzza};
use factorgraph::lie::angle_axis_rotate_point;
use factorgraph::{AutoDiffCostFunction, CostFunction, CostFunctor, Scalar};
use nalgebra::{Vector2, Vector3};
use std::marker::PhantomData;
use std::sync::Arc;

/// Reprojection residual of a board corner (see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct ReprojectionFactor<M> {
    /// The corner in the board frame.
    pub point_b: Vector3<f64>,
    /// The detected pixel.
    pub uv: Vector2<f64>,
    model: PhantomData<fn() -> M>,
}

impl<M> ReprojectionFactor<M> {
    /// A factor for corner `point_b` seen at `uv`.
    pub fn new(point_b: Vector3<f64>, uv: Vector2<f64>) -> Self {
        Self {
            point_b,
            uv,
            model: PhantomData,
        }
    }
}

impl<M: ProjectionModel> CostFunctor for ReprojectionFactor<M> {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[M::NUM_INTRINSICS, 6];

    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let x = [
            T::from_f64(self.point_b.x),
            T::from_f64(self.point_b.y),
            T::from_f64(self.point_b.z),
        ];
        let mut pc = [T::zero(); 3];
        angle_axis_rotate_point(&p[1][0..3], &x, &mut pc);
        for (c, t) in pc.iter_mut().zip(&p[1][3..6]) {
            *c += *t;
        }
        let Some([u, v]) = M::project_generic(p[0], &pc) else {
            return false;
        };
        r[0] = u - self.uv.x;
        r[1] = v - self.uv.y;
        true
    }
}

/// A camera model that can be calibrated: it gives the reprojection cost of one corner (jets of
/// the model's generic projection, or analytic Jacobians).
pub trait CalibrationModel: ProjectionModel + 'static {
    /// The reprojection cost of one corner, differentiated with jets of size
    /// `NUM_INTRINSICS + 6`.
    fn reprojection_cost(point_b: Vector3<f64>, uv: Vector2<f64>) -> Arc<dyn CostFunction>;
}

/// Analytic Jacobians ([`RadtanReprojection`](super::RadtanReprojection)): the model OpenCV's
/// `calibrateCamera` fits, and the one calibrated most often.
impl CalibrationModel for PinholeRadtan {
    fn reprojection_cost(point_b: Vector3<f64>, uv: Vector2<f64>) -> Arc<dyn CostFunction> {
        Arc::new(super::RadtanReprojection { point_b, uv })
    }
}

impl CalibrationModel for KannalaBrandt {
    fn reprojection_cost(point_b: Vector3<f64>, uv: Vector2<f64>) -> Arc<dyn CostFunction> {
        Arc::new(AutoDiffCostFunction::<_, 14>::new(
            ReprojectionFactor::<Self>::new(point_b, uv),
        ))
    }
}

impl CalibrationModel for Mei {
    fn reprojection_cost(point_b: Vector3<f64>, uv: Vector2<f64>) -> Arc<dyn CostFunction> {
        Arc::new(AutoDiffCostFunction::<_, 15>::new(
            ReprojectionFactor::<Self>::new(point_b, uv),
        ))
    }
}

/// The factor exists (25 intrinsics: affine, centre, 20 inverse-polynomial coefficients), but
/// [`CalibrationModelKind`](super::CalibrationModelKind) does not offer the model: from a
/// planar board the 20 coefficients in powers of `θ ∈ [−π/2, 0]` are nearly collinear, so the
/// normal equations are rank-deficient to working precision and the standard deviations
/// meaningless (OCamCalib fits 4–5 forward coefficients, then the inverse polynomial to them).
impl CalibrationModel for Scaramuzza {
    fn reprojection_cost(point_b: Vector3<f64>, uv: Vector2<f64>) -> Arc<dyn CostFunction> {
        Arc::new(AutoDiffCostFunction::<_, 31>::new(
            ReprojectionFactor::<Self>::new(point_b, uv),
        ))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::camera::CameraModel;
    use factorgraph::testing::check_cost_function_jacobians;

    fn check<M: CalibrationModel>(intrinsics: &[f64], tolerance: f64) {
        let pose = [0.2, -0.3, 0.1, -0.05, 0.04, 0.5];
        for (p, uv) in [
            (Vector3::new(0.03, 0.06, 0.0), Vector2::new(300.0, 200.0)),
            (Vector3::new(0.15, 0.0, 0.0), Vector2::new(100.0, 400.0)),
        ] {
            let cost = M::reprojection_cost(p, uv);
            let report = check_cost_function_jacobians(
                cost.as_ref(),
                &[None, None],
                &[intrinsics, &pose],
                tolerance,
            );
            assert!(report.ok, "{report:?}");
        }
    }

    #[test]
    fn jet_jacobians_match_numeric_differentiation() {
        check::<PinholeRadtan>(
            &[
                536.0, 535.0, 342.0, 235.0, -0.26, -0.05, 0.0018, -0.0003, 0.25,
            ],
            1e-6,
        );
        check::<KannalaBrandt>(
            &[380.0, 379.0, 322.0, 241.0, 0.02, -0.01, 0.004, -0.001],
            1e-6,
        );
        check::<Mei>(
            &[300.0, 298.0, 322.0, 241.0, 0.9, -0.05, 0.01, 5e-4, -4e-4],
            1e-6,
        );
        let ocam = Scaramuzza::from_pinhole(380.0, 379.0, 322.0, 241.0, (640, 480));
        let mut k = ocam.intrinsics().to_vec();
        k[1] = 0.002;
        k[2] = -0.001;
        // The 20-term polynomial in θ ≈ −1.3 (terms up to ~400 that cancel to ~1) costs the
        // numeric differences about one more digit: measured 3.4e-6 on the pose block, 8e-8 on
        // the intrinsics.
        check::<Scaramuzza>(&k, 2e-5);
    }
}
