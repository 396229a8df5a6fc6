//! Cartesian products of manifolds.

use super::Manifold;

/// The Cartesian product `M₁ × M₂ × …`: the ambient vector is the concatenation of the parts'
/// ambient vectors, the tangent vector the concatenation of their tangent vectors; `plus` and
/// `minus` act part by part and both Jacobians are block diagonal.
///
/// E.g. a VINS-Mono pose: `ProductManifold::new(vec![Box::new(Euclidean::new(3)),
/// Box::new(QuaternionManifold::vins())])` (which equals
/// [`Se3Manifold::decoupled`](crate::manifold::Se3Manifold::decoupled)).
#[derive(Debug)]
pub struct ProductManifold {
    parts: Vec<Box<dyn Manifold>>,
    ambient: usize,
    tangent: usize,
}

impl ProductManifold {
    /// The product of `parts`, in order.
    pub fn new(parts: Vec<Box<dyn Manifold>>) -> Self {
        let ambient = parts.iter().map(|p| p.ambient_size()).sum();
        let tangent = parts.iter().map(|p| p.tangent_size()).sum();
        Self {
            parts,
            ambient,
            tangent,
        }
    }

    /// Appends a factor: `self × part`.
    pub fn with(mut self, part: impl Manifold + 'static) -> Self {
        self.ambient += part.ambient_size();
        self.tangent += part.tangent_size();
        self.parts.push(Box::new(part));
        self
    }

    /// The factors, in order.
    pub fn parts(&self) -> &[Box<dyn Manifold>] {
        &self.parts
    }

    /// Calls `f(part, ambient_offset, tangent_offset)` for every part; stops at the first
    /// `false`.
    fn for_each(&self, mut f: impl FnMut(&dyn Manifold, usize, usize) -> bool) -> bool {
        let (mut a, mut t) = (0, 0);
        for part in &self.parts {
            if !f(part.as_ref(), a, t) {
                return false;
            }
            a += part.ambient_size();
            t += part.tangent_size();
        }
        true
    }
}

impl Manifold for ProductManifold {
    fn ambient_size(&self) -> usize {
        self.ambient
    }

    fn tangent_size(&self) -> usize {
        self.tangent
    }

    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        if x.len() < self.ambient || delta.len() < self.tangent || x_plus_delta.len() < self.ambient
        {
            return false;
        }
        self.for_each(|p, a, t| {
            let (na, nt) = (p.ambient_size(), p.tangent_size());
            p.plus(
                &x[a..a + na],
                &delta[t..t + nt],
                &mut x_plus_delta[a..a + na],
            )
        })
    }

    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        let (n, m) = (self.ambient, self.tangent);
        if x.len() < n || jacobian.len() < n * m {
            return false;
        }
        jacobian[..n * m].fill(0.0);
        let mut block = Vec::new();
        self.for_each(|p, a, t| {
            let (na, nt) = (p.ambient_size(), p.tangent_size());
            block.clear();
            block.resize(na * nt, 0.0);
            if !p.plus_jacobian(&x[a..a + na], &mut block) {
                return false;
            }
            for r in 0..na {
                jacobian[(a + r) * m + t..(a + r) * m + t + nt]
                    .copy_from_slice(&block[r * nt..(r + 1) * nt]);
            }
            true
        })
    }

    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        if x.len() < self.ambient || y.len() < self.ambient || y_minus_x.len() < self.tangent {
            return false;
        }
        self.for_each(|p, a, t| {
            let (na, nt) = (p.ambient_size(), p.tangent_size());
            p.minus(&y[a..a + na], &x[a..a + na], &mut y_minus_x[t..t + nt])
        })
    }

    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        let (n, m) = (self.ambient, self.tangent);
        if x.len() < n || jacobian.len() < n * m {
            return false;
        }
        jacobian[..n * m].fill(0.0);
        let mut block = Vec::new();
        self.for_each(|p, a, t| {
            let (na, nt) = (p.ambient_size(), p.tangent_size());
            block.clear();
            block.resize(na * nt, 0.0);
            if !p.minus_jacobian(&x[a..a + na], &mut block) {
                return false;
            }
            for r in 0..nt {
                jacobian[(t + r) * n + a..(t + r) * n + a + na]
                    .copy_from_slice(&block[r * na..(r + 1) * na]);
            }
            true
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifold::{
        Euclidean, QuaternionManifold, Se2Manifold, Se3Manifold, SphereManifold, SubsetManifold,
    };
    use crate::testing::{assert_manifold_invariants, ManifoldCheckOptions};

    #[test]
    fn manifold_product_invariants() {
        let options = ManifoldCheckOptions::default();
        let h = 0.5f64.sqrt();
        let pose = ProductManifold::new(vec![
            Box::new(Euclidean::new(3)),
            Box::new(QuaternionManifold::vins()),
        ]);
        assert_eq!((pose.ambient_size(), pose.tangent_size()), (7, 6));
        assert_manifold_invariants(&pose, &[1.0, 2.0, 3.0, 0.0, h, 0.0, -h], &options);
        assert_manifold_invariants(&pose, &[1.0, 2.0, 3.0, 0.1, 0.7, -0.1, 0.7], &options);
        let Some(subset) = SubsetManifold::new(3, &[1]) else {
            panic!("valid subset");
        };
        let mixed = ProductManifold::new(vec![Box::new(SphereManifold::new(3))])
            .with(subset)
            .with(Se2Manifold::group())
            .with(Se3Manifold::group())
            .with(QuaternionManifold::ceres_wxyz());
        assert_eq!(mixed.ambient_size(), 3 + 3 + 3 + 7 + 4);
        assert_eq!(mixed.tangent_size(), 2 + 2 + 3 + 6 + 3);
        assert_eq!(mixed.parts().len(), 5);
        let x = [
            0.0, 0.6, 0.8, // sphere
            1.0, 2.0, 3.0, // subset
            0.5, -0.5, 3.0, // se2
            1.0, 0.0, -1.0, 0.5, 0.5, 0.5, -0.5, // se3
            0.0, 0.0, 1.0, 0.0, // quaternion
        ];
        assert_manifold_invariants(&mixed, &x, &options);
        // The empty product.
        assert_manifold_invariants(&ProductManifold::new(vec![]), &[], &options);
    }

    #[test]
    fn manifold_product_equals_decoupled_se3() {
        let pose = ProductManifold::new(vec![
            Box::new(Euclidean::new(3)),
            Box::new(QuaternionManifold::vins()),
        ]);
        let se3 = Se3Manifold::decoupled();
        let x = [1.0, 2.0, 3.0, 0.5, -0.5, 0.5, 0.5];
        let delta = [0.1, 0.2, -0.3, 0.05, -0.02, 0.3];
        let (mut a, mut b) = ([0.0; 7], [0.0; 7]);
        assert!(pose.plus(&x, &delta, &mut a) && se3.plus(&x, &delta, &mut b));
        assert_eq!(a, b);
        let (mut ja, mut jb) = ([0.0; 42], [0.0; 42]);
        assert!(pose.plus_jacobian(&x, &mut ja) && se3.plus_jacobian(&x, &mut jb));
        assert_eq!(ja, jb);
        assert!(pose.minus_jacobian(&x, &mut ja) && se3.minus_jacobian(&x, &mut jb));
        assert_eq!(ja, jb);
    }

    #[test]
    fn manifold_product_propagates_failures() {
        let m = ProductManifold::new(vec![
            Box::new(Euclidean::new(1)),
            Box::new(SphereManifold::new(1)),
        ]);
        let mut out = [0.0; 2];
        assert!(!m.plus(&[1.0, 1.0], &[0.0], &mut out));
        assert!(!m.plus(&[1.0], &[0.0], &mut out));
        let mut j = [0.0; 2];
        assert!(!m.plus_jacobian(&[1.0, 1.0], &mut j));
    }
}
