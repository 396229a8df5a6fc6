//! Dual numbers for forward-mode automatic differentiation (Ceres' `jet.h`).
//!
//! A [`Jet<N>`] carries a value `a` and its gradient `v ∈ ℝᴺ` with respect to `N` independent
//! variables. Every arithmetic operation and elementary function propagates the gradient by the
//! chain rule, so evaluating a residual written against [`Scalar`] with jets yields the residual
//! and its Jacobian in one pass. The gradient lives on the stack (`[f64; N]`); all loops run over
//! fixed-size arrays and are written to vectorise.

use std::cmp::Ordering;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use crate::Scalar;

/// A dual number `a + v·ε` with an `N`-dimensional infinitesimal part (`ε_i ε_j = 0`).
///
/// `a` is the value, `v` the partial derivatives of that value with respect to the `N`
/// variables. Comparisons with `<`/`>` look at `a` only (as in Ceres), so that residuals may
/// branch on values; `==` (derived) compares both parts.
///
/// ```
/// use factorgraph::{Jet, Scalar};
/// // f(x, y) = x·sin(y) at (2, 0): value 0, gradient (sin 0, 2·cos 0) = (0, 2).
/// let x = Jet::<2>::variable(2.0, 0);
/// let y = Jet::<2>::variable(0.0, 1);
/// let f = x * y.sin();
/// assert_eq!(f.a, 0.0);
/// assert_eq!(f.v, [0.0, 2.0]);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jet<const N: usize> {
    /// The real part (value).
    pub a: f64,
    /// The infinitesimal part: partial derivatives with respect to the `N` variables.
    pub v: [f64; N],
}

impl<const N: usize> Jet<N> {
    /// A constant: value `a`, zero derivative.
    #[inline(always)]
    pub fn constant(a: f64) -> Self {
        Self { a, v: [0.0; N] }
    }

    /// The `i`-th independent variable at value `a`: `v = e_i`.
    ///
    /// If `i ≥ N` the jet is a constant (no derivative slot exists for it).
    #[inline(always)]
    pub fn variable(a: f64, i: usize) -> Self {
        let mut v = [0.0; N];
        if i < N {
            v[i] = 1.0;
        }
        Self { a, v }
    }

    /// A jet from its parts.
    #[inline(always)]
    pub fn new(a: f64, v: [f64; N]) -> Self {
        Self { a, v }
    }

    /// Chain rule for a unary function: value `a`, derivative `f'(self.a) = d`, i.e.
    /// `v = d · self.v`.
    #[inline(always)]
    fn chain(&self, a: f64, d: f64) -> Self {
        let mut v = [0.0; N];
        for i in 0..N {
            v[i] = self.v[i] * d;
        }
        Self { a, v }
    }

    /// Linear combination of two gradients: value `a`, `v = da · x.v + db · y.v`.
    #[inline(always)]
    fn chain2(a: f64, x: &Self, da: f64, y: &Self, db: f64) -> Self {
        let mut v = [0.0; N];
        for i in 0..N {
            v[i] = x.v[i] * da + y.v[i] * db;
        }
        Self { a, v }
    }
}

impl<const N: usize> Default for Jet<N> {
    /// The constant zero.
    #[inline(always)]
    fn default() -> Self {
        Self::constant(0.0)
    }
}

impl<const N: usize> From<f64> for Jet<N> {
    /// A constant.
    #[inline(always)]
    fn from(a: f64) -> Self {
        Self::constant(a)
    }
}

impl<const N: usize> PartialOrd for Jet<N> {
    /// Compares the real parts only.
    #[inline(always)]
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        self.a.partial_cmp(&other.a)
    }
}

// ---------------------------------------------------------------------------------------------
// Jet ∘ Jet
// ---------------------------------------------------------------------------------------------

impl<const N: usize> Add for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, rhs: Self) -> Self {
        self += rhs;
        self
    }
}

impl<const N: usize> Sub for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, rhs: Self) -> Self {
        self -= rhs;
        self
    }
}

impl<const N: usize> Mul for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, rhs: Self) -> Self {
        Self::chain2(self.a * rhs.a, &self, rhs.a, &rhs, self.a)
    }
}

impl<const N: usize> Div for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, rhs: Self) -> Self {
        // (a + u ε) / (b + w ε) = a/b + (u − (a/b) w)/b ε
        let inv = 1.0 / rhs.a;
        let q = self.a * inv;
        Self::chain2(q, &self, inv, &rhs, -q * inv)
    }
}

impl<const N: usize> Neg for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.chain(-self.a, -1.0)
    }
}

impl<const N: usize> AddAssign for Jet<N> {
    #[inline(always)]
    fn add_assign(&mut self, rhs: Self) {
        self.a += rhs.a;
        for i in 0..N {
            self.v[i] += rhs.v[i];
        }
    }
}

impl<const N: usize> SubAssign for Jet<N> {
    #[inline(always)]
    fn sub_assign(&mut self, rhs: Self) {
        self.a -= rhs.a;
        for i in 0..N {
            self.v[i] -= rhs.v[i];
        }
    }
}

impl<const N: usize> MulAssign for Jet<N> {
    #[inline(always)]
    fn mul_assign(&mut self, rhs: Self) {
        *self = *self * rhs;
    }
}

impl<const N: usize> DivAssign for Jet<N> {
    #[inline(always)]
    fn div_assign(&mut self, rhs: Self) {
        *self = *self / rhs;
    }
}

// ---------------------------------------------------------------------------------------------
// Jet ∘ f64
// ---------------------------------------------------------------------------------------------

impl<const N: usize> Add<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, rhs: f64) -> Self {
        self.a += rhs;
        self
    }
}

impl<const N: usize> Sub<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, rhs: f64) -> Self {
        self.a -= rhs;
        self
    }
}

impl<const N: usize> Mul<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, rhs: f64) -> Self {
        self.chain(self.a * rhs, rhs)
    }
}

impl<const N: usize> Div<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, rhs: f64) -> Self {
        let inv = 1.0 / rhs;
        self.chain(self.a * inv, inv)
    }
}

impl<const N: usize> AddAssign<f64> for Jet<N> {
    #[inline(always)]
    fn add_assign(&mut self, rhs: f64) {
        self.a += rhs;
    }
}

impl<const N: usize> SubAssign<f64> for Jet<N> {
    #[inline(always)]
    fn sub_assign(&mut self, rhs: f64) {
        self.a -= rhs;
    }
}

impl<const N: usize> MulAssign<f64> for Jet<N> {
    #[inline(always)]
    fn mul_assign(&mut self, rhs: f64) {
        *self = *self * rhs;
    }
}

impl<const N: usize> DivAssign<f64> for Jet<N> {
    #[inline(always)]
    fn div_assign(&mut self, rhs: f64) {
        *self = *self / rhs;
    }
}

// ---------------------------------------------------------------------------------------------
// f64 ∘ Jet
// ---------------------------------------------------------------------------------------------

impl<const N: usize> Add<Jet<N>> for f64 {
    type Output = Jet<N>;
    #[inline(always)]
    fn add(self, rhs: Jet<N>) -> Jet<N> {
        rhs + self
    }
}

impl<const N: usize> Sub<Jet<N>> for f64 {
    type Output = Jet<N>;
    #[inline(always)]
    fn sub(self, rhs: Jet<N>) -> Jet<N> {
        rhs.chain(self - rhs.a, -1.0)
    }
}

impl<const N: usize> Mul<Jet<N>> for f64 {
    type Output = Jet<N>;
    #[inline(always)]
    fn mul(self, rhs: Jet<N>) -> Jet<N> {
        rhs * self
    }
}

impl<const N: usize> Div<Jet<N>> for f64 {
    type Output = Jet<N>;
    #[inline(always)]
    fn div(self, rhs: Jet<N>) -> Jet<N> {
        // d(s/b) = −s/b² db
        let inv = 1.0 / rhs.a;
        let q = self * inv;
        rhs.chain(q, -q * inv)
    }
}

// ---------------------------------------------------------------------------------------------
// Elementary functions
// ---------------------------------------------------------------------------------------------

impl<const N: usize> Scalar for Jet<N> {
    #[inline(always)]
    fn from_f64(value: f64) -> Self {
        Self::constant(value)
    }

    #[inline(always)]
    fn value(&self) -> f64 {
        self.a
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        let s = self.a.sqrt();
        self.chain(s, 0.5 / s)
    }

    #[inline(always)]
    fn sin(self) -> Self {
        let (s, c) = self.a.sin_cos();
        self.chain(s, c)
    }

    #[inline(always)]
    fn cos(self) -> Self {
        let (s, c) = self.a.sin_cos();
        self.chain(c, -s)
    }

    #[inline(always)]
    fn tan(self) -> Self {
        let t = self.a.tan();
        self.chain(t, 1.0 + t * t)
    }

    #[inline(always)]
    fn asin(self) -> Self {
        self.chain(self.a.asin(), 1.0 / (1.0 - self.a * self.a).sqrt())
    }

    #[inline(always)]
    fn acos(self) -> Self {
        self.chain(self.a.acos(), -1.0 / (1.0 - self.a * self.a).sqrt())
    }

    #[inline(always)]
    fn atan(self) -> Self {
        self.chain(self.a.atan(), 1.0 / (1.0 + self.a * self.a))
    }

    /// `atan2(y, x)` with `self = y`; derivative `(x dy − y dx) / (x² + y²)`.
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        let inv = 1.0 / (x.a * x.a + self.a * self.a);
        Self::chain2(self.a.atan2(x.a), &self, x.a * inv, &x, -self.a * inv)
    }

    #[inline(always)]
    fn exp(self) -> Self {
        let e = self.a.exp();
        self.chain(e, e)
    }

    #[inline(always)]
    fn ln(self) -> Self {
        self.chain(self.a.ln(), 1.0 / self.a)
    }

    /// `|x|` with derivative `sign(x)·v`, and zero derivative at `x = 0`.
    #[inline(always)]
    fn abs(self) -> Self {
        let d = if self.a > 0.0 {
            1.0
        } else if self.a < 0.0 {
            -1.0
        } else if self.a == 0.0 {
            0.0
        } else {
            f64::NAN
        };
        self.chain(self.a.abs(), d)
    }

    /// `xⁿ` with derivative `n·xⁿ⁻¹` (exactly zero for `n = 0`).
    #[inline(always)]
    fn powi(self, n: i32) -> Self {
        if n == 0 {
            return Self::constant(1.0);
        }
        let pm1 = self.a.powi(n - 1);
        self.chain(pm1 * self.a, f64::from(n) * pm1)
    }

    /// `xᵖ` with derivative `p·xᵖ⁻¹` (exactly zero for `p = 0`).
    #[inline(always)]
    fn powf(self, p: f64) -> Self {
        if p == 0.0 {
            return Self::constant(1.0);
        }
        self.chain(self.a.powf(p), p * self.a.powf(p - 1.0))
    }

    #[inline(always)]
    fn sinh(self) -> Self {
        self.chain(self.a.sinh(), self.a.cosh())
    }

    #[inline(always)]
    fn cosh(self) -> Self {
        self.chain(self.a.cosh(), self.a.sinh())
    }

    #[inline(always)]
    fn tanh(self) -> Self {
        let t = self.a.tanh();
        self.chain(t, 1.0 - t * t)
    }

    /// `sqrt(x² + y²)` without overflow; derivative `(x dx + y dy) / h`, taken as zero at the
    /// origin (where the function is not differentiable), like [`Scalar::abs`] at 0.
    #[inline(always)]
    fn hypot(self, other: Self) -> Self {
        let h = self.a.hypot(other.a);
        if h == 0.0 {
            return Self::constant(0.0);
        }
        let inv = 1.0 / h;
        Self::chain2(h, &self, self.a * inv, &other, other.a * inv)
    }

    #[inline(always)]
    fn is_finite(&self) -> bool {
        self.a.is_finite() && self.v.iter().all(|d| d.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: f64 = 1e-6;

    fn central(f: impl Fn(f64) -> f64, x: f64) -> f64 {
        (f(x + H) - f(x - H)) / (2.0 * H)
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * a.abs().max(b.abs()).max(1.0)
    }

    /// Checks value and derivative of a unary function at several points.
    fn check_unary(
        name: &str,
        jet_f: impl Fn(Jet<1>) -> Jet<1>,
        f: impl Fn(f64) -> f64,
        points: &[f64],
    ) {
        for &x in points {
            let j = jet_f(Jet::variable(x, 0));
            assert!(
                close(j.a, f(x), 1e-15),
                "{name}: value at {x}: {} vs {}",
                j.a,
                f(x)
            );
            let fd = central(&f, x);
            assert!(
                close(j.v[0], fd, 1e-7),
                "{name}: derivative at {x}: {} vs {fd}",
                j.v[0]
            );
        }
    }

    #[test]
    fn jet_constructors() {
        let c = Jet::<3>::constant(2.5);
        assert_eq!(c.a, 2.5);
        assert_eq!(c.v, [0.0; 3]);
        let x = Jet::<3>::variable(-1.0, 2);
        assert_eq!(x.a, -1.0);
        assert_eq!(x.v, [0.0, 0.0, 1.0]);
        let out_of_range = Jet::<3>::variable(1.0, 7);
        assert_eq!(out_of_range.v, [0.0; 3]);
        assert_eq!(Jet::<2>::default(), Jet::constant(0.0));
        assert_eq!(Jet::<2>::from(4.0), Jet::constant(4.0));
        assert_eq!(<Jet<2> as Scalar>::one().a, 1.0);
        assert_eq!(<Jet<2> as Scalar>::zero().a, 0.0);
        assert_eq!(Jet::<2>::from_f64(3.0).value(), 3.0);
    }

    #[test]
    fn jet_arithmetic_rules() {
        let x = Jet::<2>::variable(3.0, 0);
        let y = Jet::<2>::variable(-2.0, 1);
        let s = x + y;
        assert_eq!((s.a, s.v), (1.0, [1.0, 1.0]));
        let d = x - y;
        assert_eq!((d.a, d.v), (5.0, [1.0, -1.0]));
        let p = x * y;
        assert_eq!((p.a, p.v), (-6.0, [-2.0, 3.0]));
        let q = x / y;
        // d(x/y) = (1/y, −x/y²) = (−0.5, −0.75)
        assert_eq!(q.a, -1.5);
        assert!(close(q.v[0], -0.5, 1e-15) && close(q.v[1], -0.75, 1e-15));
        let n = -x;
        assert_eq!((n.a, n.v), (-3.0, [-1.0, 0.0]));

        // with f64 on either side
        assert_eq!((x + 1.0).v, x.v);
        assert_eq!((x + 1.0).a, 4.0);
        assert_eq!((1.0 + x).a, 4.0);
        assert_eq!((x - 1.0).a, 2.0);
        let r = 1.0 - x;
        assert_eq!((r.a, r.v), (-2.0, [-1.0, 0.0]));
        assert_eq!((x * 2.0).v, [2.0, 0.0]);
        assert_eq!((2.0 * x).v, [2.0, 0.0]);
        assert_eq!((x / 2.0).v, [0.5, 0.0]);
        let inv = 6.0 / x; // d = −6/x² = −2/3
        assert_eq!(inv.a, 2.0);
        assert!(close(inv.v[0], -2.0 / 3.0, 1e-15));

        // assign variants agree with the binary ops
        let mut m = x;
        m += y;
        assert_eq!(m, x + y);
        m = x;
        m -= y;
        assert_eq!(m, x - y);
        m = x;
        m *= y;
        assert_eq!(m, x * y);
        m = x;
        m /= y;
        assert_eq!(m, x / y);
        m = x;
        m += 2.0;
        assert_eq!(m, x + 2.0);
        m = x;
        m -= 2.0;
        assert_eq!(m, x - 2.0);
        m = x;
        m *= 2.0;
        assert_eq!(m, x * 2.0);
        m = x;
        m /= 2.0;
        assert_eq!(m, x / 2.0);
    }

    #[test]
    fn jet_identities() {
        let x = Jet::<2>::new(0.7, [1.0, -0.5]);
        let y = Jet::<2>::new(-1.3, [0.25, 2.0]);
        let tol = 1e-14;
        let same = |a: Jet<2>, b: Jet<2>| {
            close(a.a, b.a, tol) && a.v.iter().zip(&b.v).all(|(p, q)| close(*p, *q, tol))
        };
        assert!(same((x * y) / y, x));
        assert!(same(x - x, Jet::constant(0.0)));
        assert!(same(x + x, x * 2.0));
        assert!(same(x.exp().ln(), x));
        assert!(same(
            x.sin() * x.sin() + x.cos() * x.cos(),
            Jet::constant(1.0)
        ));
        assert!(same(x.sqrt() * x.sqrt(), x));
        assert!(same(x.powi(3), x * x * x));
        assert!(same(x.powf(2.0), x * x));
        assert!(same(
            x.cosh() * x.cosh() - x.sinh() * x.sinh(),
            Jet::constant(1.0)
        ));
        assert!(same(x.tan(), x.sin() / x.cos()));
        assert!(same(x.tanh(), x.sinh() / x.cosh()));
        assert!(same(y.abs(), -y));
        assert!(same(x.abs(), x));
        assert!(same(x.hypot(y), (x * x + y * y).sqrt()));
        assert!(same(y.atan2(x), (y / x).atan())); // x > 0
        assert!(same(x.asin().sin(), x));
        assert!(same(x.atan().tan(), x));
    }

    #[test]
    fn jet_comparisons_use_real_part() {
        let x = Jet::<1>::new(1.0, [5.0]);
        let y = Jet::<1>::new(2.0, [-5.0]);
        assert!(x < y);
        assert!(y > x);
        assert_eq!(x.partial_cmp(&Jet::new(1.0, [0.0])), Some(Ordering::Equal));
        assert_ne!(x, Jet::new(1.0, [0.0]));
    }

    #[test]
    fn jet_unary_derivatives_match_finite_differences() {
        let general = [-2.3, -0.4, 0.3, 1.7];
        let positive = [0.05, 0.6, 2.0, 9.0];
        let unit = [-0.9, -0.2, 0.35, 0.8];
        check_unary("sqrt", |j| j.sqrt(), f64::sqrt, &positive);
        check_unary("sin", |j| j.sin(), f64::sin, &general);
        check_unary("cos", |j| j.cos(), f64::cos, &general);
        check_unary("tan", |j| j.tan(), f64::tan, &[-1.2, -0.3, 0.5, 1.1]);
        check_unary("asin", |j| j.asin(), f64::asin, &unit);
        check_unary("acos", |j| j.acos(), f64::acos, &unit);
        check_unary("atan", |j| j.atan(), f64::atan, &general);
        check_unary("exp", |j| j.exp(), f64::exp, &general);
        check_unary("ln", |j| j.ln(), f64::ln, &positive);
        check_unary("abs", |j| j.abs(), f64::abs, &general);
        check_unary("powi3", |j| j.powi(3), |x| x.powi(3), &general);
        check_unary("powi-2", |j| j.powi(-2), |x| x.powi(-2), &general);
        check_unary("powi1", |j| j.powi(1), |x| x, &general);
        check_unary("powf", |j| j.powf(2.5), |x| x.powf(2.5), &positive);
        check_unary("powf-0.5", |j| j.powf(-0.5), |x| x.powf(-0.5), &positive);
        check_unary("sinh", |j| j.sinh(), f64::sinh, &general);
        check_unary("cosh", |j| j.cosh(), f64::cosh, &general);
        check_unary("tanh", |j| j.tanh(), f64::tanh, &general);
        check_unary(
            "composite",
            |j| (j.sin() * j.exp() + 3.0) / (j * j + 1.0),
            |x| (x.sin() * x.exp() + 3.0) / (x * x + 1.0),
            &general,
        );
    }

    #[test]
    fn jet_special_points() {
        let z = Jet::<1>::variable(0.0, 0);
        assert_eq!(z.abs().v, [0.0]);
        assert_eq!(z.powi(0), Jet::constant(1.0));
        assert_eq!(z.powf(0.0), Jet::constant(1.0));
        assert_eq!(z.powi(2).v, [0.0]);
        assert_eq!(z.hypot(z), Jet::constant(0.0));
        assert!(z.sqrt().v[0].is_infinite());
        assert!(!z.sqrt().is_finite());
        assert!(Jet::<1>::variable(1.0, 0).is_finite());
        assert!(!Jet::<1>::constant(f64::NAN).is_finite());
        assert!(!Jet::<1>::new(0.0, [f64::INFINITY]).is_finite());
    }

    #[test]
    fn jet_binary_derivatives_match_finite_differences() {
        let points = [
            (0.3, 1.2),
            (-0.7, 0.4),
            (1.5, -2.0),
            (-1.0, -0.25),
            (2.0, 0.0),
        ];
        for (yv, xv) in points {
            // atan2(y, x)
            let j = Jet::<2>::variable(yv, 0).atan2(Jet::variable(xv, 1));
            assert!(close(j.a, yv.atan2(xv), 1e-15));
            let dy = central(|t| t.atan2(xv), yv);
            let dx = central(|t| yv.atan2(t), xv);
            assert!(
                close(j.v[0], dy, 1e-7),
                "atan2 dy at ({yv},{xv}): {} vs {dy}",
                j.v[0]
            );
            assert!(
                close(j.v[1], dx, 1e-7),
                "atan2 dx at ({yv},{xv}): {} vs {dx}",
                j.v[1]
            );
            // explicit formula
            let r2 = xv * xv + yv * yv;
            assert!(close(j.v[0], xv / r2, 1e-15) && close(j.v[1], -yv / r2, 1e-15));

            // hypot(y, x)
            let h = Jet::<2>::variable(yv, 0).hypot(Jet::variable(xv, 1));
            assert!(close(h.a, yv.hypot(xv), 1e-15));
            let dy = central(|t| t.hypot(xv), yv);
            let dx = central(|t| yv.hypot(t), xv);
            assert!(close(h.v[0], dy, 1e-7) && close(h.v[1], dx, 1e-7));

            // product / quotient of two variables
            let q = Jet::<2>::variable(yv, 0) / (Jet::<2>::variable(xv, 1) + 3.0);
            let dy = central(|t| t / (xv + 3.0), yv);
            let dx = central(|t| yv / (t + 3.0), xv);
            assert!(close(q.v[0], dy, 1e-7) && close(q.v[1], dx, 1e-7));
        }
    }

    #[test]
    fn jet_generic_code_matches_f64() {
        fn f<T: Scalar>(x: T, y: T) -> T {
            (x * y + T::from_f64(2.0)).sqrt() * (x - y).cos() + x.atan2(y) - (x / y).abs()
        }
        let (x0, y0) = (0.8, 1.9);
        let j = f(Jet::<2>::variable(x0, 0), Jet::variable(y0, 1));
        assert!(close(j.a, f(x0, y0), 1e-15));
        assert!(close(j.v[0], central(|t| f(t, y0), x0), 1e-7));
        assert!(close(j.v[1], central(|t| f(x0, t), y0), 1e-7));
    }
}
