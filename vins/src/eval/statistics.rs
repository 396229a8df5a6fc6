//! Summary statistics of an error sequence, with evo's definitions.
//!
//! ```text
//! rmse = sqrt(Σ eᵢ² / n),  mean = Σ eᵢ / n,  std = sqrt(Σ (eᵢ − mean)² / n)  (population),
//! median = middle value (mean of the two middle values for even n),  sse = Σ eᵢ²
//! ```

use serde::{Deserialize, Serialize};

/// Statistics of a non-empty sequence of errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Statistics {
    /// Number of values.
    pub count: usize,
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Sum of squares.
    pub sse: f64,
}

impl Statistics {
    /// The statistics of `values`; `None` when it is empty.
    pub fn compute(values: &[f64]) -> Option<Statistics> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let sum: f64 = values.iter().sum();
        let sse: f64 = values.iter().map(|v| v * v).sum();
        let mean = sum / n;
        let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        let mut sorted = values.to_vec();
        sorted.sort_unstable_by(f64::total_cmp);
        let mid = sorted.len() / 2;
        let median = if sorted.len() % 2 == 1 {
            sorted[mid]
        } else {
            0.5 * (sorted[mid - 1] + sorted[mid])
        };
        Some(Statistics {
            count: values.len(),
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std: var.sqrt(),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
            sse,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn matches_numpy_definitions() {
        let s = Statistics::compute(&[3.0, 1.0, 4.0, 1.0, 5.0, 9.0]).unwrap();
        assert_eq!(s.count, 6);
        assert_eq!(s.mean, 23.0 / 6.0);
        assert_eq!(s.median, 3.5);
        assert_eq!(s.min, 1.0);
        assert_eq!(s.max, 9.0);
        assert_eq!(s.sse, 133.0);
        assert!((s.rmse - (133.0f64 / 6.0).sqrt()).abs() < 1e-15);
        // numpy.std([3,1,4,1,5,9]) = 2.73353657...
        assert!((s.std - 2.733_536_577_809_454).abs() < 1e-12);
        assert_eq!(Statistics::compute(&[2.0, 7.0, 1.0]).unwrap().median, 2.0);
        assert!(Statistics::compute(&[]).is_none());
    }
}
