//! Frame conventions and small helpers shared by the geometry solvers.
//!
//! # Frame convention
//!
//! Rigid transforms are [`Se3`](factorgraph::lie::Se3)s. One named `T_ab` maps coordinates
//! expressed in frame `b` into frame `a`:
//!
//! ```text
//! X_a = R_ab * X_b + t_ab
//! ```
//!
//! Camera poses used by the PnP / triangulation solvers are `T_cw` (world → camera):
//! `X_c = R_cw X_w + t_cw`; the camera centre in the world is `C_w = -R_cwᵀ t_cw`
//! ([`Se3::center`](factorgraph::lie::Se3::center)).
//! Relative poses returned by the essential-matrix code are `T_21` (camera 1 → camera 2):
//! `X_2 = R_21 X_1 + t_21`.

use nalgebra::{Vector2, Vector3};

/// Pinhole projection onto the normalised image plane, `π(X) = (X/Z, Y/Z)`;
/// `None` if `Z ≤ 0`.
pub fn project(p: &Vector3<f64>) -> Option<Vector2<f64>> {
    if p.z > 0.0 {
        Some(Vector2::new(p.x / p.z, p.y / p.z))
    } else {
        None
    }
}

/// `true` if all components are finite.
pub(crate) fn is_finite3(v: &Vector3<f64>) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

/// `true` for a usable bearing: finite, and `|f|²` a normal float (neither zero, subnormal nor
/// overflowing), so that `f / |f|` is a unit vector. A bearing like `(1e200, 1e200, 1e200)` is
/// finite but its norm overflows: normalising it gives the zero vector, which the solvers
/// would otherwise read as "no motion" (a pure rotation).
pub(crate) fn is_valid_bearing(v: &Vector3<f64>) -> bool {
    is_finite3(v) && v.norm_squared().is_normal()
}
