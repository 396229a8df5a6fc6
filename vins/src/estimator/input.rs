//! The input guard: checks every IMU sample and camera frame before the estimator sees it, and
//! turns bad input into typed, printable [`InputIssue`]s instead of panics or silent NaNs.
//!
//! | input | issue | what happens |
//! |---|---|---|
//! | IMU sample with a NaN/inf component | [`InputIssue::ImuNonFinite`] | dropped |
//! | IMU sample beyond the sensor range | [`InputIssue::ImuOutOfRange`] | dropped |
//! | IMU sample at the previous sample's time | [`InputIssue::ImuDuplicate`] | dropped |
//! | IMU sample before the previous sample | [`InputIssue::ImuOutOfOrder`] | dropped |
//! | IMU sample more than `max_imu_gap` after the previous one | [`InputIssue::ImuGap`] | **kept**, reported |
//! | frame with a non-finite time | [`InputIssue::FrameNonFiniteTime`] | dropped |
//! | frame without observations (after cleaning) | [`InputIssue::FrameEmpty`] | dropped |
//! | frame at the previous frame's time | [`InputIssue::FrameDuplicate`] | dropped |
//! | frame before the previous frame | [`InputIssue::FrameOutOfOrder`] | dropped |
//! | frame more than `max_frame_gap` after the previous one | [`InputIssue::FrameGap`] | **kept**, reported |
//! | observation with a NaN/inf pixel, point or velocity, or a repeated id | [`InputIssue::ObservationInvalid`] | removed by [`InputGuard::clean_frame`] |
//!
//! Every check returns `Err(issue)` for every issue; [`InputIssue::drops_input`] tells whether
//! the input must be discarded (all issues except the two gaps: after a gap the stream goes on,
//! and the estimator decides what a long preintegration interval means). A dropped input does
//! not move the guard's notion of "the previous time", so one bad timestamp does not make the
//! following good samples look out of order.

use std::fmt;

use factors::imu::{ImuSample, Timestamp};
use serde::{Deserialize, Serialize};

use crate::types::CameraFrame;

/// Thresholds of the [`InputGuard`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct InputGuardOptions {
    /// An interval between IMU samples longer than this (s) is reported as a gap (EuRoC: 5 ms
    /// nominal; default 25 ms, five missing samples at 200 Hz).
    pub max_imu_gap: f64,
    /// Largest plausible accelerometer component magnitude (m/s²) (ADIS16448: ±18 g).
    pub max_accel: f64,
    /// Largest plausible gyroscope component magnitude (rad/s) (ADIS16448: ±1000 °/s).
    pub max_gyro: f64,
    /// An interval between frames longer than this (s) is reported as a gap.
    pub max_frame_gap: f64,
    /// Frames with fewer valid observations than this are dropped as empty (at least 1).
    pub min_frame_features: usize,
}

impl Default for InputGuardOptions {
    fn default() -> Self {
        Self {
            max_imu_gap: 0.025,
            max_accel: 200.0,
            max_gyro: 40.0,
            max_frame_gap: 0.5,
            min_frame_features: 1,
        }
    }
}

/// One problem found in the input, with the time it happened (s since the sequence origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InputIssue {
    /// An IMU sample has a NaN or infinite component.
    ImuNonFinite {
        /// Sample time (s).
        t: f64,
    },
    /// An IMU sample exceeds the plausible sensor range.
    ImuOutOfRange {
        /// Sample time (s).
        t: f64,
        /// Largest accelerometer component magnitude (m/s²).
        accel: f64,
        /// Largest gyroscope component magnitude (rad/s).
        gyro: f64,
    },
    /// An IMU sample repeats the previous sample's timestamp.
    ImuDuplicate {
        /// Sample time (s).
        t: f64,
    },
    /// An IMU sample is older than the previous accepted one.
    ImuOutOfOrder {
        /// Sample time (s).
        t: f64,
        /// Time of the previous accepted sample (s).
        previous: f64,
    },
    /// The interval since the previous IMU sample exceeds `max_imu_gap` (the sample is kept).
    ImuGap {
        /// Time of the previous accepted sample (s).
        from: f64,
        /// Time of this sample (s).
        to: f64,
    },
    /// A frame's time is NaN or infinite.
    FrameNonFiniteTime,
    /// A frame has fewer valid observations than `min_frame_features`.
    FrameEmpty {
        /// Frame time (s).
        t: f64,
        /// Valid observations found.
        features: usize,
    },
    /// A frame repeats the previous frame's time.
    FrameDuplicate {
        /// Frame time (s).
        t: f64,
    },
    /// A frame is older than the previous accepted one.
    FrameOutOfOrder {
        /// Frame time (s).
        t: f64,
        /// Time of the previous accepted frame (s).
        previous: f64,
    },
    /// The interval since the previous frame exceeds `max_frame_gap` (the frame is kept).
    FrameGap {
        /// Time of the previous accepted frame (s).
        from: f64,
        /// Time of this frame (s).
        to: f64,
    },
    /// An observation has a non-finite value or repeats a feature id of its frame.
    ObservationInvalid {
        /// Frame time (s).
        t: f64,
        /// The feature id.
        feature_id: u64,
    },
}

impl InputIssue {
    /// Whether the input that caused the issue must be discarded (everything but the gaps).
    pub fn drops_input(&self) -> bool {
        !matches!(
            self,
            InputIssue::ImuGap { .. } | InputIssue::FrameGap { .. }
        )
    }

    /// A short stable name of the kind, for counters and JSON.
    pub fn kind(&self) -> &'static str {
        match self {
            InputIssue::ImuNonFinite { .. } => "imu_non_finite",
            InputIssue::ImuOutOfRange { .. } => "imu_out_of_range",
            InputIssue::ImuDuplicate { .. } => "imu_duplicate",
            InputIssue::ImuOutOfOrder { .. } => "imu_out_of_order",
            InputIssue::ImuGap { .. } => "imu_gap",
            InputIssue::FrameNonFiniteTime => "frame_non_finite_time",
            InputIssue::FrameEmpty { .. } => "frame_empty",
            InputIssue::FrameDuplicate { .. } => "frame_duplicate",
            InputIssue::FrameOutOfOrder { .. } => "frame_out_of_order",
            InputIssue::FrameGap { .. } => "frame_gap",
            InputIssue::ObservationInvalid { .. } => "observation_invalid",
        }
    }
}

impl fmt::Display for InputIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            InputIssue::ImuNonFinite { t } => {
                write!(f, "t={t:.3} s: IMU sample with NaN/inf values, dropped")
            }
            InputIssue::ImuOutOfRange { t, accel, gyro } => write!(
                f,
                "t={t:.3} s: IMU sample out of range (|a| {accel:.1} m/s², |ω| {gyro:.1} rad/s), dropped"
            ),
            InputIssue::ImuDuplicate { t } => {
                write!(f, "t={t:.6} s: duplicated IMU timestamp, sample dropped")
            }
            InputIssue::ImuOutOfOrder { t, previous } => write!(
                f,
                "t={t:.6} s: IMU sample out of order (previous {previous:.6} s), dropped"
            ),
            InputIssue::ImuGap { from, to } => write!(
                f,
                "t={to:.3} s: IMU gap of {:.1} ms since {from:.3} s (sample kept)",
                (to - from) * 1e3
            ),
            InputIssue::FrameNonFiniteTime => write!(f, "frame with a NaN/inf time, dropped"),
            InputIssue::FrameEmpty { t, features } => write!(
                f,
                "t={t:.3} s: frame with {features} valid features, dropped"
            ),
            InputIssue::FrameDuplicate { t } => {
                write!(f, "t={t:.6} s: duplicated frame time, frame dropped")
            }
            InputIssue::FrameOutOfOrder { t, previous } => write!(
                f,
                "t={t:.6} s: frame out of order (previous {previous:.6} s), dropped"
            ),
            InputIssue::FrameGap { from, to } => write!(
                f,
                "t={to:.3} s: no frame for {:.3} s since {from:.3} s (frame kept)",
                to - from
            ),
            InputIssue::ObservationInvalid { t, feature_id } => write!(
                f,
                "t={t:.3} s: feature {feature_id} has NaN/inf values or a repeated id, removed"
            ),
        }
    }
}

/// Counts of what the guard has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct InputCounts {
    /// IMU samples accepted.
    pub imu_accepted: usize,
    /// IMU samples dropped.
    pub imu_dropped: usize,
    /// IMU gaps reported.
    pub imu_gaps: usize,
    /// Frames accepted.
    pub frames_accepted: usize,
    /// Frames dropped.
    pub frames_dropped: usize,
    /// Frame gaps reported.
    pub frame_gaps: usize,
    /// Observations removed by [`InputGuard::clean_frame`].
    pub observations_removed: usize,
}

/// Stateful checker of the IMU and frame streams (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct InputGuard {
    options: InputGuardOptions,
    last_imu: Option<Timestamp>,
    last_frame: Option<f64>,
    counts: InputCounts,
}

impl InputGuard {
    /// A guard with `options`.
    pub fn new(options: InputGuardOptions) -> Self {
        Self {
            options,
            ..Self::default()
        }
    }

    /// The options.
    pub fn options(&self) -> &InputGuardOptions {
        &self.options
    }

    /// What the guard has seen so far.
    pub fn counts(&self) -> InputCounts {
        self.counts
    }

    /// Forgets the previous times (after an estimator reset the streams may restart).
    pub fn reset(&mut self) {
        self.last_imu = None;
        self.last_frame = None;
    }

    /// Checks one IMU sample; `Err(issue)` with [`InputIssue::drops_input`] means "discard it".
    pub fn check_imu(&mut self, sample: &ImuSample) -> Result<(), InputIssue> {
        let t = sample.time.as_seconds();
        let result = self.imu_issue(sample, t);
        match &result {
            Err(issue) if issue.drops_input() => self.counts.imu_dropped += 1,
            other => {
                if other.is_err() {
                    self.counts.imu_gaps += 1;
                }
                self.counts.imu_accepted += 1;
                self.last_imu = Some(sample.time);
            }
        }
        result
    }

    fn imu_issue(&self, sample: &ImuSample, t: f64) -> Result<(), InputIssue> {
        let finite = sample
            .accel
            .iter()
            .chain(sample.gyro.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Err(InputIssue::ImuNonFinite { t });
        }
        let accel = sample.accel.amax();
        let gyro = sample.gyro.amax();
        if accel > self.options.max_accel || gyro > self.options.max_gyro {
            return Err(InputIssue::ImuOutOfRange { t, accel, gyro });
        }
        let Some(last) = self.last_imu else {
            return Ok(());
        };
        if sample.time == last {
            return Err(InputIssue::ImuDuplicate { t });
        }
        if sample.time < last {
            return Err(InputIssue::ImuOutOfOrder {
                t,
                previous: last.as_seconds(),
            });
        }
        if sample.time.seconds_since(last) > self.options.max_imu_gap {
            return Err(InputIssue::ImuGap {
                from: last.as_seconds(),
                to: t,
            });
        }
        Ok(())
    }

    /// Checks one frame as it is (an observation with NaN values makes the frame count as
    /// having fewer valid features; use [`InputGuard::clean_frame`] first to keep the rest).
    pub fn check_frame(&mut self, frame: &CameraFrame) -> Result<(), InputIssue> {
        let result = self.frame_issue(frame);
        match &result {
            Err(issue) if issue.drops_input() => self.counts.frames_dropped += 1,
            other => {
                if other.is_err() {
                    self.counts.frame_gaps += 1;
                }
                self.counts.frames_accepted += 1;
                self.last_frame = Some(frame.t);
            }
        }
        result
    }

    fn frame_issue(&self, frame: &CameraFrame) -> Result<(), InputIssue> {
        let t = frame.t;
        if !t.is_finite() {
            return Err(InputIssue::FrameNonFiniteTime);
        }
        let features = frame
            .observations
            .iter()
            .filter(|o| observation_is_finite(o))
            .count();
        if features < self.options.min_frame_features.max(1) {
            return Err(InputIssue::FrameEmpty { t, features });
        }
        let Some(last) = self.last_frame else {
            return Ok(());
        };
        // Frame times come from integer nanoseconds; closer than 1 µs is the same time.
        if (t - last).abs() < 1e-6 {
            return Err(InputIssue::FrameDuplicate { t });
        }
        if t < last {
            return Err(InputIssue::FrameOutOfOrder { t, previous: last });
        }
        if t - last > self.options.max_frame_gap {
            return Err(InputIssue::FrameGap { from: last, to: t });
        }
        Ok(())
    }

    /// A copy of `frame` without its invalid observations (non-finite values, repeated feature
    /// ids: the first occurrence is kept), and one issue per removed observation.
    pub fn clean_frame(&mut self, frame: &CameraFrame) -> (CameraFrame, Vec<InputIssue>) {
        let mut issues = Vec::new();
        let mut seen = std::collections::HashSet::with_capacity(frame.observations.len());
        let observations = frame
            .observations
            .iter()
            .filter(|o| {
                let ok = observation_is_finite(o) && seen.insert(o.feature_id);
                if !ok {
                    issues.push(InputIssue::ObservationInvalid {
                        t: frame.t,
                        feature_id: o.feature_id,
                    });
                }
                ok
            })
            .copied()
            .collect();
        self.counts.observations_removed += issues.len();
        (
            CameraFrame {
                t: frame.t,
                observations,
            },
            issues,
        )
    }
}

fn observation_is_finite(o: &crate::types::FeatureObservation) -> bool {
    o.uv.iter()
        .chain(o.point.iter())
        .chain(o.velocity.iter())
        .all(|v| v.is_finite())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::types::FeatureObservation;
    use nalgebra::{Vector2, Vector3};

    fn imu(ms: i64) -> ImuSample {
        ImuSample {
            time: Timestamp::from_nanos(ms * 1_000_000),
            accel: Vector3::new(0.0, 0.0, 9.81),
            gyro: Vector3::zeros(),
        }
    }

    fn frame(t: f64, n: usize) -> CameraFrame {
        CameraFrame {
            t,
            observations: (0..n as u64)
                .map(|id| FeatureObservation {
                    feature_id: id,
                    uv: Vector2::new(1.0, 2.0),
                    point: Vector3::new(0.1, 0.2, 1.0),
                    velocity: Vector2::zeros(),
                })
                .collect(),
        }
    }

    #[test]
    fn input_guard_accepts_a_clean_stream() {
        let mut g = InputGuard::default();
        for k in 0..100 {
            g.check_imu(&imu(5 * k)).unwrap();
        }
        for k in 0..10 {
            g.check_frame(&frame(0.05 * k as f64, 3)).unwrap();
        }
        let c = g.counts();
        assert_eq!(
            (c.imu_accepted, c.imu_dropped, c.frames_accepted),
            (100, 0, 10)
        );
    }

    #[test]
    fn input_guard_drops_bad_imu_samples_and_keeps_gaps() {
        let mut g = InputGuard::default();
        g.check_imu(&imu(0)).unwrap();
        g.check_imu(&imu(5)).unwrap();
        let e = g.check_imu(&imu(5)).unwrap_err();
        assert!(matches!(e, InputIssue::ImuDuplicate { .. }) && e.drops_input());
        let e = g.check_imu(&imu(3)).unwrap_err();
        assert!(matches!(e, InputIssue::ImuOutOfOrder { previous, .. } if previous == 0.005));
        assert!(e.to_string().contains("out of order"), "{e}");
        let mut nan = imu(10);
        nan.gyro.y = f64::NAN;
        assert!(matches!(
            g.check_imu(&nan),
            Err(InputIssue::ImuNonFinite { .. })
        ));
        let mut inf = imu(10);
        inf.accel.x = f64::INFINITY;
        assert!(matches!(
            g.check_imu(&inf),
            Err(InputIssue::ImuNonFinite { .. })
        ));
        let mut big = imu(10);
        big.accel.x = 1e4;
        assert!(matches!(
            g.check_imu(&big),
            Err(InputIssue::ImuOutOfRange { .. })
        ));
        // The dropped samples did not advance the clock: 10 ms follows 5 ms cleanly.
        g.check_imu(&imu(10)).unwrap();
        let e = g.check_imu(&imu(110)).unwrap_err();
        assert!(!e.drops_input());
        assert_eq!(
            e.to_string(),
            "t=0.110 s: IMU gap of 100.0 ms since 0.010 s (sample kept)"
        );
        g.check_imu(&imu(115)).unwrap();
        let c = g.counts();
        assert_eq!((c.imu_accepted, c.imu_dropped, c.imu_gaps), (5, 5, 1));
    }

    #[test]
    fn input_guard_checks_frames() {
        let mut g = InputGuard::default();
        assert!(matches!(
            g.check_frame(&frame(0.0, 0)),
            Err(InputIssue::FrameEmpty { features: 0, .. })
        ));
        g.check_frame(&frame(0.0, 5)).unwrap();
        g.check_frame(&frame(0.05, 5)).unwrap();
        assert!(matches!(
            g.check_frame(&frame(0.05, 5)),
            Err(InputIssue::FrameDuplicate { .. })
        ));
        assert!(matches!(
            g.check_frame(&frame(0.01, 5)),
            Err(InputIssue::FrameOutOfOrder { .. })
        ));
        assert!(matches!(
            g.check_frame(&frame(f64::NAN, 5)),
            Err(InputIssue::FrameNonFiniteTime)
        ));
        let e = g.check_frame(&frame(2.0, 5)).unwrap_err();
        assert!(matches!(e, InputIssue::FrameGap { .. }) && !e.drops_input());
        g.check_frame(&frame(2.05, 5)).unwrap();
        let c = g.counts();
        assert_eq!(
            (c.frames_accepted, c.frames_dropped, c.frame_gaps),
            (4, 4, 1)
        );
    }

    #[test]
    fn input_guard_cleans_observations() {
        let mut g = InputGuard::default();
        let mut f = frame(1.0, 4);
        f.observations[1].uv.x = f64::NAN;
        f.observations[3].feature_id = 0;
        let (clean, issues) = g.clean_frame(&f);
        assert_eq!(clean.observations.len(), 2);
        assert_eq!(issues.len(), 2);
        assert!(matches!(
            issues[0],
            InputIssue::ObservationInvalid { feature_id: 1, .. }
        ));
        g.check_frame(&clean).unwrap();
        // Only NaN features: empty after cleaning, and check_frame alone counts them invalid.
        let mut all_nan = frame(2.0, 2);
        for o in &mut all_nan.observations {
            o.point.x = f64::NAN;
        }
        assert!(matches!(
            g.check_frame(&all_nan),
            Err(InputIssue::FrameEmpty { features: 0, .. })
        ));
        assert_eq!(g.counts().observations_removed, 2);
    }
}
