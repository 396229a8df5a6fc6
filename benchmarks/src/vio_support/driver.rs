//! Feeding a sequence to a visual-inertial odometry in time order and recording what it says.
//!
//! The runner talks to the estimator through the small [`Odometry`] trait, so that the driver,
//! the report and the plots are tested on their own (with a ground-truth "odometry" in the
//! tests) and the estimator adapter is [`EstimatorOdometry`](super::EstimatorOdometry).
//!
//! Order of the inputs: before a frame at `t`, every IMU sample up to and including the first
//! sample at or after `t` is pushed (VINS-Mono waits for an IMU sample past the image time so
//! that the interval up to the image is covered).

use std::time::Instant;

use factorgraph::lie::Se3;
use factors::imu::ImuSample;
use serde::{Deserialize, Serialize};
use vins::dataset::{CameraFrame, Sequence};

/// What the odometry is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OdometryState {
    /// Waiting: stationary, or not enough motion or parallax yet.
    Waiting,
    /// Trying to initialise.
    Initializing,
    /// Tracking: poses are output.
    Tracking,
}

impl OdometryState {
    /// Lower-case name for logs.
    pub fn name(self) -> &'static str {
        match self {
            OdometryState::Waiting => "waiting",
            OdometryState::Initializing => "initialising",
            OdometryState::Tracking => "tracking",
        }
    }
}

/// The odometry's answer to one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryOutput {
    /// State after the frame.
    pub state: OdometryState,
    /// Body pose `T_wb` of the frame, when tracking.
    pub pose: Option<Se3>,
    /// Trajectory segment (+1 at each reset).
    pub segment: u32,
}

/// Time spent in one stage of the estimator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTiming {
    /// Stage name (`input`, `initialization`, `solve`, `marginalization`, …).
    pub stage: String,
    /// Number of calls.
    pub count: usize,
    /// Total (ms).
    pub total_ms: f64,
    /// Mean (ms).
    pub mean_ms: f64,
    /// Maximum (ms).
    pub max_ms: f64,
}

/// What the runner needs from an estimator.
pub trait Odometry {
    /// One IMU sample.
    fn push_imu(&mut self, sample: ImuSample);
    /// One frame of feature tracks.
    fn push_frame(&mut self, frame: &CameraFrame) -> OdometryOutput;
    /// Log lines produced since the last call (time and kind in each line).
    fn drain_log(&mut self) -> Vec<String>;
    /// Per-stage timings so far.
    fn stage_timings(&self) -> Vec<StageTiming>;
    /// The camera–IMU time offset `t_d` (s) in use: an image stamped `t` is at `t + t_d` on the
    /// IMU clock, and the runner hands over the IMU up to there before the image.
    fn imu_time_offset(&self) -> f64 {
        0.0
    }
}

/// One output pose of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunPose {
    /// Frame time (s since the sequence origin).
    pub t: f64,
    /// `T_wb`.
    pub pose: Se3,
    /// Segment.
    pub segment: u32,
}

/// Everything a run produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VioRun {
    /// Frames pushed.
    pub frames: usize,
    /// IMU samples pushed.
    pub imu_samples: usize,
    /// Output poses, in time order.
    pub poses: Vec<RunPose>,
    /// Time of the first frame with the state `Tracking` (s), if any.
    pub initialized_at_s: Option<f64>,
    /// Time of the first frame (s).
    pub first_frame_s: Option<f64>,
    /// Number of segment changes (resets).
    pub resets: u32,
    /// State after the last frame.
    pub final_state: Option<OdometryState>,
    /// Frames spent in each state `[waiting, initialising, tracking]`.
    pub state_frames: [usize; 3],
    /// Every log line, in order.
    pub log: Vec<String>,
    /// Data time covered (s): last − first input time.
    pub data_duration_s: f64,
    /// Wall time inside the odometry calls (s).
    pub wall_s: f64,
    /// Stage timings at the end.
    pub stage_timings: Vec<StageTiming>,
}

/// A progress line, printed by the runner about once per second of data.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// Data time (s).
    pub t: f64,
    /// Frames so far.
    pub frames: usize,
    /// Frames per wall second since the previous progress line.
    pub frames_per_s: f64,
    /// Current state.
    pub state: OdometryState,
    /// Current segment.
    pub segment: u32,
    /// Latest position, if tracking.
    pub position: Option<nalgebra::Vector3<f64>>,
}

impl std::fmt::Display for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "t {:7.2} s  frames {:5}  {:7.0} frames/s  {:<12}  segment {}",
            self.t,
            self.frames,
            self.frames_per_s,
            self.state.name(),
            self.segment
        )?;
        if let Some(p) = self.position {
            write!(f, "  p = ({:7.3}, {:7.3}, {:7.3}) m", p.x, p.y, p.z)?;
        }
        Ok(())
    }
}

/// Runs `odometry` over `sequence` (IMU and frames interleaved by time; see the module docs).
/// `on_progress` is called about once per `progress_interval_s` of data, `on_log` with every
/// log line as it appears.
pub fn run_sequence(
    odometry: &mut dyn Odometry,
    sequence: &Sequence,
    progress_interval_s: f64,
    on_progress: &mut dyn FnMut(&Progress),
    on_log: &mut dyn FnMut(&str),
) -> VioRun {
    let mut run = VioRun::default();
    let imu = &sequence.imu;
    let mut next_imu = 0usize;
    let mut wall = 0.0f64;
    let mut last_segment = None;
    let mut last_progress_t = f64::NEG_INFINITY;
    let mut last_progress_frames = 0usize;
    let mut last_progress_wall = 0.0f64;
    let mut collect_log = |odometry: &mut dyn Odometry, run: &mut VioRun| {
        for line in odometry.drain_log() {
            on_log(&line);
            run.log.push(line);
        }
    };
    for frame in &sequence.frames {
        let start = Instant::now();
        let frame_imu_t = frame.t + odometry.imu_time_offset();
        while let Some(sample) = imu.get(next_imu) {
            let t = sample.time.as_seconds();
            odometry.push_imu(*sample);
            next_imu += 1;
            run.imu_samples += 1;
            if t >= frame_imu_t {
                break;
            }
        }
        let out = odometry.push_frame(frame);
        wall += start.elapsed().as_secs_f64();
        collect_log(odometry, &mut run);
        run.frames += 1;
        run.first_frame_s.get_or_insert(frame.t);
        run.final_state = Some(out.state);
        run.state_frames[match out.state {
            OdometryState::Waiting => 0,
            OdometryState::Initializing => 1,
            OdometryState::Tracking => 2,
        }] += 1;
        if let Some(prev) = last_segment {
            if out.segment != prev {
                run.resets += out.segment.saturating_sub(prev).max(1);
            }
        }
        last_segment = Some(out.segment);
        if out.state == OdometryState::Tracking {
            run.initialized_at_s.get_or_insert(frame.t);
            if let Some(pose) = out.pose {
                run.poses.push(RunPose {
                    t: frame.t,
                    pose,
                    segment: out.segment,
                });
            }
        }
        if frame.t - last_progress_t >= progress_interval_s {
            let dw = wall - last_progress_wall;
            let df = run.frames - last_progress_frames;
            on_progress(&Progress {
                t: frame.t,
                frames: run.frames,
                frames_per_s: if dw > 0.0 { df as f64 / dw } else { 0.0 },
                state: out.state,
                segment: out.segment,
                position: out
                    .pose
                    .filter(|_| out.state == OdometryState::Tracking)
                    .map(|p| p.translation),
            });
            last_progress_t = frame.t;
            last_progress_frames = run.frames;
            last_progress_wall = wall;
        }
    }
    // The IMU after the last frame.
    let start = Instant::now();
    for sample in &imu[next_imu.min(imu.len())..] {
        odometry.push_imu(*sample);
        run.imu_samples += 1;
    }
    wall += start.elapsed().as_secs_f64();
    collect_log(odometry, &mut run);
    let first = [
        imu.first().map(|s| s.time.as_seconds()),
        sequence.frames.first().map(|f| f.t),
    ]
    .into_iter()
    .flatten()
    .fold(f64::INFINITY, f64::min);
    let last = [
        imu.last().map(|s| s.time.as_seconds()),
        sequence.frames.last().map(|f| f.t),
    ]
    .into_iter()
    .flatten()
    .fold(f64::NEG_INFINITY, f64::max);
    run.data_duration_s = if last > first { last - first } else { 0.0 };
    run.wall_s = wall;
    run.stage_timings = odometry.stage_timings();
    run
}
