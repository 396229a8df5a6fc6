//! Invariant checks for [`Manifold`] implementations (the counterpart of Ceres'
//! `manifold_test_utils.h` matchers).

use crate::Manifold;

/// Settings of [`check_manifold_invariants`] / [`assert_manifold_invariants`].
#[derive(Clone, Debug)]
pub struct ManifoldCheckOptions {
    /// Allowed error, relative to `max(1, |expected|)` of the compared quantity.
    pub tolerance: f64,
    /// Random steps have components uniform in `[−delta_scale, delta_scale]`.
    pub delta_scale: f64,
    /// How many random steps to try for the round-trip checks.
    pub num_random_deltas: usize,
    /// Seed of the (deterministic, built-in xorshift) generator of random steps.
    pub seed: u64,
}

impl Default for ManifoldCheckOptions {
    /// `tolerance = 1e-8`, `delta_scale = 0.1`, `num_random_deltas = 10`, `seed = 5489`.
    fn default() -> Self {
        Self {
            tolerance: 1e-8,
            delta_scale: 0.1,
            num_random_deltas: 10,
            seed: 5489,
        }
    }
}

/// Step of the central differences (Richardson-extrapolated from `h` and `h/2`, error `O(h⁴)`).
const NUMERIC_STEP: f64 = 1e-3;

/// xorshift64* — enough randomness for test steps, no dependency.
struct XorShift(u64);

impl XorShift {
    fn new(seed: u64) -> Self {
        // Avoid the all-zero state; mix the seed a little.
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `[−1, 1)`.
    fn symmetric(&mut self) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        2.0 * unit - 1.0
    }
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, c| m.max(c.abs()))
}

/// Compares `actual` with `expected` entrywise, relative to `max(1, |expected|∞)`.
fn compare(what: &str, actual: &[f64], expected: &[f64], tolerance: f64) -> Result<(), String> {
    if actual.len() != expected.len() {
        return Err(format!(
            "{what}: length {} instead of {}",
            actual.len(),
            expected.len()
        ));
    }
    let scale = max_abs(expected).max(1.0);
    for (i, (a, e)) in actual.iter().zip(expected).enumerate() {
        if !a.is_finite() || (a - e).abs() > tolerance * scale {
            return Err(format!(
                "{what}: entry {i} is {a:e}, expected {e:e} (error {:e}, tolerance {:e})\n  \
                 actual   {actual:?}\n  expected {expected:?}",
                (a - e).abs(),
                tolerance * scale
            ));
        }
    }
    Ok(())
}

fn identity(m: usize) -> Vec<f64> {
    let mut out = vec![0.0; m * m];
    for i in 0..m {
        out[i * m + i] = 1.0;
    }
    out
}

/// Row-major `(r × k) · (k × c)`.
fn matmul(a: &[f64], b: &[f64], r: usize, k: usize, c: usize) -> Vec<f64> {
    let mut out = vec![0.0; r * c];
    for i in 0..r {
        for j in 0..c {
            out[i * c + j] = (0..k).map(|l| a[i * k + l] * b[l * c + j]).sum();
        }
    }
    out
}

/// Numeric Jacobian (rows × m, row-major) of `f: ℝᵐ → ℝ^rows` at 0, by Richardson-extrapolated
/// central differences.
fn numeric_jacobian(
    m: usize,
    rows: usize,
    mut f: impl FnMut(&[f64], &mut [f64]) -> Result<(), String>,
) -> Result<Vec<f64>, String> {
    let mut jac = vec![0.0; rows * m];
    let mut delta = vec![0.0; m];
    let mut plus = vec![0.0; rows];
    let mut minus = vec![0.0; rows];
    let mut central = |j: usize, h: f64, out: &mut [f64]| -> Result<(), String> {
        delta.fill(0.0);
        delta[j] = h;
        f(&delta, &mut plus)?;
        delta[j] = -h;
        f(&delta, &mut minus)?;
        for r in 0..rows {
            out[r] = (plus[r] - minus[r]) / (2.0 * h);
        }
        Ok(())
    };
    let mut d1 = vec![0.0; rows];
    let mut d2 = vec![0.0; rows];
    for j in 0..m {
        central(j, NUMERIC_STEP, &mut d1)?;
        central(j, 0.5 * NUMERIC_STEP, &mut d2)?;
        for r in 0..rows {
            jac[r * m + j] = (4.0 * d2[r] - d1[r]) / 3.0;
        }
    }
    Ok(jac)
}

/// Checks the invariants every [`Manifold`] must satisfy at the point `x`; returns the first
/// violation as a message.
///
/// 1. `x.len() == ambient_size ≥ tangent_size`;
/// 2. `plus(x, 0) = x` and `minus(x, x) = 0`;
/// 3. `minus_jacobian · plus_jacobian = I`;
/// 4. `plus_jacobian = ∂ plus(x, δ)/∂δ` at `δ = 0` (central differences);
/// 5. `∂ minus(plus(x, δ), x)/∂δ = I` at `δ = 0` (central differences) — together with 3 this
///    checks `minus_jacobian` along the manifold without leaving it;
/// 6. `minus_jacobian = ∂ minus(y, x)/∂y` at `y = x`, by central differences in the ambient
///    space (Ceres' `HasCorrectMinusJacobianAt`): also the directions that leave the manifold
///    (e.g. a quaternion's norm), where 3 and 5 say nothing;
/// 7. for `num_random_deltas` random small `δ`: `minus(plus(x, δ), x) = δ`,
///    `plus(x, minus(y, x)) = y` for `y = plus(x, δ)`, 3 at `y`, and 6 at `y`.
///
/// Every method must return `true` and finite values. `x` must be a canonical point (e.g. a
/// unit quaternion, an angle in the manifold's range), since 2 compares raw ambient values.
pub fn check_manifold_invariants(
    manifold: &dyn Manifold,
    x: &[f64],
    options: &ManifoldCheckOptions,
) -> Result<(), String> {
    let n = manifold.ambient_size();
    let m = manifold.tangent_size();
    let tol = options.tolerance;
    if x.len() != n {
        return Err(format!(
            "x has length {} but the ambient size is {n}",
            x.len()
        ));
    }
    if m > n {
        return Err(format!("tangent size {m} exceeds ambient size {n}"));
    }
    if !x.iter().all(|c| c.is_finite()) {
        return Err(format!("x is not finite: {x:?}"));
    }

    let plus = |x: &[f64], delta: &[f64], out: &mut [f64]| -> Result<(), String> {
        if !manifold.plus(x, delta, out) {
            return Err(format!("plus(x = {x:?}, δ = {delta:?}) returned false"));
        }
        if !out.iter().all(|c| c.is_finite()) {
            return Err(format!(
                "plus(x = {x:?}, δ = {delta:?}) = {out:?} is not finite"
            ));
        }
        Ok(())
    };
    let minus = |y: &[f64], x: &[f64], out: &mut [f64]| -> Result<(), String> {
        if !manifold.minus(y, x, out) {
            return Err(format!("minus(y = {y:?}, x = {x:?}) returned false"));
        }
        if !out.iter().all(|c| c.is_finite()) {
            return Err(format!(
                "minus(y = {y:?}, x = {x:?}) = {out:?} is not finite"
            ));
        }
        Ok(())
    };
    let jacobians = |x: &[f64]| -> Result<(Vec<f64>, Vec<f64>), String> {
        let mut jp = vec![0.0; n * m];
        let mut jm = vec![0.0; m * n];
        if !manifold.plus_jacobian(x, &mut jp) {
            return Err(format!("plus_jacobian(x = {x:?}) returned false"));
        }
        if !manifold.minus_jacobian(x, &mut jm) {
            return Err(format!("minus_jacobian(x = {x:?}) returned false"));
        }
        if !jp.iter().chain(&jm).all(|c| c.is_finite()) {
            return Err(format!("Jacobians at x = {x:?} are not finite"));
        }
        let product = matmul(&jm, &jp, m, n, m);
        compare(
            &format!("minus_jacobian · plus_jacobian at x = {x:?} (expected I)"),
            &product,
            &identity(m),
            tol,
        )?;
        Ok((jp, jm))
    };

    // 2. plus(x, 0) = x, minus(x, x) = 0.
    let zero = vec![0.0; m];
    let mut y = vec![0.0; n];
    plus(x, &zero, &mut y)?;
    compare("plus(x, 0) (expected x)", &y, x, tol)?;
    let mut d = vec![0.0; m];
    minus(x, x, &mut d)?;
    compare("minus(x, x) (expected 0)", &d, &zero, tol)?;

    // 3. minus_jacobian · plus_jacobian = I.
    let (jp, jm) = jacobians(x)?;

    // 4. plus_jacobian against numeric differentiation.
    let numeric = numeric_jacobian(m, n, |delta, out| plus(x, delta, out))?;
    compare(
        "plus_jacobian (rows: ambient, columns: tangent; expected: numeric)",
        &jp,
        &numeric,
        tol,
    )?;

    // 5. ∂ minus(plus(x, δ), x)/∂δ = I.
    let mut tmp = vec![0.0; n];
    let numeric = numeric_jacobian(m, m, |delta, out| {
        plus(x, delta, &mut tmp)?;
        minus(&tmp, x, out)
    })?;
    compare(
        "∂ minus(plus(x, δ), x)/∂δ at δ = 0 (expected I)",
        &numeric,
        &identity(m),
        tol,
    )?;

    // 6. minus_jacobian against numeric differentiation in the ambient space.
    let check_minus_jacobian = |x: &[f64], jm: &[f64]| -> Result<(), String> {
        let mut shifted = vec![0.0; n];
        let numeric = numeric_jacobian(n, m, |dy, out| {
            for ((s, a), b) in shifted.iter_mut().zip(x).zip(dy) {
                *s = a + b;
            }
            minus(&shifted, x, out)
        })?;
        compare(
            &format!(
                "minus_jacobian at x = {x:?} (rows: tangent, columns: ambient; expected: numeric \
                 ∂ minus(y, x)/∂y at y = x)"
            ),
            jm,
            &numeric,
            tol,
        )
    };
    check_minus_jacobian(x, &jm)?;

    // 7. Round trips for random steps.
    let mut rng = XorShift::new(options.seed);
    let mut back = vec![0.0; n];
    for _ in 0..options.num_random_deltas {
        let delta: Vec<f64> = (0..m)
            .map(|_| options.delta_scale * rng.symmetric())
            .collect();
        plus(x, &delta, &mut y)?;
        minus(&y, x, &mut d)?;
        compare(
            &format!("minus(plus(x, δ), x) for δ = {delta:?} (expected δ)"),
            &d,
            &delta,
            tol,
        )?;
        plus(x, &d, &mut back)?;
        compare(
            &format!("plus(x, minus(y, x)) for y = plus(x, {delta:?}) (expected y)"),
            &back,
            &y,
            tol,
        )?;
        let (_, jm_y) = jacobians(&y)?;
        check_minus_jacobian(&y, &jm_y)?;
    }
    Ok(())
}

/// Panics with a descriptive message unless [`check_manifold_invariants`] passes.
#[allow(clippy::panic)]
pub fn assert_manifold_invariants(
    manifold: &dyn Manifold,
    x: &[f64],
    options: &ManifoldCheckOptions,
) {
    if let Err(message) = check_manifold_invariants(manifold, x, options) {
        panic!("manifold invariant violated for {manifold:?} at x = {x:?}:\n{message}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifold::Euclidean;

    /// A deliberately wrong manifold: its plus-Jacobian is scaled.
    #[derive(Debug)]
    struct Broken;

    impl Manifold for Broken {
        fn ambient_size(&self) -> usize {
            2
        }
        fn tangent_size(&self) -> usize {
            2
        }
        fn plus(&self, x: &[f64], delta: &[f64], out: &mut [f64]) -> bool {
            out[0] = x[0] + delta[0];
            out[1] = x[1] + delta[1];
            true
        }
        fn plus_jacobian(&self, _x: &[f64], j: &mut [f64]) -> bool {
            j.copy_from_slice(&[2.0, 0.0, 0.0, 1.0]);
            true
        }
        fn minus(&self, y: &[f64], x: &[f64], out: &mut [f64]) -> bool {
            out[0] = y[0] - x[0];
            out[1] = y[1] - x[1];
            true
        }
        fn minus_jacobian(&self, _x: &[f64], j: &mut [f64]) -> bool {
            j.copy_from_slice(&[0.5, 0.0, 0.0, 1.0]);
            true
        }
    }

    /// The unit circle in ℝ² (tangent: the angle). `minus(y, x) = atan2(x × y, x · y)` is
    /// defined for any `y ≠ 0`, so its ambient Jacobian at `y = x` is `(−x₁, x₀)` (no radial
    /// part). With `radial_error`, the minus-Jacobian gains a radial component `c · x`, which
    /// `minus_jacobian · plus_jacobian = I` and the along-the-manifold check cannot see.
    #[derive(Debug)]
    struct Circle {
        radial_error: f64,
    }

    impl Manifold for Circle {
        fn ambient_size(&self) -> usize {
            2
        }
        fn tangent_size(&self) -> usize {
            1
        }
        fn plus(&self, x: &[f64], delta: &[f64], out: &mut [f64]) -> bool {
            let (s, c) = delta[0].sin_cos();
            out[0] = c * x[0] - s * x[1];
            out[1] = s * x[0] + c * x[1];
            true
        }
        fn plus_jacobian(&self, x: &[f64], j: &mut [f64]) -> bool {
            j.copy_from_slice(&[-x[1], x[0]]);
            true
        }
        fn minus(&self, y: &[f64], x: &[f64], out: &mut [f64]) -> bool {
            out[0] = (x[0] * y[1] - x[1] * y[0]).atan2(x[0] * y[0] + x[1] * y[1]);
            true
        }
        fn minus_jacobian(&self, x: &[f64], j: &mut [f64]) -> bool {
            let c = self.radial_error;
            j.copy_from_slice(&[-x[1] + c * x[0], x[0] + c * x[1]]);
            true
        }
    }

    #[test]
    fn testing_manifold_check_checks_minus_jacobian_off_the_manifold() {
        let options = ManifoldCheckOptions::default();
        let x = [0.6, 0.8];
        assert_manifold_invariants(&Circle { radial_error: 0.0 }, &x, &options);
        let Err(message) = check_manifold_invariants(&Circle { radial_error: 0.3 }, &x, &options)
        else {
            panic!("a wrong radial minus-Jacobian passed");
        };
        assert!(message.contains("minus_jacobian at"), "{message}");
    }

    #[test]
    fn testing_manifold_check_accepts_euclidean() {
        let options = ManifoldCheckOptions::default();
        assert_manifold_invariants(&Euclidean::new(3), &[1.0, 2.0, -3.0], &options);
        assert_manifold_invariants(&Euclidean::new(0), &[], &options);
    }

    #[test]
    fn testing_manifold_check_rejects_wrong_jacobian() {
        let options = ManifoldCheckOptions::default();
        let err = check_manifold_invariants(&Broken, &[1.0, 2.0], &options);
        let Err(message) = err else {
            panic!("the broken manifold passed");
        };
        assert!(message.contains("plus_jacobian"), "{message}");
    }

    #[test]
    fn testing_manifold_check_rejects_wrong_size() {
        let options = ManifoldCheckOptions::default();
        assert!(check_manifold_invariants(&Euclidean::new(3), &[1.0], &options).is_err());
    }

    #[test]
    #[should_panic(expected = "manifold invariant violated")]
    fn testing_manifold_check_assert_panics() {
        assert_manifold_invariants(&Broken, &[0.0, 0.0], &ManifoldCheckOptions::default());
    }

    #[test]
    fn testing_manifold_check_xorshift_is_deterministic() {
        let mut a = XorShift::new(7);
        let mut b = XorShift::new(7);
        for _ in 0..100 {
            let (x, y) = (a.symmetric(), b.symmetric());
            assert_eq!(x, y);
            assert!((-1.0..1.0).contains(&x));
        }
        assert_ne!(XorShift::new(0).next_u64(), XorShift::new(1).next_u64());
    }
}
