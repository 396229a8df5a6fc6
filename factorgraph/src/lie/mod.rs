//! Rotation and rigid-transform geometry used by factors and manifolds.
//!
//! - SO(3) on `f64` ([`exp_so3`], [`log_so3`], [`hat`], right/left Jacobians): rotations are
//!   nalgebra [`UnitQuaternion`](nalgebra::UnitQuaternion)s, tangent vectors are rotation vectors
//!   (radians), `Exp(ω) = [cos(|ω|/2), sin(|ω|/2)·ω/|ω|]`.
//! - Rigid transforms [`Se3`] and [`Se2`] with `compose`, `inverse`, `act`, `exp`, `log`. Frame
//!   convention: `T_ab` maps points in frame `b` to frame `a`.
//! - Helpers generic over [`Scalar`](crate::Scalar) for autodiff cost functors
//!   ([`angle_axis_rotate_point`], [`quaternion_rotate_point`], [`quaternion_product`], …), with
//!   quaternions stored `[w, x, y, z]` as in Ceres' `rotation.h`.

mod rotation;
mod se2;
mod se3;
mod so3;

pub use rotation::{
    angle_axis_rotate_point, angle_axis_to_quaternion, angle_axis_to_rotation_matrix,
    quaternion_conjugate, quaternion_product, quaternion_rotate_point, quaternion_to_angle_axis,
    quaternion_to_rotation_matrix,
};
pub use se2::{rotation_2d, wrap_angle, Se2};
pub use se3::Se3;
pub use so3::{
    exp_so3, hat, left_jacobian_inverse_so3, left_jacobian_so3, log_so3,
    right_jacobian_inverse_so3, right_jacobian_so3, vee,
};

pub(crate) use se2::{se2_v_inverse_times, se2_v_times};
pub(crate) use so3::log_quaternion;
