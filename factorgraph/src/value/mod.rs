//! Typed values of parameter blocks: what a block stores, read and written in one place.
//!
//! A parameter block is a slice of `f64`s in the [`Problem`](crate::Problem)'s contiguous
//! storage. [`BlockValue`] names the layout of such a slice once — its size, how a value is read
//! from it and written to it (with the normalisation and finiteness rules), and the manifold a
//! block of that type naturally lives on — so that no factor parses `[p, q_xyzw]` by hand.
//!
//! | type | storage (size) | natural manifold |
//! |---|---|---|
//! | [`Se3`](crate::lie::Se3) `T_wb` | `[p_x, p_y, p_z, q_x, q_y, q_z, q_w]` (7) | [`Se3Manifold::decoupled`](crate::manifold::Se3Manifold::decoupled) |
//! | [`UnitQuaternion`](nalgebra::UnitQuaternion) `q_wb` | `[q_x, q_y, q_z, q_w]` (4) | [`QuaternionManifold::vins`](crate::manifold::QuaternionManifold::vins) |
//! | [`Se2`](crate::lie::Se2) | `[x, y, θ]` (3) | [`Se2Manifold::decoupled`](crate::manifold::Se2Manifold::decoupled) |
//! | [`SpeedBias`] | `[v_wb, b_a, b_g]` (9) | Euclidean |
//! | [`SVector<f64, N>`](nalgebra::SVector) (e.g. `Vector3`), `[f64; N]`, `f64` | the values (N) | Euclidean |
//!
//! Rules, the same for every type: reading fails with a [`ValueError`] for a slice of the wrong
//! length or a non-finite entry; quaternions are normalised on read (a zero quaternion is an
//! error) and written normalised; angles are wrapped to `(−π, π]` on read.
//!
//! The typed [`Problem`](crate::Problem) accessors are
//! [`add_value`](crate::Problem::add_value), [`value`](crate::Problem::value) and
//! [`set_value`](crate::Problem::set_value):
//!
//! ```
//! use factorgraph::lie::Se3;
//! use factorgraph::Problem;
//! use nalgebra::{UnitQuaternion, Vector3};
//!
//! let mut problem = Problem::new();
//! let t_wb = Se3::new(UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3), Vector3::new(1.0, 2.0, 3.0));
//! let pose = problem.add_value(&t_wb).unwrap(); // 7 values on Se3Manifold::decoupled()
//! let back: Se3 = problem.value(pose).unwrap();
//! assert!(back.rotation_angle_to(&t_wb) < 1e-15);
//! ```

mod error;
mod rigid;
mod speed_bias;
mod vector;

use std::sync::Arc;

pub use error::ValueError;
pub use speed_bias::SpeedBias;

use crate::Manifold;

/// A value stored in a parameter block of [`BlockValue::SIZE`] numbers.
///
/// Implementations keep the layout in one place: [`read`](BlockValue::read) validates and
/// normalises, [`to_storage`](BlockValue::to_storage) writes the canonical layout, and
/// [`manifold`](BlockValue::manifold) names the manifold a block of this type should live on.
pub trait BlockValue: Sized {
    /// The ambient size of the block.
    const SIZE: usize;

    /// The block's values, `SIZE` numbers (`[f64; SIZE]`).
    type Storage: AsRef<[f64]>;

    /// Reads a value from a block's values (exactly `SIZE` numbers), applying the
    /// normalisation rules of the type.
    fn read(x: &[f64]) -> Result<Self, ValueError>;

    /// The block layout of this value (quaternions normalised).
    fn to_storage(&self) -> Self::Storage;

    /// The manifold a block of this type naturally lives on; `None` for a Euclidean block.
    fn manifold() -> Option<Arc<dyn Manifold>>;

    /// Writes [`to_storage`](BlockValue::to_storage) into `out` (exactly `SIZE` numbers).
    fn write(&self, out: &mut [f64]) -> Result<(), ValueError> {
        check_size(Self::SIZE, out.len())?;
        out.copy_from_slice(self.to_storage().as_ref());
        Ok(())
    }
}

/// `Err(WrongSize)` unless `actual == expected`.
pub(crate) fn check_size(expected: usize, actual: usize) -> Result<(), ValueError> {
    if expected == actual {
        Ok(())
    } else {
        Err(ValueError::WrongSize { expected, actual })
    }
}

/// `Err(NonFinite)` at the first non-finite entry.
pub(crate) fn check_finite(x: &[f64]) -> Result<(), ValueError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(ValueError::NonFinite { index }),
        None => Ok(()),
    }
}

/// Size and finiteness checks shared by every reader.
pub(crate) fn check(expected: usize, x: &[f64]) -> Result<(), ValueError> {
    check_size(expected, x.len())?;
    check_finite(x)
}
