//! The estimator's log: typed events with their time, shown as one line each, and the status.

use serde::{Deserialize, Serialize};

use super::failure::FailureReason;

/// Why the estimator is waiting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum WaitReason {
    /// The window is not full yet.
    FillingWindow,
    /// The IMU shows no motion (excitation below `min_excitation`).
    Stationary,
}

/// What the estimator is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EstimatorStatus {
    /// Collecting frames or waiting for motion; no initialisation attempted.
    Waiting(WaitReason),
    /// Trying to initialise (attempts failed so far).
    Initializing,
    /// Initialised; the window is optimised at every frame.
    Tracking,
}

impl std::fmt::Display for EstimatorStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Waiting(WaitReason::FillingWindow) => write!(f, "waiting (filling window)"),
            Self::Waiting(WaitReason::Stationary) => write!(f, "waiting (stationary)"),
            Self::Initializing => write!(f, "initialising"),
            Self::Tracking => write!(f, "tracking"),
        }
    }
}

/// What happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum EventKind {
    /// The IMU shows no motion: waiting instead of trying SfM.
    StationaryStart {
        /// The measured excitation (m/s²).
        excitation: f64,
        /// Gyroscope-bias norm (rad/s) estimated from the static span, if computed.
        static_bias_gyro: Option<f64>,
    },
    /// Motion after a stationary start.
    MotionDetected {
        /// The measured excitation (m/s²).
        excitation: f64,
    },
    /// An initialisation attempt failed.
    InitializationFailed {
        /// Why.
        reason: String,
    },
    /// The window was initialised.
    Initialized {
        /// Frames in the window.
        frames: usize,
    },
    /// A failure: back to initialisation, a new segment starts.
    Reset {
        /// Why.
        reason: FailureReason,
    },
    /// An input was dropped.
    InputRejected {
        /// What and why.
        what: String,
    },
    /// Features removed after a solve (reprojection error or negative depth).
    OutliersRemoved {
        /// How many.
        count: usize,
    },
    /// The camera–IMU rotation was calibrated from relative rotations
    /// ([`ExtrinsicMode::Calibrate`](super::ExtrinsicMode)).
    ExtrinsicCalibrated {
        /// Rotation (deg) between the calibrated `q_bc` and the configured one.
        change_deg: f64,
        /// The second-smallest singular value of the hand-eye system.
        condition: f64,
        /// Frame pairs used.
        pairs: usize,
    },
}

/// One log entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorEvent {
    /// Time (s) of the frame or sample that caused it.
    pub t: f64,
    /// Trajectory segment at the time.
    pub segment: u32,
    /// What happened.
    pub kind: EventKind,
}

impl std::fmt::Display for EstimatorEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{:9.3} s, segment {}] ", self.t, self.segment)?;
        match &self.kind {
            EventKind::StationaryStart {
                excitation,
                static_bias_gyro,
            } => {
                write!(
                    f,
                    "stationary: IMU excitation {excitation:.3} m/s², waiting for motion"
                )?;
                if let Some(b) = static_bias_gyro {
                    write!(f, " (static |b_g| = {b:.4} rad/s)")?;
                }
                Ok(())
            }
            EventKind::MotionDetected { excitation } => {
                write!(f, "motion detected: IMU excitation {excitation:.3} m/s²")
            }
            EventKind::InitializationFailed { reason } => {
                write!(f, "initialisation failed: {reason}")
            }
            EventKind::Initialized { frames } => write!(f, "initialised over {frames} frames"),
            EventKind::Reset { reason } => write!(f, "reset: {reason}"),
            EventKind::InputRejected { what } => write!(f, "input rejected: {what}"),
            EventKind::OutliersRemoved { count } => write!(f, "{count} outlier features removed"),
            EventKind::ExtrinsicCalibrated {
                change_deg,
                condition,
                pairs,
            } => write!(
                f,
                "extrinsic rotation calibrated from {pairs} frame pairs (condition {condition:.3}): {change_deg:.2}° from the configured q_bc"
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_print_one_line_with_time_and_segment() {
        let e = EstimatorEvent {
            t: 12.25,
            segment: 1,
            kind: EventKind::Reset {
                reason: FailureReason::PositionJump {
                    meters: 7.0,
                    max: 5.0,
                },
            },
        };
        let s = e.to_string();
        assert!(
            s.contains("12.250 s, segment 1") && s.contains("reset: position jumped"),
            "{s}"
        );
        assert_eq!(EstimatorStatus::Tracking.to_string(), "tracking");
    }
}
