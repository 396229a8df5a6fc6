//! Powell's dogleg, traditional and subspace (Ceres' `DoglegStrategy`).
//!
//! Gauss-Newton step `δ_gn` from `(JᵀJ + μ diag(JᵀJ)) δ = −Jᵀr` with a tiny, adaptive `μ`
//! (raised tenfold when the factorisation fails); Cauchy point `δ_c = −α g`,
//! `α = ‖g‖² / ‖Jg‖²`, `g = Jᵀr`.
//! - Traditional: `δ_gn` if inside the radius Δ, else `−Δ g/‖g‖` if the Cauchy point is outside,
//!   else the point where the segment `δ_c → δ_gn` leaves the ball.
//! - Subspace: the minimiser of the model over `span{g, δ_gn}` within the ball.
//!
//! Radius: on acceptance with ρ > ¾, `Δ ← max(Δ, 3‖δ‖)`; with ρ < ¼, `Δ ← Δ/2`; on rejection
//! `Δ ← Δ/2` and the Gauss-Newton step is reused (the point did not move).

use factorgraph::program::BlockSparseMatrix;

use super::{StepOutcome, Strategy};
use crate::linear::{LinearSolver, LinearSolverError};
use crate::options::{DoglegKind, Options};

pub(crate) struct DoglegStrategy {
    kind: DoglegKind,
    radius: f64,
    max_radius: f64,
    mu: f64,
    min_mu: f64,
    max_mu: f64,
    min_diagonal: f64,
    max_diagonal: f64,
    reuse: bool,
    gradient: Vec<f64>,
    gauss_newton: Vec<f64>,
    diagonal: Vec<f64>,
    rhs: Vec<f64>,
    jg: Vec<f64>,
    last_step_norm: f64,
}

impl DoglegStrategy {
    pub fn new(options: &Options) -> Self {
        Self {
            kind: options.dogleg_kind,
            radius: options.initial_trust_region_radius,
            max_radius: options.max_trust_region_radius,
            mu: 1e-8,
            min_mu: 1e-8,
            max_mu: 1.0,
            min_diagonal: options.min_lm_diagonal,
            max_diagonal: options.max_lm_diagonal,
            reuse: false,
            gradient: Vec::new(),
            gauss_newton: Vec::new(),
            diagonal: Vec::new(),
            rhs: Vec::new(),
            jg: Vec::new(),
            last_step_norm: 0.0,
        }
    }

    fn compute_gauss_newton(
        &mut self,
        jacobian: &BlockSparseMatrix,
        residuals: &[f64],
        column_norms: &[f64],
        linear_solver: &mut dyn LinearSolver,
    ) -> StepOutcome {
        let n = jacobian.num_cols();
        self.diagonal.resize(n, 0.0);
        let norms: Vec<f64> = column_norms
            .iter()
            .map(|d| d.clamp(self.min_diagonal, self.max_diagonal))
            .collect();
        self.rhs.clear();
        self.rhs.extend(residuals.iter().map(|r| -r));
        self.gauss_newton.resize(n, 0.0);
        loop {
            for (d, norm) in self.diagonal.iter_mut().zip(&norms) {
                *d = (self.mu * norm).sqrt();
            }
            match linear_solver.solve(jacobian, &self.rhs, &self.diagonal, &mut self.gauss_newton) {
                Ok(s) => {
                    return StepOutcome::Ok {
                        linear_solver_iterations: s.iterations,
                    }
                }
                Err(LinearSolverError::Fatal(m)) => return StepOutcome::Fatal(m),
                Err(LinearSolverError::Failure(m)) => {
                    self.mu *= 10.0;
                    if self.mu > self.max_mu {
                        return StepOutcome::Failure(m);
                    }
                }
            }
        }
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl Strategy for DoglegStrategy {
    fn compute_step(
        &mut self,
        jacobian: &BlockSparseMatrix,
        residuals: &[f64],
        column_norms: &[f64],
        linear_solver: &mut dyn LinearSolver,
        step: &mut [f64],
    ) -> StepOutcome {
        let n = jacobian.num_cols();
        let mut iterations = 0;
        if !self.reuse {
            self.gradient.resize(n, 0.0);
            jacobian.transpose_multiply(residuals, &mut self.gradient);
            match self.compute_gauss_newton(jacobian, residuals, column_norms, linear_solver) {
                StepOutcome::Ok {
                    linear_solver_iterations,
                } => iterations = linear_solver_iterations,
                other => return other,
            }
            self.jg.resize(jacobian.num_rows(), 0.0);
            jacobian.multiply(&self.gradient, &mut self.jg);
        }
        self.reuse = false;
        let g = &self.gradient;
        let gn = &self.gauss_newton;
        let g_norm = norm(g);
        let gn_norm = norm(gn);
        let jg_sq = dot(&self.jg, &self.jg);
        if gn_norm <= self.radius {
            step.copy_from_slice(gn);
        } else if g_norm == 0.0 || jg_sq == 0.0 {
            let s = self.radius / gn_norm;
            for (o, v) in step.iter_mut().zip(gn) {
                *o = s * v;
            }
        } else {
            let alpha = g_norm * g_norm / jg_sq;
            match self.kind {
                DoglegKind::Traditional => {
                    if alpha * g_norm >= self.radius {
                        let s = -self.radius / g_norm;
                        for (o, v) in step.iter_mut().zip(g) {
                            *o = s * v;
                        }
                    } else {
                        // c = −α g; find τ ∈ [0,1] with ‖c + τ(gn − c)‖ = Δ.
                        let c: Vec<f64> = g.iter().map(|v| -alpha * v).collect();
                        let dvec: Vec<f64> = gn.iter().zip(&c).map(|(a, b)| a - b).collect();
                        let a2 = dot(&dvec, &dvec);
                        let b2 = 2.0 * dot(&c, &dvec);
                        let c2 = dot(&c, &c) - self.radius * self.radius;
                        let disc = (b2 * b2 - 4.0 * a2 * c2).max(0.0).sqrt();
                        let tau = if a2 > 0.0 {
                            (-b2 + disc) / (2.0 * a2)
                        } else {
                            0.0
                        };
                        let tau = tau.clamp(0.0, 1.0);
                        for ((o, ci), di) in step.iter_mut().zip(&c).zip(&dvec) {
                            *o = ci + tau * di;
                        }
                    }
                }
                DoglegKind::Subspace => {
                    subspace_step(jacobian, residuals, g, gn, self.radius, step);
                }
            }
        }
        self.last_step_norm = norm(step);
        StepOutcome::Ok {
            linear_solver_iterations: iterations,
        }
    }

    fn step_accepted(&mut self, quality: f64) {
        if quality > 0.75 {
            self.radius = self
                .radius
                .max(3.0 * self.last_step_norm)
                .min(self.max_radius);
        } else if quality < 0.25 {
            self.radius *= 0.5;
        }
        self.mu = (self.mu / 10.0).max(self.min_mu);
    }

    fn step_rejected(&mut self, _quality: f64) {
        self.radius *= 0.5;
        self.reuse = true;
    }

    fn step_is_invalid(&mut self) {
        self.radius *= 0.5;
        self.reuse = true;
    }

    fn radius(&self) -> f64 {
        self.radius
    }
}

/// Minimises `m(s) = rᵀJs + ½‖Js‖²` over `s ∈ span{g, gn}`, `‖s‖ ≤ Δ`.
fn subspace_step(
    jacobian: &BlockSparseMatrix,
    residuals: &[f64],
    g: &[f64],
    gn: &[f64],
    radius: f64,
    step: &mut [f64],
) {
    // Orthonormal basis q1 = g/‖g‖, q2 = (gn − (gn·q1) q1)/‖·‖.
    let g_norm = norm(g);
    let q1: Vec<f64> = g.iter().map(|v| v / g_norm).collect();
    let proj = dot(gn, &q1);
    let mut q2: Vec<f64> = gn.iter().zip(&q1).map(|(a, b)| a - proj * b).collect();
    let q2_norm = norm(&q2);
    let two_d = q2_norm > 1e-12 * norm(gn).max(1e-300);
    if two_d {
        q2.iter_mut().for_each(|v| *v /= q2_norm);
    }
    let m = jacobian.num_rows();
    let mut jq1 = vec![0.0; m];
    let mut jq2 = vec![0.0; m];
    jacobian.multiply(&q1, &mut jq1);
    if two_d {
        jacobian.multiply(&q2, &mut jq2);
    }
    // Reduced model: m(y) = bᵀy + ½ yᵀ B y.
    let b = [
        dot(residuals, &jq1),
        if two_d { dot(residuals, &jq2) } else { 0.0 },
    ];
    let bm = [
        [dot(&jq1, &jq1), if two_d { dot(&jq1, &jq2) } else { 0.0 }],
        [
            if two_d { dot(&jq1, &jq2) } else { 0.0 },
            if two_d { dot(&jq2, &jq2) } else { 1.0 },
        ],
    ];
    let model = |y: [f64; 2]| {
        b[0] * y[0]
            + b[1] * y[1]
            + 0.5 * (bm[0][0] * y[0] * y[0] + 2.0 * bm[0][1] * y[0] * y[1] + bm[1][1] * y[1] * y[1])
    };
    // On the boundary y = Δ(cos t, sin t): sample, then refine by golden-section search.
    let boundary = |t: f64| [radius * t.cos(), radius * t.sin()];
    let samples = if two_d { 720 } else { 2 };
    let mut best_t = 0.0;
    let mut best = f64::INFINITY;
    for k in 0..samples {
        let t = if two_d {
            k as f64 * std::f64::consts::TAU / samples as f64
        } else {
            k as f64 * std::f64::consts::PI
        };
        let v = model(boundary(t));
        if v < best {
            best = v;
            best_t = t;
        }
    }
    if two_d {
        let h = std::f64::consts::TAU / samples as f64;
        let (mut lo, mut hi) = (best_t - h, best_t + h);
        let phi = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..60 {
            let t1 = hi - phi * (hi - lo);
            let t2 = lo + phi * (hi - lo);
            if model(boundary(t1)) < model(boundary(t2)) {
                hi = t2;
            } else {
                lo = t1;
            }
        }
        best_t = 0.5 * (lo + hi);
    }
    let y = boundary(best_t);
    for ((o, a), c) in step.iter_mut().zip(&q1).zip(&q2) {
        *o = y[0] * a + if two_d { y[1] * c } else { 0.0 };
    }
}
