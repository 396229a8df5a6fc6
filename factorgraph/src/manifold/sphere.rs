//! The sphere Sⁿ⁻¹ ⊂ ℝⁿ (homogeneous vectors, unit directions), as Ceres' `SphereManifold`.

use std::f64::consts::PI;

use super::Manifold;

/// The sphere of radius `|x|` in ℝⁿ (`n = ambient_size ≥ 2`, tangent size `n − 1`); for unit
/// `x` the unit sphere Sⁿ⁻¹.
///
/// **Tangent basis**: with `x̂ = x/|x|`, `s = sign(x̂ₙ)` (`+1` for `x̂ₙ = 0`) and the Householder
/// vector `v = x̂ + s·eₙ`, the reflection `H = I − 2vvᵀ/(vᵀv)` maps `x̂` to `−s·eₙ`; its first
/// `n − 1` columns `B` are an orthonormal basis of the tangent space at `x` (the choice of sign
/// keeps `vᵀv ≥ 2`, so the basis is well conditioned everywhere).
///
/// **Operations** (geodesic, as Ceres):
/// - `x ⊞ δ = |x|·(cos|u|·x̂ + sin|u|·u/|u|)` with `u = H·[δ; 0] = B δ` (`|u| = |δ|`, the angle
///   travelled along the great circle); the norm of `x` is preserved;
/// - `y ⊟ x`: with `z = H·y/|y|`, `δ = atan2(|z₁..ₙ₋₁|, −s·zₙ)/|z₁..ₙ₋₁| · z₁..ₙ₋₁` (for the
///   antipode, where every direction is a geodesic, `δ = π·eₙ₋₁`).
///
/// **Jacobians**: `plus = |x|·B` (n × (n−1)), `minus = Bᵀ/|x|` ((n−1) × n), so
/// `minus · plus = I`.
///
/// An ambient size below 2 (no sphere) is not a panic: every method returns `false`; use
/// [`SphereManifold::try_new`] to reject it up front. A zero or non-finite `x` also gives `false`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SphereManifold {
    size: usize,
}

impl SphereManifold {
    /// The sphere in ℝ^`ambient_size`. Sizes below 2 are accepted but every operation then
    /// returns `false`.
    pub const fn new(ambient_size: usize) -> Self {
        Self { size: ambient_size }
    }

    /// `Some` sphere in ℝ^`ambient_size` for `ambient_size ≥ 2`, `None` otherwise.
    pub const fn try_new(ambient_size: usize) -> Option<Self> {
        if ambient_size >= 2 {
            Some(Self::new(ambient_size))
        } else {
            None
        }
    }

    /// The Householder data of `x`: `(|x|, s)`, or `None` for a degenerate `x` or size.
    fn frame(&self, x: &[f64]) -> Option<(f64, f64)> {
        let n = self.size;
        if n < 2 || x.len() < n {
            return None;
        }
        let r = x[..n].iter().map(|c| c * c).sum::<f64>().sqrt();
        if !(r > 0.0 && r.is_finite()) {
            return None;
        }
        let s = if x[n - 1] >= 0.0 { 1.0 } else { -1.0 };
        Some((r, s))
    }

    /// Basis entry `B_ij = H_ij` (`j < n − 1`) for `x̂ = x/r`, with `β = 2/(vᵀv)`.
    #[inline]
    fn basis(&self, x: &[f64], r: f64, s: f64, beta: f64, i: usize, j: usize) -> f64 {
        let n = self.size;
        let vi = if i == n - 1 { x[i] / r + s } else { x[i] / r };
        let vj = x[j] / r;
        let kron = if i == j { 1.0 } else { 0.0 };
        kron - beta * vi * vj
    }
}

/// `β = 2/(vᵀv)` with `vᵀv = 2 + 2|x̂ₙ|`.
fn beta(x_last: f64, r: f64) -> f64 {
    1.0 / (1.0 + (x_last / r).abs())
}

impl Manifold for SphereManifold {
    fn ambient_size(&self) -> usize {
        self.size
    }

    fn tangent_size(&self) -> usize {
        self.size.saturating_sub(1)
    }

    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        let n = self.size;
        let Some((r, s)) = self.frame(x) else {
            return false;
        };
        if delta.len() < n - 1 || x_plus_delta.len() < n {
            return false;
        }
        let delta = &delta[..n - 1];
        let t_sq: f64 = delta.iter().map(|d| d * d).sum();
        if t_sq == 0.0 {
            x_plus_delta[..n].copy_from_slice(&x[..n]);
            return true;
        }
        if !t_sq.is_finite() {
            return false;
        }
        let t = t_sq.sqrt();
        let (sin_t, cos_t) = t.sin_cos();
        let sinc = if t_sq < 1e-8 {
            1.0 - t_sq / 6.0
        } else {
            sin_t / t
        };
        let b = beta(x[n - 1], r);
        // u = H [δ; 0] = [δ; 0] − β v (vᵀ[δ; 0]), with vⱼ = x̂ⱼ for j < n − 1.
        let v_dot: f64 = delta
            .iter()
            .zip(&x[..n - 1])
            .map(|(d, xj)| d * xj / r)
            .sum();
        for i in 0..n {
            let vi = if i == n - 1 { x[i] / r + s } else { x[i] / r };
            let ui = if i < n - 1 { delta[i] } else { 0.0 } - b * vi * v_dot;
            x_plus_delta[i] = cos_t * x[i] + r * sinc * ui;
        }
        true
    }

    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        let n = self.size;
        let Some((r, s)) = self.frame(x) else {
            return false;
        };
        let m = n - 1;
        if jacobian.len() < n * m {
            return false;
        }
        let b = beta(x[n - 1], r);
        for i in 0..n {
            for j in 0..m {
                jacobian[i * m + j] = r * self.basis(x, r, s, b, i, j);
            }
        }
        true
    }

    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        let n = self.size;
        let Some((r, s)) = self.frame(x) else {
            return false;
        };
        let m = n - 1;
        if y.len() < n || y_minus_x.len() < m {
            return false;
        }
        let ry = y[..n].iter().map(|c| c * c).sum::<f64>().sqrt();
        if !(ry > 0.0 && ry.is_finite()) {
            return false;
        }
        let b = beta(x[n - 1], r);
        // z = H ŷ = ŷ − β v (vᵀŷ).
        let v_dot: f64 = (0..n)
            .map(|i| {
                let vi = if i == n - 1 { x[i] / r + s } else { x[i] / r };
                vi * y[i] / ry
            })
            .sum();
        let mut tangent_sq = 0.0;
        for j in 0..m {
            let zj = y[j] / ry - b * (x[j] / r) * v_dot;
            y_minus_x[j] = zj;
            tangent_sq += zj * zj;
        }
        let z_last = y[n - 1] / ry - b * (x[n - 1] / r + s) * v_dot;
        // H x̂ = −s eₙ, so the cosine of the angle between x̂ and ŷ is −s·zₙ.
        let cos_angle = -s * z_last;
        if tangent_sq == 0.0 {
            y_minus_x[..m].fill(0.0);
            if cos_angle < 0.0 {
                y_minus_x[m - 1] = PI;
            }
            return true;
        }
        let t = tangent_sq.sqrt();
        let k = t.atan2(cos_angle) / t;
        for d in &mut y_minus_x[..m] {
            *d *= k;
        }
        true
    }

    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        let n = self.size;
        let Some((r, s)) = self.frame(x) else {
            return false;
        };
        let m = n - 1;
        if jacobian.len() < n * m {
            return false;
        }
        let b = beta(x[n - 1], r);
        for j in 0..m {
            for i in 0..n {
                jacobian[j * n + i] = self.basis(x, r, s, b, i, j) / r;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{assert_manifold_invariants, ManifoldCheckOptions};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_unit(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
        loop {
            let v: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let r = v.iter().map(|c| c * c).sum::<f64>().sqrt();
            if r > 0.1 {
                return v.iter().map(|c| c / r).collect();
            }
        }
    }

    #[test]
    fn manifold_sphere_invariants() {
        let mut rng = ChaCha8Rng::seed_from_u64(400);
        let options = ManifoldCheckOptions::default();
        for n in [2, 3, 4, 6] {
            let m = SphereManifold::new(n);
            assert_eq!(m.tangent_size(), n - 1);
            for _ in 0..15 {
                let x = random_unit(&mut rng, n);
                assert_manifold_invariants(&m, &x, &options);
            }
            // Along the axes, both signs of the last coordinate, and the equator (x̂ₙ = 0).
            for k in 0..n {
                for sign in [1.0, -1.0] {
                    let mut x = vec![0.0; n];
                    x[k] = sign;
                    assert_manifold_invariants(&m, &x, &options);
                }
            }
            // A non-unit point: a sphere of radius |x|.
            let x: Vec<f64> = random_unit(&mut rng, n).iter().map(|c| 3.0 * c).collect();
            assert_manifold_invariants(&m, &x, &options);
        }
    }

    #[test]
    fn manifold_sphere_known_values() {
        // S¹: a step of π/2 from e₂ reaches ±e₁.
        let m = SphereManifold::new(2);
        let mut out = [0.0; 2];
        assert!(m.plus(&[0.0, 1.0], &[std::f64::consts::FRAC_PI_2], &mut out));
        assert!((out[0].abs() - 1.0).abs() < 1e-15 && out[1].abs() < 1e-15);
        // S²: the geodesic distance is the norm of the tangent step, and the radius is kept.
        let m = SphereManifold::new(3);
        let x = [0.0, 0.0, 2.0];
        let mut y = [0.0; 3];
        assert!(m.plus(&x, &[0.3, 0.4], &mut y));
        let r: f64 = y.iter().map(|c| c * c).sum::<f64>().sqrt();
        assert!((r - 2.0).abs() < 1e-14);
        let cos = y[2] / 2.0;
        assert!((cos - 0.5f64.cos()).abs() < 1e-14);
        // The antipode.
        let mut d = [0.0; 2];
        assert!(m.minus(&[0.0, 0.0, -1.0], &[0.0, 0.0, 1.0], &mut d));
        assert!((d[0].abs() + d[1].abs() - PI).abs() < 1e-15);
        let mut back = [0.0; 3];
        assert!(m.plus(&[0.0, 0.0, 1.0], &d, &mut back));
        assert!((back[2] + 1.0).abs() < 1e-15);
        // Far points: y ⊟ x has the geodesic angle as norm, even beyond π/2.
        assert!(m.minus(&[0.0, 0.6, -0.8], &[0.0, 0.0, 1.0], &mut d));
        let angle = (d[0] * d[0] + d[1] * d[1]).sqrt();
        assert!((angle - (-0.8f64).acos()).abs() < 1e-14);
        assert!(m.plus(&[0.0, 0.0, 1.0], &d, &mut back));
        assert!((back[1] - 0.6).abs() < 1e-14 && (back[2] + 0.8).abs() < 1e-14);
    }

    #[test]
    fn manifold_sphere_bad_sizes_do_not_panic() {
        assert!(SphereManifold::try_new(1).is_none());
        assert!(SphereManifold::try_new(0).is_none());
        assert!(SphereManifold::try_new(2).is_some());
        for n in [0, 1] {
            let m = SphereManifold::new(n);
            assert_eq!(m.tangent_size(), 0);
            let mut out = [0.0; 2];
            assert!(!m.plus(&[1.0], &[], &mut out));
            assert!(!m.plus_jacobian(&[1.0], &mut out));
            assert!(!m.minus(&[1.0], &[1.0], &mut out));
            assert!(!m.minus_jacobian(&[1.0], &mut out));
        }
        let m = SphereManifold::new(3);
        let mut out = [0.0; 6];
        assert!(!m.plus(&[0.0; 3], &[0.1, 0.0], &mut out));
        assert!(!m.plus(&[1.0, 0.0], &[0.1, 0.0], &mut out));
        assert!(!m.plus(&[1.0, 0.0, 0.0], &[0.1], &mut out));
        assert!(!m.plus_jacobian(&[1.0, 0.0, 0.0], &mut out[..5]));
        assert!(!m.minus(&[0.0; 3], &[1.0, 0.0, 0.0], &mut out));
    }
}
