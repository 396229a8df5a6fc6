//! Gaussian noise for synthetic test data: one helper for every crate's tests, drawn through
//! `rand_distr::Normal` (so no test carries its own Box–Muller transform).
//!
//! ```
//! use rand::SeedableRng;
//! let mut rng = rand::rngs::StdRng::seed_from_u64(7);
//! let e = factorgraph::testing::gaussian_vector3(&mut rng, 0.01);
//! assert!(e.norm() < 0.1);
//! ```

use nalgebra::Vector3;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// One sample of `N(0, sigma²)`; `sigma` may be zero (then the result is exactly 0).
///
/// Drawn as `sigma · z` with `z` standard normal, which is what `rand_distr::Normal::new(0,
/// sigma)` does, without its `Result` for a negative or NaN `sigma`: the sign of `sigma` is
/// ignored.
pub fn gaussian<R: Rng + ?Sized>(rng: &mut R, sigma: f64) -> f64 {
    let z: f64 = StandardNormal.sample(rng);
    sigma.abs() * z
}

/// A vector of three independent `N(0, sigma²)` samples (isotropic noise).
pub fn gaussian_vector3<R: Rng + ?Sized>(rng: &mut R, sigma: f64) -> Vector3<f64> {
    Vector3::new(
        gaussian(rng, sigma),
        gaussian(rng, sigma),
        gaussian(rng, sigma),
    )
}

/// `N` independent `N(0, sigma²)` samples.
pub fn gaussian_array<R: Rng + ?Sized, const N: usize>(rng: &mut R, sigma: f64) -> [f64; N] {
    std::array::from_fn(|_| gaussian(rng, sigma))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gaussian_moments_match_the_requested_sigma() {
        // n = 40 000 samples: the sample mean has standard error σ/√n = σ/200 and the sample
        // variance a relative standard error √(2/n) ≈ 0.71 %; bounds at 5 standard errors.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let sigma = 0.3;
        let n = 40_000;
        let samples: Vec<f64> = (0..n).map(|_| gaussian(&mut rng, sigma)).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        assert!(mean.abs() < 5.0 * sigma / (n as f64).sqrt(), "mean {mean}");
        let rel = (var / (sigma * sigma) - 1.0).abs();
        assert!(rel < 5.0 * (2.0 / n as f64).sqrt(), "variance {var}");
        // Fourth moment of a Gaussian: 3σ⁴ (a uniform or wrongly-scaled transform fails this).
        let m4 = samples.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n as f64;
        let kurtosis = m4 / (var * var);
        assert!((kurtosis - 3.0).abs() < 0.15, "kurtosis {kurtosis}");
        assert_eq!(gaussian(&mut rng, 0.0), 0.0);
        let v = gaussian_vector3(&mut rng, 1.0);
        let a: [f64; 4] = gaussian_array(&mut rng, 1.0);
        assert!(v.iter().chain(a.iter()).all(|x| x.is_finite() && *x != 0.0));
    }
}
