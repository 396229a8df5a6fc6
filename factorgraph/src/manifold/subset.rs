//! ℝⁿ with some coordinates held constant (Ceres' `SubsetManifold`).

use super::Manifold;

/// ℝⁿ in which the coordinates listed at construction are held constant; the tangent space is
/// made of the remaining (free) coordinates, in increasing index order.
///
/// `x ⊞ δ` adds `δₖ` to the `k`-th free coordinate and copies the constant ones;
/// `y ⊟ x = (yᵢ − xᵢ)` over the free coordinates. `plus_jacobian` (n × m) has a 1 at
/// `(freeₖ, k)`, `minus_jacobian` (m × n) at `(k, freeₖ)`. All coordinates may be constant
/// (tangent size 0).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SubsetManifold {
    size: usize,
    free: Vec<usize>,
}

impl SubsetManifold {
    /// ℝ^`size` with `constant_indices` held constant. `None` if an index is out of range or
    /// repeated.
    pub fn new(size: usize, constant_indices: &[usize]) -> Option<Self> {
        let mut constant = vec![false; size];
        for &i in constant_indices {
            match constant.get_mut(i) {
                Some(c) if !*c => *c = true,
                _ => return None,
            }
        }
        let free = (0..size).filter(|&i| !constant[i]).collect();
        Some(Self { size, free })
    }

    /// The free coordinates, in tangent order.
    pub fn free_indices(&self) -> &[usize] {
        &self.free
    }

    /// Whether coordinate `i` is held constant (`false` for out-of-range `i`).
    pub fn is_constant(&self, i: usize) -> bool {
        i < self.size && self.free.binary_search(&i).is_err()
    }
}

impl Manifold for SubsetManifold {
    fn ambient_size(&self) -> usize {
        self.size
    }

    fn tangent_size(&self) -> usize {
        self.free.len()
    }

    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        let (n, m) = (self.size, self.free.len());
        if x.len() < n || delta.len() < m || x_plus_delta.len() < n {
            return false;
        }
        x_plus_delta[..n].copy_from_slice(&x[..n]);
        for (k, &i) in self.free.iter().enumerate() {
            x_plus_delta[i] += delta[k];
        }
        true
    }

    fn plus_jacobian(&self, _x: &[f64], jacobian: &mut [f64]) -> bool {
        let (n, m) = (self.size, self.free.len());
        if jacobian.len() < n * m {
            return false;
        }
        jacobian[..n * m].fill(0.0);
        for (k, &i) in self.free.iter().enumerate() {
            jacobian[i * m + k] = 1.0;
        }
        true
    }

    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        let (n, m) = (self.size, self.free.len());
        if x.len() < n || y.len() < n || y_minus_x.len() < m {
            return false;
        }
        for (k, &i) in self.free.iter().enumerate() {
            y_minus_x[k] = y[i] - x[i];
        }
        true
    }

    fn minus_jacobian(&self, _x: &[f64], jacobian: &mut [f64]) -> bool {
        let (n, m) = (self.size, self.free.len());
        if jacobian.len() < n * m {
            return false;
        }
        jacobian[..n * m].fill(0.0);
        for (k, &i) in self.free.iter().enumerate() {
            jacobian[k * n + i] = 1.0;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{assert_manifold_invariants, ManifoldCheckOptions};

    #[test]
    fn manifold_subset_invariants() {
        let options = ManifoldCheckOptions::default();
        let x = [1.0, -2.0, 3.5, 0.25, 7.0];
        for constant in [&[][..], &[0], &[4], &[1, 3], &[0, 1, 2, 3], &[3, 0, 2]] {
            let Some(m) = SubsetManifold::new(5, constant) else {
                panic!("valid subset {constant:?}");
            };
            assert_eq!(m.tangent_size(), 5 - constant.len());
            assert_manifold_invariants(&m, &x, &options);
        }
    }

    #[test]
    fn manifold_subset_plus_keeps_constants() {
        let Some(m) = SubsetManifold::new(4, &[1, 2]) else {
            panic!("valid subset");
        };
        assert_eq!(m.free_indices(), &[0, 3]);
        assert!(m.is_constant(1) && !m.is_constant(0) && !m.is_constant(9));
        let mut out = [0.0; 4];
        assert!(m.plus(&[1.0, 2.0, 3.0, 4.0], &[10.0, 20.0], &mut out));
        assert_eq!(out, [11.0, 2.0, 3.0, 24.0]);
        let mut d = [0.0; 2];
        assert!(m.minus(&[0.0, 9.0, 9.0, 1.0], &[1.0, 2.0, 3.0, 4.0], &mut d));
        assert_eq!(d, [-1.0, -3.0]);
    }

    #[test]
    fn manifold_subset_rejects_bad_indices() {
        assert!(SubsetManifold::new(3, &[3]).is_none());
        assert!(SubsetManifold::new(3, &[1, 1]).is_none());
        assert!(SubsetManifold::new(0, &[0]).is_none());
        let Some(all) = SubsetManifold::new(2, &[0, 1]) else {
            panic!("all constant is valid");
        };
        assert_eq!(all.tangent_size(), 0);
        let mut out = [0.0; 2];
        assert!(all.plus(&[1.0, 2.0], &[], &mut out));
        assert_eq!(out, [1.0, 2.0]);
        let Some(m) = SubsetManifold::new(3, &[0]) else {
            panic!("valid subset");
        };
        assert!(!m.plus(&[1.0, 2.0], &[0.0, 0.0], &mut out));
        assert!(!m.plus_jacobian(&[1.0, 2.0, 3.0], &mut [0.0; 5]));
    }
}
