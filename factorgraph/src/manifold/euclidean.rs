//! Euclidean space ℝⁿ: `x ⊞ δ = x + δ`.

use super::Manifold;

/// ℝⁿ with `x ⊞ δ = x + δ` and `y ⊟ x = y − x`; both Jacobians are the identity.
///
/// A block without a manifold behaves exactly like this one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Euclidean {
    size: usize,
}

impl Euclidean {
    /// ℝ^`size`.
    pub fn new(size: usize) -> Self {
        Self { size }
    }
}

impl Manifold for Euclidean {
    fn ambient_size(&self) -> usize {
        self.size
    }
    fn tangent_size(&self) -> usize {
        self.size
    }
    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        for ((o, a), d) in x_plus_delta.iter_mut().zip(x).zip(delta) {
            *o = a + d;
        }
        true
    }
    fn plus_jacobian(&self, _x: &[f64], jacobian: &mut [f64]) -> bool {
        identity(self.size, jacobian);
        true
    }
    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        for ((o, a), b) in y_minus_x.iter_mut().zip(y).zip(x) {
            *o = a - b;
        }
        true
    }
    fn minus_jacobian(&self, _x: &[f64], jacobian: &mut [f64]) -> bool {
        identity(self.size, jacobian);
        true
    }
}

fn identity(n: usize, out: &mut [f64]) {
    out.fill(0.0);
    for i in 0..n {
        out[i * n + i] = 1.0;
    }
}
