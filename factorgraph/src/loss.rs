//! Robust loss functions ρ(s) on the squared residual norm `s = ‖r‖²` (Ceres' convention).
//!
//! A residual block with a loss contributes `½ ρ(‖r‖²)` to the cost instead of `½ ‖r‖²`.
//!
//! Every kernel here follows `ceres/loss_function.h` (Ceres 2.x): the same formulas, the same
//! parameterisation (the scale `a` is a residual *norm*, so the inlier/outlier boundary of the
//! Huber and Tukey kernels is at `s = a²`) and the same clamping of `ρ'` to the smallest positive
//! normal `f64` where Ceres clamps it, so that the robust corrector never sees `ρ' = 0` from
//! underflow.
//!
//! # Parameter validation
//!
//! The library does not panic on bad input, so every kernel has two constructors:
//!
//! - `try_new(..) -> Option<Self>` validates its parameters (finite, and strictly positive unless
//!   stated otherwise) and returns `None` for invalid ones. Use it for user-supplied values.
//! - `new(..) -> Self` is for parameters known to be valid (literals, values already checked).
//!   Passing invalid parameters to `new` is a logic error: it trips a `debug_assert!` in debug
//!   builds, and in release builds yields a kernel whose values are unspecified (possibly NaN).
//!
//! [`LossSpec`] names a validated kernel by value (its `Display` is the command-line form
//! `huber:1.0`, `tolerant:2,0.5`); the runners' parser of that form lives with the command-line
//! tools (`benchmarks::cli::parse_loss_spec`), not in this modelling crate.

use std::fmt::{self, Debug, Display};
use std::sync::Arc;

/// A robust kernel: `evaluate(s) = [ρ(s), ρ'(s), ρ''(s)]` for `s = ‖r‖² ≥ 0`.
///
/// Requirements (as in Ceres): `ρ(0) = 0`, `ρ'(0) = 1` (after scaling: the loss is the identity
/// near zero), `ρ'(s) ≥ 0` for outlier rejection to be meaningful.
pub trait LossFunction: Send + Sync + Debug {
    /// `[ρ(s), ρ'(s), ρ''(s)]`.
    fn evaluate(&self, s: f64) -> [f64; 3];
}

impl<L: LossFunction + ?Sized> LossFunction for std::sync::Arc<L> {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        (**self).evaluate(s)
    }
}

impl<L: LossFunction + ?Sized> LossFunction for Box<L> {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        (**self).evaluate(s)
    }
}

/// `ρ(s) = s`: plain least squares.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrivialLoss;

impl LossFunction for TrivialLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        [s, 1.0, 0.0]
    }
}

/// Smallest positive normal `f64`; Ceres clamps `ρ'` from below by this value.
const RHO1_MIN: f64 = f64::MIN_POSITIVE;

/// `true` for a finite, strictly positive parameter.
fn is_positive(a: f64) -> bool {
    a.is_finite() && a > 0.0
}

/// Huber's kernel (Ceres `HuberLoss`), with scale `a > 0`:
///
/// ```text
/// ρ(s) = s               for s ≤ a²
/// ρ(s) = 2a√s − a²       for s > a²
/// ```
///
/// Quadratic for residual norms up to `a`, linear beyond; `ρ` and `ρ'` are continuous at `s = a²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HuberLoss {
    a: f64,
    /// `a²`.
    b: f64,
}

impl HuberLoss {
    /// Huber loss with scale `a`. Requires `a` finite and `> 0` (checked by `debug_assert!`
    /// only; see the [module documentation](self)). Use [`HuberLoss::try_new`] for untrusted
    /// values.
    pub fn new(a: f64) -> Self {
        debug_assert!(
            is_positive(a),
            "HuberLoss: a must be finite and > 0, got {a}"
        );
        Self { a, b: a * a }
    }

    /// Huber loss with scale `a`, or `None` unless `a` is finite and `> 0`.
    pub fn try_new(a: f64) -> Option<Self> {
        is_positive(a).then(|| Self::new(a))
    }

    /// The scale `a` (the residual norm at which the kernel turns linear).
    pub fn a(&self) -> f64 {
        self.a
    }
}

impl LossFunction for HuberLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        if s > self.b {
            // Outlier region; r > 0.
            let r = s.sqrt();
            let rho1 = (self.a / r).max(RHO1_MIN);
            [2.0 * self.a * r - self.b, rho1, -rho1 / (2.0 * s)]
        } else {
            [s, 1.0, 0.0]
        }
    }
}

/// The "soft L1" kernel (Ceres `SoftLOneLoss`), a smooth Huber approximation, with scale `a > 0`:
///
/// ```text
/// ρ(s) = 2a² (√(1 + s/a²) − 1)
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoftLOneLoss {
    a: f64,
    /// `a²`.
    b: f64,
    /// `1 / a²`.
    c: f64,
}

impl SoftLOneLoss {
    /// Soft-L1 loss with scale `a`. Requires `a` finite and `> 0` (checked by `debug_assert!`
    /// only; see the [module documentation](self)). Use [`SoftLOneLoss::try_new`] for untrusted
    /// values.
    pub fn new(a: f64) -> Self {
        debug_assert!(
            is_positive(a),
            "SoftLOneLoss: a must be finite and > 0, got {a}"
        );
        let b = a * a;
        Self { a, b, c: 1.0 / b }
    }

    /// Soft-L1 loss with scale `a`, or `None` unless `a` is finite and `> 0`.
    pub fn try_new(a: f64) -> Option<Self> {
        is_positive(a).then(|| Self::new(a))
    }

    /// The scale `a`.
    pub fn a(&self) -> f64 {
        self.a
    }
}

impl LossFunction for SoftLOneLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let x = s * self.c;
        let sum = 1.0 + x;
        let tmp = sum.sqrt();
        // √(1 + x) − 1 = x / (√(1 + x) + 1), without cancellation for small x.
        let rho0 = 2.0 * self.b * (x / (tmp + 1.0));
        let rho1 = (1.0 / tmp).max(RHO1_MIN);
        [rho0, rho1, -(self.c * rho1) / (2.0 * sum)]
    }
}

/// The Cauchy (Lorentzian) kernel (Ceres `CauchyLoss`), with scale `a > 0`:
///
/// ```text
/// ρ(s) = a² log(1 + s/a²)
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CauchyLoss {
    a: f64,
    /// `a²`.
    b: f64,
    /// `1 / a²`.
    c: f64,
}

impl CauchyLoss {
    /// Cauchy loss with scale `a`. Requires `a` finite and `> 0` (checked by `debug_assert!`
    /// only; see the [module documentation](self)). Use [`CauchyLoss::try_new`] for untrusted
    /// values.
    pub fn new(a: f64) -> Self {
        debug_assert!(
            is_positive(a),
            "CauchyLoss: a must be finite and > 0, got {a}"
        );
        let b = a * a;
        Self { a, b, c: 1.0 / b }
    }

    /// Cauchy loss with scale `a`, or `None` unless `a` is finite and `> 0`.
    pub fn try_new(a: f64) -> Option<Self> {
        is_positive(a).then(|| Self::new(a))
    }

    /// The scale `a`.
    pub fn a(&self) -> f64 {
        self.a
    }
}

impl LossFunction for CauchyLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let x = s * self.c;
        let inv = 1.0 / (1.0 + x);
        [self.b * x.ln_1p(), inv.max(RHO1_MIN), -self.c * (inv * inv)]
    }
}

/// The arctangent kernel (Ceres `ArctanLoss`), with scale `a > 0`:
///
/// ```text
/// ρ(s) = a · atan(s / a)
/// ```
///
/// Bounded: `ρ(s) → aπ/2` as `s → ∞`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArctanLoss {
    a: f64,
    /// `1 / a²`.
    b: f64,
}

impl ArctanLoss {
    /// Arctan loss with scale `a`. Requires `a` finite and `> 0` (checked by `debug_assert!`
    /// only; see the [module documentation](self)). Use [`ArctanLoss::try_new`] for untrusted
    /// values.
    pub fn new(a: f64) -> Self {
        debug_assert!(
            is_positive(a),
            "ArctanLoss: a must be finite and > 0, got {a}"
        );
        Self {
            a,
            b: 1.0 / (a * a),
        }
    }

    /// Arctan loss with scale `a`, or `None` unless `a` is finite and `> 0`.
    pub fn try_new(a: f64) -> Option<Self> {
        is_positive(a).then(|| Self::new(a))
    }

    /// The scale `a`.
    pub fn a(&self) -> f64 {
        self.a
    }
}

impl LossFunction for ArctanLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let inv = 1.0 / (1.0 + s * s * self.b);
        [
            self.a * s.atan2(self.a),
            inv.max(RHO1_MIN),
            -2.0 * s * self.b * (inv * inv),
        ]
    }
}

/// The tolerant kernel (Ceres `TolerantLoss`), with offset `a ≥ 0` and width `b > 0`:
///
/// ```text
/// ρ(s) = b log(1 + e^{(s − a)/b}) − b log(1 + e^{−a/b})
/// ```
///
/// Residuals with `s` well below `a` cost almost nothing; well above `a` the cost grows like
/// `s`. The kernel does not satisfy `ρ'(0) = 1` (`ρ'(0) = 1 / (1 + e^{a/b})`). As in Ceres,
/// for `(s − a)/b > 36.7 ≈ ln 2⁵³` the exact value `ρ = s − a − b log(1 + e^{−a/b})`, `ρ' = 1`,
/// `ρ'' = 0` (to double precision) is used, so `e^{(s−a)/b}` never overflows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TolerantLoss {
    a: f64,
    b: f64,
    /// `b log(1 + e^{−a/b})`, so that `ρ(0) = 0`.
    c: f64,
}

impl TolerantLoss {
    /// Above this value of `(s − a)/b`, `log(1 + eˣ) = x` in double precision.
    const LOG_2_POW_53: f64 = 36.7;

    /// Tolerant loss with offset `a` and width `b`. Requires `a` finite and `≥ 0`, and `b` finite
    /// and `> 0` (checked by `debug_assert!` only; see the [module documentation](self)). Use
    /// [`TolerantLoss::try_new`] for untrusted values.
    pub fn new(a: f64, b: f64) -> Self {
        debug_assert!(
            a.is_finite() && a >= 0.0 && is_positive(b),
            "TolerantLoss: need finite a >= 0 and b > 0, got a = {a}, b = {b}"
        );
        Self {
            a,
            b,
            c: b * (-a / b).exp().ln_1p(),
        }
    }

    /// Tolerant loss, or `None` unless `a` is finite and `≥ 0` and `b` is finite and `> 0`.
    pub fn try_new(a: f64, b: f64) -> Option<Self> {
        (a.is_finite() && a >= 0.0 && is_positive(b)).then(|| Self::new(a, b))
    }

    /// The offset `a`.
    pub fn a(&self) -> f64 {
        self.a
    }

    /// The width `b`.
    pub fn b(&self) -> f64 {
        self.b
    }
}

impl LossFunction for TolerantLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let x = (s - self.a) / self.b;
        if x > Self::LOG_2_POW_53 {
            [s - self.a - self.c, 1.0, 0.0]
        } else {
            let e_x = x.exp();
            [
                self.b * e_x.ln_1p() - self.c,
                (e_x / (1.0 + e_x)).max(RHO1_MIN),
                0.5 / (self.b * (1.0 + x.cosh())),
            ]
        }
    }
}

/// Tukey's biweight kernel (Ceres `TukeyLoss`), with scale `a > 0`:
///
/// ```text
/// ρ(s) = a²/3 · (1 − (1 − s/a²)³)   for s ≤ a²
/// ρ(s) = a²/3                       for s > a²
/// ```
///
/// This is the Ceres ≥ 2.0 normalisation (`a_squared_ / 3.0`), for which `ρ'(0) = 1` like every
/// other kernel; Ceres 1.x used `a²/6`, i.e. half of this. Residuals with norm above `a` are
/// ignored entirely (`ρ' = 0`); `ρ`, `ρ'` and `ρ''` are continuous at `s = a²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TukeyLoss {
    a: f64,
    /// `a²`.
    a_squared: f64,
}

impl TukeyLoss {
    /// Tukey loss with scale `a`. Requires `a` finite and `> 0` (checked by `debug_assert!`
    /// only; see the [module documentation](self)). Use [`TukeyLoss::try_new`] for untrusted
    /// values.
    pub fn new(a: f64) -> Self {
        debug_assert!(
            is_positive(a),
            "TukeyLoss: a must be finite and > 0, got {a}"
        );
        Self {
            a,
            a_squared: a * a,
        }
    }

    /// Tukey loss with scale `a`, or `None` unless `a` is finite and `> 0`.
    pub fn try_new(a: f64) -> Option<Self> {
        is_positive(a).then(|| Self::new(a))
    }

    /// The scale `a` (residuals with norm above `a` are rejected).
    pub fn a(&self) -> f64 {
        self.a
    }
}

impl LossFunction for TukeyLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        if s <= self.a_squared {
            let value = 1.0 - s / self.a_squared;
            let value_sq = value * value;
            [
                self.a_squared / 3.0 * (1.0 - value_sq * value),
                value_sq,
                -2.0 / self.a_squared * value,
            ]
        } else {
            [self.a_squared / 3.0, 0.0, 0.0]
        }
    }
}

/// A scaled kernel (Ceres `ScaledLoss`): `ρ(s) = a · ρ_inner(s)`, where a missing inner kernel
/// means [`TrivialLoss`] (`ρ(s) = a · s`).
///
/// Typically used to weight residual blocks. The scale must be finite and `≥ 0` (`a = 0`
/// switches the block off).
#[derive(Debug, Clone)]
pub struct ScaledLoss {
    inner: Option<Arc<dyn LossFunction>>,
    a: f64,
}

impl ScaledLoss {
    /// `a · inner(s)` (`a · s` for `inner = None`). Requires `a` finite and `≥ 0` (checked by
    /// `debug_assert!` only; see the [module documentation](self)). Use [`ScaledLoss::try_new`]
    /// for untrusted values.
    pub fn new(inner: Option<Arc<dyn LossFunction>>, a: f64) -> Self {
        debug_assert!(
            a.is_finite() && a >= 0.0,
            "ScaledLoss: a must be finite and >= 0, got {a}"
        );
        Self { inner, a }
    }

    /// `a · inner(s)`, or `None` unless `a` is finite and `≥ 0`.
    pub fn try_new(inner: Option<Arc<dyn LossFunction>>, a: f64) -> Option<Self> {
        (a.is_finite() && a >= 0.0).then(|| Self::new(inner, a))
    }

    /// Convenience for `ScaledLoss::new(Some(Arc::new(inner)), a)`.
    pub fn with_inner<L: LossFunction + 'static>(inner: L, a: f64) -> Self {
        Self::new(Some(Arc::new(inner)), a)
    }

    /// The wrapped kernel (`None` means trivial).
    pub fn inner(&self) -> Option<&Arc<dyn LossFunction>> {
        self.inner.as_ref()
    }

    /// The scale factor `a`.
    pub fn scale(&self) -> f64 {
        self.a
    }
}

impl LossFunction for ScaledLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        match &self.inner {
            None => [self.a * s, self.a, 0.0],
            Some(inner) => {
                let [r0, r1, r2] = inner.evaluate(s);
                [self.a * r0, self.a * r1, self.a * r2]
            }
        }
    }
}

/// The composition of two kernels (Ceres `ComposedLoss`): `ρ(s) = f(g(s))`, with
///
/// ```text
/// ρ'(s)  = f'(g(s)) g'(s)
/// ρ''(s) = f''(g(s)) g'(s)² + f'(g(s)) g''(s)
/// ```
#[derive(Debug, Clone)]
pub struct ComposedLoss {
    f: Arc<dyn LossFunction>,
    g: Arc<dyn LossFunction>,
}

impl ComposedLoss {
    /// `f ∘ g`.
    pub fn new(f: Arc<dyn LossFunction>, g: Arc<dyn LossFunction>) -> Self {
        Self { f, g }
    }

    /// Convenience for `ComposedLoss::new(Arc::new(f), Arc::new(g))`.
    pub fn from_losses<F, G>(f: F, g: G) -> Self
    where
        F: LossFunction + 'static,
        G: LossFunction + 'static,
    {
        Self::new(Arc::new(f), Arc::new(g))
    }

    /// The outer kernel `f`.
    pub fn f(&self) -> &Arc<dyn LossFunction> {
        &self.f
    }

    /// The inner kernel `g`.
    pub fn g(&self) -> &Arc<dyn LossFunction> {
        &self.g
    }
}

impl LossFunction for ComposedLoss {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        let [g0, g1, g2] = self.g.evaluate(s);
        let [f0, f1, f2] = self.f.evaluate(g0);
        [f0, f1 * g1, f2 * g1 * g1 + f1 * g2]
    }
}

/// A validated, named kernel choice by value (e.g. a configuration's `loss: Some(LossSpec::…)`).
///
/// Textual form, written by `Display` (the runners parse it back):
///
/// | spec                         | kernel                     |
/// |------------------------------|----------------------------|
/// | `trivial`, `none`            | [`TrivialLoss`]            |
/// | `huber:a`                    | [`HuberLoss`]              |
/// | `soft_l1:a`, `softlone:a`    | [`SoftLOneLoss`]           |
/// | `cauchy:a`                   | [`CauchyLoss`]             |
/// | `arctan:a`                   | [`ArctanLoss`]             |
/// | `tolerant:a,b`               | [`TolerantLoss`]           |
/// | `tukey:a`                    | [`TukeyLoss`]              |
///
/// [`Display`] writes the canonical form (`trivial`, `huber:a`, `soft_l1:a`, …) with
/// shortest round-trip float formatting, so parsing it back gives the same kernel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LossSpec {
    /// `trivial` / `none`.
    Trivial,
    /// `huber:a`.
    Huber(HuberLoss),
    /// `soft_l1:a`.
    SoftLOne(SoftLOneLoss),
    /// `cauchy:a`.
    Cauchy(CauchyLoss),
    /// `arctan:a`.
    Arctan(ArctanLoss),
    /// `tolerant:a,b`.
    Tolerant(TolerantLoss),
    /// `tukey:a`.
    Tukey(TukeyLoss),
}

impl LossSpec {
    /// The kernel as a boxed trait object.
    pub fn build(&self) -> Box<dyn LossFunction> {
        match *self {
            LossSpec::Trivial => Box::new(TrivialLoss),
            LossSpec::Huber(l) => Box::new(l),
            LossSpec::SoftLOne(l) => Box::new(l),
            LossSpec::Cauchy(l) => Box::new(l),
            LossSpec::Arctan(l) => Box::new(l),
            LossSpec::Tolerant(l) => Box::new(l),
            LossSpec::Tukey(l) => Box::new(l),
        }
    }

    /// The kernel as a shared trait object.
    pub fn build_arc(&self) -> Arc<dyn LossFunction> {
        Arc::from(self.build())
    }
}

impl LossFunction for LossSpec {
    fn evaluate(&self, s: f64) -> [f64; 3] {
        match self {
            LossSpec::Trivial => TrivialLoss.evaluate(s),
            LossSpec::Huber(l) => l.evaluate(s),
            LossSpec::SoftLOne(l) => l.evaluate(s),
            LossSpec::Cauchy(l) => l.evaluate(s),
            LossSpec::Arctan(l) => l.evaluate(s),
            LossSpec::Tolerant(l) => l.evaluate(s),
            LossSpec::Tukey(l) => l.evaluate(s),
        }
    }
}

impl Display for LossSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LossSpec::Trivial => write!(f, "trivial"),
            LossSpec::Huber(l) => write!(f, "huber:{}", l.a()),
            LossSpec::SoftLOne(l) => write!(f, "soft_l1:{}", l.a()),
            LossSpec::Cauchy(l) => write!(f, "cauchy:{}", l.a()),
            LossSpec::Arctan(l) => write!(f, "arctan:{}", l.a()),
            LossSpec::Tolerant(l) => write!(f, "tolerant:{},{}", l.a(), l.b()),
            LossSpec::Tukey(l) => write!(f, "tukey:{}", l.a()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `|got − want| ≤ rel · |want| + abs`.
    fn close(got: f64, want: f64, rel: f64, abs: f64) -> bool {
        (got - want).abs() <= rel * want.abs() + abs
    }

    #[track_caller]
    fn assert_close(got: f64, want: f64, rel: f64, what: &str) {
        assert!(
            close(got, want, rel, 1e-12),
            "{what}: got {got:e}, want {want:e} (diff {:e})",
            got - want
        );
    }

    #[track_caller]
    fn assert_rho(l: &dyn LossFunction, s: f64, want: [f64; 3]) {
        let got = l.evaluate(s);
        for k in 0..3 {
            assert_close(got[k], want[k], 1e-14, &format!("{l:?} rho[{k}]({s})"));
        }
    }

    /// ρ' and ρ'' against central differences of ρ and ρ' at `s` (away from kinks).
    #[track_caller]
    fn check_derivatives(l: &dyn LossFunction, s: f64) {
        let h = 1e-5 * s.max(1e-2);
        let [_, d1, d2] = l.evaluate(s);
        let [p0, p1, _] = l.evaluate(s + h);
        let [m0, m1, _] = l.evaluate(s - h);
        let fd1 = (p0 - m0) / (2.0 * h);
        let fd2 = (p1 - m1) / (2.0 * h);
        assert!(
            close(fd1, d1, 1e-6, 1e-10),
            "{l:?}: rho' at s = {s}: analytic {d1:e}, numeric {fd1:e}"
        );
        assert!(
            close(fd2, d2, 1e-6, 1e-10),
            "{l:?}: rho'' at s = {s}: analytic {d2:e}, numeric {fd2:e}"
        );
    }

    const SAMPLES: [f64; 9] = [1e-3, 0.1, 0.5, 0.9, 1.5, 3.0, 10.0, 100.0, 1e4];

    fn standard_kernels() -> Vec<Box<dyn LossFunction>> {
        vec![
            Box::new(TrivialLoss),
            Box::new(HuberLoss::new(0.7)),
            Box::new(HuberLoss::new(2.0)),
            Box::new(SoftLOneLoss::new(0.7)),
            Box::new(SoftLOneLoss::new(2.0)),
            Box::new(CauchyLoss::new(0.7)),
            Box::new(CauchyLoss::new(2.0)),
            Box::new(ArctanLoss::new(0.7)),
            Box::new(ArctanLoss::new(2.0)),
            Box::new(TukeyLoss::new(1.3)),
            Box::new(TukeyLoss::new(4.0)),
        ]
    }

    #[test]
    fn identity_near_zero() {
        for l in standard_kernels() {
            let [r0, r1, _] = l.evaluate(0.0);
            assert_eq!(r0, 0.0, "{l:?}: rho(0)");
            assert_eq!(r1, 1.0, "{l:?}: rho'(0)");
            // ρ(s) ≈ s for tiny s.
            let s = 1e-9;
            assert_close(l.evaluate(s)[0], s, 1e-6, &format!("{l:?}: rho(1e-9)"));
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let mut kernels = standard_kernels();
        kernels.push(Box::new(TolerantLoss::new(2.0, 0.5)));
        kernels.push(Box::new(TolerantLoss::new(0.0, 1.0)));
        for l in &kernels {
            for &s in &SAMPLES {
                check_derivatives(l.as_ref(), s);
            }
        }
    }

    #[test]
    fn monotone_and_nonnegative() {
        let mut kernels = standard_kernels();
        kernels.push(Box::new(TolerantLoss::new(2.0, 0.5)));
        for l in &kernels {
            let mut prev = 0.0;
            for i in 0..200 {
                let s = 0.05 * f64::from(i);
                let [r0, r1, _] = l.evaluate(s);
                assert!(r0 >= prev - 1e-15, "{l:?}: rho not monotone at {s}");
                assert!(r1 >= 0.0, "{l:?}: rho' < 0 at {s}");
                prev = r0;
            }
        }
    }

    #[test]
    fn huber_values_and_continuity() {
        let l = HuberLoss::new(2.0);
        assert_eq!(l.a(), 2.0);
        assert_rho(&l, 0.0, [0.0, 1.0, 0.0]);
        assert_rho(&l, 3.0, [3.0, 1.0, 0.0]);
        // s = 9 > a² = 4: 2·2·3 − 4 = 8, ρ' = 2/3, ρ'' = −ρ'/(2s).
        assert_rho(&l, 9.0, [8.0, 2.0 / 3.0, -(2.0 / 3.0) / 18.0]);
        // Boundary s = a² belongs to the inlier branch; both branches agree there.
        assert_rho(&l, 4.0, [4.0, 1.0, 0.0]);
        let above = l.evaluate(4.0 * (1.0 + 1e-12));
        assert_close(above[0], 4.0, 1e-10, "huber rho just above a²");
        assert_close(above[1], 1.0, 1e-10, "huber rho' just above a²");
        // Large s: ρ ≈ 2a√s.
        let big = l.evaluate(1e12);
        assert_close(big[0], 4.0e6 - 4.0, 1e-14, "huber rho(1e12)");
        assert_close(big[1], 2e-6, 1e-14, "huber rho'(1e12)");
    }

    #[test]
    fn soft_l1_values() {
        let l = SoftLOneLoss::new(1.0);
        // s = 3: 2(√4 − 1) = 2, ρ' = 1/2, ρ'' = −(1/2)/(2·4).
        assert_rho(&l, 3.0, [2.0, 0.5, -1.0 / 16.0]);
        let l = SoftLOneLoss::new(2.0);
        // s = 12: 2·4·(√4 − 1) = 8, ρ' = 1/2, ρ'' = −(1/4)(1/2)/(2·4).
        assert_rho(&l, 12.0, [8.0, 0.5, -0.25 * 0.5 / 8.0]);
        // No cancellation for tiny s: ρ ≈ s − s²/(4a²).
        let s = 1e-10;
        assert_close(l.evaluate(s)[0], s - s * s / 16.0, 1e-15, "soft_l1 tiny s");
    }

    #[test]
    fn cauchy_values() {
        let l = CauchyLoss::new(1.0);
        assert_rho(&l, 1.0, [std::f64::consts::LN_2, 0.5, -0.25]);
        let l = CauchyLoss::new(0.5);
        // s = 0.75: 0.25·ln 4, ρ' = 1/4, ρ'' = −4/16.
        assert_rho(&l, 0.75, [0.25 * 4f64.ln(), 0.25, -0.25]);
    }

    #[test]
    fn arctan_values() {
        let l = ArctanLoss::new(1.0);
        assert_rho(&l, 1.0, [std::f64::consts::FRAC_PI_4, 0.5, -0.5]);
        let l = ArctanLoss::new(2.0);
        // s = 2: 2·atan(1) = π/2, ρ' = 1/(1 + 1) = 1/2, ρ'' = −2·2·(1/4)·(1/4).
        assert_rho(&l, 2.0, [std::f64::consts::FRAC_PI_2, 0.5, -0.25]);
        // Bounded by aπ/2.
        let far = l.evaluate(1e15)[0];
        assert!(far < std::f64::consts::PI && far > std::f64::consts::PI - 1e-12);
    }

    #[test]
    fn tukey_values_and_continuity() {
        let l = TukeyLoss::new(1.0);
        assert_eq!(l.a(), 1.0);
        assert_rho(&l, 0.0, [0.0, 1.0, -2.0]);
        // s = 0.5: (1/3)(1 − 1/8) = 7/24, ρ' = 1/4, ρ'' = −2·(1/2).
        assert_rho(&l, 0.5, [7.0 / 24.0, 0.25, -1.0]);
        assert_rho(&l, 2.0, [1.0 / 3.0, 0.0, 0.0]);
        let l = TukeyLoss::new(3.0);
        // Ceres ≥ 2.0 normalisation: the plateau is a²/3 = 3.
        assert_rho(&l, 9.0, [3.0, 0.0, 0.0]);
        assert_rho(&l, 100.0, [3.0, 0.0, 0.0]);
        let below = l.evaluate(9.0 * (1.0 - 1e-9));
        let above = l.evaluate(9.0 * (1.0 + 1e-9));
        for k in 0..3 {
            assert!(
                (below[k] - above[k]).abs() < 1e-8,
                "tukey rho[{k}] jumps at a²: {} vs {}",
                below[k],
                above[k]
            );
        }
    }

    #[test]
    fn tolerant_values_and_stability() {
        let (a, b) = (2.0, 0.5);
        let l = TolerantLoss::new(a, b);
        assert_eq!((l.a(), l.b()), (2.0, 0.5));
        let c = b * (1.0 + (-a / b).exp()).ln();
        let rho0 = l.evaluate(0.0);
        assert_eq!(rho0[0], 0.0);
        let e = (-a / b).exp();
        assert_close(rho0[1], e / (1.0 + e), 1e-14, "tolerant rho'(0)");
        // s = a: x = 0, ρ = b ln 2 − c, ρ' = 1/2, ρ'' = 1/(4b).
        assert_rho(&l, a, [b * std::f64::consts::LN_2 - c, 0.5, 0.25 / b]);
        // Both branches agree around x = 36.7 and nothing overflows far out.
        let s_switch = a + 36.7 * b;
        let lo = l.evaluate(s_switch - 1e-9);
        let hi = l.evaluate(s_switch + 1e-9);
        // ρ' ≈ 1 there, so ρ rises by the 2e-9 step in s and not by more.
        assert!(
            ((hi[0] - lo[0]) - 2e-9).abs() < 1e-13,
            "tolerant rho jumps across the switch: {} vs {}",
            lo[0],
            hi[0]
        );
        assert_close(lo[1], hi[1], 1e-12, "tolerant rho' across the switch");
        assert!(hi[2] == 0.0 && lo[2] < 1e-15);
        assert_rho(&l, 1e300, [1e300 - a - c, 1.0, 0.0]);
        let mid = l.evaluate(a + 700.0 * b);
        assert!(mid.iter().all(|v| v.is_finite()));
        check_derivatives(&l, a + 36.0 * b);
        check_derivatives(&l, a + 40.0 * b);
    }

    #[test]
    fn rho1_is_clamped_positive_like_ceres() {
        // Far in the tails ρ' would underflow to 0; Ceres clamps it to the smallest normal.
        assert_eq!(
            CauchyLoss::new(1.0).evaluate(f64::MAX)[1],
            f64::MIN_POSITIVE
        );
        assert_eq!(ArctanLoss::new(1.0).evaluate(1e300)[1], f64::MIN_POSITIVE);
        assert_eq!(
            TolerantLoss::new(1e6, 1.0).evaluate(0.0)[1],
            f64::MIN_POSITIVE
        );
    }

    #[test]
    fn constructors_validate() {
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(HuberLoss::try_new(bad).is_none());
            assert!(SoftLOneLoss::try_new(bad).is_none());
            assert!(CauchyLoss::try_new(bad).is_none());
            assert!(ArctanLoss::try_new(bad).is_none());
            assert!(TukeyLoss::try_new(bad).is_none());
            assert!(TolerantLoss::try_new(1.0, bad).is_none());
        }
        assert!(TolerantLoss::try_new(-1.0, 1.0).is_none());
        assert!(TolerantLoss::try_new(f64::NAN, 1.0).is_none());
        assert_eq!(
            TolerantLoss::try_new(0.0, 1.0),
            Some(TolerantLoss::new(0.0, 1.0))
        );
        assert_eq!(HuberLoss::try_new(1.5), Some(HuberLoss::new(1.5)));
        assert!(ScaledLoss::try_new(None, -1.0).is_none());
        assert!(ScaledLoss::try_new(None, f64::NAN).is_none());
        assert!(ScaledLoss::try_new(None, 0.0).is_some());
    }

    #[test]
    fn scaled_loss() {
        let trivial = ScaledLoss::new(None, 3.0);
        assert!(trivial.inner().is_none());
        assert_eq!(trivial.scale(), 3.0);
        assert_rho(&trivial, 2.0, [6.0, 3.0, 0.0]);

        let inner = CauchyLoss::new(0.8);
        let scaled = ScaledLoss::with_inner(inner, 2.5);
        for &s in &SAMPLES {
            let want = inner.evaluate(s).map(|v| 2.5 * v);
            assert_rho(&scaled, s, want);
            check_derivatives(&scaled, s);
        }
        let zero = ScaledLoss::with_inner(HuberLoss::new(1.0), 0.0);
        assert_rho(&zero, 5.0, [0.0, 0.0, 0.0]);
    }

    #[test]
    fn composed_loss_chain_rule() {
        let f = CauchyLoss::new(1.0);
        let g = SoftLOneLoss::new(0.5);
        let composed = ComposedLoss::from_losses(f, g);
        for &s in &SAMPLES {
            let [g0, g1, g2] = g.evaluate(s);
            let [f0, f1, f2] = f.evaluate(g0);
            assert_rho(&composed, s, [f0, f1 * g1, f2 * g1 * g1 + f1 * g2]);
            check_derivatives(&composed, s);
        }
        // Closed form at s = 0.75 for g = soft_l1(0.5): g = 0.5(√4 − 1) = 0.5,
        // g' = 1/2, g'' = −4·(1/2)/(2·4) = −1/4; f = ln(1.5), f' = 2/3, f'' = −4/9.
        let want = [1.5f64.ln(), 1.0 / 3.0, -4.0 / 9.0 * 0.25 - 2.0 / 3.0 * 0.25];
        assert_rho(&composed, 0.75, want);

        // Composition with the identity is the identity, on either side.
        let h = HuberLoss::new(1.0);
        let left = ComposedLoss::new(Arc::new(TrivialLoss), Arc::new(h));
        let right = ComposedLoss::new(Arc::new(h), Arc::new(TrivialLoss));
        for &s in &SAMPLES {
            assert_rho(&left, s, h.evaluate(s));
            assert_rho(&right, s, h.evaluate(s));
        }
        // Nesting with a ScaledLoss.
        let nested = ScaledLoss::with_inner(ComposedLoss::from_losses(f, g), 2.0);
        check_derivatives(&nested, 1.7);
        assert_rho(&nested, 0.75, want.map(|v| 2.0 * v));
    }

    #[test]
    fn spec_display_is_the_canonical_form() {
        assert_eq!(LossSpec::Trivial.to_string(), "trivial");
        assert_eq!(
            LossSpec::Huber(HuberLoss::new(1.5)).to_string(),
            "huber:1.5"
        );
        assert_eq!(
            LossSpec::Tolerant(TolerantLoss::new(2.0, 0.5)).to_string(),
            "tolerant:2,0.5"
        );
        assert_eq!(
            LossSpec::SoftLOne(SoftLOneLoss::new(1.0)).to_string(),
            "soft_l1:1"
        );
        for &s in &SAMPLES {
            let spec = LossSpec::Cauchy(CauchyLoss::new(0.5));
            assert_eq!(
                spec.build_arc().evaluate(s),
                CauchyLoss::new(0.5).evaluate(s)
            );
        }
    }

    #[test]
    fn trait_objects_forward() {
        let arc: Arc<dyn LossFunction> = Arc::new(HuberLoss::new(1.0));
        let boxed: Box<dyn LossFunction> = Box::new(arc.clone());
        assert_eq!(boxed.evaluate(4.0), [3.0, 0.5, -0.0625]);
        assert_eq!(arc.evaluate(0.25), [0.25, 1.0, 0.0]);
    }
}
