//! Errors of IMU preintegration and of the IMU factor.

/// Errors of IMU preintegration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImuError {
    /// Fewer than two samples.
    #[error("need at least two IMU samples, got {count}")]
    TooFewSamples {
        /// Number of samples given.
        count: usize,
    },
    /// A sample's time is not after the previous one's.
    #[error("IMU sample {index} is not later than the previous sample")]
    NonIncreasingTime {
        /// Index of the offending sample.
        index: usize,
    },
    /// A noise density is negative or not finite.
    #[error("IMU noise densities must be finite and non-negative")]
    InvalidNoise,
    /// Gravity or the body-from-sensor transform is not finite.
    #[error("preintegration parameters must be finite (gravity, body-from-sensor transform)")]
    InvalidParameters,
    /// The covariance is not positive definite (e.g. zero noise), so it cannot whiten.
    #[error("preintegration covariance is not positive definite")]
    NotPositiveDefinite,
    /// The preintegration was run with `propagate_uncertainty = false`: it has no covariance
    /// and no bias Jacobians, so no factor can be built from it.
    #[error("preintegration was run without covariance and bias Jacobians")]
    UncertaintyNotPropagated,
    /// A parameter block is shorter than its layout.
    #[error("parameter block has {actual} values, expected {expected}")]
    InvalidBlockSize {
        /// Values the layout needs.
        expected: usize,
        /// Values given.
        actual: usize,
    },
    /// The sample stream does not cover the requested interval.
    #[error("IMU samples do not cover the interval [{start_ns}, {end_ns}] (ns)")]
    IntervalNotCovered {
        /// Start of the interval (ns).
        start_ns: i64,
        /// End of the interval (ns).
        end_ns: i64,
    },
}
