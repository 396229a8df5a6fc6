//! The estimator behind the runner's [`Odometry`] interface, the runner's default
//! configuration for a EuRoC folder, and cropping a sequence to a time range: shared by the
//! `vio` binary and the Python binding (`factorgraph.run_vio`), so that both run the same
//! pipeline.

use std::path::Path;

use factorgraph::lie::Se3;
use nalgebra::Matrix6;
use vins::dataset::{CameraFrame, Sequence};
use vins::estimator::{read_vins_mono_config_full, Estimator, EstimatorConfig, EstimatorStatus};

use super::driver::{Odometry, OdometryOutput, OdometryState, StageTiming};
use super::loop_closure::LoopClosureRun;
use factors::imu::{ImuNoise, ImuSample, ImuState};

/// One output pose with its covariance from the window (`EstimatorConfig::report_covariance`).
#[derive(Debug, Clone)]
pub struct CovariancePose {
    /// Image time (s).
    pub t: f64,
    /// The estimated pose `T_wb`.
    pub pose: Se3,
    /// Its covariance on the pose block's tangent (δp in the world frame, δθ in the body frame).
    pub covariance: Matrix6<f64>,
    /// Trajectory segment.
    pub segment: u32,
}

/// The full optimised state of one output frame (`vio --states`): pose, speed and biases.
#[derive(Debug, Clone, Copy)]
pub struct StateRecord {
    /// Image time (s).
    pub t: f64,
    /// The latest frame's state from the window (world frame).
    pub state: ImuState,
    /// Trajectory segment.
    pub segment: u32,
}

/// Writes `records` as CSV: `t,px,py,pz,qx,qy,qz,qw,vx,vy,vz,bax,bay,baz,bgx,bgy,bgz,segment`
/// (s, m, unit quaternion `q_wb`, m/s, m/s², rad/s).
pub fn write_states(path: &std::path::Path, records: &[StateRecord]) -> std::io::Result<()> {
    use std::fmt::Write as _;
    let mut text =
        String::from("t,px,py,pz,qx,qy,qz,qw,vx,vy,vz,bax,bay,baz,bgx,bgy,bgz,segment\n");
    for r in records {
        let (p, q) = (r.state.t_wb.translation, r.state.t_wb.rotation.quaternion());
        let (v, ba, bg) = (r.state.v_wb, r.state.bias.accel, r.state.bias.gyro);
        let values = [
            r.t, p.x, p.y, p.z, q.i, q.j, q.k, q.w, v.x, v.y, v.z, ba.x, ba.y, ba.z, bg.x, bg.y,
            bg.z,
        ];
        for v in values {
            let _ = write!(text, "{v:.9},");
        }
        let _ = writeln!(text, "{}", r.segment);
    }
    std::fs::write(path, text)
}

/// [`Estimator`] as an [`Odometry`], optionally with loop closure fed by its marginalised
/// keyframes.
pub struct EstimatorOdometry {
    /// The estimator.
    pub estimator: Estimator,
    /// Loop closure on the marginalised keyframes (`vio --loop-closure`), if any.
    pub loop_closure: Option<LoopClosureRun>,
    /// The output poses that came with a covariance.
    pub covariance_poses: Vec<CovariancePose>,
    /// With [`EstimatorOdometry::record_states`]: every output frame's full state.
    pub states: Vec<StateRecord>,
    /// Whether to fill [`EstimatorOdometry::states`].
    pub record_states: bool,
    /// Log lines of the loop closure not yet drained.
    log: Vec<String>,
}

impl EstimatorOdometry {
    /// The estimator alone.
    pub fn new(estimator: Estimator) -> Self {
        Self::with_loop_closure(estimator, None)
    }

    /// The estimator with loop closure on its marginalised keyframes (turns the estimator's
    /// keyframe output on when `loop_closure` is some).
    pub fn with_loop_closure(
        mut estimator: Estimator,
        loop_closure: Option<LoopClosureRun>,
    ) -> Self {
        estimator.set_keyframe_output(loop_closure.is_some());
        if let Some(lc) = &loop_closure {
            lc.configure(&mut estimator);
        }
        Self {
            estimator,
            loop_closure,
            covariance_poses: Vec::new(),
            states: Vec::new(),
            record_states: false,
            log: Vec::new(),
        }
    }
}

/// The odometry state of an estimator status.
pub fn odometry_state(status: EstimatorStatus) -> OdometryState {
    match status {
        EstimatorStatus::Waiting(_) => OdometryState::Waiting,
        EstimatorStatus::Initializing => OdometryState::Initializing,
        EstimatorStatus::Tracking => OdometryState::Tracking,
    }
}

impl Odometry for EstimatorOdometry {
    fn imu_time_offset(&self) -> f64 {
        self.estimator.td()
    }
    fn push_imu(&mut self, sample: ImuSample) {
        // The IMU-rate propagated state is not needed by the runner.
        let _ = self.estimator.push_imu(sample);
    }

    fn push_frame(&mut self, frame: &CameraFrame) -> OdometryOutput {
        let r = self.estimator.push_frame(frame);
        if let (Some(x), Some(c)) = (r.state, r.pose_covariance) {
            self.covariance_poses.push(CovariancePose {
                t: r.t,
                pose: x.t_wb,
                covariance: c,
                segment: r.segment,
            });
        }
        if let (true, Some(state)) = (self.record_states, r.state) {
            self.states.push(StateRecord {
                t: r.t,
                state,
                segment: r.segment,
            });
        }
        if let Some(lc) = &mut self.loop_closure {
            self.log.extend(lc.process(&mut self.estimator));
            if let Some(x) = r.state {
                lc.record_live(r.t, r.segment, &x.t_wb);
            }
        }
        OdometryOutput {
            state: odometry_state(r.status),
            pose: r.state.map(|s| s.t_wb),
            segment: r.segment,
        }
    }

    fn drain_log(&mut self) -> Vec<String> {
        let mut log: Vec<String> = self
            .estimator
            .drain_events()
            .into_iter()
            .map(|e| e.to_string())
            .collect();
        log.append(&mut self.log);
        log
    }

    fn stage_timings(&self) -> Vec<StageTiming> {
        let t = self.estimator.timings();
        [
            ("input", &t.input),
            ("feature_manager", &t.feature_manager),
            ("initialization", &t.initialization),
            ("solve", &t.solve),
            ("solve_build", &t.solve_build),
            ("solve_preprocess", &t.solve_preprocess),
            ("solve_evaluation", &t.solve_evaluation),
            ("solve_linear", &t.solve_linear),
            ("iterations/solve", &t.solve_iterations),
            ("marginalization", &t.marginalization),
            ("propagation", &t.propagation),
            ("motion_only_ba", &t.motion_only_ba),
            ("covariance", &t.covariance),
            ("frame_total", &t.frame_total),
        ]
        .into_iter()
        .map(|(name, s)| StageTiming {
            stage: name.to_string(),
            count: s.count as usize,
            total_ms: s.total_ms,
            mean_ms: s.mean_ms(),
            max_ms: s.max_ms,
        })
        .collect()
    }
}

/// The factor applied to the white-noise densities (σ_a, σ_g) of a folder's `imu0/sensor.yaml`
/// in [`default_config`].
///
/// Measured, not tuned on the estimator: `factors/tests/imu_euroc.rs` preintegrates the real
/// V1_01 IMU between ground-truth states 0.1 s apart and whitens the motion residual with the
/// datasheet densities; its median is 10.2 × the χ²₉ median, i.e. the densities are 3.2 × too
/// small (the rotor vibration of the platform: at rest the accelerometer's per-sample standard
/// deviation is 15–20 × the datasheet's `σ_a/√Δt`), and with them × 3.2 held-out intervals pass
/// the χ² median test. The random walks of the datasheet fit (7.5 % of the intervals above
/// χ²₆(0.999)) and are kept.
pub const DATASHEET_WHITE_NOISE_INFLATION: f64 = 3.2;

/// The runner's configuration without a VINS-Mono file: the estimator's EuRoC defaults with
/// the sequence's `T_bc` (`cam0/sensor.yaml`) and, unless `vins_mono_noise`, the IMU noise
/// densities of its `imu0/sensor.yaml`, the white-noise ones multiplied by
/// [`DATASHEET_WHITE_NOISE_INFLATION`]. Returns the configuration and one note per choice.
pub fn default_config(
    sequence: &Sequence,
    vins_mono_noise: bool,
) -> (EstimatorConfig, Vec<String>) {
    let mut c = EstimatorConfig::default();
    let mut notes = Vec::new();
    if let Some(cam) = &sequence.camera {
        c.t_bc = cam.t_bc;
        notes.push("config: EuRoC defaults, T_bc from mav0/cam0/sensor.yaml".to_string());
    }
    match (&sequence.imu_noise, vins_mono_noise) {
        (Some(n), false) => {
            let k = DATASHEET_WHITE_NOISE_INFLATION;
            c.imu_noise = Some(ImuNoise {
                accel_noise_density: k * n.accel_noise_density,
                gyro_noise_density: k * n.gyro_noise_density,
                ..*n
            });
            notes.push(format!(
                "config: IMU noise densities from mav0/imu0/sensor.yaml, white noise × {k} for the platform's vibration (σ_a {:.3e} m/s²/√Hz, σ_g {:.3e} rad/s/√Hz, σ_ba {:.3e} m/s³/√Hz, σ_bg {:.3e} rad/s²/√Hz)",
                k * n.accel_noise_density, k * n.gyro_noise_density, n.accel_random_walk, n.gyro_random_walk
            ));
        }
        _ => {
            notes.push("config: IMU noise from VINS-Mono's acc_n, gyr_n, acc_w, gyr_w".to_string())
        }
    }
    (c, notes)
}

/// The publishing rate (Hz) of a run: `rate` when given, else the `freq` of the VINS-Mono
/// configuration file `config`, else 0 (every frame). Errors name the file or the bad rate.
pub fn publish_rate(rate: Option<f64>, config: Option<&Path>) -> Result<f64, String> {
    let file_rate = match (rate, config) {
        (None, Some(path)) => {
            read_vins_mono_config_full(path)
                .map_err(|e| e.to_string())?
                .publish_rate_hz
        }
        _ => None,
    };
    let rate = rate.or(file_rate).unwrap_or(0.0);
    if !(rate.is_finite() && rate >= 0.0) {
        return Err(format!(
            "the publishing rate (--rate) must be finite and >= 0, got {rate}"
        ));
    }
    Ok(rate)
}

/// Keeps the frames VINS-Mono's publishing rule passes at `rate` Hz
/// ([`vins::frontend::PublishRate`]; every frame for `rate ≤ 0`); the IMU is kept. Returns the
/// number of frames before.
pub fn publish_frames(sequence: &mut Sequence, rate: f64) -> usize {
    let before = sequence.frames.len();
    if rate > 0.0 {
        let mut gate = vins::frontend::PublishRate::new(rate);
        sequence.frames.retain(|f| gate.accept(f.t));
    }
    before
}

/// The part of `sequence` inside `[range[0], range[1]]` seconds (IMU, ground truth, image
/// times, feature frames).
pub fn crop_sequence(sequence: &Sequence, range: [f64; 2]) -> Sequence {
    let inside = |t: f64| t >= range[0] && t <= range[1];
    Sequence {
        imu: sequence
            .imu
            .iter()
            .filter(|s| inside(s.time.as_seconds()))
            .copied()
            .collect(),
        ground_truth: sequence
            .ground_truth
            .iter()
            .filter(|g| inside(g.t))
            .copied()
            .collect(),
        frame_times: sequence
            .frame_times
            .iter()
            .filter(|t| inside(**t))
            .copied()
            .collect(),
        frames: sequence
            .frames
            .iter()
            .filter(|f| inside(f.t))
            .cloned()
            .collect(),
        ..sequence.clone()
    }
}
