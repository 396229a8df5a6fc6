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
                Err(e) => {
                    self.mu *= 10.0;
                    if self.mu > self.max_mu {
                        return StepOutcome::Failure(e.to_string());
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

    fn structure_changed(&mut self) {
        self.reuse = false;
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

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    //! The dogleg step against closed forms computed here with dense 2 × 2 / 3 × 2 algebra.
    use std::sync::Arc;

    use factorgraph::program::{BlockSparseMatrix, BlockStructure};

    use super::*;
    use crate::linear::{DenseQrSolver, LinearSolverSummary};

    /// A dense `m × n` Jacobian (row-major) as one block.
    fn dense(m: usize, n: usize, values: &[f64]) -> BlockSparseMatrix {
        let structure = Arc::new(BlockStructure::new(&[n], [(m, [0])]));
        let mut j = structure.create_matrix();
        j.values.copy_from_slice(values);
        j
    }

    fn column_norms(j: &BlockSparseMatrix) -> Vec<f64> {
        let mut out = vec![0.0; j.num_cols()];
        j.squared_column_norms(&mut out);
        out
    }

    fn norm2(v: &[f64]) -> f64 {
        v.iter().map(|x| x * x).sum::<f64>().sqrt()
    }

    /// J = [[2, 1], [0, 1], [1, −1]], r = [1, −2, 0.5]: full column rank, g and δ_gn not parallel.
    fn problem() -> (BlockSparseMatrix, Vec<f64>) {
        (
            dense(3, 2, &[2.0, 1.0, 0.0, 1.0, 1.0, -1.0]),
            vec![1.0, -2.0, 0.5],
        )
    }

    /// g = Jᵀr, δ_gn = −(JᵀJ)⁻¹ g (Cramer's rule), Cauchy point −(‖g‖²/‖Jg‖²) g.
    fn closed_forms(j: &BlockSparseMatrix, r: &[f64]) -> ([f64; 2], [f64; 2], [f64; 2]) {
        let a = j.to_dense();
        let (m, n) = (j.num_rows(), 2);
        let at = |i: usize, k: usize| a[i * n + k];
        let mut h = [[0.0; 2]; 2];
        let mut g = [0.0; 2];
        for i in 0..m {
            for p in 0..2 {
                g[p] += at(i, p) * r[i];
                for q in 0..2 {
                    h[p][q] += at(i, p) * at(i, q);
                }
            }
        }
        let det = h[0][0] * h[1][1] - h[0][1] * h[1][0];
        let gn = [
            -(h[1][1] * g[0] - h[0][1] * g[1]) / det,
            -(-h[1][0] * g[0] + h[0][0] * g[1]) / det,
        ];
        let g_hg =
            g[0] * (h[0][0] * g[0] + h[0][1] * g[1]) + g[1] * (h[1][0] * g[0] + h[1][1] * g[1]);
        let alpha = (g[0] * g[0] + g[1] * g[1]) / g_hg;
        (g, gn, [-alpha * g[0], -alpha * g[1]])
    }

    /// The model decrease m(s) = rᵀJs + ½‖Js‖².
    fn model(j: &BlockSparseMatrix, r: &[f64], s: &[f64]) -> f64 {
        let mut js = vec![0.0; j.num_rows()];
        j.multiply(s, &mut js);
        js.iter().zip(r).map(|(a, b)| a * b + 0.5 * a * a).sum()
    }

    fn strategy(kind: DoglegKind, radius: f64) -> DoglegStrategy {
        DoglegStrategy::new(&Options {
            dogleg_kind: kind,
            initial_trust_region_radius: radius,
            ..Default::default()
        })
    }

    fn step(s: &mut DoglegStrategy, j: &BlockSparseMatrix, r: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; j.num_cols()];
        let outcome = s.compute_step(j, r, &column_norms(j), &mut DenseQrSolver, &mut out);
        assert!(matches!(outcome, StepOutcome::Ok { .. }), "{outcome:?}");
        out
    }

    #[test]
    fn gauss_newton_step_inside_the_radius() {
        let (j, r) = problem();
        let (_, gn, _) = closed_forms(&j, &r);
        for kind in [DoglegKind::Traditional, DoglegKind::Subspace] {
            let s = step(&mut strategy(kind, 1e3), &j, &r);
            // The Gauss-Newton system carries μ = 1e-8 of diag(JᵀJ): relative error ~1e-8.
            for k in 0..2 {
                assert!(
                    (s[k] - gn[k]).abs() < 1e-7 * norm2(&gn),
                    "{kind:?}: {s:?} vs {gn:?}"
                );
            }
        }
    }

    #[test]
    fn cauchy_direction_when_the_cauchy_point_is_outside() {
        let (j, r) = problem();
        let (g, _, c) = closed_forms(&j, &r);
        let radius = 0.5 * norm2(&c);
        let s = step(&mut strategy(DoglegKind::Traditional, radius), &j, &r);
        let g_norm = norm2(&g);
        for k in 0..2 {
            assert!((s[k] + radius * g[k] / g_norm).abs() < 1e-14, "{s:?}");
        }
    }

    #[test]
    fn interpolated_step_lies_on_the_dogleg_segment_at_the_radius() {
        let (j, r) = problem();
        let (_, gn, c) = closed_forms(&j, &r);
        let (c_norm, gn_norm) = (norm2(&c), norm2(&gn));
        assert!(c_norm < gn_norm);
        let radius = 0.5 * (c_norm + gn_norm);
        let s = step(&mut strategy(DoglegKind::Traditional, radius), &j, &r);
        assert!(
            (norm2(&s) - radius).abs() < 1e-9 * radius,
            "‖s‖ {}",
            norm2(&s)
        );
        // s = c + τ (gn − c) with one τ ∈ (0, 1) for both components (to the 1e-8 relative
        // regularisation μ of the strategy's Gauss-Newton step, amplified by the division).
        let tau: Vec<f64> = (0..2).map(|k| (s[k] - c[k]) / (gn[k] - c[k])).collect();
        assert!((tau[0] - tau[1]).abs() < 1e-6, "{tau:?}");
        assert!(tau[0] > 0.0 && tau[0] < 1.0, "{tau:?}");
        // The model decreases monotonically along the dogleg path: between Cauchy and GN.
        assert!(model(&j, &r, &s) < model(&j, &r, &c));
        assert!(model(&j, &r, &s) > model(&j, &r, &gn));
    }

    #[test]
    fn every_variant_respects_the_radius() {
        let mut state = 0x9e3779b97f4a7c15u64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..50 {
            let values: Vec<f64> = (0..12).map(|_| uniform()).collect();
            let j = dense(4, 3, &values);
            let r: Vec<f64> = (0..4).map(|_| 3.0 * uniform()).collect();
            for radius in [1e-4, 1e-2, 0.3, 1.0, 10.0] {
                for kind in [DoglegKind::Traditional, DoglegKind::Subspace] {
                    let s = step(&mut strategy(kind, radius), &j, &r);
                    assert!(norm2(&s) <= radius * (1.0 + 1e-12), "{kind:?} Δ {radius}");
                    assert!(model(&j, &r, &s) < 0.0, "{kind:?}: no model decrease");
                }
            }
        }
    }

    #[test]
    fn subspace_step_minimizes_the_model_over_the_two_dimensional_subspace() {
        // With n = 2 the subspace spanned by g and δ_gn is the whole space: the step must be the
        // trust-region solution, found here by brute force over the disc.
        let (j, r) = problem();
        let (_, gn, c) = closed_forms(&j, &r);
        for radius in [0.3 * norm2(&c), 0.5 * (norm2(&c) + norm2(&gn))] {
            let s = step(&mut strategy(DoglegKind::Subspace, radius), &j, &r);
            assert!((norm2(&s) - radius).abs() < 1e-9 * radius);
            let mut best = f64::INFINITY;
            for a in 0..3600 {
                let t = a as f64 * std::f64::consts::TAU / 3600.0;
                for k in 1..=50 {
                    let rho = radius * k as f64 / 50.0;
                    best = best.min(model(&j, &r, &[rho * t.cos(), rho * t.sin()]));
                }
            }
            let m = model(&j, &r, &s);
            assert!(m <= best + 1e-9 * best.abs(), "model {m} vs grid {best}");
            // And it is at least as good as the traditional dogleg step.
            let d = step(&mut strategy(DoglegKind::Traditional, radius), &j, &r);
            assert!(m <= model(&j, &r, &d) + 1e-12);
        }
    }

    /// Counts the solves; fails when told to.
    struct Counting {
        solves: usize,
        fail: Option<LinearSolverError>,
    }
    impl LinearSolver for Counting {
        fn solve(
            &mut self,
            jacobian: &BlockSparseMatrix,
            b: &[f64],
            d: &[f64],
            x: &mut [f64],
        ) -> Result<LinearSolverSummary, LinearSolverError> {
            self.solves += 1;
            match &self.fail {
                Some(e) => Err(e.clone()),
                None => DenseQrSolver.solve(jacobian, b, d, x),
            }
        }
    }

    #[test]
    fn radius_updates_and_reuse_of_the_gauss_newton_step() {
        let (j, r) = problem();
        let norms = column_norms(&j);
        let mut solver = Counting {
            solves: 0,
            fail: None,
        };
        let mut s = DoglegStrategy::new(&Options {
            initial_trust_region_radius: 0.1,
            max_trust_region_radius: 1.0,
            ..Default::default()
        });
        let mut out = vec![0.0; 2];
        s.compute_step(&j, &r, &norms, &mut solver, &mut out);
        let step_norm = norm2(&out);
        assert!((step_norm - 0.1).abs() < 1e-12);
        // ρ > ¾: Δ ← max(Δ, 3‖δ‖), capped at the maximum.
        s.step_accepted(0.9);
        assert!((s.radius() - 0.3).abs() < 1e-12);
        // ¼ ≤ ρ ≤ ¾: unchanged.
        s.step_accepted(0.5);
        assert!((s.radius() - 0.3).abs() < 1e-12);
        // ρ < ¼: halved.
        s.step_accepted(0.1);
        assert!((s.radius() - 0.15).abs() < 1e-12);
        s.compute_step(&j, &r, &norms, &mut solver, &mut out);
        s.step_accepted(0.99);
        s.compute_step(&j, &r, &norms, &mut solver, &mut out);
        s.step_accepted(0.99);
        s.compute_step(&j, &r, &norms, &mut solver, &mut out);
        s.step_accepted(0.99);
        assert_eq!(s.radius(), 1.0, "capped at max_trust_region_radius");
        // Rejection halves the radius and reuses the Gauss-Newton step without a new solve.
        let solves = solver.solves;
        s.step_rejected(0.0);
        assert_eq!(s.radius(), 0.5);
        s.compute_step(&j, &r, &norms, &mut solver, &mut out);
        assert_eq!(
            solver.solves, solves,
            "a rejected step must reuse the factorisation"
        );
        s.step_is_invalid();
        assert_eq!(s.radius(), 0.25);
        s.compute_step(&j, &r, &norms, &mut solver, &mut out);
        assert_eq!(solver.solves, solves);
        assert!(norm2(&out) <= 0.25 * (1.0 + 1e-12));
        // After an acceptance the point moved: a new solve.
        s.step_accepted(0.5);
        s.compute_step(&j, &r, &norms, &mut solver, &mut out);
        assert_eq!(solver.solves, solves + 1);
    }

    #[test]
    fn failing_linear_solver_raises_mu_then_reports_failure() {
        let (j, r) = problem();
        let norms = column_norms(&j);
        let mut out = vec![0.0; 2];
        let mut solver = Counting {
            solves: 0,
            fail: Some(LinearSolverError::NotPositiveDefinite {
                solver: "test",
                pivot: None,
            }),
        };
        let mut s = strategy(DoglegKind::Traditional, 1.0);
        let outcome = s.compute_step(&j, &r, &norms, &mut solver, &mut out);
        assert!(matches!(outcome, StepOutcome::Failure(_)), "{outcome:?}");
        // μ = 1e-8, 1e-7, …, ~1: eight or nine tries (depending on the rounding of 1e-8·10⁸)
        // before μ exceeds its maximum of 1, then the failure is passed on.
        assert!((8..=9).contains(&solver.solves), "{} solves", solver.solves);
        let mut fatal = Counting {
            solves: 0,
            fail: Some(LinearSolverError::Fatal("broken".into())),
        };
        let outcome = s.compute_step(&j, &r, &norms, &mut fatal, &mut out);
        assert!(matches!(outcome, StepOutcome::Fatal(_)), "{outcome:?}");
        assert_eq!(fatal.solves, 1);
    }
}
