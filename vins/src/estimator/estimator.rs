//! The [`Estimator`]: a thin orchestrator over the feature manager, the initialiser, the sliding
//! window, the marginalisation policy, the failure detector and the IMU-rate propagator.
//!
//! Per image (`push_frame`): preintegrate the IMU from the previous frame to this one (at image
//! time + `t_d`, end points interpolated), add the tracks to the feature manager (keyframe
//! decision), then
//! - before initialisation: fill the window; when full, wait if the IMU shows no motion
//!   (stationary start, logged), else try the initialiser every `init_retry_interval`; slide
//!   (drop the oldest or the second-newest frame) while it fails;
//! - when tracking: triangulate new features, solve the window, remove outliers, check for
//!   failure (→ reset, new segment), marginalise, and re-propagate the IMU-rate output.

use std::collections::VecDeque;
use std::time::Instant;

use factorgraph::lie::Se3;
use factors::imu::{
    ImuBias, ImuPreintegration, ImuSample, ImuState, PreintegrationParams, Timestamp,
};
use nalgebra::{Matrix6, UnitQuaternion, Vector3};
use thiserror::Error;

use super::events::{EstimatorEvent, EstimatorStatus, EventKind, WaitReason};
use super::extrinsic_rotation::{relative_rotation, ExtrinsicRotationEstimator};
use super::failure::{detect_failure, FailureCheck, FailureReason};
use super::feature_manager::{FeatureManager, FeatureManagerOptions};
use super::input::InputGuard;
use super::keyframe_output::{KeyframeOutput, MarginalizedKeyframe};
use super::marginalization_policy::{merge_preintegrations, MarginalizationKind};
use super::propagator::OutputPropagator;
use super::relocalization::{
    Relocalization, RelocalizationOptions, RelocalizationRequest, RelocalizationResult,
};
use super::timing::StageTimings;
use super::window::{SlidingWindow, WindowError};
use super::{EstimatorConfig, ExtrinsicMode, SfmOptions};
use crate::types::CameraFrame;

/// Errors of [`Estimator::new`].
#[derive(Debug, Error)]
pub enum EstimatorError {
    /// A configuration value is unusable.
    #[error("invalid estimator configuration: {0}")]
    InvalidConfig(String),
    /// The window could not be set up.
    #[error(transparent)]
    Window(#[from] WindowError),
}

/// Turns a full window of frames into initial states (world frame, gravity along −z).
///
/// `preintegrations[k]` is frame `k → k+1`; an initialiser that estimates the gyroscope bias
/// re-propagates them with it. The returned states are one per frame.
pub trait WindowInitializer: Send {
    /// Initialises, or says why not.
    fn initialize(
        &mut self,
        frames: &[CameraFrame],
        preintegrations: &mut [ImuPreintegration],
        config: &EstimatorConfig,
    ) -> Result<Vec<ImuState>, String>;
}

impl<F> WindowInitializer for F
where
    F: FnMut(
            &[CameraFrame],
            &mut [ImuPreintegration],
            &EstimatorConfig,
        ) -> Result<Vec<ImuState>, String>
        + Send,
{
    fn initialize(
        &mut self,
        frames: &[CameraFrame],
        preintegrations: &mut [ImuPreintegration],
        config: &EstimatorConfig,
    ) -> Result<Vec<ImuState>, String> {
        self(frames, preintegrations, config)
    }
}

/// The visual-inertial initialiser: vision-only SfM + visual-inertial alignment over the
/// window and the frames that left it since the previous attempt
/// ([`MotionInitializer`](super::MotionInitializer)).
#[derive(Debug, Clone, Default)]
pub struct VisualInertialInitializer {
    initializer: super::MotionInitializer,
}

impl VisualInertialInitializer {
    /// An initialiser with `options`.
    pub fn new(options: super::MotionInitializerOptions) -> Self {
        Self {
            initializer: super::MotionInitializer::new(options),
        }
    }
}

impl WindowInitializer for VisualInertialInitializer {
    fn initialize(
        &mut self,
        frames: &[CameraFrame],
        preintegrations: &mut [ImuPreintegration],
        config: &EstimatorConfig,
    ) -> Result<Vec<ImuState>, String> {
        self.initializer
            .initialize(frames, preintegrations, config)
            .map(|w| w.window_states)
            .map_err(|e| e.to_string())
    }
}

/// An initialiser that reads known states at the frame times from `truth(t)` (a simulator's
/// ground truth, or a recording's), for measuring the back end alone. The accelerometer bias
/// starts at zero, as an initialiser that ignores it (VINS-Mono's) would leave it; everything
/// else is taken as given. Fails, naming the time, where `truth` has no state.
pub struct TruthInitializer<F>(pub F);

impl<F> WindowInitializer for TruthInitializer<F>
where
    F: FnMut(f64) -> Option<ImuState> + Send,
{
    fn initialize(
        &mut self,
        frames: &[CameraFrame],
        _: &mut [ImuPreintegration],
        _: &EstimatorConfig,
    ) -> Result<Vec<ImuState>, String> {
        frames
            .iter()
            .map(|f| {
                (self.0)(f.t)
                    .map(|mut state| {
                        state.bias.accel = Vector3::zeros();
                        state
                    })
                    .ok_or_else(|| format!("no ground truth at {:.3} s", f.t))
            })
            .collect()
    }
}

/// What `push_frame` returns.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// Image time (s).
    pub t: f64,
    /// Status after the frame.
    pub status: EstimatorStatus,
    /// The latest frame's optimised state (world), when tracking.
    pub state: Option<ImuState>,
    /// Whether the second-newest frame was a keyframe.
    pub is_keyframe: bool,
    /// Trajectory segment.
    pub segment: u32,
    /// With [`EstimatorConfig::report_covariance`]: the covariance of the latest pose from the
    /// window, in the tangent `[δp (world, m), δθ (body, rad)]` of its pose block
    /// (see [`pose_error`](super::pose_error)).
    pub pose_covariance: Option<Matrix6<f64>>,
    /// With [`EstimatorConfig::motion_only_ba`]: the latest frame's state from the motion-only
    /// visual-inertial BA, computed before the window solve.
    pub motion_only_state: Option<ImuState>,
}

/// A frame waiting for initialisation.
#[derive(Debug, Clone)]
struct PendingFrame {
    frame: CameraFrame,
    /// From the previous pending frame.
    preintegration: Option<ImuPreintegration>,
}

enum Mode {
    Initializing {
        pending: VecDeque<PendingFrame>,
        last_attempt: Option<f64>,
        stationary: bool,
        attempted: bool,
    },
    Tracking {
        window: Box<SlidingWindow>,
        previous_latest: ImuState,
    },
}

/// The monocular visual-inertial estimator (see the module docs).
pub struct Estimator {
    config: EstimatorConfig,
    params: PreintegrationParams,
    initializer: Box<dyn WindowInitializer>,
    features: FeatureManager,
    mode: Mode,
    imu: Vec<ImuSample>,
    /// Time (IMU clock) of the last accepted frame.
    last_frame_time: Option<Timestamp>,
    last_frame_t: Option<f64>,
    /// Gyroscope bias from a static start, used as the linearisation bias before initialisation.
    static_bias_gyro: Option<Vector3<f64>>,
    propagator: OutputPropagator,
    events: Vec<EstimatorEvent>,
    timings: StageTimings,
    segment: u32,
    last_keyframe: bool,
    marginalization: solvers::MarginalizationOptions,
    /// Checks of the IMU and frame streams (gaps, duplicates, order, NaN, empty frames).
    input_guard: InputGuard,
    /// Keyframes marginalised out of the window, for the global estimator.
    keyframe_output: KeyframeOutput,
    /// Verified loops tightly coupled in the window solves (off by default).
    relocalization: Relocalization,
    /// [`ExtrinsicMode::Calibrate`]: the hand-eye estimator of `q_bc`, until it has converged.
    extrinsic_rotation: Option<ExtrinsicRotationEstimator>,
    /// The frame the next hand-eye pair starts from, the IMU rotation `q_{b_ref b}` since it
    /// and the number of frames since.
    calibration_reference: Option<(CameraFrame, UnitQuaternion<f64>, usize)>,
    /// Per-frame outputs of the last frame (covariance, motion-only BA).
    last_covariance: Option<Matrix6<f64>>,
    last_motion_only: Option<ImuState>,
}

impl std::fmt::Debug for Estimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Estimator")
            .field("status", &self.status())
            .field("segment", &self.segment)
            .field("features", &self.features.len())
            .finish()
    }
}

fn ms_since(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

/// An interval between IMU samples of more than this many sample periods is bridged by
/// interpolated samples ([`Estimator::push_imu`]).
const IMU_GAP_PERIODS: i64 = 4;

/// A window that turned more than this (deg) is not stationary, whatever the accelerometer says.
const STATIC_MAX_ROTATION_DEG: f64 = 2.0;
/// Largest gyroscope standard deviation (rad/s) over a window taken as static.
const STATIC_GYRO_STD: f64 = 0.02;
/// Largest mean gyroscope rate (rad/s) accepted as a bias from a static window.
const STATIC_MAX_BIAS_GYRO: f64 = 0.1;
/// Frames between the two images of one hand-eye pair of the extrinsic-rotation calibration
/// (0.25 s at 20 Hz: consecutive images turn too little for the essential matrix to resolve the
/// rotation against 1 px of noise).
const CALIBRATION_FRAME_STRIDE: usize = 5;

/// VINS-Mono's IMU excitation: the standard deviation (m/s²) of the per-frame average specific
/// force `Δv_k / Δt_k` over the window's preintegrations (0 for fewer than 2).
fn average_accel_std<'a>(preintegrations: impl Iterator<Item = &'a ImuPreintegration>) -> f64 {
    let averages: Vec<Vector3<f64>> = preintegrations
        .filter(|p| p.sum_dt() > 0.0)
        .map(|p| p.delta_velocity() / p.sum_dt())
        .collect();
    if averages.len() < 2 {
        return 0.0;
    }
    let n = averages.len() as f64;
    let mean = averages.iter().sum::<Vector3<f64>>() / n;
    let var = averages
        .iter()
        .map(|a| (a - mean).norm_squared())
        .sum::<f64>()
        / (n - 1.0);
    var.sqrt()
}

impl Estimator {
    /// An estimator with the [`VisualInertialInitializer`].
    pub fn new(config: EstimatorConfig) -> Result<Self, EstimatorError> {
        Self::with_initializer(config, Box::<VisualInertialInitializer>::default())
    }

    /// An estimator with another initialiser (e.g. one reading the simulator's truth in tests).
    pub fn with_initializer(
        config: EstimatorConfig,
        initializer: Box<dyn WindowInitializer>,
    ) -> Result<Self, EstimatorError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if config.window_size < 2 {
            return Err(EstimatorError::InvalidConfig(format!(
                "window_size must be at least 2, got {}",
                config.window_size
            )));
        }
        for (name, v) in [
            ("focal_length", config.focal_length),
            ("pixel_sigma", config.pixel_sigma),
            ("acc_n", config.acc_n),
            ("gyr_n", config.gyr_n),
            ("acc_w", config.acc_w),
            ("gyr_w", config.gyr_w),
            ("g_norm", config.g_norm),
            ("initial_depth", config.initial_depth),
            ("max_solver_time", config.max_solver_time),
        ] {
            if !positive(v) {
                return Err(EstimatorError::InvalidConfig(format!(
                    "{name} must be finite and positive, got {v}"
                )));
            }
        }
        // The IMU's densities when given; else VINS-Mono's noise values, per sample at 200 Hz
        // (EuRoC), re-scaled to densities at that period.
        if let Some(n) = &config.imu_noise {
            for (name, v) in [
                ("imu_noise.accel_noise_density", n.accel_noise_density),
                ("imu_noise.gyro_noise_density", n.gyro_noise_density),
                ("imu_noise.accel_random_walk", n.accel_random_walk),
                ("imu_noise.gyro_random_walk", n.gyro_random_walk),
            ] {
                if !positive(v) {
                    return Err(EstimatorError::InvalidConfig(format!(
                        "{name} must be finite and positive, got {v}"
                    )));
                }
            }
        }
        let params = PreintegrationParams {
            gravity: config.gravity(),
            ..PreintegrationParams::with_noise(config.imu_noise_densities(0.005))
        };
        params
            .validate()
            .map_err(|e| EstimatorError::InvalidConfig(e.to_string()))?;
        let features = FeatureManager::new(FeatureManagerOptions {
            focal_length: config.focal_length,
            keyframe_parallax: config.keyframe_parallax,
            min_track_length: config.min_track_length,
            initial_depth: config.initial_depth,
            ..Default::default()
        });
        Ok(Self {
            params,
            initializer,
            features,
            mode: Self::initializing(),
            imu: Vec::new(),
            last_frame_time: None,
            last_frame_t: None,
            static_bias_gyro: None,
            propagator: OutputPropagator::new(params),
            events: Vec::new(),
            timings: StageTimings::default(),
            segment: 0,
            last_keyframe: true,
            // VINS-Mono: the prior's Jacobian is held at its linearisation point.
            marginalization: solvers::MarginalizationOptions {
                prior_jacobian: solvers::PriorJacobian::FirstEstimate,
                ..Default::default()
            },
            input_guard: InputGuard::default(),
            keyframe_output: KeyframeOutput::default(),
            relocalization: Relocalization::default(),
            extrinsic_rotation: (config.extrinsic_mode == ExtrinsicMode::Calibrate)
                .then(|| ExtrinsicRotationEstimator::new((&config).into())),
            calibration_reference: None,
            last_covariance: None,
            last_motion_only: None,
            config,
        })
    }

    fn initializing() -> Mode {
        Mode::Initializing {
            pending: VecDeque::new(),
            last_attempt: None,
            stationary: false,
            attempted: false,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// What the estimator is doing.
    pub fn status(&self) -> EstimatorStatus {
        match &self.mode {
            Mode::Tracking { .. } => EstimatorStatus::Tracking,
            Mode::Initializing {
                stationary: true, ..
            } => EstimatorStatus::Waiting(WaitReason::Stationary),
            Mode::Initializing {
                attempted: true, ..
            } => EstimatorStatus::Initializing,
            Mode::Initializing { .. } => EstimatorStatus::Waiting(WaitReason::FillingWindow),
        }
    }

    /// The events since the last call.
    pub fn drain_events(&mut self) -> Vec<EstimatorEvent> {
        std::mem::take(&mut self.events)
    }

    /// Per-stage timings.
    pub fn timings(&self) -> &StageTimings {
        &self.timings
    }

    /// Trajectory segment (+1 at every reset).
    pub fn segment(&self) -> u32 {
        self.segment
    }

    /// `(t, state)` of every window frame when tracking (empty otherwise).
    pub fn window_states(&self) -> Vec<(f64, ImuState)> {
        match &self.mode {
            Mode::Tracking { window, .. } => window.states().unwrap_or_default(),
            Mode::Initializing { .. } => Vec::new(),
        }
    }

    /// The camera–IMU extrinsic `T_bc` in use.
    pub fn extrinsic(&self) -> Se3 {
        match &self.mode {
            Mode::Tracking { window, .. } => window.extrinsic(),
            Mode::Initializing { .. } => self.config.t_bc,
        }
    }

    /// The camera–IMU time offset (s) in use.
    pub fn td(&self) -> f64 {
        match &self.mode {
            Mode::Tracking { window, .. } => window.td(),
            Mode::Initializing { .. } => self.config.td,
        }
    }

    fn log(&mut self, t: f64, kind: EventKind) {
        self.events.push(EstimatorEvent {
            t,
            segment: self.segment,
            kind,
        });
    }

    /// Buffers an IMU sample; returns the IMU-rate propagated state when tracking. Samples
    /// with non-finite values or not after the previous one are rejected (logged).
    pub fn push_imu(&mut self, sample: ImuSample) -> Option<ImuState> {
        let start = Instant::now();
        if let Err(issue) = self.input_guard.check_imu(&sample) {
            self.log(
                sample.time.as_seconds(),
                EventKind::InputRejected {
                    what: issue.to_string(),
                },
            );
            if issue.drops_input() {
                return None;
            }
        }
        let finite = sample
            .accel
            .iter()
            .chain(sample.gyro.iter())
            .all(|v| v.is_finite());
        let t = sample.time.as_seconds();
        if !finite {
            self.log(
                t,
                EventKind::InputRejected {
                    what: "IMU sample with non-finite values".into(),
                },
            );
            return None;
        }
        if let Some(last) = self.imu.last() {
            if sample.time <= last.time {
                self.log(
                    t,
                    EventKind::InputRejected {
                        what: format!(
                            "IMU sample at {t:.6} s not after the previous one ({:.6} s)",
                            last.time.as_seconds()
                        ),
                    },
                );
                return None;
            }
        }
        self.bridge_imu_gap(&sample);
        self.imu.push(sample);
        let out = self.propagator.push(&sample);
        self.timings.input.record(ms_since(start));
        out
    }

    /// An interval of more than [`IMU_GAP_PERIODS`] sample periods before `sample` (a dropped
    /// stretch of the IMU stream) is bridged with samples at the period of the last two,
    /// linearly interpolated between the samples around the gap, and logged. The
    /// preintegration across it then grows its covariance as `σ²·Δt` per step over the whole
    /// gap, the white-noise density the IMU model implies for that span; a single midpoint
    /// step of the gap's length would instead weigh one interpolated measurement as if it were
    /// `Δt/period` independent ones and can leave the covariance numerically indefinite.
    fn bridge_imu_gap(&mut self, sample: &ImuSample) {
        let n = self.imu.len();
        if n < 2 {
            return;
        }
        let (prev, last) = (self.imu[n - 2], self.imu[n - 1]);
        let period = last.time.as_nanos() - prev.time.as_nanos();
        let gap = sample.time.as_nanos() - last.time.as_nanos();
        if period <= 0 || gap <= IMU_GAP_PERIODS * period {
            return;
        }
        let steps = gap / period;
        let mut added = 0;
        for k in 1..steps {
            let time = Timestamp::from_nanos(last.time.as_nanos() + k * period);
            if time >= sample.time {
                break;
            }
            let s = (k * period) as f64 / gap as f64;
            self.imu.push(ImuSample {
                time,
                accel: last.accel * (1.0 - s) + sample.accel * s,
                gyro: last.gyro * (1.0 - s) + sample.gyro * s,
            });
            added += 1;
        }
        self.log(
            sample.time.as_seconds(),
            EventKind::InputRejected {
                what: format!(
                    "IMU gap of {:.1} ms bridged with {added} interpolated samples",
                    gap as f64 * 1e-6
                ),
            },
        );
    }

    /// The frame time on the IMU clock.
    fn imu_time(&self, t: f64) -> Timestamp {
        Timestamp::from_seconds(t + self.td())
    }

    fn linearization_bias(&self) -> ImuBias {
        match &self.mode {
            Mode::Tracking { window, .. } => window
                .state(window.len() - 1)
                .map(|s| s.bias)
                .unwrap_or_else(|_| ImuBias::zero()),
            Mode::Initializing { .. } => ImuBias {
                accel: Vector3::zeros(),
                gyro: self.static_bias_gyro.unwrap_or_else(Vector3::zeros),
            },
        }
    }

    /// Processes one image's feature tracks.
    pub fn push_frame(&mut self, frame: &CameraFrame) -> FrameResult {
        let start = Instant::now();
        let result = self.process_frame(frame);
        self.timings.frame_total.record(ms_since(start));
        result
    }

    fn result(&self, t: f64, is_keyframe: bool) -> FrameResult {
        let state = match &self.mode {
            Mode::Tracking { window, .. } => window.state(window.len() - 1).ok(),
            Mode::Initializing { .. } => None,
        };
        FrameResult {
            t,
            status: self.status(),
            state,
            is_keyframe,
            segment: self.segment,
            pose_covariance: state.and(self.last_covariance),
            motion_only_state: state.and(self.last_motion_only),
        }
    }

    fn process_frame(&mut self, frame: &CameraFrame) -> FrameResult {
        let t = frame.t;
        let (cleaned, issues) = self.input_guard.clean_frame(frame);
        for issue in issues {
            self.log(
                t,
                EventKind::InputRejected {
                    what: issue.to_string(),
                },
            );
        }
        if let Err(issue) = self.input_guard.check_frame(&cleaned) {
            self.log(
                t,
                EventKind::InputRejected {
                    what: issue.to_string(),
                },
            );
            if issue.drops_input() {
                return self.result(t, false);
            }
        }
        let frame = &cleaned;
        self.last_covariance = None;
        self.last_motion_only = None;
        let input_start = Instant::now();
        if !t.is_finite() || self.last_frame_t.is_some_and(|last| t <= last) {
            self.log(
                t,
                EventKind::InputRejected {
                    what: format!("image at {t:.6} s not after the previous one"),
                },
            );
            return self.result(t, false);
        }
        let time = self.imu_time(t);
        // Preintegration from the previous frame.
        let preintegration = match self.last_frame_time {
            None => None,
            Some(prev) => {
                match ImuPreintegration::between(
                    &self.imu,
                    prev,
                    time,
                    self.linearization_bias(),
                    self.params,
                ) {
                    Ok(p) => Some(p),
                    Err(e) => {
                        self.log(
                            t,
                            EventKind::InputRejected {
                                what: format!("image at {t:.3} s: no IMU to reach it ({e})"),
                            },
                        );
                        return self.result(t, false);
                    }
                }
            }
        };
        if self.last_frame_time.is_none() && self.imu.first().is_none_or(|s| s.time > time) {
            self.log(
                t,
                EventKind::InputRejected {
                    what: format!("image at {t:.3} s before the first IMU sample"),
                },
            );
            return self.result(t, false);
        }
        self.last_frame_time = Some(time);
        self.last_frame_t = Some(t);
        // Keep the IMU samples from the one at or before this frame on.
        let keep = self
            .imu
            .partition_point(|s| s.time <= time)
            .saturating_sub(1);
        self.imu.drain(..keep);
        self.timings.input.record(ms_since(input_start));

        let fm_start = Instant::now();
        let td = self.td();
        let index = match &self.mode {
            Mode::Tracking { window, .. } => window.len(),
            Mode::Initializing { pending, .. } => pending.len(),
        };
        let keyframe = self.features.add_frame(index, frame, td);
        self.last_keyframe = keyframe;
        self.timings.feature_manager.record(ms_since(fm_start));

        let tracking = matches!(self.mode, Mode::Tracking { .. });
        if tracking {
            if let Err(reason) = self.track(frame, preintegration, keyframe) {
                self.reset(t, reason);
            }
        } else {
            self.initialize_step(frame, preintegration, keyframe);
        }
        self.result(t, keyframe)
    }

    /// Before initialisation: add the frame, try to initialise, slide.
    fn initialize_step(
        &mut self,
        frame: &CameraFrame,
        preintegration: Option<ImuPreintegration>,
        keyframe: bool,
    ) {
        let t = frame.t;
        self.calibrate_extrinsic_rotation(frame, preintegration.as_ref());
        let full = self.config.window_size + 1;
        let (pending_len, due, was_stationary) = {
            let Mode::Initializing {
                pending,
                last_attempt,
                stationary,
                ..
            } = &mut self.mode
            else {
                return;
            };
            pending.push_back(PendingFrame {
                frame: frame.clone(),
                preintegration,
            });
            let due = last_attempt.is_none_or(|last| t - last >= self.config.init_retry_interval);
            (pending.len(), due, *stationary)
        };
        if pending_len < full {
            return;
        }
        // Stationary start: wait instead of trying SfM.
        let excitation = self.window_excitation();
        // The rotation test is made on the raw preintegrations, which carry the gyroscope bias
        // (EuRoC's 0.08 rad/s turns a static 0.5 s window by 2.3°): a mean rate small enough
        // to be a bias also counts as not turning (the real EuRoC start vibrates the gyroscope
        // by 0.05–0.1 rad/s per sample, so its spread cannot be the test).
        let plausible_bias = self
            .mean_gyro()
            .is_some_and(|m| m.norm() < STATIC_MAX_BIAS_GYRO);
        if excitation < self.config.min_excitation
            && (self.window_rotation_deg() < STATIC_MAX_ROTATION_DEG || plausible_bias)
        {
            if !was_stationary {
                let bias = self.static_gyro_bias();
                self.static_bias_gyro = bias.or(self.static_bias_gyro);
                self.log(
                    t,
                    EventKind::StationaryStart {
                        excitation,
                        static_bias_gyro: bias.map(|b| b.norm()),
                    },
                );
            }
            self.set_stationary(true);
        } else {
            if was_stationary {
                self.log(t, EventKind::MotionDetected { excitation });
                self.set_stationary(false);
            }
            if due && self.extrinsic_rotation.is_some() {
                if let Mode::Initializing { last_attempt, .. } = &mut self.mode {
                    *last_attempt = Some(t);
                }
                let reason = format!(
                    "waiting for the extrinsic rotation calibration ({} frame pairs)",
                    self.extrinsic_rotation.as_ref().map_or(0, |c| c.len())
                );
                self.log(t, EventKind::InitializationFailed { reason });
            } else if due {
                if let Err(reason) = self.window_parallax_check() {
                    if let Mode::Initializing { last_attempt, .. } = &mut self.mode {
                        *last_attempt = Some(t);
                    }
                    self.log(t, EventKind::InitializationFailed { reason });
                } else if self.try_initialize(t) {
                    return;
                }
            }
        }
        self.slide_pending(keyframe);
    }

    /// [`ExtrinsicMode::Calibrate`]: every [`CALIBRATION_FRAME_STRIDE`] frames, one hand-eye
    /// pair (the camera rotation between the reference frame and `frame` from the essential
    /// matrix, the IMU rotation composed from the preintegrations) goes to the
    /// [`ExtrinsicRotationEstimator`]; once it has converged, `q_bc` of the configuration is
    /// replaced (logged) and the window refines it from there.
    fn calibrate_extrinsic_rotation(
        &mut self,
        frame: &CameraFrame,
        preintegration: Option<&ImuPreintegration>,
    ) {
        let Some(calibration) = self.extrinsic_rotation.as_mut() else {
            return;
        };
        let (reference, q_b, count) = match (self.calibration_reference.take(), preintegration) {
            (Some((reference, q_b, count)), Some(pre)) => {
                (reference, q_b * pre.delta_rotation(), count + 1)
            }
            // No IMU link to the reference: start again from this frame.
            _ => {
                self.calibration_reference = Some((frame.clone(), UnitQuaternion::identity(), 0));
                return;
            }
        };
        if count < CALIBRATION_FRAME_STRIDE {
            self.calibration_reference = Some((reference, q_b, count));
            return;
        }
        self.calibration_reference = Some((frame.clone(), UnitQuaternion::identity(), 0));
        let Some(q_c) = relative_rotation(&reference, frame, &SfmOptions::default()) else {
            return;
        };
        let Some(q_bc) = calibration.push(q_c, q_b) else {
            return;
        };
        let change_deg = q_bc.angle_to(&self.config.t_bc.rotation).to_degrees();
        let (condition, pairs) = (calibration.condition(), calibration.len());
        self.config.t_bc = Se3::new(q_bc, self.config.t_bc.translation);
        self.extrinsic_rotation = None;
        self.calibration_reference = None;
        self.log(
            frame.t,
            EventKind::ExtrinsicCalibrated {
                change_deg,
                condition,
                pairs,
            },
        );
    }

    /// VINS-Mono's condition for starting on a window (`relativePose`): some pending frame shares
    /// at least `init_min_correspondences` features with the newest one at an average parallax
    /// of at least `init_min_parallax` px. Without it the features' depths, and with them the
    /// positions of the window (and the accelerometer bias against gravity), are left to the
    /// IMU alone: a window that has just left a stationary start has none, whatever the
    /// initialiser. Checked for every initialiser, before it is called.
    fn window_parallax_check(&self) -> Result<(), String> {
        let Mode::Initializing { pending, .. } = &self.mode else {
            return Ok(());
        };
        let newest = pending.len().saturating_sub(1);
        let (mut best_px, mut best_count) = (0.0f64, 0usize);
        for k in 0..newest {
            let pairs = self.features.correspondences(k, newest);
            if pairs.len() < self.config.init_min_correspondences {
                continue;
            }
            let mean = pairs
                .iter()
                .map(|(a, b)| (a.xy() - b.xy()).norm())
                .sum::<f64>()
                / pairs.len() as f64
                * self.config.focal_length;
            if mean >= self.config.init_min_parallax {
                return Ok(());
            }
            if mean > best_px {
                (best_px, best_count) = (mean, pairs.len());
            }
        }
        Err(format!(
            "not enough parallax in the window: best {best_px:.1} px over {best_count} features (needs {:.0} px over {})",
            self.config.init_min_parallax, self.config.init_min_correspondences
        ))
    }

    fn set_stationary(&mut self, value: bool) {
        if let Mode::Initializing { stationary, .. } = &mut self.mode {
            *stationary = value;
        }
    }

    fn pending_samples(&self) -> Vec<ImuSample> {
        let Mode::Initializing { pending, .. } = &self.mode else {
            return Vec::new();
        };
        pending
            .iter()
            .filter_map(|p| p.preintegration.as_ref())
            .flat_map(|p| p.samples().iter().copied())
            .collect()
    }

    fn window_excitation(&self) -> f64 {
        let Mode::Initializing { pending, .. } = &self.mode else {
            return 0.0;
        };
        average_accel_std(pending.iter().filter_map(|p| p.preintegration.as_ref()))
    }

    /// Total rotation (deg) of the pending window, `Σ |Log Δq_k|`.
    fn window_rotation_deg(&self) -> f64 {
        let Mode::Initializing { pending, .. } = &self.mode else {
            return 0.0;
        };
        pending
            .iter()
            .filter_map(|p| p.preintegration.as_ref())
            .map(|p| p.delta_rotation().angle().to_degrees())
            .sum()
    }

    /// Mean gyroscope rate over the pending window (the bias when static), if static
    /// initialisation is enabled.
    fn static_gyro_bias(&self) -> Option<Vector3<f64>> {
        if !self.config.static_initialization {
            return None;
        }
        self.quiet_gyro_mean()
    }

    /// Mean gyroscope rate over the pending window.
    fn mean_gyro(&self) -> Option<Vector3<f64>> {
        let samples = self.pending_samples();
        if samples.is_empty() {
            return None;
        }
        Some(samples.iter().map(|s| s.gyro).sum::<Vector3<f64>>() / samples.len() as f64)
    }

    /// Mean gyroscope rate over the pending window when the gyroscope is quiet (standard
    /// deviation below `STATIC_GYRO_STD`) and the mean is small enough to be a bias.
    fn quiet_gyro_mean(&self) -> Option<Vector3<f64>> {
        let samples = self.pending_samples();
        if samples.len() < 2 {
            return None;
        }
        let n = samples.len() as f64;
        let mean: Vector3<f64> = samples.iter().map(|s| s.gyro).sum::<Vector3<f64>>() / n;
        let var = samples
            .iter()
            .map(|s| (s.gyro - mean).norm_squared())
            .sum::<f64>()
            / (n - 1.0);
        // Only a quiet gyroscope is a bias measurement (a slow turn is not).
        (var.sqrt() < STATIC_GYRO_STD && mean.norm() < STATIC_MAX_BIAS_GYRO).then_some(mean)
    }

    /// Drops the oldest (keyframe) or second-newest pending frame.
    fn slide_pending(&mut self, keyframe: bool) {
        let Mode::Initializing { pending, .. } = &mut self.mode else {
            return;
        };
        if pending.len() <= self.config.window_size {
            return;
        }
        if keyframe {
            pending.pop_front();
            if let Some(first) = pending.front_mut() {
                first.preintegration = None;
            }
            self.features.remove_back();
        } else {
            let n = pending.len();
            let dropped = pending.remove(n - 2);
            if let (Some(d), Some(newest)) = (dropped, pending.back_mut()) {
                newest.preintegration = match (&d.preintegration, &newest.preintegration) {
                    (Some(a), Some(b)) => merge_preintegrations(a, b).ok(),
                    _ => None,
                };
            }
            self.features.remove_front(n - 1);
        }
    }

    /// One attempt; on success the window is built and solved once. Returns success.
    fn try_initialize(&mut self, t: f64) -> bool {
        let start = Instant::now();
        let Mode::Initializing {
            pending,
            last_attempt,
            attempted,
            ..
        } = &mut self.mode
        else {
            return false;
        };
        *last_attempt = Some(t);
        *attempted = true;
        let frames: Vec<CameraFrame> = pending.iter().map(|p| p.frame.clone()).collect();
        let mut preintegrations: Vec<ImuPreintegration> = pending
            .iter()
            .skip(1)
            .filter_map(|p| p.preintegration.clone())
            .collect();
        if preintegrations.len() + 1 != frames.len() {
            self.timings.initialization.record(ms_since(start));
            return false;
        }
        let outcome = self
            .initializer
            .initialize(&frames, &mut preintegrations, &self.config);
        let result = match outcome {
            Ok(states) if states.len() == frames.len() => {
                self.start_tracking(&frames, &states, preintegrations)
            }
            Ok(states) => Err(format!(
                "initialiser returned {} states for {} frames",
                states.len(),
                frames.len()
            )),
            Err(e) => Err(e),
        };
        self.timings.initialization.record(ms_since(start));
        match result {
            Ok(()) => {
                self.log(
                    t,
                    EventKind::Initialized {
                        frames: frames.len(),
                    },
                );
                true
            }
            Err(reason) => {
                self.log(t, EventKind::InitializationFailed { reason });
                false
            }
        }
    }

    fn start_tracking(
        &mut self,
        frames: &[CameraFrame],
        states: &[ImuState],
        preintegrations: Vec<ImuPreintegration>,
    ) -> Result<(), String> {
        let mut window = SlidingWindow::new(&self.config).map_err(|e| e.to_string())?;
        let mut pre = preintegrations.into_iter();
        for (k, (f, x)) in frames.iter().zip(states).enumerate() {
            let p = if k == 0 { None } else { pre.next() };
            window.push_frame(f.t, x, p).map_err(|e| e.to_string())?;
        }
        let poses = window.camera_poses().map_err(|e| e.to_string())?;
        self.features.triangulate(&poses);
        let latest = states[states.len() - 1];
        let pending = std::mem::replace(
            &mut self.mode,
            Mode::Tracking {
                window: Box::new(window),
                previous_latest: latest,
            },
        );
        // The first solve and marginalisation of the initialised window. If it fails the
        // window is discarded and the estimator keeps initialising over its pending frames
        // (the failure test runs before the marginalisation, so the feature manager's frame
        // indices still match them).
        let t = frames[frames.len() - 1].t;
        let result = self
            .optimize_and_slide(t, self.last_keyframe)
            .map_err(|r| r.to_string());
        if result.is_err() {
            self.mode = pending;
        }
        result
    }

    /// Tracking: add the frame, solve, check, marginalise.
    fn track(
        &mut self,
        frame: &CameraFrame,
        preintegration: Option<ImuPreintegration>,
        keyframe: bool,
    ) -> Result<(), FailureReason> {
        let Mode::Tracking { window, .. } = &mut self.mode else {
            return Ok(());
        };
        let numerical = |e: WindowError| FailureReason::Numerical(e.to_string());
        let latest = window.state(window.len() - 1).map_err(numerical)?;
        let guess = preintegration
            .as_ref()
            .map_or(latest, |p| p.predict(&latest));
        window
            .push_frame(frame.t, &guess, preintegration)
            .map_err(numerical)?;
        if self.config.motion_only_ba {
            let start = Instant::now();
            // A failed motion-only BA only means no early output for this frame.
            self.last_motion_only = window
                .motion_only_ba(&self.features)
                .ok()
                .flatten()
                .map(|r| r.state);
            self.timings.motion_only_ba.record(ms_since(start));
        }
        self.optimize_and_slide(frame.t, keyframe)
    }

    fn optimize_and_slide(&mut self, t: f64, keyframe: bool) -> Result<(), FailureReason> {
        let numerical = |e: WindowError| FailureReason::Numerical(e.to_string());
        let Mode::Tracking {
            window,
            previous_latest,
        } = &mut self.mode
        else {
            return Ok(());
        };
        let fm_start = Instant::now();
        let poses = window.camera_poses().map_err(numerical)?;
        self.features.triangulate(&poses);
        self.timings.feature_manager.record(ms_since(fm_start));

        let solve_start = Instant::now();
        let oldest_before = window.state(0).map_err(numerical)?.t_wb;
        self.relocalization
            .attach(window, &self.features)
            .map_err(numerical)?;
        let report = window.solve(&mut self.features).map_err(numerical)?;
        let gauge = if self.config.reanchor_gauge && report.usable {
            Some(window.reanchor_gauge(&oldest_before).map_err(numerical)?)
        } else {
            None
        };
        self.relocalization
            .detach(window, t, gauge.as_ref(), self.config.focal_length)
            .map_err(numerical)?;
        self.timings.solve.record(ms_since(solve_start));
        self.timings.solve_build.record(report.build_ms);
        self.timings.solve_preprocess.record(report.preprocess_ms);
        self.timings.solve_evaluation.record(report.evaluation_ms);
        self.timings.solve_linear.record(report.linear_solver_ms);
        self.timings
            .solve_iterations
            .record(report.iterations as f64);
        if !report.usable {
            return Err(FailureReason::Numerical(format!(
                "window solve unusable (cost {:.3e} → {:.3e})",
                report.initial_cost, report.final_cost
            )));
        }
        let fm_start = Instant::now();
        // The failure test counts only established features (already consistent with an
        // earlier solved window): a feature triangulated now from a short baseline (the
        // first frames of motion after a stationary start) can miss the outlier threshold
        // without the window being wrong.
        let mut established: Vec<u64> = window
            .visual
            .iter()
            .map(|(id, _)| *id)
            .filter(|id| self.features.is_established(*id))
            .collect();
        established.sort_unstable();
        let outliers = window
            .reject_outliers(&mut self.features)
            .map_err(numerical)?;
        let established_outliers = outliers
            .iter()
            .filter(|id| established.binary_search(id).is_ok())
            .count();
        self.timings.feature_manager.record(ms_since(fm_start));

        if self.config.report_covariance {
            let start = Instant::now();
            let newest = window.len() - 1;
            // A window whose covariance cannot be computed is not a failure of the estimate.
            self.last_covariance = window
                .pose_covariance(&[newest])
                .ok()
                .map(|c| c.fixed_view::<6, 6>(0, 0).into_owned());
            self.timings.covariance.record(ms_since(start));
        }
        let latest = window.state(window.len() - 1).map_err(numerical)?;
        let extrinsic = window.extrinsic();
        let failure = detect_failure(
            &self.config,
            &FailureCheck {
                tracked_features: self.features.last_track_count(),
                previous_latest: Some(previous_latest),
                latest: &latest,
                extrinsic: (&self.config.t_bc, &extrinsic),
                outliers: (established_outliers, established.len()),
            },
        );
        if let Some(reason) = failure {
            return Err(reason);
        }
        *previous_latest = latest;
        let latest_t = window.time(window.len() - 1).map_err(numerical)?;

        if window.len() > self.config.window_size {
            let marg_start = Instant::now();
            if keyframe {
                self.keyframe_output
                    .capture(window, &self.features, self.segment)
                    .map_err(numerical)?;
            }
            window
                .marginalize(
                    MarginalizationKind::for_keyframe(keyframe),
                    &mut self.features,
                    &self.marginalization,
                )
                .map_err(numerical)?;
            self.timings.marginalization.record(ms_since(marg_start));
        }
        if !outliers.is_empty() {
            self.log(
                t,
                EventKind::OutliersRemoved {
                    count: outliers.len(),
                },
            );
        }
        let prop_start = Instant::now();
        let time = self.imu_time(latest_t);
        self.propagator.restart(latest, time, &self.imu);
        self.timings.propagation.record(ms_since(prop_start));
        Ok(())
    }

    /// Back to initialisation after a failure; a new segment starts.
    fn reset(&mut self, t: f64, reason: FailureReason) {
        self.log(t, EventKind::Reset { reason });
        self.segment += 1;
        self.mode = Self::initializing();
        self.relocalization.clear();
        self.features.clear();
        self.propagator.clear();
        self.last_frame_time = None;
        self.last_frame_t = None;
    }

    /// Turns the keyframe output on or off (off by default): with it on, every keyframe
    /// marginalised out of the window is kept for [`Self::drain_keyframes`].
    pub fn set_keyframe_output(&mut self, enabled: bool) {
        self.keyframe_output.enabled = enabled;
    }

    /// The keyframes marginalised since the last call, oldest first (see
    /// [`MarginalizedKeyframe`]).
    pub fn drain_keyframes(&mut self) -> Vec<MarginalizedKeyframe> {
        self.keyframe_output.drain()
    }

    /// Sets the tightly coupled relocalisation's options (off by default; see
    /// [`crate::estimator::relocalization`]).
    pub fn set_relocalization(&mut self, options: RelocalizationOptions) {
        self.relocalization.options = options;
    }

    /// Hands a verified loop to the window: its matches enter the next window solves (see
    /// [`RelocalizationRequest`]). Returns `false` (nothing done) when the relocalisation is
    /// off, the estimator is not tracking, or the request is empty or not finite.
    pub fn relocalize(&mut self, request: RelocalizationRequest) -> bool {
        matches!(self.mode, Mode::Tracking { .. }) && self.relocalization.request(request)
    }

    /// The relocalisation results (one per window solve that used a request) since the last
    /// call.
    pub fn drain_relocalizations(&mut self) -> Vec<RelocalizationResult> {
        self.relocalization.drain()
    }

    /// The newest relocalisation result of this segment (kept across calls, cleared at a reset).
    pub fn latest_relocalization(&self) -> Option<&RelocalizationResult> {
        self.relocalization.latest()
    }

    /// Test hook: applies `teleport` (world frame) to every window state, rotating the
    /// velocities with it, and, with `drop_prior`, discards the marginal prior (which otherwise
    /// pulls a teleported window back within one solve).
    #[doc(hidden)]
    pub fn corrupt_window(&mut self, teleport: &Se3, drop_prior: bool) {
        if let Mode::Tracking { window, .. } = &mut self.mode {
            if drop_prior {
                window.drop_prior();
            }
            for k in 0..window.len() {
                if let Ok(mut x) = window.state(k) {
                    x.t_wb = *teleport * x.t_wb;
                    x.v_wb = teleport.rotation * x.v_wb;
                    let _ = window.set_state(k, &x);
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::estimator::window::tests::sim_config;
    use crate::estimator::ExtrinsicMode;
    use crate::eval::{evaluate, AlignmentMethod, EvaluationOptions, Trajectory};
    use crate::sim::{simulate, SimConfig, SimData};
    use std::sync::Arc;

    /// An initialiser reading the simulator's truth at the frame times.
    fn truth_initializer(data: Arc<SimData>) -> Box<dyn WindowInitializer> {
        Box::new(TruthInitializer(move |t| {
            data.ground_truth_at(t).map(|g| g.state)
        }))
    }

    struct Run {
        estimate: Trajectory,
        reference: Trajectory,
        events: Vec<EstimatorEvent>,
        estimator: Estimator,
        wall_s: f64,
    }

    fn run(data: &Arc<SimData>, sim: &SimConfig, corrupt_at: Option<(f64, bool)>) -> Run {
        run_with(data, sim, corrupt_at, Some(truth_initializer(data.clone())))
    }

    fn run_with(
        data: &Arc<SimData>,
        sim: &SimConfig,
        corrupt_at: Option<(f64, bool)>,
        initializer: Option<Box<dyn WindowInitializer>>,
    ) -> Run {
        let drop_prior = corrupt_at.is_some_and(|c| c.1);
        let corrupt_at = corrupt_at.map(|c| c.0);
        let config = sim_config(sim);
        let mut est = match initializer {
            Some(i) => Estimator::with_initializer(config, i).unwrap(),
            None => Estimator::new(config).unwrap(),
        };
        let seq = &data.sequence;
        let mut imu = seq.imu.iter().peekable();
        let (mut times, mut poses, mut gt_times, mut gt_poses) = (vec![], vec![], vec![], vec![]);
        let mut events = Vec::new();
        let start = Instant::now();
        let mut corrupted = false;
        for frame in &seq.frames {
            while let Some(s) = imu.next_if(|s| s.time <= Timestamp::from_seconds(frame.t)) {
                est.push_imu(*s);
            }
            if let Some(s) = imu.peek() {
                // The sample after the frame, as a real driver would have before processing.
                est.push_imu(**s);
                imu.next();
            }
            if corrupt_at.is_some_and(|t| frame.t >= t) && !corrupted {
                est.corrupt_window(
                    &Se3::new(
                        nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.0, 1.5)),
                        Vector3::new(20.0, -5.0, 3.0),
                    ),
                    drop_prior,
                );
                corrupted = true;
            }
            let r = est.push_frame(frame);
            if corrupted && frame.t < corrupt_at.unwrap_or(0.0) + 0.12 {
                let g = data.ground_truth_at(frame.t).unwrap();
                let e = r
                    .state
                    .map(|x| (x.t_wb.translation - g.state.t_wb.translation).norm());
                println!(
                    "t {:.2}: position error after the corruption {e:?}",
                    frame.t
                );
            }
            events.extend(est.drain_events());
            if let (Some(x), 0) = (r.state, r.segment) {
                times.push(frame.t);
                poses.push(x.t_wb);
                let g = data.ground_truth_at(frame.t).unwrap();
                gt_times.push(frame.t);
                gt_poses.push(g.state.t_wb);
            }
        }
        Run {
            estimate: Trajectory::new(times, poses).unwrap(),
            reference: Trajectory::new(gt_times, gt_poses).unwrap(),
            events,
            estimator: est,
            wall_s: start.elapsed().as_secs_f64(),
        }
    }

    #[test]
    fn estimator_tracks_the_simulated_figure_eight() {
        let sim = SimConfig::default();
        let data = Arc::new(simulate(&sim));
        let r = run(&data, &sim, None);
        for e in &r.events {
            println!("{e}");
        }
        assert!(r
            .events
            .iter()
            .any(|e| matches!(e.kind, EventKind::Initialized { .. })));
        assert!(!r
            .events
            .iter()
            .any(|e| matches!(e.kind, EventKind::Reset { .. })));
        assert_eq!(r.estimator.segment(), 0);
        let mut options = EvaluationOptions::default();
        options.alignment.method = AlignmentMethod::Se3;
        let eval = evaluate(&r.reference, &r.estimate, &options).unwrap();
        let length = r.reference.path_length();
        let ate = eval.ate.translation.rmse;
        println!(
            "ATE SE(3) {ate:.4} m over {length:.1} m = {:.3} %, {} poses; {:.2} s wall for {:.1} s of data ({:.1}× real time)\n{}",
            100.0 * ate / length,
            r.estimate.len(),
            r.wall_s,
            sim.duration,
            sim.duration / r.wall_s,
            r.estimator.timings()
        );
        assert!(ate < 0.005 * length, "ATE {ate} m over {length} m");
    }

    #[test]
    fn estimator_initializes_itself_and_tracks_the_figure_eight() {
        let sim = SimConfig::default();
        let data = Arc::new(simulate(&sim));
        let r = run_with(&data, &sim, None, None);
        for e in r
            .events
            .iter()
            .filter(|e| !matches!(e.kind, EventKind::OutliersRemoved { .. }))
        {
            println!("{e}");
        }
        let first = r
            .events
            .iter()
            .find(|e| matches!(e.kind, EventKind::Initialized { .. }))
            .map(|e| e.t);
        assert!(first.is_some_and(|t| t < 3.0), "initialised at {first:?}");
        assert_eq!(r.estimator.segment(), 0);
        let mut options = EvaluationOptions::default();
        options.alignment.method = AlignmentMethod::Se3;
        let eval = evaluate(&r.reference, &r.estimate, &options).unwrap();
        let length = r.reference.path_length();
        let ate = eval.ate.translation.rmse;
        println!(
            "ATE SE(3) {ate:.4} m over {length:.1} m = {:.3} %",
            100.0 * ate / length
        );
        assert!(ate < 0.003 * length, "ATE {ate} m over {length} m");
    }

    #[test]
    fn a_corrupted_window_triggers_a_reset_and_tracking_resumes() {
        let (sim, data) = simulated(8.0);
        // The window teleported by 21 m and 88°; its prior (first-estimate Jacobians) cannot
        // pull it back: a reset, then a new initialisation.
        let r = run(&data, &sim, Some((4.0, false)));
        for e in &r.events {
            println!("{e}");
        }
        let resets: Vec<_> = r
            .events
            .iter()
            .filter(|e| matches!(e.kind, EventKind::Reset { .. }))
            .collect();
        assert_eq!(resets.len(), 1, "{resets:?}");
        assert!(resets[0].t >= 4.0 && resets[0].t < 4.2);
        assert_eq!(r.estimator.segment(), 1);
        assert_eq!(r.estimator.status(), EstimatorStatus::Tracking);
    }

    /// Runs `config` on `frames` (with the sequence's IMU) from `initializer`; returns the
    /// estimator, every frame's result and the events.
    fn run_frames(
        imu: &[ImuSample],
        frames: &[CameraFrame],
        config: EstimatorConfig,
        initializer: Box<dyn WindowInitializer>,
    ) -> (Estimator, Vec<FrameResult>, Vec<EstimatorEvent>) {
        let mut est = Estimator::with_initializer(config, initializer).unwrap();
        let mut samples = imu.iter().peekable();
        let (mut results, mut events) = (Vec::new(), Vec::new());
        for frame in frames {
            let until = Timestamp::from_seconds(frame.t + est.td() + 0.006);
            while let Some(s) = samples.next_if(|s| s.time <= until) {
                est.push_imu(*s);
            }
            results.push(est.push_frame(frame));
            events.extend(est.drain_events());
        }
        (est, results, events)
    }

    /// The simulator's default scene and trajectory over `duration` s.
    fn simulated(duration: f64) -> (SimConfig, Arc<SimData>) {
        let sim = SimConfig {
            duration,
            ..Default::default()
        };
        let data = Arc::new(simulate(&sim));
        (sim, data)
    }

    /// [`run_frames`] on the whole simulated sequence, initialised from its truth.
    fn run_from_truth(
        data: &Arc<SimData>,
        config: EstimatorConfig,
    ) -> (Estimator, Vec<FrameResult>, Vec<EstimatorEvent>) {
        run_frames(
            &data.sequence.imu,
            &data.sequence.frames,
            config,
            truth_initializer(data.clone()),
        )
    }

    fn resets(events: &[EstimatorEvent]) -> usize {
        let resets: Vec<_> = events
            .iter()
            .filter(|e| matches!(e.kind, EventKind::Reset { .. }))
            .collect();
        for e in &resets {
            println!("{e}");
        }
        resets.len()
    }

    /// `T_bc` perturbed by 1.5° and (3, −2, 2) cm.
    fn perturbed(t_bc: &Se3) -> Se3 {
        Se3::new(
            t_bc.rotation
                * nalgebra::UnitQuaternion::from_scaled_axis(
                    Vector3::new(0.6, -1.0, 0.8).normalize() * 1.5_f64.to_radians(),
                ),
            t_bc.translation + Vector3::new(0.03, -0.02, 0.02),
        )
    }

    fn extrinsic_errors(estimate: &Se3, truth: &Se3) -> (f64, f64) {
        (
            estimate.rotation.angle_to(&truth.rotation).to_degrees(),
            (estimate.translation - truth.translation).norm(),
        )
    }

    #[test]
    fn extrinsic_refinement_recovers_a_perturbed_t_bc() {
        let (sim, data) = simulated(12.0);
        let config = EstimatorConfig {
            t_bc: perturbed(&sim.t_bc),
            extrinsic_mode: ExtrinsicMode::Refine,
            ..sim_config(&sim)
        };
        let (start_deg, start_m) = extrinsic_errors(&config.t_bc, &sim.t_bc);
        let (est, _, events) = run_from_truth(&data, config);
        assert_eq!(resets(&events), 0);
        let (deg, m) = extrinsic_errors(&est.extrinsic(), &sim.t_bc);
        println!("T_bc error: {start_deg:.3}° / {start_m:.4} m → {deg:.3}° / {m:.4} m");
        assert!(deg < 0.5 && m < 0.015, "{deg}° {m} m");
    }

    #[test]
    fn extrinsic_calibration_finds_q_bc_before_initialising_then_refines_it() {
        let (sim, data) = simulated(12.0);
        // VINS-Mono's `estimate_extrinsic: 2`: no rotation known, a translation guess of zero.
        let config = EstimatorConfig {
            t_bc: Se3::identity(),
            extrinsic_mode: ExtrinsicMode::Calibrate,
            ..sim_config(&sim)
        };
        let (est, _, events) = run_from_truth(&data, config);
        let calibrated = events
            .iter()
            .find(|e| matches!(e.kind, EventKind::ExtrinsicCalibrated { .. }))
            .expect("no calibration event");
        let initialized = events
            .iter()
            .find(|e| matches!(e.kind, EventKind::Initialized { .. }))
            .expect("never initialised");
        println!("{calibrated}\n{initialized}");
        assert!(calibrated.t <= initialized.t);
        assert!(
            matches!(calibrated.kind, EventKind::ExtrinsicCalibrated { change_deg, .. } if change_deg > 80.0)
        );
        assert_eq!(resets(&events), 0);
        let (deg, m) = extrinsic_errors(&est.extrinsic(), &sim.t_bc);
        println!("T_bc error after the run: {deg:.3}° / {m:.4} m");
        // Measured: the hand-eye rotation (2–3° at acceptance) is refined to 0.25°; the
        // translation, guessed as zero (0.059 m off), is not recovered in 12 s (0.070 m).
        assert!(deg < 0.5 && m < 0.1, "{deg}° {m} m");
    }

    /// Runs the 10 s figure-eight with its images stamped `td_true` early (image clock + t_d =
    /// IMU clock), estimating `t_d` from 0; the window starts at the true states at its frames'
    /// times on the IMU clock (image stamp + the configured `t_d` = 0).
    /// Returns the final `t_d` and the number of resets.
    fn estimated_time_offset(td_true: f64) -> (f64, usize) {
        estimated_time_offset_with(td_true, SimConfig::default().pixel_sigma)
    }

    /// [`estimated_time_offset`] with the simulator's pixel noise `pixel_sigma` (px).
    fn estimated_time_offset_with(td_true: f64, pixel_sigma: f64) -> (f64, usize) {
        let sim = SimConfig {
            duration: 10.0,
            pixel_sigma,
            ..Default::default()
        };
        let data = Arc::new(simulate(&sim));
        let frames: Vec<CameraFrame> = data
            .sequence
            .frames
            .iter()
            .map(|f| CameraFrame {
                t: f.t - td_true,
                ..f.clone()
            })
            .collect();
        let config = EstimatorConfig {
            estimate_td: true,
            td: 0.0,
            ..sim_config(&sim)
        };
        let truth = data.clone();
        let (est, _, events) = run_frames(
            &data.sequence.imu,
            &frames,
            config,
            Box::new(TruthInitializer(move |t: f64| {
                truth.ground_truth_at(t).map(|g| g.state)
            })),
        );
        println!("t_d {:.5} s (truth {td_true} s)", est.td());
        (est.td(), resets(&events))
    }

    #[test]
    #[ignore = "measurement: t_d estimated without pixel noise, true 0 and 5 ms (prints)"]
    fn time_offset_without_pixel_noise() {
        for td_true in [0.0, 0.005] {
            let (td, resets) = estimated_time_offset_with(td_true, 0.0);
            println!("no pixel noise: true {td_true}, estimated {td:.5}, resets {resets}");
        }
    }

    /// Measured (10 s figure-eight, 1 px; before → after the time-offset factor took its
    /// velocities from the track's other observations, `track_velocity`): no true offset,
    /// t_d 31.4 ms → 1.39 ms; the images' own noise in the front end's backward-difference
    /// velocities was the drift.
    #[test]
    fn time_offset_without_a_true_offset_stays_near_zero() {
        let (td, resets) = estimated_time_offset(0.0);
        assert_eq!(resets, 0);
        assert!(td.abs() < 3e-3, "t_d {td}");
    }

    /// Measured: a true 5 ms ends at 1.48 ms (1 px) and at 1.77 ms without pixel noise
    /// (`time_offset_without_pixel_noise`); with the front end's velocities 64.6 ms and
    /// 0.24 ms. One window of 11 frames without noise recovers 0.49 of 5 ms
    /// (`one_window_time_offset`): a time shift of the images is nearly absorbed by the poses
    /// (the IMU sees it only through the change of the rates over it), so on this 10 s
    /// trajectory t_d is too weakly observed to be recovered.
    #[test]
    #[ignore = "fails: a true 5 ms offset is estimated as 1.5 ms on the 10 s figure-eight (weakly \
                observable, see the doc comment)"]
    fn time_offset_is_recovered() {
        let td_true = 0.005;
        let (td, resets) = estimated_time_offset(td_true);
        assert_eq!(resets, 0);
        assert!((td - td_true).abs() < 1e-3, "t_d {td} (true {td_true})");
    }

    #[test]
    fn motion_only_ba_output_follows_the_truth_and_is_off_by_default() {
        let (sim, data) = simulated(6.0);
        let on = EstimatorConfig {
            motion_only_ba: true,
            ..sim_config(&sim)
        };
        let (est, results, _) = run_from_truth(&data, on);
        let tracking: Vec<&FrameResult> = results.iter().filter(|r| r.state.is_some()).collect();
        let with = tracking
            .iter()
            .filter(|r| r.motion_only_state.is_some())
            .count();
        let error = |x: &ImuState, t: f64| {
            (x.t_wb.translation - data.ground_truth_at(t).unwrap().state.t_wb.translation).norm()
        };
        let (mut sum_mo, mut sum_w) = (0.0, 0.0);
        for r in tracking.iter().filter(|r| r.motion_only_state.is_some()) {
            sum_mo += error(&r.motion_only_state.unwrap(), r.t);
            sum_w += error(&r.state.unwrap(), r.t);
        }
        let n = with.max(1) as f64;
        println!(
            "motion-only BA on {with} of {} tracking frames: mean position error {:.4} m (window {:.4} m)\n{}",
            tracking.len(),
            sum_mo / n,
            sum_w / n,
            est.timings()
        );
        assert!(with + 2 >= tracking.len() && with > 50);
        assert!(sum_mo / n < 1.5 * sum_w / n + 0.01);
        let (_, off, _) = run_frames(
            &data.sequence.imu,
            &data.sequence.frames[..40],
            sim_config(&sim),
            truth_initializer(data.clone()),
        );
        assert!(off.iter().all(|r| r.motion_only_state.is_none()));
    }

    /// The NEES of the latest pose of a run, whole and split into position and rotation (3
    /// dof each), and the whole pose's mean over the first and the second half of the run.
    fn nees_split(
        data: &SimData,
        results: &[FrameResult],
    ) -> ([crate::estimator::NeesSummary; 3], [f64; 2]) {
        let mut values = [Vec::new(), Vec::new(), Vec::new()];
        for r in results {
            let (Some(x), Some(c), Some(gt)) =
                (r.state, r.pose_covariance, data.ground_truth_at(r.t))
            else {
                continue;
            };
            let e = crate::estimator::pose_error(&x.t_wb, &gt.state.t_wb);
            for (k, (o, n)) in [(0, 6), (0, 3), (3, 3)].into_iter().enumerate() {
                if let Some(v) = crate::estimator::nees(
                    &nalgebra::DVector::from_column_slice(&e.as_slice()[o..o + n]),
                    &nalgebra::DMatrix::from_fn(n, n, |i, j| c[(o + i, o + j)]),
                ) {
                    values[k].push(v);
                }
            }
        }
        let half = values[0].len() / 2;
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        (
            [
                crate::estimator::NeesSummary::new(&values[0], 6),
                crate::estimator::NeesSummary::new(&values[1], 3),
                crate::estimator::NeesSummary::new(&values[2], 3),
            ],
            [mean(&values[0][..half]), mean(&values[0][half..])],
        )
    }

    /// Measured (8 s figure-eight, truth initialisation; NEES of the latest pose, 6 dof, mean;
    /// position and rotation alone, 3 dof each):
    ///
    /// | setting | pose (1st / 2nd half) | position | rotation |
    /// |---|---|---|---|
    /// | `sim_config` (IMU noise ×2, Cauchy) | 13.8 (15.2 / 12.5) | 8.0 | 13.0 |
    /// | exact noise, no loss | 19.8 (29.6 / 10.1) | 8.7 | 14.2 |
    /// | exact noise, no loss, 30 iterations | 21.7 (34.0 / 9.6) | 6.9 | 14.8 |
    /// | exact noise, no loss, true `b_a` at init | 19.8 (identical) | 8.7 | 14.2 |
    ///
    /// | `sim_config`, `count_anchor_noise` | 6.18 (7.45 / 4.92) | 2.83 | 5.45 |
    /// | exact noise, no loss, `count_anchor_noise` | 10.7 (16.4 / 5.03) | 4.26 | 7.99 |
    ///
    /// Not the iteration budget, not the IMU noise (inflating it ×2 leaves 13.8), no outliers in
    /// the simulator, and no growth over time (the second half is better): the over-confidence
    /// is largest right after initialisation, mostly in rotation. Its main cause is the
    /// anchored factor's exact anchor observation (`window_nees_with_exact_anchor_observations`:
    /// a window's NEES / dof 1.80 with noisy anchors, 0.88 with noise-free ones);
    /// `count_anchor_noise` weights the residuals for it.
    #[test]
    #[ignore = "measurement: the NEES of the latest pose on the simulator by setting (prints)"]
    fn nees_of_the_latest_pose_by_setting() {
        let (sim, data) = simulated(8.0);
        let exact = EstimatorConfig {
            report_covariance: true,
            imu_noise: Some(sim.imu_noise),
            pixel_sigma: sim.pixel_sigma,
            visual_loss: crate::estimator::VisualLoss::None,
            ..sim_config(&sim)
        };
        let truth = data.clone();
        let truth_with_accel_bias = move || -> Box<dyn WindowInitializer> {
            let truth = truth.clone();
            Box::new(
                move |frames: &[CameraFrame], _: &mut [ImuPreintegration], _: &EstimatorConfig| {
                    frames
                        .iter()
                        .map(|f| {
                            truth
                                .ground_truth_at(f.t)
                                .map(|g| g.state)
                                .ok_or_else(String::new)
                        })
                        .collect::<Result<Vec<ImuState>, String>>()
                },
            )
        };
        let settings: Vec<(&str, EstimatorConfig, Box<dyn WindowInitializer>)> = vec![
            (
                "sim_config (IMU noise x2, Cauchy)",
                EstimatorConfig {
                    report_covariance: true,
                    ..sim_config(&sim)
                },
                truth_initializer(data.clone()),
            ),
            (
                "sim_config, count_anchor_noise",
                EstimatorConfig {
                    report_covariance: true,
                    count_anchor_noise: true,
                    ..sim_config(&sim)
                },
                truth_initializer(data.clone()),
            ),
            (
                "exact noise, no loss",
                exact.clone(),
                truth_initializer(data.clone()),
            ),
            (
                "exact noise, no loss, count_anchor_noise",
                EstimatorConfig {
                    count_anchor_noise: true,
                    ..exact.clone()
                },
                truth_initializer(data.clone()),
            ),
            (
                "exact noise, no loss, 30 iterations",
                EstimatorConfig {
                    max_num_iterations: 30,
                    ..exact.clone()
                },
                truth_initializer(data.clone()),
            ),
            (
                "exact noise, no loss, true b_a at init",
                exact.clone(),
                truth_with_accel_bias(),
            ),
            (
                "exact noise, no loss, true b_a, 30 iterations",
                EstimatorConfig {
                    max_num_iterations: 30,
                    ..exact.clone()
                },
                truth_with_accel_bias(),
            ),
        ];
        for (name, config, initializer) in settings {
            let (_, results, events) = run_frames(
                &data.sequence.imu,
                &data.sequence.frames,
                config,
                initializer,
            );
            let ([pose, position, rotation], halves) = nees_split(&data, &results);
            println!(
                "{name:48}: resets {}, NEES pose mean {:.2} median {:.2} ({:.0} % in the 95 % band; halves {:.2} / {:.2}), position mean {:.2}, rotation mean {:.2}",
                resets(&events),
                pose.mean,
                pose.median,
                100.0 * pose.fraction_in_band_95,
                halves[0],
                halves[1],
                position.mean,
                rotation.mean
            );
        }
    }

    #[test]
    fn estimator_reports_the_nees_of_its_latest_pose() {
        let (sim, data) = simulated(4.0);
        let config = EstimatorConfig {
            report_covariance: true,
            ..sim_config(&sim)
        };
        let (est, results, _) = run_from_truth(&data, config);
        let values: Vec<f64> = results
            .iter()
            .filter_map(|r| {
                let (x, c) = (r.state?, r.pose_covariance?);
                let gt = data.ground_truth_at(r.t)?.state;
                let e = crate::estimator::pose_error(&x.t_wb, &gt.t_wb);
                crate::estimator::nees(
                    &nalgebra::DVector::from_column_slice(e.as_slice()),
                    &nalgebra::DMatrix::from_column_slice(6, 6, c.as_slice()),
                )
            })
            .collect();
        let summary = crate::estimator::NeesSummary::new(&values, 6);
        println!("{summary:?}\n{}", est.timings());
        // Sanity only. Measured on this 4 s run: mean 15.2 for 6 dof (χ²₆ mean 6), and about
        // 115 with `reanchor_gauge`: the window's covariance is over-confident.
        assert!(summary.count > 40, "{summary:?}");
        assert!(summary.mean > 0.3 && summary.mean < 1000.0, "{summary:?}");
    }
}
