//! Unit quaternions (rotations) with a rotation-vector tangent space.

use nalgebra::{Quaternion, Vector3};

use super::Manifold;
use crate::lie::{exp_so3, log_quaternion};

/// How the four numbers of a quaternion are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum QuaternionOrder {
    /// `[w, x, y, z]`, as Ceres' `QuaternionManifold` and `rotation.h`.
    Wxyz,
    /// `[x, y, z, w]`, as `Eigen::Quaterniond::coeffs()` (and so VINS-Mono, g2o, nalgebra's
    /// `coords`).
    Xyzw,
}

impl QuaternionOrder {
    /// Storage index of component `c` (0 = w, 1 = x, 2 = y, 3 = z).
    #[inline]
    fn index(self, c: usize) -> usize {
        match self {
            QuaternionOrder::Wxyz => c,
            QuaternionOrder::Xyzw => (c + 3) % 4,
        }
    }

    /// Reads `[w, x, y, z]` from storage.
    #[inline]
    pub(crate) fn read(self, x: &[f64]) -> [f64; 4] {
        [
            x[self.index(0)],
            x[self.index(1)],
            x[self.index(2)],
            x[self.index(3)],
        ]
    }

    /// Writes `[w, x, y, z]` to storage.
    #[inline]
    pub(crate) fn write(self, q: &[f64; 4], out: &mut [f64]) {
        for (c, v) in q.iter().enumerate() {
            out[self.index(c)] = *v;
        }
    }
}

/// On which side of the current rotation a step is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Perturbation {
    /// `q ⊞ δ = Exp(δ) ⊗ q`: `δ` is a rotation vector in the world (global) frame, as Ceres'
    /// `QuaternionManifold` / `EigenQuaternionManifold`.
    Left,
    /// `q ⊞ δ = q ⊗ Exp(δ)`: `δ` is a rotation vector in the body (local) frame, as VINS-Mono's
    /// `PoseLocalParameterization` and most VIO/SLAM systems.
    Right,
}

/// Unit quaternions (ambient 4) as a 3-dimensional manifold of rotations.
///
/// **Tangent space**: rotation vectors in radians, with the proper exponential map
/// `Exp(δ) = [cos(|δ|/2), sin(|δ|/2)·δ/|δ|]` (Taylor series for small `|δ|`). This differs from
/// Ceres' `QuaternionManifold`, whose `Exp(δ) = [cos|δ|, sin|δ|·δ/|δ|]` rotates by `2|δ|`: a Ceres
/// tangent step is half of ours and Ceres' plus-Jacobian is twice ours. Tangent vectors here are
/// directly comparable with angular velocities, gyroscope integrals and IMU covariances.
///
/// **Operations** (`⊗` the Hamilton product, `q*` the conjugate):
/// - [`Perturbation::Left`]: `q ⊞ δ = Exp(δ) ⊗ q`, `y ⊟ x = Log(y ⊗ x*)`;
/// - [`Perturbation::Right`]: `q ⊞ δ = q ⊗ Exp(δ)`, `y ⊟ x = Log(x* ⊗ y)`.
///
/// The result of `plus` is normalised. `minus` uses the shortest rotation (`Log` with angle
/// `≤ π`), so `y` and `−y` (the double cover) give the same `δ`; it is scale-invariant in `x`
/// and `y`.
///
/// **Jacobians** at `q = [w, v]` (written in `[w, x, y, z]` order, `[v]×` the cross-product
/// matrix; rows/columns are permuted to the storage order):
/// - plus, left: `½·[−vᵀ; wI − [v]×]`; plus, right: `½·[−vᵀ; wI + [v]×]` (4×3), from
///   `[0, δ/2] ⊗ q` resp. `q ⊗ [0, δ/2]`;
/// - minus, left: `2·[−v | wI + [v]×]`; minus, right: `2·[−v | wI − [v]×]` (3×4), twice the
///   vector part of `dy ⊗ q*` resp. `q* ⊗ dy`.
///
/// Both are evaluated at `x/|x|`, so `minus_jacobian · plus_jacobian = I₃` exactly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct QuaternionManifold {
    order: QuaternionOrder,
    perturbation: Perturbation,
}

impl Default for QuaternionManifold {
    /// [`QuaternionManifold::vins`]: `[x, y, z, w]` storage, the order of every quaternion in
    /// this crate ([`Se3Manifold`](super::Se3Manifold), the [`lie`](crate::lie) helpers).
    fn default() -> Self {
        Self::vins()
    }
}

impl QuaternionManifold {
    /// A quaternion manifold with the given storage order and perturbation side.
    pub const fn new(order: QuaternionOrder, perturbation: Perturbation) -> Self {
        Self {
            order,
            perturbation,
        }
    }

    /// **`[w, x, y, z]` storage**, left perturbation: the layout of Ceres' `QuaternionManifold`
    /// (tangent scale differs, see the type docs). This is the only layout in the crate with
    /// `w` first; the [`lie`](crate::lie) helpers read `[x, y, z, w]`, so a block on this
    /// manifold must be reordered before it is passed to them.
    pub const fn ceres_wxyz() -> Self {
        Self::new(QuaternionOrder::Wxyz, Perturbation::Left)
    }

    /// The former name of [`QuaternionManifold::ceres_wxyz`].
    #[deprecated(
        note = "stores [w, x, y, z] unlike the rest of the crate: use `ceres_wxyz()` \
                         (or `vins()` / `eigen()` for [x, y, z, w])"
    )]
    pub const fn ceres() -> Self {
        Self::ceres_wxyz()
    }

    /// `[x, y, z, w]` storage, left perturbation (the layout of Ceres'
    /// `EigenQuaternionManifold`).
    pub const fn eigen() -> Self {
        Self::new(QuaternionOrder::Xyzw, Perturbation::Left)
    }

    /// `[x, y, z, w]` storage, right (body-frame) perturbation, as VINS-Mono.
    pub const fn vins() -> Self {
        Self::new(QuaternionOrder::Xyzw, Perturbation::Right)
    }

    /// The storage order.
    pub const fn order(&self) -> QuaternionOrder {
        self.order
    }

    /// The perturbation side.
    pub const fn perturbation(&self) -> Perturbation {
        self.perturbation
    }

    /// Reads `x` as `[w, x, y, z]` divided by its norm; `None` for a zero or non-finite norm.
    fn read_normalized(&self, x: &[f64]) -> Option<[f64; 4]> {
        normalized(self.order.read(x))
    }
}

/// `q/|q|`, or `None` for a zero or non-finite norm.
fn normalized(q: [f64; 4]) -> Option<[f64; 4]> {
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    if n > 0.0 && n.is_finite() {
        Some([q[0] / n, q[1] / n, q[2] / n, q[3] / n])
    } else {
        None
    }
}

/// `∂(q ⊞ δ)/∂δ` at `δ = 0`, rows `[w, x, y, z]`, for a unit `q`.
pub(crate) fn plus_jacobian_wxyz(q: &[f64; 4], perturbation: Perturbation) -> [[f64; 3]; 4] {
    let [w, x, y, z] = *q;
    let (hw, hx, hy, hz) = (0.5 * w, 0.5 * x, 0.5 * y, 0.5 * z);
    match perturbation {
        Perturbation::Left => [[-hx, -hy, -hz], [hw, hz, -hy], [-hz, hw, hx], [hy, -hx, hw]],
        Perturbation::Right => [[-hx, -hy, -hz], [hw, -hz, hy], [hz, hw, -hx], [-hy, hx, hw]],
    }
}

/// `∂(y ⊟ q)/∂y` at `y = q`, columns `[w, x, y, z]`, for a unit `q`: `4 · plus_jacobianᵀ`.
pub(crate) fn minus_jacobian_wxyz(q: &[f64; 4], perturbation: Perturbation) -> [[f64; 4]; 3] {
    let p = plus_jacobian_wxyz(q, perturbation);
    let mut m = [[0.0; 4]; 3];
    for (r, row) in m.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = 4.0 * p[c][r];
        }
    }
    m
}

impl Manifold for QuaternionManifold {
    fn ambient_size(&self) -> usize {
        4
    }

    fn tangent_size(&self) -> usize {
        3
    }

    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        if x.len() < 4 || delta.len() < 3 || x_plus_delta.len() < 4 {
            return false;
        }
        let [w, i, j, k] = self.order.read(x);
        let q = Quaternion::new(w, i, j, k);
        let d = exp_so3(&Vector3::new(delta[0], delta[1], delta[2])).into_inner();
        let r = match self.perturbation {
            Perturbation::Left => d * q,
            Perturbation::Right => q * d,
        };
        match normalized([r.w, r.i, r.j, r.k]) {
            Some(r) => {
                self.order.write(&r, x_plus_delta);
                true
            }
            None => false,
        }
    }

    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        if x.len() < 4 || jacobian.len() < 12 {
            return false;
        }
        let Some(q) = self.read_normalized(x) else {
            return false;
        };
        let j = plus_jacobian_wxyz(&q, self.perturbation);
        for (c, row) in j.iter().enumerate() {
            let r = self.order.index(c);
            jacobian[3 * r..3 * r + 3].copy_from_slice(row);
        }
        true
    }

    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        if x.len() < 4 || y.len() < 4 || y_minus_x.len() < 3 {
            return false;
        }
        let (Some(qx), Some(qy)) = (self.read_normalized(x), self.read_normalized(y)) else {
            return false;
        };
        let conj = Quaternion::new(qx[0], -qx[1], -qx[2], -qx[3]);
        let qy = Quaternion::new(qy[0], qy[1], qy[2], qy[3]);
        let r = match self.perturbation {
            Perturbation::Left => qy * conj,
            Perturbation::Right => conj * qy,
        };
        let d = log_quaternion(r.w, &Vector3::new(r.i, r.j, r.k));
        y_minus_x[..3].copy_from_slice(d.as_slice());
        true
    }

    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        if x.len() < 4 || jacobian.len() < 12 {
            return false;
        }
        let Some(q) = self.read_normalized(x) else {
            return false;
        };
        let j = minus_jacobian_wxyz(&q, self.perturbation);
        for (r, row) in j.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                jacobian[4 * r + self.order.index(c)] = *v;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{assert_manifold_invariants, ManifoldCheckOptions};
    use nalgebra::{Quaternion, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, PI};

    const ALL: [QuaternionManifold; 4] = [
        QuaternionManifold {
            order: QuaternionOrder::Wxyz,
            perturbation: Perturbation::Left,
        },
        QuaternionManifold {
            order: QuaternionOrder::Wxyz,
            perturbation: Perturbation::Right,
        },
        QuaternionManifold {
            order: QuaternionOrder::Xyzw,
            perturbation: Perturbation::Left,
        },
        QuaternionManifold {
            order: QuaternionOrder::Xyzw,
            perturbation: Perturbation::Right,
        },
    ];

    fn store(m: &QuaternionManifold, q: [f64; 4]) -> [f64; 4] {
        let mut out = [0.0; 4];
        m.order.write(&q, &mut out);
        out
    }

    fn random_unit_wxyz(rng: &mut ChaCha8Rng) -> [f64; 4] {
        loop {
            let q: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            if let Some(n) = normalized(q) {
                if q.iter().map(|c| c * c).sum::<f64>() > 0.01 {
                    return n;
                }
            }
        }
    }

    #[test]
    fn manifold_quaternion_invariants_random_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(100);
        let options = ManifoldCheckOptions::default();
        for m in &ALL {
            for _ in 0..20 {
                let q = random_unit_wxyz(&mut rng);
                assert_manifold_invariants(m, &store(m, q), &options);
            }
        }
    }

    #[test]
    fn manifold_quaternion_invariants_special_points() {
        let s = FRAC_1_SQRT_2;
        let points: [[f64; 4]; 8] = [
            [1.0, 0.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, -1.0],
            [1e-9, 0.6, 0.0, (1.0f64 - 0.36 - 1e-18).sqrt()],
            [-1e-9, 0.0, -0.8, 0.6],
            [-s, s, 0.0, 0.0],
            [-0.5, 0.5, -0.5, 0.5],
        ];
        let options = ManifoldCheckOptions {
            num_random_deltas: 20,
            ..Default::default()
        };
        for m in &ALL {
            for q in points {
                let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
                let q = q.map(|c| c / n);
                assert_manifold_invariants(m, &store(m, q), &options);
            }
        }
    }

    #[test]
    fn manifold_quaternion_vins_known_value() {
        // Identity ⊞ [0, 0, π/2] is a 90° rotation about z.
        let m = QuaternionManifold::vins();
        let mut out = [0.0; 4];
        assert!(m.plus(&[0.0, 0.0, 0.0, 1.0], &[0.0, 0.0, FRAC_PI_2], &mut out));
        let h = (0.5f64).sqrt();
        let expected = [0.0, 0.0, h, h];
        for i in 0..4 {
            assert!((out[i] - expected[i]).abs() < 1e-15, "{out:?}");
        }
        // Right perturbation is in the body frame: rotate about x first, then step about z.
        let qx = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, 0.0, 0.0));
        let c = qx.coords;
        assert!(m.plus(&[c.x, c.y, c.z, c.w], &[0.0, 0.0, 0.3], &mut out));
        let expected = qx * UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.3));
        let e = expected.coords;
        for (o, v) in out.iter().zip([e.x, e.y, e.z, e.w]) {
            assert!((o - v).abs() < 1e-15);
        }
        // Left perturbation (eigen, ceres) is in the world frame.
        let expected = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.3)) * qx;
        let e = expected.coords;
        let m = QuaternionManifold::eigen();
        assert!(m.plus(&[c.x, c.y, c.z, c.w], &[0.0, 0.0, 0.3], &mut out));
        for (o, v) in out.iter().zip([e.x, e.y, e.z, e.w]) {
            assert!((o - v).abs() < 1e-15);
        }
        assert_eq!(QuaternionManifold::vins(), QuaternionManifold::default());
        let m = QuaternionManifold::ceres_wxyz();
        assert!(m.plus(&[c.w, c.x, c.y, c.z], &[0.0, 0.0, 0.3], &mut out));
        for (o, v) in out.iter().zip([e.w, e.x, e.y, e.z]) {
            assert!((o - v).abs() < 1e-15);
        }
    }

    #[test]
    fn manifold_quaternion_minus_double_cover() {
        let mut rng = ChaCha8Rng::seed_from_u64(101);
        for m in &ALL {
            for _ in 0..10 {
                let x = store(m, random_unit_wxyz(&mut rng));
                let y = store(m, random_unit_wxyz(&mut rng));
                let neg_y = y.map(|c| -c);
                let neg_x = x.map(|c| -c);
                let mut a = [0.0; 3];
                let mut b = [0.0; 3];
                let mut c = [0.0; 3];
                assert!(m.minus(&y, &x, &mut a));
                assert!(m.minus(&neg_y, &x, &mut b));
                assert!(m.minus(&y, &neg_x, &mut c));
                for i in 0..3 {
                    assert!((a[i] - b[i]).abs() < 1e-12 && (a[i] - c[i]).abs() < 1e-12);
                }
                // Shortest rotation, and plus recovers y up to sign.
                assert!(Vector3::from(a).norm() <= PI + 1e-12);
                let mut back = [0.0; 4];
                assert!(m.plus(&x, &a, &mut back));
                let dot: f64 = back.iter().zip(&y).map(|(p, q)| p * q).sum();
                assert!((dot.abs() - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn manifold_quaternion_tangent_is_half_of_ceres_angle() {
        // A step of |δ| rotates by |δ| (Ceres' QuaternionManifold would rotate by 2|δ|).
        let m = QuaternionManifold::ceres_wxyz();
        let mut out = [0.0; 4];
        assert!(m.plus(&[1.0, 0.0, 0.0, 0.0], &[0.3, 0.0, 0.0], &mut out));
        let q = UnitQuaternion::from_quaternion(Quaternion::new(out[0], out[1], out[2], out[3]));
        assert!((q.angle() - 0.3).abs() < 1e-15);
    }

    #[test]
    fn manifold_quaternion_bad_inputs() {
        let m = QuaternionManifold::vins();
        let mut out = [0.0; 4];
        let mut j = [0.0; 12];
        assert!(!m.plus(&[0.0; 4], &[0.1, 0.0, 0.0], &mut out));
        assert!(!m.plus(&[0.0; 3], &[0.1, 0.0, 0.0], &mut out));
        assert!(!m.plus(&[0.0, 0.0, 0.0, 1.0], &[0.1], &mut out));
        assert!(!m.plus_jacobian(&[0.0; 4], &mut j));
        assert!(!m.plus_jacobian(&[0.0, 0.0, 0.0, 1.0], &mut j[..5]));
        assert!(!m.minus(&[0.0; 4], &[0.0, 0.0, 0.0, 1.0], &mut out[..3]));
        assert!(!m.minus_jacobian(&[f64::NAN; 4], &mut j));
        assert!(!m.plus(&[f64::NAN, 0.0, 0.0, 1.0], &[0.0; 3], &mut out));
    }

    #[test]
    fn manifold_quaternion_non_unit_input_is_normalised() {
        let m = QuaternionManifold::eigen();
        let mut out = [0.0; 4];
        assert!(m.plus(&[0.0, 0.0, 0.0, 2.0], &[0.0, 0.0, 0.0], &mut out));
        assert_eq!(out, [0.0, 0.0, 0.0, 1.0]);
        let mut d = [0.0; 3];
        assert!(m.minus(&[0.0, 0.0, 3.0, 3.0], &[0.0, 0.0, 0.0, 0.5], &mut d));
        assert!((d[2] - FRAC_PI_2).abs() < 1e-15);
    }
}
