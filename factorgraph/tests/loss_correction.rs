//! The loss-corrected residual and Jacobian that `Problem::evaluate` hands out, checked against
//! the closed forms that define them (Triggs et al., "Bundle adjustment — a modern synthesis",
//! §4.3; Ceres' `Corrector`), with ρ, ρ′, ρ″ written out here from each kernel's formula rather
//! than taken from the kernel:
//!
//! ```text
//! cost       = ½ ρ(s),                        s = ‖r‖²
//! J̃ᵀ r̃      = ρ′ Jᵀ r                         (the gradient of ½ρ(‖r(x)‖²), exactly)
//! J̃ᵀ J̃      = Jᵀ (ρ′ I + 2 ρ″ r rᵀ) J         when ρ″ > 0 (the ρ″ term of the Hessian)
//! J̃ᵀ J̃      = ρ′ JᵀJ                          when ρ″ ≤ 0 (Ceres drops the term: it could make
//!                                              the model indefinite)
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::loss::{CauchyLoss, HuberLoss, TolerantLoss};
use factorgraph::{
    AutoDiffCostFunction, CostFunctor, EvaluateOptions, Evaluation, LossFunction, Problem, Scalar,
};

/// r(x) = [x₀² − 1 + x₁, x₀ x₁ + 0.5, sin x₁ − 2 x₀]: three residuals over one 2-D block.
struct Curved;
impl CostFunctor for Curved {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[2];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (x0, x1) = (p[0][0], p[0][1]);
        r[0] = x0 * x0 - 1.0 + x1;
        r[1] = x0 * x1 + 0.5;
        r[2] = x1.sin() - x0 * 2.0;
        true
    }
}

/// The Jacobian as a dense row-major `rows × cols` matrix (the one place that reads the
/// evaluation's sparse type).
fn dense_jacobian(e: &Evaluation) -> (usize, usize, Vec<f64>) {
    (
        e.jacobian.num_rows,
        e.jacobian.num_cols,
        e.jacobian.to_dense(),
    )
}

fn evaluate(x: [f64; 2], loss: Option<Box<dyn LossFunction>>, apply_loss: bool) -> Evaluation {
    let mut problem = Problem::new();
    let b = problem.add_parameter_block(&x);
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 2>::new(Curved), loss, &[b])
        .unwrap();
    problem
        .evaluate(&EvaluateOptions {
            apply_loss,
            residuals: true,
            gradient: true,
            jacobian: true,
            num_threads: 1,
        })
        .unwrap()
}

/// AᵀB for row-major `m × n` matrices.
fn at_b(m: usize, n: usize, a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    for p in 0..n {
        for q in 0..n {
            out[p * n + q] = (0..m).map(|i| a[i * n + p] * b[i * n + q]).sum();
        }
    }
    out
}

/// Checks the corrected evaluation against the closed forms for `[ρ, ρ′, ρ″]` at `s`.
fn check(x: [f64; 2], loss: Box<dyn LossFunction>, rho: impl Fn(f64) -> [f64; 3], what: &str) {
    let raw = evaluate(x, None, false);
    let corrected = evaluate(x, Some(loss), true);
    let (m, n, j) = dense_jacobian(&raw);
    let r = &raw.residuals;
    let s: f64 = r.iter().map(|v| v * v).sum();
    let [rho0, rho1, rho2] = rho(s);
    let tol = 1e-12;
    assert!(
        (corrected.cost - 0.5 * rho0).abs() < tol * (1.0 + rho0),
        "{what}: cost {} vs {}",
        corrected.cost,
        0.5 * rho0
    );
    // Gradient.
    for (k, g) in corrected.gradient.iter().enumerate() {
        let expected = rho1 * (0..m).map(|i| j[i * n + k] * r[i]).sum::<f64>();
        assert!(
            (g - expected).abs() < tol * (1.0 + expected.abs()),
            "{what}: gradient {g} vs {expected}"
        );
    }
    // Gauss-Newton Hessian.
    let (_, _, jt) = dense_jacobian(&corrected);
    let h = at_b(m, n, &jt, &jt);
    let jtj = at_b(m, n, &j, &j);
    let jtr: Vec<f64> = (0..n)
        .map(|k| (0..m).map(|i| j[i * n + k] * r[i]).sum())
        .collect();
    let curvature = if rho2 > 0.0 { 2.0 * rho2 } else { 0.0 };
    for p in 0..n {
        for q in 0..n {
            let expected = rho1 * jtj[p * n + q] + curvature * jtr[p] * jtr[q];
            assert!(
                (h[p * n + q] - expected).abs() < 1e-11 * (1.0 + expected.abs()),
                "{what}: H[{p}{q}] {} vs {expected}",
                h[p * n + q]
            );
        }
    }
}

#[test]
fn tolerant_loss_correction_carries_the_second_derivative_term() {
    // ρ(s) = b ln(1 + e^{(s−a)/b}) − b ln(1 + e^{−a/b}); ρ′ = σ((s − a)/b); ρ″ = ρ′(1 − ρ′)/b > 0.
    let (a, b) = (2.0, 1.5);
    let rho = move |s: f64| {
        let z = (s - a) / b;
        let sigma = 1.0 / (1.0 + (-z).exp());
        [
            b * z.exp().ln_1p() - b * (-a / b).exp().ln_1p(),
            sigma,
            sigma * (1.0 - sigma) / b,
        ]
    };
    for x in [[0.3, -0.2], [1.1, 0.4], [-0.8, 1.3]] {
        check(x, Box::new(TolerantLoss::new(a, b)), rho, "tolerant");
    }
}

#[test]
fn cauchy_and_huber_corrections_scale_by_the_first_derivative() {
    // Cauchy: ρ = c² ln(1 + s/c²), ρ′ = 1/(1 + s/c²), ρ″ = −ρ′²/c² < 0.
    let c: f64 = 0.7;
    let cauchy = move |s: f64| {
        let inv = 1.0 / (1.0 + s / (c * c));
        [c * c * (s / (c * c)).ln_1p(), inv, -inv * inv / (c * c)]
    };
    // Huber, outlier region s > δ²: ρ = 2δ√s − δ², ρ′ = δ/√s, ρ″ = −δ/(2 s^{3/2}).
    let delta: f64 = 0.5;
    let huber = move |s: f64| {
        if s <= delta * delta {
            [s, 1.0, 0.0]
        } else {
            [
                2.0 * delta * s.sqrt() - delta * delta,
                delta / s.sqrt(),
                -delta / (2.0 * s.powf(1.5)),
            ]
        }
    };
    for x in [[0.3, -0.2], [1.1, 0.4], [-0.8, 1.3]] {
        check(x, Box::new(CauchyLoss::new(c)), cauchy, "cauchy");
        check(x, Box::new(HuberLoss::new(delta)), huber, "huber");
    }
    // Huber's inlier region (ρ″ = 0): the residual and Jacobian are unchanged.
    let small = [0.0, 0.0];
    let raw = evaluate(small, None, false);
    assert!(raw.residuals.iter().map(|v| v * v).sum::<f64>() < 9.0);
    let corrected = evaluate(small, Some(Box::new(HuberLoss::new(3.0))), true);
    assert_eq!(raw.residuals, corrected.residuals);
    assert_eq!(dense_jacobian(&raw), dense_jacobian(&corrected));
}
