//! 3-D point-set registration: find the rotation `q_ts` (a unit quaternion on its manifold)
//! and translation `t_ts` mapping source points into the target frame,
//! `x_t = R(q_ts) x_s + t_ts`, from noisy correspondences.

use factorgraph::lie::quaternion_rotate_point;
use factorgraph::manifold::QuaternionManifold;
use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use solvers::{Options, SolveError, Summary};

/// `r = x_t − (R(q) x_s + t)`; blocks: `q` `[w, x, y, z]` (4), `t` (3).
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
    let q = problem.add_parameter_block_on(&[1.0, 0.0, 0.0, 0.0], QuaternionManifold::ceres())?;
    let t = problem.add_parameter_block(&[0.0, 0.0, 0.0]);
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
    let qv = problem.parameter_values(q)?;
    let q_est =
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qv[0], qv[1], qv[2], qv[3]));
    let tv = problem.parameter_values(t)?;
    Ok(Registration {
        rotation_error: q_est.angle_to(&q_true),
        translation_error: (Vector3::new(tv[0], tv[1], tv[2]) - t_true).norm(),
        summary,
    })
}
