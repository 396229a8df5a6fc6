//! Rotation and rigid-transform geometry: the one home of SO(3), SE(3), SE(2) and Sim(3) maths
//! in the workspace.
//!
//! - SO(3) on `f64` ([`exp_so3`], [`log_so3`], [`hat`], [`vee`], right/left Jacobians and their
//!   inverses, [`log_so3_matrix`], [`rotation_angle`]): rotations are nalgebra
//!   [`UnitQuaternion`](nalgebra::UnitQuaternion)s, tangent vectors are rotation vectors
//!   (radians), `Exp(ω) = [sin(|ω|/2)·ω/|ω|, cos(|ω|/2)]`.
//! - Roll/pitch/yaw ([`rotation_from_rpy`], [`rpy_from_rotation`]) and [`wrap_angle`].
//! - Transforms [`Se3`], [`Se2`] and [`Sim3`] with `compose`, `inverse`, `transform_point`,
//!   `exp`, `log`. Frame convention: `T_ab` maps points in frame `b` to frame `a`; a body pose
//!   in the world is `T_wb`.
//! - Helpers generic over [`Scalar`](crate::Scalar) for autodiff cost functors
//!   ([`angle_axis_rotate_point`], [`quaternion_rotate_point`], [`pose_transform_point`],
//!   [`quaternion_product`], …). **Every quaternion here is stored `[x, y, z, w]`**, the order of
//!   [`Se3Manifold`](crate::manifold::Se3Manifold) blocks (`[p, q_xyzw]`), of the default
//!   [`QuaternionManifold`](crate::manifold::QuaternionManifold) and of nalgebra's `coords`
//!   (Ceres' `rotation.h` uses `[w, x, y, z]`; only
//!   [`QuaternionManifold::ceres_wxyz`](crate::manifold::QuaternionManifold::ceres_wxyz) keeps
//!   that layout).

mod rotation;
mod rpy;
mod se2;
mod se3;
mod sim3;
mod so3;

pub use rotation::{
    angle_axis_rotate_point, angle_axis_to_quaternion, angle_axis_to_rotation_matrix,
    pose_inverse_transform_point, pose_transform_point, quaternion_conjugate, quaternion_product,
    quaternion_rotate_point, quaternion_to_angle_axis, quaternion_to_rotation_matrix,
    unit_quaternion_rotate_point,
};
pub use rpy::{quaternion_from_rpy, rotation_from_rpy, rpy_from_quaternion, rpy_from_rotation};
pub use se2::{rotation_2d, wrap_angle, Se2};
pub use se3::Se3;
pub use sim3::Sim3;
pub use so3::{
    angle_between, exp_so3, exp_so3_matrix, hat, left_jacobian_inverse_so3, left_jacobian_so3,
    log_so3, log_so3_matrix, right_jacobian_inverse_so3, right_jacobian_so3, rotation_angle, vee,
};

pub(crate) use se2::{se2_v_inverse_times, se2_v_times};
pub(crate) use so3::log_quaternion;
