//! The one numeric bound a residual is written against.
//!
//! A [`CostFunctor`](crate::CostFunctor) writes its residual once, generically over `T: Scalar`;
//! it is then evaluated with `f64` (values only, or numeric differentiation) and with
//! [`Jet`](crate::Jet) (automatic differentiation).

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// A real number type usable in residuals: `f64` or a dual number [`Jet`](crate::Jet).
///
/// Arithmetic with `f64` on the right (`x * 2.0`) is part of the bound so that constants can be
/// mixed in without conversions. Comparisons (`<`, `>`) go through [`Scalar::value`].
///
/// **`f64` on the left** (`2.0 * x`): both `f64` and every `Jet<N>` implement it, but Rust
/// cannot make a trait bound on `T` imply a bound on `f64` (a `where f64: Mul<Self>` clause on
/// this trait would not be assumed at use sites), so a generic function states it with one
/// clause, `where f64: F64Ops<T>` — [`CostFunctor::evaluate`](crate::CostFunctor::evaluate)
/// declares it, so an implementation may repeat it:
///
/// ```
/// use factorgraph::{CostFunctor, F64Ops, Scalar};
/// struct Spring { rest: f64 }
/// impl CostFunctor for Spring {
///     const NUM_RESIDUALS: usize = 1;
///     const PARAMETER_SIZES: &'static [usize] = &[1];
///     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool
///     where
///         f64: F64Ops<T>,
///     {
///         r[0] = 2.0 * p[0][0] - self.rest / (1.0 + p[0][0] * p[0][0]);
///         true
///     }
/// }
/// ```
///
/// Without the clause, write `x * 2.0` or `T::from_f64(2.0) * x`.
pub trait Scalar:
    Copy
    + Clone
    + Debug
    + Send
    + Sync
    + PartialEq
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + 'static
{
    /// A constant (its derivative is zero).
    fn from_f64(value: f64) -> Self;
    /// The real part (the value without derivatives).
    fn value(&self) -> f64;
    /// Zero.
    fn zero() -> Self {
        Self::from_f64(0.0)
    }
    /// One.
    fn one() -> Self {
        Self::from_f64(1.0)
    }
    /// Square root; the derivative at 0 is infinite.
    fn sqrt(self) -> Self;
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
    /// Tangent.
    fn tan(self) -> Self;
    /// Arc sine.
    fn asin(self) -> Self;
    /// Arc cosine.
    fn acos(self) -> Self;
    /// Arc tangent.
    fn atan(self) -> Self;
    /// Four-quadrant arc tangent of `self / x` (`self` is y).
    fn atan2(self, x: Self) -> Self;
    /// Exponential.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Absolute value (derivative sign(x), 0 at 0).
    fn abs(self) -> Self;
    /// Integer power.
    fn powi(self, n: i32) -> Self;
    /// Real power `self^p` for a constant exponent.
    fn powf(self, p: f64) -> Self;
    /// Hyperbolic sine.
    fn sinh(self) -> Self;
    /// Hyperbolic cosine.
    fn cosh(self) -> Self;
    /// Hyperbolic tangent.
    fn tanh(self) -> Self;
    /// `sqrt(self² + other²)` without overflow.
    fn hypot(self, other: Self) -> Self {
        (self * self + other * other).sqrt()
    }
    /// Whether the value and all derivative parts are finite.
    fn is_finite(&self) -> bool;
}

/// Arithmetic with `f64` on the left and `T` on the right (`2.0 * x`, `1.0 - x`, `1.0 / x`),
/// implemented for every [`Scalar`]: state `where f64: F64Ops<T>` in a generic function to use
/// it (see [`Scalar`]).
pub trait F64Ops<T>:
    Add<T, Output = T> + Sub<T, Output = T> + Mul<T, Output = T> + Div<T, Output = T>
{
}

impl<T, L> F64Ops<T> for L where
    L: Add<T, Output = T> + Sub<T, Output = T> + Mul<T, Output = T> + Div<T, Output = T>
{
}

impl Scalar for f64 {
    #[inline(always)]
    fn from_f64(value: f64) -> Self {
        value
    }
    #[inline(always)]
    fn value(&self) -> f64 {
        *self
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline(always)]
    fn tan(self) -> Self {
        f64::tan(self)
    }
    #[inline(always)]
    fn asin(self) -> Self {
        f64::asin(self)
    }
    #[inline(always)]
    fn acos(self) -> Self {
        f64::acos(self)
    }
    #[inline(always)]
    fn atan(self) -> Self {
        f64::atan(self)
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        f64::atan2(self, x)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn powi(self, n: i32) -> Self {
        f64::powi(self, n)
    }
    #[inline(always)]
    fn powf(self, p: f64) -> Self {
        f64::powf(self, p)
    }
    #[inline(always)]
    fn sinh(self) -> Self {
        f64::sinh(self)
    }
    #[inline(always)]
    fn cosh(self) -> Self {
        f64::cosh(self)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    #[inline(always)]
    fn hypot(self, other: Self) -> Self {
        f64::hypot(self, other)
    }
    #[inline(always)]
    fn is_finite(&self) -> bool {
        f64::is_finite(*self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Jet;

    fn affine<T: Scalar>(x: T) -> T
    where
        f64: F64Ops<T>,
    {
        2.0 * x + 1.0 - (3.0 / x) * (1.0 - x)
    }

    #[test]
    fn scalar_f64_on_the_left() {
        let f = affine(2.0);
        assert!((f - 6.5).abs() < 1e-15);
        let j = affine(Jet::<1>::variable(2.0, 0));
        assert!((j.a - f).abs() < 1e-15);
        // d/dx [2x + 1 − 3/x + 3] = 2 + 3/x².
        assert!((j.v[0] - (2.0 + 3.0 / 4.0)).abs() < 1e-15);
    }
}
