//! 2-D robot localisation: a robot drives a loop, measures its odometry and the range and
//! bearing to known landmarks; its poses `(x, y, θ)` (world from body, on the SE(2) manifold)
//! are estimated from dead-reckoning.

use factorgraph::lie::wrap_angle;
use factorgraph::manifold::Se2Manifold;
use factorgraph::{AutoDiffCostFunction, CostFunctor, ParameterBlockId, Problem, Scalar};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use solvers::{Options, SolveError, Summary};

use std::f64::consts::{PI, TAU};

/// Range and bearing from the robot pose `[x, y, θ]` to a known landmark, whitened.
#[derive(Debug, Clone, Copy)]
pub struct RangeBearing {
    /// Landmark position in the world.
    pub landmark: [f64; 2],
    /// Measured range (m).
    pub range: f64,
    /// Measured bearing in the body frame (rad).
    pub bearing: f64,
    /// Range standard deviation.
    pub sigma_range: f64,
    /// Bearing standard deviation.
    pub sigma_bearing: f64,
}

impl CostFunctor for RangeBearing {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let dx = -p[0][0] + self.landmark[0];
        let dy = -p[0][1] + self.landmark[1];
        let range = (dx * dx + dy * dy).sqrt();
        r[0] = (range - self.range) / self.sigma_range;
        r[1] = wrap_angle(dy.atan2(dx) - p[0][2] - self.bearing) / self.sigma_bearing;
        true
    }
}

/// Odometry between consecutive poses: `[R(θ_i)ᵀ(p_j − p_i) − d ; wrap_angle(θ_j − θ_i − dθ)]`,
/// whitened.
#[derive(Debug, Clone, Copy)]
pub struct Odometry {
    /// Measured motion `[dx, dy, dθ]` in the frame of pose i.
    pub motion: [f64; 3],
    /// Translation standard deviation.
    pub sigma_translation: f64,
    /// Rotation standard deviation.
    pub sigma_rotation: f64,
}

impl CostFunctor for Odometry {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[3, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (c, s) = (p[0][2].cos(), p[0][2].sin());
        let dx = p[1][0] - p[0][0];
        let dy = p[1][1] - p[0][1];
        r[0] = (c * dx + s * dy - self.motion[0]) / self.sigma_translation;
        r[1] = (-s * dx + c * dy - self.motion[1]) / self.sigma_translation;
        r[2] = wrap_angle(p[1][2] - p[0][2] - self.motion[2]) / self.sigma_rotation;
        true
    }
}

/// Result of the localisation demo.
#[derive(Debug, Clone)]
pub struct Localization {
    /// RMS position error of dead-reckoning (the initial guess), m.
    pub initial_rms: f64,
    /// RMS position error after optimisation, m.
    pub final_rms: f64,
    /// The solver's report.
    pub summary: Summary,
}

/// Simulates `num_poses` poses on a circle of radius 10 m with four landmarks and solves.
pub fn solve(num_poses: usize, seed: u64, options: &Options) -> Result<Localization, SolveError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = |s: f64| Normal::new(0.0, s).unwrap_or_else(|_| unreachable!());
    let (sig_t, sig_r, sig_range, sig_bearing) = (0.05, 0.02, 0.1, 0.02);
    let landmarks = [
        [12.0, 0.0],
        [0.0, 12.0],
        [-12.0, 0.0],
        [0.0, -12.0],
        [3.0, 3.0],
    ];
    let truth: Vec<[f64; 3]> = (0..num_poses)
        .map(|k| {
            let a = TAU * k as f64 / num_poses as f64;
            [10.0 * a.cos(), 10.0 * a.sin(), wrap_angle(a + PI / 2.0)]
        })
        .collect();
    let mut problem = Problem::new();
    let mut ids: Vec<ParameterBlockId> = Vec::with_capacity(num_poses);
    let mut estimate = truth[0];
    let mut odometry = Vec::new();
    for k in 0..num_poses {
        if k > 0 {
            let (a, b) = (truth[k - 1], truth[k]);
            let (c, s) = (a[2].cos(), a[2].sin());
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let motion = [
                c * dx + s * dy + normal(sig_t).sample(&mut rng),
                -s * dx + c * dy + normal(sig_t).sample(&mut rng),
                wrap_angle(b[2] - a[2] + normal(sig_r).sample(&mut rng)),
            ];
            // Dead-reckoning initial guess.
            let (c, s) = (estimate[2].cos(), estimate[2].sin());
            estimate = [
                estimate[0] + c * motion[0] - s * motion[1],
                estimate[1] + s * motion[0] + c * motion[1],
                wrap_angle(estimate[2] + motion[2]),
            ];
            odometry.push(motion);
        }
        ids.push(problem.add_parameter_block_on(&estimate, Se2Manifold::decoupled())?);
    }
    for (k, motion) in odometry.iter().enumerate() {
        problem.add_residual_block(
            AutoDiffCostFunction::<_, 6>::new(Odometry {
                motion: *motion,
                sigma_translation: sig_t,
                sigma_rotation: sig_r,
            }),
            None,
            &[ids[k], ids[k + 1]],
        )?;
    }
    for (k, pose) in truth.iter().enumerate() {
        for l in &landmarks {
            let (dx, dy) = (l[0] - pose[0], l[1] - pose[1]);
            let measurement = RangeBearing {
                landmark: *l,
                range: (dx * dx + dy * dy).sqrt() + normal(sig_range).sample(&mut rng),
                bearing: wrap_angle(dy.atan2(dx) - pose[2] + normal(sig_bearing).sample(&mut rng)),
                sigma_range: sig_range,
                sigma_bearing: sig_bearing,
            };
            problem.add_residual_block(
                AutoDiffCostFunction::<_, 3>::new(measurement),
                None,
                &[ids[k]],
            )?;
        }
    }
    let rms = |problem: &Problem| -> Result<f64, SolveError> {
        let mut sum = 0.0;
        for (id, t) in ids.iter().zip(&truth) {
            let p = problem.parameter_values(*id)?;
            sum += (p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2);
        }
        Ok((sum / truth.len() as f64).sqrt())
    };
    let initial_rms = rms(&problem)?;
    let summary = solvers::solve(&mut problem, options)?;
    Ok(Localization {
        initial_rms,
        final_rms: rms(&problem)?,
        summary,
    })
}
