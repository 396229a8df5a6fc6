//! 3-D point-set registration: find the rotation `q_ts` (a unit quaternion on its manifold)
//! and translation `t_ts` mapping source points into the target frame,
//! `x_t = R(q_ts) x_s + t_ts`, from noisy correspondences.

use factorgraph::lie::{angle_between, quaternion_rotate_point};
use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use solvers::{Options, SolveError, Summary};

/// `r = x_t − (R(q) x_s + t)`; blocks: `q` `[x, y, z, w]` (4, the layout of a
/// `UnitQuaternion` block value), `t` (3).
#[derive(Debug, Clone, Copy)]
pub struct PointToPoint {
    /// Source point.
    pub source: [f64; 3],
    /// Corresponding target point.
    pub target: [f64; 3],
}

impl CostFunctor for PointToPoint {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[4, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let s = [
            T::from_f64(self.source[0]),
            T::from_f64(self.source[1]),
            T::from_f64(self.source[2]),
        ];
        let mut rotated = [T::zero(); 3];
        quaternion_rotate_point(p[0], &s, &mut rotated);
        for i in 0..3 {
            r[i] = -(rotated[i] + p[1][i]) + self.target[i];
        }
        true
    }
}

/// Result of the registration demo.
#[derive(Debug, Clone)]
pub struct Registration {
    /// Angle of `R_estimated⁻¹ R_true`, rad.
    pub rotation_error: f64,
    /// `‖t_estimated − t_true‖`.
    pub translation_error: f64,
    /// The solver's report.
    pub summary: Summary,
}

/// Registers `n` random points (noise σ = 0.01) from the identity.
pub fn solve(n: usize, seed: u64, options: &Options) -> Result<Registration, SolveError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.01).unwrap_or_else(|_| unreachable!());
    let q_true = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.5, 0.8));
    let t_true = Vector3::new(1.0, -2.0, 0.5);
    let mut problem = Problem::new();
    let q = problem.add_value(&UnitQuaternion::identity())?;
    let t = problem.add_value(&Vector3::zeros())?;
    for _ in 0..n {
        let s = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let x = q_true * s + t_true;
        let target = [
            x.x + noise.sample(&mut rng),
            x.y + noise.sample(&mut rng),
            x.z + noise.sample(&mut rng),
        ];
        problem.add_residual_block(
            AutoDiffCostFunction::<_, 7>::new(PointToPoint {
                source: [s.x, s.y, s.z],
                target,
            }),
            None,
            &[q, t],
        )?;
    }
    let summary = solvers::solve(&mut problem, options)?;
    let q_est: UnitQuaternion<f64> = problem.value(q)?;
    let t_est: Vector3<f64> = problem.value(t)?;
    Ok(Registration {
        rotation_error: angle_between(&q_est, &q_true),
        translation_error: (t_est - t_true).norm(),
        summary,
    })
}
