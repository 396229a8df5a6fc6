//! Forward-mode automatic differentiation of a [`CostFunctor`] with [`Jet`]s (Ceres'
//! `AutoDiffCostFunction`).

use super::{CostFunction, CostFunctor, Jacobians};
use crate::Jet;

/// Jets for all parameters live in a stack array `[Jet<N>; N]` up to this total parameter count
/// (`N ≤ 64` is at most 33 KiB of stack); larger jets go to the heap.
const MAX_STACK_PARAMETERS: usize = 64;
/// Residual jets live in a stack array of this length when `NUM_RESIDUALS` fits.
const MAX_STACK_RESIDUALS: usize = 32;
/// Per-block parameter slices live in a stack array of this length when the block count fits.
const MAX_STACK_BLOCKS: usize = 16;

/// The compile-time error text of a wrong jet size, built in a `const` context (formatting
/// macros are not available there).
struct JetSizeMessage {
    buffer: [u8; 160],
    len: usize,
}

impl JetSizeMessage {
    const fn new(n: usize, expected: usize) -> Self {
        let mut m = Self {
            buffer: [0; 160],
            len: 0,
        };
        m = m.push_str("AutoDiffCostFunction: the jet size N = ");
        m = m.push_number(n);
        m = m.push_str(" must equal the sum of the functor's PARAMETER_SIZES = ");
        m = m.push_number(expected);
        m.push_str(" (write N = F::NUM_PARAMETERS)")
    }

    const fn push_str(mut self, s: &str) -> Self {
        let bytes = s.as_bytes();
        let mut i = 0;
        while i < bytes.len() && self.len < self.buffer.len() {
            self.buffer[self.len] = bytes[i];
            self.len += 1;
            i += 1;
        }
        self
    }

    const fn push_number(mut self, mut n: usize) -> Self {
        let mut digits = [0u8; 20];
        let mut count = 0;
        loop {
            digits[count] = b'0' + (n % 10) as u8;
            count += 1;
            n /= 10;
            if n == 0 {
                break;
            }
        }
        while count > 0 && self.len < self.buffer.len() {
            count -= 1;
            self.buffer[self.len] = digits[count];
            self.len += 1;
        }
        self
    }

    const fn as_bytes(&self) -> &[u8] {
        self.buffer.split_at(self.len).0
    }
}

/// A [`CostFunction`] whose Jacobians are computed exactly (to rounding) by evaluating a
/// [`CostFunctor`] with dual numbers.
///
/// `N` is the jet size and must equal the total parameter count, the sum of
/// `F::PARAMETER_SIZES`, which the functor also provides as
/// [`CostFunctor::NUM_PARAMETERS`]: write `AutoDiffCostFunction::<F, { F::NUM_PARAMETERS }>`
/// for a concrete functor type `F` (stable Rust cannot infer `N` from `F` in generic code). A
/// wrong `N` is a compile error from [`AutoDiffCostFunction::new`] that states both numbers,
/// e.g. `AutoDiffCostFunction<ExpResidual, 3>: the jet size N = 3 must equal the sum of
/// PARAMETER_SIZES = 2`, followed by the line of the call.
/// Jacobians are with respect to the ambient coordinates ([`CostFunction::tangent_sizes`] is
/// `None`). When no Jacobian is requested the functor is evaluated with `f64` only.
///
/// Parameter block `k`, coordinate `j` becomes the jet variable `offset_k + j`, where `offset_k`
/// is the sum of the sizes of the blocks before `k`; the Jacobian of block `k` is read from the
/// residual jets' `v[offset_k .. offset_k + size_k]`.
///
/// ```
/// use factorgraph::{AutoDiffCostFunction, CostFunction, CostFunctor, Scalar};
///
/// /// r = y − exp(m·x + c) for one observation (x, y); blocks: m (1), c (1).
/// struct ExpResidual { x: f64, y: f64 }
/// impl CostFunctor for ExpResidual {
///     const NUM_RESIDUALS: usize = 1;
///     const PARAMETER_SIZES: &'static [usize] = &[1, 1];
///     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
///         r[0] = -(p[0][0] * self.x + p[1][0]).exp() + self.y;
///         true
///     }
/// }
///
/// let cost = AutoDiffCostFunction::<_, 2>::new(ExpResidual { x: 2.0, y: 3.0 });
/// // The same without summing the sizes by hand:
/// let same = AutoDiffCostFunction::<ExpResidual, { ExpResidual::NUM_PARAMETERS }>::new(
///     ExpResidual { x: 2.0, y: 3.0 },
/// );
/// assert_eq!(same.parameter_block_sizes(), &[1, 1]);
/// let (m, c) = (0.3, 0.1);
/// let mut r = [0.0];
/// let mut dm = [0.0];
/// let mut dc = [0.0];
/// let mut jacobians = [Some(&mut dm[..]), Some(&mut dc[..])];
/// assert!(cost.evaluate(&[&[m], &[c]], &mut r, Some(&mut jacobians)));
/// let e = (m * 2.0 + c).exp();
/// assert!((r[0] - (3.0 - e)).abs() < 1e-15);
/// assert!((dm[0] + 2.0 * e).abs() < 1e-14); // ∂r/∂m = −x·e
/// assert!((dc[0] + e).abs() < 1e-14); // ∂r/∂c = −e
/// ```
///
/// A jet size that does not match the parameter sizes does not compile:
///
/// ```compile_fail,E0080
/// # use factorgraph::{AutoDiffCostFunction, CostFunctor, Scalar};
/// # struct ExpResidual { x: f64, y: f64 }
/// # impl CostFunctor for ExpResidual {
/// #     const NUM_RESIDUALS: usize = 1;
/// #     const PARAMETER_SIZES: &'static [usize] = &[1, 1];
/// #     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
/// #         r[0] = -(p[0][0] * self.x + p[1][0]).exp() + self.y;
/// #         true
/// #     }
/// # }
/// let cost = AutoDiffCostFunction::<_, 3>::new(ExpResidual { x: 2.0, y: 3.0 });
/// ```
#[derive(Clone, Debug)]
pub struct AutoDiffCostFunction<F: CostFunctor, const N: usize> {
    functor: F,
}

impl<F: CostFunctor, const N: usize> AutoDiffCostFunction<F, N> {
    /// Checked when [`new`](Self::new) is instantiated: the jet size equals the parameter
    /// count, or compilation stops with a message that states both.
    const JET_SIZE_CHECK: () = {
        let expected = super::const_sum(F::PARAMETER_SIZES);
        if expected != N {
            let message = JetSizeMessage::new(N, expected);
            match core::str::from_utf8(message.as_bytes()) {
                Ok(text) => panic!("{}", text),
                Err(_) => panic!(
                    "AutoDiffCostFunction: the jet size N must equal the sum of F::PARAMETER_SIZES"
                ),
            }
        }
    };

    /// Wraps `functor`; fails to compile unless `N` is the sum of `F::PARAMETER_SIZES`
    /// ([`CostFunctor::NUM_PARAMETERS`]), with an error that names both numbers.
    pub fn new(functor: F) -> Self {
        #[allow(clippy::let_unit_value)]
        let () = Self::JET_SIZE_CHECK;
        Self { functor }
    }

    /// The wrapped functor.
    pub fn functor(&self) -> &F {
        &self.functor
    }

    /// Unwraps the functor.
    pub fn into_functor(self) -> F {
        self.functor
    }

    /// Seeds `x` with the parameter jets, splits it into per-block slices and evaluates the
    /// functor into `r`; then copies values and requested Jacobian blocks out.
    #[inline]
    fn evaluate_jets(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Jacobians<'_, '_>,
        x: &mut [Jet<N>],
        r: &mut [Jet<N>],
    ) -> bool {
        let sizes = F::PARAMETER_SIZES;
        let m = F::NUM_RESIDUALS;
        if parameters.len() < sizes.len() || residuals.len() < m {
            return false;
        }

        // Seed: block k, coordinate j → variable offset_k + j.
        let mut offset = 0;
        for (block, &size) in parameters.iter().zip(sizes) {
            for (j, &value) in block[..size].iter().enumerate() {
                x[offset + j] = Jet::variable(value, offset + j);
            }
            offset += size;
        }

        let ok = if sizes.len() <= MAX_STACK_BLOCKS {
            let mut blocks: [&[Jet<N>]; MAX_STACK_BLOCKS] = [&[]; MAX_STACK_BLOCKS];
            let mut rest: &[Jet<N>] = x;
            for (slot, &size) in blocks.iter_mut().zip(sizes) {
                let (head, tail) = rest.split_at(size);
                *slot = head;
                rest = tail;
            }
            self.functor.evaluate(&blocks[..sizes.len()], r)
        } else {
            let mut blocks: Vec<&[Jet<N>]> = Vec::with_capacity(sizes.len());
            let mut rest: &[Jet<N>] = x;
            for &size in sizes {
                let (head, tail) = rest.split_at(size);
                blocks.push(head);
                rest = tail;
            }
            self.functor.evaluate(&blocks, r)
        };
        if !ok {
            return false;
        }

        for (out, jet) in residuals[..m].iter_mut().zip(r.iter()) {
            *out = jet.a;
        }
        let mut offset = 0;
        for (jacobian, &size) in jacobians.iter_mut().zip(sizes) {
            if let Some(jacobian) = jacobian.as_deref_mut().filter(|_| size > 0) {
                for (row, jet) in jacobian.chunks_exact_mut(size).zip(r.iter()) {
                    row.copy_from_slice(&jet.v[offset..offset + size]);
                }
            }
            offset += size;
        }
        true
    }

    /// Residual jets on the stack (`NUM_RESIDUALS ≤ 32`) or the heap.
    ///
    /// The stack buffer is the smallest of 2, 4, 8, 16 or 32 jets that holds the residuals:
    /// zero-initialising 32 jets of `N + 1` doubles for a 2-residual factor was 4 KB of
    /// `memset` per evaluation (a third of a calibration's autodiff time).
    #[inline]
    fn evaluate_with_parameter_jets(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Jacobians<'_, '_>,
        x: &mut [Jet<N>],
    ) -> bool {
        let m = F::NUM_RESIDUALS;
        macro_rules! on_stack {
            ($len:expr) => {{
                let mut r = [Jet::<N>::constant(0.0); $len];
                self.evaluate_jets(parameters, residuals, jacobians, x, &mut r[..m])
            }};
        }
        if m <= 2 {
            on_stack!(2)
        } else if m <= 4 {
            on_stack!(4)
        } else if m <= 8 {
            on_stack!(8)
        } else if m <= 16 {
            on_stack!(16)
        } else if m <= MAX_STACK_RESIDUALS {
            on_stack!(MAX_STACK_RESIDUALS)
        } else {
            let mut r = vec![Jet::<N>::constant(0.0); m];
            self.evaluate_jets(parameters, residuals, jacobians, x, &mut r)
        }
    }

    /// Parameter jets in a stack array `[Jet<N>; N]`. Kept out of line so that the large frame
    /// exists only when this path is taken.
    #[inline(never)]
    fn evaluate_stack(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Jacobians<'_, '_>,
    ) -> bool {
        let mut x = [Jet::<N>::constant(0.0); N];
        self.evaluate_with_parameter_jets(parameters, residuals, jacobians, &mut x)
    }

    /// Parameter jets on the heap, for large `N`.
    #[inline(never)]
    fn evaluate_heap(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Jacobians<'_, '_>,
    ) -> bool {
        let mut x = vec![Jet::<N>::constant(0.0); N];
        self.evaluate_with_parameter_jets(parameters, residuals, jacobians, &mut x)
    }
}

impl<F: CostFunctor, const N: usize> CostFunction for AutoDiffCostFunction<F, N> {
    fn num_residuals(&self) -> usize {
        F::NUM_RESIDUALS
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        F::PARAMETER_SIZES
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        match jacobians {
            Some(jacobians) if jacobians.iter().any(Option::is_some) => {
                if N <= MAX_STACK_PARAMETERS {
                    self.evaluate_stack(parameters, residuals, jacobians)
                } else {
                    self.evaluate_heap(parameters, residuals, jacobians)
                }
            }
            _ => match residuals.get_mut(..F::NUM_RESIDUALS) {
                Some(residuals) => self.functor.evaluate::<f64>(parameters, residuals),
                None => false,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn autodiff_jet_size_message_states_both_numbers() {
        let m = JetSizeMessage::new(3, 12);
        assert_eq!(
            core::str::from_utf8(m.as_bytes()).unwrap(),
            "AutoDiffCostFunction: the jet size N = 3 must equal the sum of the functor's \
             PARAMETER_SIZES = 12 (write N = F::NUM_PARAMETERS)"
        );
    }
    use crate::Scalar;

    fn assert_close(a: &[f64], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= tol * x.abs().max(y.abs()).max(1.0),
                "entry {i}: {x} vs {y}"
            );
        }
    }

    /// Powell's function, four scalar blocks x1..x4.
    struct Powell;
    impl CostFunctor for Powell {
        const NUM_RESIDUALS: usize = 4;
        const PARAMETER_SIZES: &'static [usize] = &[1, 1, 1, 1];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            let (x1, x2, x3, x4) = (p[0][0], p[1][0], p[2][0], p[3][0]);
            r[0] = x1 + x2 * 10.0;
            r[1] = (x3 - x4) * 5f64.sqrt();
            r[2] = (x2 - x3 * 2.0).powi(2);
            r[3] = (x1 - x4).powi(2) * 10f64.sqrt();
            true
        }
    }

    fn powell_analytic(x: [f64; 4]) -> [[f64; 4]; 4] {
        let [x1, x2, x3, x4] = x;
        let s5 = 5f64.sqrt();
        let s10 = 10f64.sqrt();
        // jac[block][row]
        [
            [1.0, 0.0, 0.0, 2.0 * s10 * (x1 - x4)],
            [10.0, 0.0, 2.0 * (x2 - 2.0 * x3), 0.0],
            [0.0, s5, -4.0 * (x2 - 2.0 * x3), 0.0],
            [0.0, -s5, 0.0, -2.0 * s10 * (x1 - x4)],
        ]
    }

    #[test]
    fn autodiff_powell_matches_analytic() {
        let cost = AutoDiffCostFunction::<_, 4>::new(Powell);
        assert_eq!(cost.num_residuals(), 4);
        assert_eq!(cost.parameter_block_sizes(), &[1, 1, 1, 1]);
        assert!(cost.tangent_sizes().is_none());
        for x in [[3.0, -1.0, 0.0, 1.0], [0.5, 2.0, -1.5, 0.25]] {
            let mut r = [0.0; 4];
            let mut j = [[0.0; 4]; 4];
            {
                let [j0, j1, j2, j3] = &mut j;
                let mut jac = [
                    Some(&mut j0[..]),
                    Some(&mut j1[..]),
                    Some(&mut j2[..]),
                    Some(&mut j3[..]),
                ];
                assert!(cost.evaluate(
                    &[&[x[0]], &[x[1]], &[x[2]], &[x[3]]],
                    &mut r,
                    Some(&mut jac)
                ));
            }
            let mut r_plain = [0.0; 4];
            assert!(Powell.evaluate::<f64>(&[&[x[0]], &[x[1]], &[x[2]], &[x[3]]], &mut r_plain));
            assert_close(&r, &r_plain, 0.0);
            let expected = powell_analytic(x);
            for k in 0..4 {
                assert_close(&j[k], &expected[k], 1e-15);
            }
        }
    }

    /// r = y − exp(m·x + c), one 2-vector block (m, c) for a multi-column Jacobian.
    struct ExpCurve {
        x: f64,
        y: f64,
    }
    impl CostFunctor for ExpCurve {
        const NUM_RESIDUALS: usize = 1;
        const PARAMETER_SIZES: &'static [usize] = &[2];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            r[0] = -(p[0][0] * self.x + p[0][1]).exp() + self.y;
            true
        }
    }

    #[test]
    fn autodiff_exp_curve_matches_analytic() {
        let cost = AutoDiffCostFunction::<_, 2>::new(ExpCurve { x: 1.5, y: 2.0 });
        assert_eq!(cost.functor().x, 1.5);
        for mc in [[0.3, 0.1], [-0.2, 0.7]] {
            let mut r = [0.0];
            let mut jm = [0.0; 2];
            let mut jac = [Some(&mut jm[..])];
            assert!(cost.evaluate(&[&mc], &mut r, Some(&mut jac)));
            let e = (mc[0] * 1.5 + mc[1]).exp();
            assert_close(&r, &[2.0 - e], 1e-15);
            assert_close(&jm, &[-1.5 * e, -e], 1e-15);
        }
    }

    /// Rotates a point (block 1, size 3) by an angle-axis vector (block 0, size 3); residual is
    /// the rotated point. Ceres' `AngleAxisRotatePoint`.
    struct RotatePoint;
    fn angle_axis_rotate<T: Scalar>(w: &[T], p: &[T], out: &mut [T]) {
        let theta2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
        let cross = [
            w[1] * p[2] - w[2] * p[1],
            w[2] * p[0] - w[0] * p[2],
            w[0] * p[1] - w[1] * p[0],
        ];
        if theta2.value() > f64::EPSILON {
            let theta = theta2.sqrt();
            let (c, s) = (theta.cos(), theta.sin());
            let k = [w[0] / theta, w[1] / theta, w[2] / theta];
            let kxp = [cross[0] / theta, cross[1] / theta, cross[2] / theta];
            let kdotp = k[0] * p[0] + k[1] * p[1] + k[2] * p[2];
            for i in 0..3 {
                out[i] = p[i] * c + kxp[i] * s + k[i] * kdotp * (T::one() - c);
            }
        } else {
            // First order: R ≈ I + [w]×, exact in value and derivative at w = 0.
            for i in 0..3 {
                out[i] = p[i] + cross[i];
            }
        }
    }
    impl CostFunctor for RotatePoint {
        const NUM_RESIDUALS: usize = 3;
        const PARAMETER_SIZES: &'static [usize] = &[3, 3];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            angle_axis_rotate(p[0], p[1], r);
            true
        }
    }

    fn rotation_matrix(w: [f64; 3]) -> [[f64; 3]; 3] {
        let mut m = [[0.0; 3]; 3];
        for c in 0..3 {
            let mut e = [0.0; 3];
            e[c] = 1.0;
            let mut col = [0.0; 3];
            angle_axis_rotate(&w, &e, &mut col);
            for r in 0..3 {
                m[r][c] = col[r];
            }
        }
        m
    }

    #[test]
    fn autodiff_rotation_matches_analytic() {
        let cost = AutoDiffCostFunction::<_, 6>::new(RotatePoint);
        let p = [1.0, -2.0, 0.5];

        // At w = 0: ∂(Rp)/∂w = −[p]×, ∂(Rp)/∂p = I.
        let mut r = [0.0; 3];
        let mut jw = [0.0; 9];
        let mut jp = [0.0; 9];
        {
            let mut jac = [Some(&mut jw[..]), Some(&mut jp[..])];
            assert!(cost.evaluate(&[&[0.0; 3], &p], &mut r, Some(&mut jac)));
        }
        assert_close(&r, &p, 0.0);
        let minus_px = [0.0, p[2], -p[1], -p[2], 0.0, p[0], p[1], -p[0], 0.0];
        assert_close(&jw, &minus_px, 1e-15);
        assert_close(&jp, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], 1e-15);

        // General w: ∂(Rp)/∂p = R; ∂(Rp)/∂w against central differences.
        let w = [0.3, -0.4, 1.1];
        {
            let mut jac = [Some(&mut jw[..]), Some(&mut jp[..])];
            assert!(cost.evaluate(&[&w, &p], &mut r, Some(&mut jac)));
        }
        let rot = rotation_matrix(w);
        let rot_flat: Vec<f64> = rot.iter().flatten().copied().collect();
        assert_close(&jp, &rot_flat, 1e-14);
        let rp: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| rot[i][j] * p[j]).sum())
            .collect();
        assert_close(&r, &rp, 1e-14);
        let h = 1e-6;
        for c in 0..3 {
            let (mut wp, mut wm) = (w, w);
            wp[c] += h;
            wm[c] -= h;
            let (mut rp, mut rm) = ([0.0; 3], [0.0; 3]);
            angle_axis_rotate(&wp, &p, &mut rp);
            angle_axis_rotate(&wm, &p, &mut rm);
            for row in 0..3 {
                let fd = (rp[row] - rm[row]) / (2.0 * h);
                assert!(
                    (jw[row * 3 + c] - fd).abs() < 1e-8,
                    "({row},{c}): {} vs {fd}",
                    jw[row * 3 + c]
                );
            }
        }
    }

    #[test]
    fn autodiff_partial_jacobian_requests() {
        let cost = AutoDiffCostFunction::<_, 6>::new(RotatePoint);
        let w = [0.3, -0.4, 1.1];
        let p = [1.0, -2.0, 0.5];
        let mut r_full = [0.0; 3];
        let mut jw_full = [0.0; 9];
        let mut jp_full = [0.0; 9];
        {
            let mut jac = [Some(&mut jw_full[..]), Some(&mut jp_full[..])];
            assert!(cost.evaluate(&[&w, &p], &mut r_full, Some(&mut jac)));
        }

        // Only the point block.
        let mut r = [0.0; 3];
        let mut jp = [7.0; 9];
        {
            let mut jac = [None, Some(&mut jp[..])];
            assert!(cost.evaluate(&[&w, &p], &mut r, Some(&mut jac)));
        }
        assert_close(&r, &r_full, 0.0);
        assert_close(&jp, &jp_full, 0.0);

        // Only the rotation block.
        let mut jw = [7.0; 9];
        {
            let mut jac = [Some(&mut jw[..]), None];
            assert!(cost.evaluate(&[&w, &p], &mut r, Some(&mut jac)));
        }
        assert_close(&jw, &jw_full, 0.0);

        // No Jacobians at all (fast path), both spellings.
        let mut r2 = [0.0; 3];
        assert!(cost.evaluate(&[&w, &p], &mut r2, None));
        assert_close(&r2, &r_full, 1e-15);
        let mut r3 = [0.0; 3];
        let mut none: [Option<&mut [f64]>; 2] = [None, None];
        assert!(cost.evaluate(&[&w, &p], &mut r3, Some(&mut none)));
        assert_close(&r3, &r_full, 1e-15);
    }

    struct Failing;
    impl CostFunctor for Failing {
        const NUM_RESIDUALS: usize = 1;
        const PARAMETER_SIZES: &'static [usize] = &[1];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            r[0] = p[0][0];
            p[0][0].value() >= 0.0
        }
    }

    #[test]
    fn autodiff_propagates_failure() {
        let cost = AutoDiffCostFunction::<_, 1>::new(Failing);
        let mut r = [0.0];
        let mut j = [0.0];
        let mut jac = [Some(&mut j[..])];
        assert!(!cost.evaluate(&[&[-1.0]], &mut r, Some(&mut jac)));
        assert!(!cost.evaluate(&[&[-1.0]], &mut r, None));
        assert!(cost.evaluate(&[&[2.0]], &mut r, None));
        assert_eq!(r[0], 2.0);
    }

    /// 40 residuals (heap residual path) over one 70-vector (heap parameter path) and one
    /// scalar: r_i = s·x_i² + x_{i+30}.
    struct Big;
    impl CostFunctor for Big {
        const NUM_RESIDUALS: usize = 40;
        const PARAMETER_SIZES: &'static [usize] = &[70, 1];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            for i in 0..40 {
                r[i] = p[1][0] * p[0][i] * p[0][i] + p[0][i + 30];
            }
            true
        }
    }

    #[test]
    fn autodiff_large_sizes_use_heap_paths() {
        let cost = AutoDiffCostFunction::<_, 71>::new(Big);
        let x: Vec<f64> = (0..70).map(|i| 0.1 * i as f64 - 2.0).collect();
        let s = 1.5;
        let mut r = vec![0.0; 40];
        let mut jx = vec![0.0; 40 * 70];
        let mut js = vec![0.0; 40];
        {
            let mut jac = [Some(&mut jx[..]), Some(&mut js[..])];
            assert!(cost.evaluate(&[&x, &[s]], &mut r, Some(&mut jac)));
        }
        for i in 0..40 {
            assert_close(&[r[i]], &[s * x[i] * x[i] + x[i + 30]], 1e-15);
            assert_close(&[js[i]], &[x[i] * x[i]], 1e-15);
            for j in 0..70 {
                let mut expected = 0.0;
                if j == i {
                    expected += 2.0 * s * x[i];
                }
                if j == i + 30 {
                    expected += 1.0;
                }
                assert_eq!(jx[i * 70 + j], expected, "({i},{j})");
            }
        }
    }

    /// Many blocks (heap block-slice path): 20 scalar blocks, r = Σ k·x_k².
    struct ManyBlocks;
    impl CostFunctor for ManyBlocks {
        const NUM_RESIDUALS: usize = 1;
        const PARAMETER_SIZES: &'static [usize] = &[1; 20];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            let mut sum = T::zero();
            for (k, b) in p.iter().enumerate() {
                sum += b[0] * b[0] * k as f64;
            }
            r[0] = sum;
            true
        }
    }

    #[test]
    fn autodiff_many_blocks() {
        let cost = AutoDiffCostFunction::<_, 20>::new(ManyBlocks);
        let values: Vec<[f64; 1]> = (0..20).map(|k| [0.5 + k as f64]).collect();
        let params: Vec<&[f64]> = values.iter().map(|v| &v[..]).collect();
        let mut jbuf = [[0.0; 1]; 20];
        let mut r = [0.0];
        {
            let mut jac: Vec<Option<&mut [f64]>> =
                jbuf.iter_mut().map(|b| Some(&mut b[..])).collect();
            assert!(cost.evaluate(&params, &mut r, Some(&mut jac)));
        }
        let expected: f64 = (0..20)
            .map(|k| k as f64 * values[k][0] * values[k][0])
            .sum();
        assert_close(&r, &[expected], 1e-15);
        for k in 0..20 {
            assert_close(&jbuf[k], &[2.0 * k as f64 * values[k][0]], 1e-15);
        }
    }
}
