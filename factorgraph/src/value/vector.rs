//! Euclidean block values: `f64`, `[f64; N]` and nalgebra's `SVector<f64, N>` (`Vector3`, …).

use std::sync::Arc;

use nalgebra::SVector;

use super::{check, BlockValue, ValueError};
use crate::Manifold;

impl BlockValue for f64 {
    const SIZE: usize = 1;
    type Storage = [f64; 1];

    fn read(x: &[f64]) -> Result<Self, ValueError> {
        check(1, x)?;
        Ok(x[0])
    }

    fn to_storage(&self) -> [f64; 1] {
        [*self]
    }

    fn manifold() -> Option<Arc<dyn Manifold>> {
        None
    }
}

impl<const N: usize> BlockValue for [f64; N] {
    const SIZE: usize = N;
    type Storage = [f64; N];

    fn read(x: &[f64]) -> Result<Self, ValueError> {
        check(N, x)?;
        let mut out = [0.0; N];
        out.copy_from_slice(x);
        Ok(out)
    }

    fn to_storage(&self) -> [f64; N] {
        *self
    }

    fn manifold() -> Option<Arc<dyn Manifold>> {
        None
    }
}

impl<const N: usize> BlockValue for SVector<f64, N> {
    const SIZE: usize = N;
    type Storage = [f64; N];

    fn read(x: &[f64]) -> Result<Self, ValueError> {
        check(N, x)?;
        Ok(SVector::from_column_slice(x))
    }

    fn to_storage(&self) -> [f64; N] {
        let mut out = [0.0; N];
        out.copy_from_slice(self.as_slice());
        out
    }

    fn manifold() -> Option<Arc<dyn Manifold>> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn value_vectors_round_trip() {
        let v = Vector3::new(1.0, -2.0, 3.5);
        assert_eq!(v.to_storage(), [1.0, -2.0, 3.5]);
        assert_eq!(Vector3::read(&[1.0, -2.0, 3.5]), Ok(v));
        assert_eq!(
            Vector3::<f64>::read(&[1.0]),
            Err(ValueError::WrongSize {
                expected: 3,
                actual: 1
            })
        );
        assert_eq!(<[f64; 2]>::read(&[4.0, 5.0]), Ok([4.0, 5.0]));
        assert_eq!(
            <[f64; 2]>::read(&[4.0, f64::NAN]),
            Err(ValueError::NonFinite { index: 1 })
        );
        assert_eq!(f64::read(&[2.0]), Ok(2.0));
        assert_eq!(2.0f64.to_storage(), [2.0]);
        assert!(<[f64; 5]>::manifold().is_none());
    }
}
