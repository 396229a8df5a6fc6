//! Quaternion helpers, the IMU-shaped relative constraint and the reference trajectory shared
//! by the VINS-window benches (`schur`, `marginalize`). Poses are stored `x = [p, q_xyzw]`.

// Each bench uses a part of these.
#![allow(dead_code)]

use factorgraph::{CostFunctor, Scalar};
use nalgebra::{UnitQuaternion, Vector3};

/// Time between consecutive window states (s).
pub const DT: f64 = 0.1;

/// Hamilton product `a b` (xyzw).
pub fn qmul<T: Scalar>(a: &[T; 4], b: &[T; 4]) -> [T; 4] {
    let mut out = [T::zero(); 4];
    factorgraph::lie::quaternion_product(a, b, &mut out);
    out
}

/// Conjugate (inverse of a unit quaternion).
pub fn conj<T: Scalar>(q: &[T; 4]) -> [T; 4] {
    let mut out = [T::zero(); 4];
    factorgraph::lie::quaternion_conjugate(q, &mut out);
    out
}

/// `q v q*`.
pub fn rotate<T: Scalar>(q: &[T; 4], v: [T; 3]) -> [T; 3] {
    let mut out = [T::zero(); 3];
    factorgraph::lie::unit_quaternion_rotate_point(q, &v, &mut out);
    out
}

/// The quaternion of a stored pose.
pub fn quat<T: Scalar>(x: &[T]) -> [T; 4] {
    [x[3], x[4], x[5], x[6]]
}

/// `q x + t` for a pose `x = [t, q_xyzw]`.
pub fn transform<T: Scalar>(x: &[T], v: [T; 3]) -> [T; 3] {
    let r = rotate(&quat(x), v);
    [r[0] + x[0], r[1] + x[1], r[2] + x[2]]
}

/// `qᵀ (v − t)` for a pose `x = [t, q_xyzw]`.
pub fn inverse_transform<T: Scalar>(x: &[T], v: [T; 3]) -> [T; 3] {
    rotate(&conj(&quat(x)), [v[0] - x[0], v[1] - x[1], v[2] - x[2]])
}

/// A 15-D relative constraint shaped like an IMU factor: blocks pose_i, sb_i, pose_j, sb_j.
pub struct Relative {
    pub dp: [f64; 3],
    pub dv: [f64; 3],
}

impl CostFunctor for Relative {
    const NUM_RESIDUALS: usize = 15;
    const PARAMETER_SIZES: &'static [usize] = &[7, 9, 7, 9];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (xi, si, xj, sj) = (p[0], p[1], p[2], p[3]);
        let qi = quat(xi);
        let d = [
            xj[0] - xi[0] - si[0] * DT,
            xj[1] - xi[1] - si[1] * DT,
            xj[2] - xi[2] - si[2] * DT,
        ];
        let lp = rotate(&conj(&qi), d);
        let e = qmul(&conj(&qi), &quat(xj));
        let lv = rotate(&conj(&qi), [sj[0] - si[0], sj[1] - si[1], sj[2] - si[2]]);
        for k in 0..3 {
            r[k] = (lp[k] - self.dp[k]) * 10.0;
            r[3 + k] = e[k] * 200.0;
            r[6 + k] = (lv[k] - self.dv[k]) * 10.0;
            r[9 + k] = (sj[3 + k] - si[3 + k]) * 100.0;
            r[12 + k] = (sj[6 + k] - si[6 + k]) * 1000.0;
        }
        true
    }
}

/// The reference trajectory: state `k`'s `(q_wb, p_wb)`.
pub fn pose_at(k: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
    (
        UnitQuaternion::from_euler_angles(0.02 * k, -0.01 * k, 0.05 * k),
        Vector3::new(0.3 * k, 0.05 * k * k, 0.01 * k),
    )
}
