//! Errors of reading a typed value from a parameter block.

/// Why a parameter block's values are not a valid value of a [`BlockValue`](super::BlockValue)
/// type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ValueError {
    /// The slice does not have the size of the type.
    #[error("{actual} values given for a value of size {expected}")]
    WrongSize {
        /// The type's size.
        expected: usize,
        /// The slice's length.
        actual: usize,
    },
    /// An entry is NaN or infinite.
    #[error("value {index} is not finite")]
    NonFinite {
        /// Index within the block.
        index: usize,
    },
    /// The quaternion has zero norm (it cannot be normalised).
    #[error("the quaternion starting at value {index} has zero norm")]
    ZeroQuaternion {
        /// Index of the first quaternion component within the block.
        index: usize,
    },
}
