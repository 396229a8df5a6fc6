//! Failure detection after a window solve (VINS-Mono's `failureDetection`), with a typed reason.
//!
//! A failure resets the estimator to initialisation and starts a new trajectory segment.

use factorgraph::lie::Se3;
use factors::imu::ImuState;
use serde::{Deserialize, Serialize};

use super::EstimatorConfig;

/// Why the estimator declared a failure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum FailureReason {
    /// Too few features tracked into the latest frame.
    TooFewFeatures {
        /// Tracked features.
        tracked: usize,
        /// The configured minimum.
        min: usize,
    },
    /// The accelerometer bias estimate is implausibly large.
    BiasAccel {
        /// `|b_a|` (m/s²).
        norm: f64,
        /// The limit.
        max: f64,
    },
    /// The gyroscope bias estimate is implausibly large.
    BiasGyro {
        /// `|b_g|` (rad/s).
        norm: f64,
        /// The limit.
        max: f64,
    },
    /// The extrinsic moved too far from its configured value.
    ExtrinsicChange {
        /// Translation change (m).
        meters: f64,
        /// The limit.
        max: f64,
    },
    /// The latest position jumped between consecutive outputs.
    PositionJump {
        /// The jump (m).
        meters: f64,
        /// The limit.
        max: f64,
    },
    /// The latest orientation jumped between consecutive outputs.
    RotationJump {
        /// The jump (deg).
        degrees: f64,
        /// The limit.
        max: f64,
    },
    /// Too many of the window's established features (consistent with the previous solve)
    /// disagree with the solved poses.
    OutlierFraction {
        /// Features removed as outliers.
        outliers: usize,
        /// Features in the solve.
        features: usize,
        /// The limit (fraction).
        max: f64,
    },
    /// The window solve or marginalisation failed, or the state is not finite.
    Numerical(String),
}

impl std::fmt::Display for FailureReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFewFeatures { tracked, min } => {
                write!(f, "too few tracked features: {tracked} < {min}")
            }
            Self::BiasAccel { norm, max } => {
                write!(
                    f,
                    "accelerometer bias too large: |b_a| = {norm:.3} m/s² > {max}"
                )
            }
            Self::BiasGyro { norm, max } => {
                write!(
                    f,
                    "gyroscope bias too large: |b_g| = {norm:.4} rad/s > {max}"
                )
            }
            Self::ExtrinsicChange { meters, max } => {
                write!(f, "extrinsic translation moved {meters:.3} m > {max} m")
            }
            Self::PositionJump { meters, max } => {
                write!(
                    f,
                    "position jumped {meters:.3} m between outputs (> {max} m)"
                )
            }
            Self::RotationJump { degrees, max } => {
                write!(
                    f,
                    "orientation jumped {degrees:.1}° between outputs (> {max}°)"
                )
            }
            Self::OutlierFraction {
                outliers,
                features,
                max,
            } => write!(
                f,
                "{outliers} of {features} established features are outliers after the solve (> {:.0} %)",
                100.0 * max
            ),
            Self::Numerical(what) => write!(f, "numerical failure: {what}"),
        }
    }
}

/// What the detector looks at after a solve.
#[derive(Debug, Clone, Copy)]
pub struct FailureCheck<'a> {
    /// Features tracked into the latest frame.
    pub tracked_features: usize,
    /// The latest frame's state before this solve (the previous output), if any.
    pub previous_latest: Option<&'a ImuState>,
    /// The latest frame's state after this solve.
    pub latest: &'a ImuState,
    /// The extrinsic as configured and as estimated.
    pub extrinsic: (&'a Se3, &'a Se3),
    /// `(outliers removed, features in the solve)`, both counted over the *established*
    /// features only ([`FeatureManager::is_established`](super::FeatureManager::is_established)):
    /// those already consistent with an earlier solved window, whose rejection means the window
    /// moved away from them, not that their depth was still unknown.
    pub outliers: (usize, usize),
}

/// Checks the solved window against the thresholds of `config`; `None` when all is well.
pub fn detect_failure(config: &EstimatorConfig, check: &FailureCheck<'_>) -> Option<FailureReason> {
    let x = check.latest;
    let finite = x
        .t_wb
        .translation
        .iter()
        .chain(x.v_wb.iter())
        .all(|v| v.is_finite())
        && x.t_wb.rotation.coords.iter().all(|v| v.is_finite())
        && x.bias
            .accel
            .iter()
            .chain(x.bias.gyro.iter())
            .all(|v| v.is_finite());
    if !finite {
        return Some(FailureReason::Numerical("latest state not finite".into()));
    }
    if config.failure_min_features > 0 && check.tracked_features < config.failure_min_features {
        return Some(FailureReason::TooFewFeatures {
            tracked: check.tracked_features,
            min: config.failure_min_features,
        });
    }
    let (outliers, features) = check.outliers;
    let max_fraction = config.failure_max_outlier_fraction;
    if max_fraction > 0.0 && features >= 20 && outliers as f64 > max_fraction * features as f64 {
        return Some(FailureReason::OutlierFraction {
            outliers,
            features,
            max: max_fraction,
        });
    }
    let ba = x.bias.accel.norm();
    if ba > config.failure_max_bias_accel {
        return Some(FailureReason::BiasAccel {
            norm: ba,
            max: config.failure_max_bias_accel,
        });
    }
    let bg = x.bias.gyro.norm();
    if bg > config.failure_max_bias_gyro {
        return Some(FailureReason::BiasGyro {
            norm: bg,
            max: config.failure_max_bias_gyro,
        });
    }
    let (given, estimated) = check.extrinsic;
    let moved = (given.translation - estimated.translation).norm();
    if moved > config.failure_max_extrinsic_change {
        return Some(FailureReason::ExtrinsicChange {
            meters: moved,
            max: config.failure_max_extrinsic_change,
        });
    }
    if let Some(prev) = check.previous_latest {
        let jump = (x.t_wb.translation - prev.t_wb.translation).norm();
        if jump > config.failure_max_translation {
            return Some(FailureReason::PositionJump {
                meters: jump,
                max: config.failure_max_translation,
            });
        }
        let angle = x.t_wb.rotation.angle_to(&prev.t_wb.rotation).to_degrees();
        if angle > config.failure_max_rotation_deg {
            return Some(FailureReason::RotationJump {
                degrees: angle,
                max: config.failure_max_rotation_deg,
            });
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn each_threshold_gives_its_reason() {
        let config = EstimatorConfig {
            failure_min_features: 10,
            ..Default::default()
        };
        let ok = ImuState::default();
        let t = config.t_bc;
        let check = |latest: &ImuState, prev: Option<&ImuState>, tracked| {
            detect_failure(
                &config,
                &FailureCheck {
                    tracked_features: tracked,
                    previous_latest: prev,
                    latest,
                    extrinsic: (&t, &t),
                    outliers: (1, 100),
                },
            )
        };
        assert_eq!(check(&ok, Some(&ok), 50), None);
        assert!(matches!(
            check(&ok, None, 3),
            Some(FailureReason::TooFewFeatures { .. })
        ));
        let mut far = ok;
        far.t_wb.translation = Vector3::new(6.0, 0.0, 0.0);
        assert!(matches!(
            check(&far, Some(&ok), 50),
            Some(FailureReason::PositionJump { .. })
        ));
        let mut turned = ok;
        turned.t_wb.rotation = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 1.2));
        assert!(matches!(
            check(&turned, Some(&ok), 50),
            Some(FailureReason::RotationJump { .. })
        ));
        let mut biased = ok;
        biased.bias.gyro = Vector3::new(0.0, 2.0, 0.0);
        let reason = check(&biased, None, 50).unwrap();
        assert!(reason.to_string().contains("gyroscope bias"), "{reason}");
    }
}
