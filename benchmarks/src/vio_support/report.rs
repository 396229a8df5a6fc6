//! The `vio` report: evaluation of a run against the ground truth (ATE after SE(3), 4-DoF and
//! Sim(3) alignment, RPE, rpg sub-trajectory errors), timings, the JSON document and the
//! plots.

use std::path::Path;

use serde::{Deserialize, Serialize};
use vins::dataset::Sequence;
use vins::eval::{
    evaluate, format_trajectory, AlignmentMethod, DeltaUnit, Evaluation, EvaluationOptions,
    Trajectory, TrajectoryFormat,
};

use super::driver::{StageTiming, VioRun};
use crate::traj_eval_support::{ate_over_time_svg, top_view_svg, PlotSeries, TrajEvalError};

/// Speed (m/s) of the ground truth above which the platform counts as moving (for the
/// "initialised within N s of motion" number).
pub const MOTION_SPEED_THRESHOLD: f64 = 0.1;

/// The JSON report of one run. Keys required by issue 13: `frames`, `initialized_at_s`,
/// `resets`, `ate_se3_rmse_m`, `ate_posyaw_rmse_m`, `scale_error`, `realtime_factor`,
/// `mean_solve_ms`, `mean_marginalization_ms`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VioReport {
    /// The input folder.
    pub sequence: String,
    /// Whether the feature tracks were simulated (`--simulate-tracks`).
    pub simulated_tracks: bool,
    /// Whether the window was initialised from the ground truth (`--truth-init`: the back end
    /// alone, not a VIO result).
    pub truth_initialization: bool,
    /// Rate (Hz) the frames were handed to the estimator at (VINS-Mono's `freq`; 0: every
    /// frame).
    #[serde(default)]
    pub publish_rate_hz: f64,
    /// Frames pushed.
    pub frames: usize,
    /// IMU samples pushed.
    pub imu_samples: usize,
    /// Frames in each state.
    pub frames_waiting: usize,
    /// Frames while initialising.
    pub frames_initializing: usize,
    /// Frames while tracking.
    pub frames_tracking: usize,
    /// Output poses.
    pub poses: usize,
    /// Time of the first successful initialisation (s since the sequence origin), `null` if none.
    pub initialized_at_s: Option<f64>,
    /// Time the ground truth starts moving (speed above [`MOTION_SPEED_THRESHOLD`]) (s).
    pub motion_start_s: Option<f64>,
    /// `initialized_at_s − motion_start_s` (s).
    pub initialization_delay_after_motion_s: Option<f64>,
    /// Resets (segment changes).
    pub resets: u32,
    /// Segment evaluated (the one with most poses).
    pub evaluated_segment: Option<u32>,
    /// Poses of the evaluated segment matched to the ground truth.
    pub matched_poses: Option<usize>,
    /// ATE translation RMSE after SE(3) alignment (m).
    pub ate_se3_rmse_m: Option<f64>,
    /// ATE rotation RMSE after SE(3) alignment (deg).
    pub ate_se3_rot_rmse_deg: Option<f64>,
    /// ATE translation RMSE after 4-DoF (position + yaw) alignment (m).
    pub ate_posyaw_rmse_m: Option<f64>,
    /// Sim(3) alignment scale `s`.
    pub sim3_scale: Option<f64>,
    /// `|s − 1|` of the Sim(3) alignment.
    pub scale_error: Option<f64>,
    /// Path length of the matched ground truth (m).
    pub path_length_m: Option<f64>,
    /// `ate_se3_rmse_m / path_length_m`.
    pub ate_se3_per_path_length: Option<f64>,
    /// RPE (δ = 1 m of path) translation RMSE (m), after SE(3) alignment.
    pub rpe_1m_trans_rmse_m: Option<f64>,
    /// RPE (δ = 1 m) rotation RMSE (deg).
    pub rpe_1m_rot_rmse_deg: Option<f64>,
    /// Data time (s).
    pub data_duration_s: f64,
    /// Wall time in the estimator (s).
    pub wall_s: f64,
    /// `data_duration_s / wall_s`.
    pub realtime_factor: f64,
    /// Mean window-solve time (ms), from the estimator's `solve` stage.
    pub mean_solve_ms: Option<f64>,
    /// Largest window-solve time (ms).
    pub max_solve_ms: Option<f64>,
    /// Mean marginalisation time (ms).
    pub mean_marginalization_ms: Option<f64>,
    /// Largest marginalisation time (ms).
    pub max_marginalization_ms: Option<f64>,
    /// Every stage of the estimator.
    pub stage_timings: Vec<StageTiming>,
    /// Log lines written.
    pub log_lines: usize,
}

/// The evaluations behind a report (for the plots).
#[derive(Debug, Clone)]
pub struct RunEvaluation {
    /// The ground truth as a trajectory.
    pub reference: Trajectory,
    /// SE(3)-aligned.
    pub se3: Evaluation,
    /// Position + yaw aligned.
    pub posyaw: Evaluation,
    /// Sim(3)-aligned.
    pub sim3: Evaluation,
}

/// The ground truth of `sequence` as a trajectory of body poses (`None` without ground truth).
pub fn ground_truth_trajectory(sequence: &Sequence) -> Option<Trajectory> {
    if sequence.ground_truth.len() < 2 {
        return None;
    }
    let (t, p) = sequence
        .ground_truth
        .iter()
        .map(|g| (g.t, g.state.t_wb))
        .unzip();
    Trajectory::new(t, p).ok()
}

/// The estimated poses of one segment (all segments when `segment` is `None`).
pub fn run_trajectory(run: &VioRun, segment: Option<u32>) -> Trajectory {
    let (t, p) = run
        .poses
        .iter()
        .filter(|r| segment.is_none_or(|s| r.segment == s))
        .map(|r| (r.t, r.pose))
        .unzip();
    Trajectory {
        timestamps: t,
        poses: p,
        indexed: false,
    }
}

/// The segment with the most poses.
pub fn longest_segment(run: &VioRun) -> Option<u32> {
    let mut counts: Vec<(u32, usize)> = Vec::new();
    for p in &run.poses {
        match counts.iter_mut().find(|(s, _)| *s == p.segment) {
            Some((_, n)) => *n += 1,
            None => counts.push((p.segment, 1)),
        }
    }
    counts
        .into_iter()
        .max_by_key(|&(s, n)| (n, std::cmp::Reverse(s)))
        .map(|(s, _)| s)
}

/// Time the ground truth first moves faster than [`MOTION_SPEED_THRESHOLD`].
pub fn motion_start(sequence: &Sequence) -> Option<f64> {
    sequence
        .ground_truth
        .iter()
        .find(|g| g.state.v_wb.norm() > MOTION_SPEED_THRESHOLD)
        .map(|g| g.t)
}

/// Evaluates `estimate` against `reference` with SE(3), 4-DoF and Sim(3) alignment (stamps
/// interpolated, RPE over 1 m of path).
pub fn evaluate_estimate(
    reference: &Trajectory,
    estimate: &Trajectory,
) -> Result<RunEvaluation, TrajEvalError> {
    let mut options = EvaluationOptions::default();
    options.association.interpolate = true;
    options.association.max_time_difference = 0.02;
    options.rpe.delta = 1.0;
    options.rpe.unit = DeltaUnit::Meters;
    options.sub_trajectories.distances = options
        .sub_trajectories
        .lengths(estimate_path_hint(reference, estimate));
    let with = |method| {
        let mut o = options.clone();
        o.alignment.method = method;
        evaluate(reference, estimate, &o)
    };
    Ok(RunEvaluation {
        reference: reference.clone(),
        se3: with(AlignmentMethod::Se3)?,
        posyaw: with(AlignmentMethod::PosYaw)?,
        sim3: with(AlignmentMethod::Sim3)?,
    })
}

/// Path length of the reference over the estimate's time span (the sub-trajectory lengths are
/// fractions of it).
fn estimate_path_hint(reference: &Trajectory, estimate: &Trajectory) -> f64 {
    let (Some(a), Some(b)) = (estimate.timestamps.first(), estimate.timestamps.last()) else {
        return reference.path_length();
    };
    let idx: Vec<usize> = (0..reference.len())
        .filter(|&i| reference.timestamps[i] >= *a && reference.timestamps[i] <= *b)
        .collect();
    reference.select(&idx).path_length()
}

fn stage<'a>(timings: &'a [StageTiming], names: &[&str]) -> Option<&'a StageTiming> {
    timings
        .iter()
        .find(|s| names.iter().any(|n| s.stage.eq_ignore_ascii_case(n)))
}

/// The report of `run` on `sequence` (evaluated when the sequence has ground truth and the run
/// has at least three poses). Evaluation errors leave the ATE fields `null`.
pub fn build_report(
    run: &VioRun,
    sequence: &Sequence,
    name: &str,
    simulated_tracks: bool,
) -> (VioReport, Option<RunEvaluation>) {
    let segment = longest_segment(run);
    let estimate = run_trajectory(run, segment);
    let evaluation = match ground_truth_trajectory(sequence) {
        Some(reference) if estimate.len() >= 3 => evaluate_estimate(&reference, &estimate).ok(),
        _ => None,
    };
    let motion_start_s = motion_start(sequence);
    let solve = stage(
        &run.stage_timings,
        &["solve", "optimization", "window_solve"],
    );
    let marg = stage(
        &run.stage_timings,
        &["marginalization", "marginalisation", "marginalize"],
    );
    let e = evaluation.as_ref();
    let rpe = e.and_then(|e| e.se3.rpe.as_ref());
    let report = VioReport {
        sequence: name.to_string(),
        simulated_tracks,
        truth_initialization: false,
        publish_rate_hz: 0.0,
        frames: run.frames,
        imu_samples: run.imu_samples,
        frames_waiting: run.state_frames[0],
        frames_initializing: run.state_frames[1],
        frames_tracking: run.state_frames[2],
        poses: run.poses.len(),
        initialized_at_s: run.initialized_at_s,
        motion_start_s,
        initialization_delay_after_motion_s: run
            .initialized_at_s
            .zip(motion_start_s)
            .map(|(i, m)| i - m),
        resets: run.resets,
        evaluated_segment: segment,
        matched_poses: e.map(|e| e.se3.association.matched()),
        ate_se3_rmse_m: e.map(|e| e.se3.ate.translation.rmse),
        ate_se3_rot_rmse_deg: e.map(|e| e.se3.ate.rotation.rmse),
        ate_posyaw_rmse_m: e.map(|e| e.posyaw.ate.translation.rmse),
        sim3_scale: e.map(|e| e.sim3.alignment.scale),
        scale_error: e.map(|e| (e.sim3.alignment.scale - 1.0).abs()),
        path_length_m: e.map(|e| e.se3.path_length_m),
        ate_se3_per_path_length: e
            .filter(|e| e.se3.path_length_m > 0.0)
            .map(|e| e.se3.ate.translation.rmse / e.se3.path_length_m),
        rpe_1m_trans_rmse_m: rpe.map(|r| r.translation.rmse),
        rpe_1m_rot_rmse_deg: rpe.map(|r| r.rotation.rmse),
        data_duration_s: run.data_duration_s,
        wall_s: run.wall_s,
        realtime_factor: if run.wall_s > 0.0 {
            run.data_duration_s / run.wall_s
        } else {
            0.0
        },
        mean_solve_ms: solve.map(|s| s.mean_ms),
        max_solve_ms: solve.map(|s| s.max_ms),
        mean_marginalization_ms: marg.map(|s| s.mean_ms),
        max_marginalization_ms: marg.map(|s| s.max_ms),
        stage_timings: run.stage_timings.clone(),
        log_lines: run.log.len(),
    };
    (report, evaluation)
}

fn opt(v: Option<f64>, digits: usize, unit: &str) -> String {
    v.map_or_else(|| "n/a".to_string(), |v| format!("{v:.digits$}{unit}"))
}

/// The human-readable summary printed at the end of a run.
pub fn format_report(r: &VioReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "frames {} (waiting {}, initialising {}, tracking {}), poses {}, resets {}\n",
        r.frames, r.frames_waiting, r.frames_initializing, r.frames_tracking, r.poses, r.resets
    ));
    s.push_str(&format!(
        "initialised at {} (motion starts at {}, delay {})\n",
        opt(r.initialized_at_s, 2, " s"),
        opt(r.motion_start_s, 2, " s"),
        opt(r.initialization_delay_after_motion_s, 2, " s"),
    ));
    if r.ate_se3_rmse_m.is_some() {
        s.push_str(&format!(
            "ATE SE(3) {} ({} rot), 4-DoF {}, Sim(3) scale {} (error {}), path {} ({} of path); RPE 1 m {} / {}\n",
            opt(r.ate_se3_rmse_m, 4, " m"),
            opt(r.ate_se3_rot_rmse_deg, 3, " deg"),
            opt(r.ate_posyaw_rmse_m, 4, " m"),
            opt(r.sim3_scale, 4, ""),
            opt(r.scale_error.map(|e| e * 100.0), 2, " %"),
            opt(r.path_length_m, 2, " m"),
            opt(r.ate_se3_per_path_length.map(|e| e * 100.0), 3, " %"),
            opt(r.rpe_1m_trans_rmse_m, 4, " m"),
            opt(r.rpe_1m_rot_rmse_deg, 3, " deg"),
        ));
    } else {
        s.push_str("no evaluation (no ground truth or fewer than 3 poses)\n");
    }
    s.push_str(&format!(
        "speed: {:.2} s of data in {:.3} s wall = {:.1}x real time\n",
        r.data_duration_s, r.wall_s, r.realtime_factor
    ));
    if !r.stage_timings.is_empty() {
        s.push_str("stage              count    total ms    mean ms     max ms\n");
        for t in &r.stage_timings {
            s.push_str(&format!(
                "{:<16} {:>7} {:>11.1} {:>10.3} {:>10.3}\n",
                t.stage, t.count, t.total_ms, t.mean_ms, t.max_ms
            ));
        }
    }
    s
}

/// Writes the run's poses (all segments) in TUM format.
pub fn write_tum(path: &Path, run: &VioRun) -> Result<(), TrajEvalError> {
    let text = format_trajectory(&run_trajectory(run, None), TrajectoryFormat::Tum)?;
    std::fs::write(path, text).map_err(|source| TrajEvalError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `top_view.svg` and `ate_over_time.svg` into `dir`; returns the files.
pub fn write_plots(
    dir: &Path,
    evaluation: &RunEvaluation,
    name: &str,
) -> Result<Vec<std::path::PathBuf>, TrajEvalError> {
    std::fs::create_dir_all(dir).map_err(|source| TrajEvalError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let series = [
        PlotSeries {
            label: "vio (se3)",
            evaluation: &evaluation.se3,
        },
        PlotSeries {
            label: "vio (posyaw)",
            evaluation: &evaluation.posyaw,
        },
    ];
    let top = dir.join("top_view.svg");
    top_view_svg(
        &top,
        &evaluation.reference,
        &series,
        &format!("vio top view vs ground truth: {name}"),
    )?;
    let ate = dir.join("ate_over_time.svg");
    ate_over_time_svg(&ate, &series, "vio ATE translation error over time")?;
    Ok(vec![top, ate])
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::driver::{
        run_sequence, Odometry, OdometryOutput, OdometryState, StageTiming,
    };
    use super::*;
    use factorgraph::lie::Se3;
    use factors::imu::ImuSample;
    use nalgebra::{UnitQuaternion, Vector3};
    use vins::dataset::CameraFrame;
    use vins::sim::{simulate, SimConfig};

    /// Outputs the ground truth, moved by a fixed transform and scaled, after `start`, with a
    /// reset at `reset_at`.
    struct GroundTruthOdometry {
        sequence: Sequence,
        start: f64,
        reset_at: f64,
        imu: usize,
        log: Vec<String>,
        reset_logged: bool,
    }

    impl Odometry for GroundTruthOdometry {
        fn push_imu(&mut self, _sample: ImuSample) {
            self.imu += 1;
        }
        fn push_frame(&mut self, frame: &CameraFrame) -> OdometryOutput {
            let segment = u32::from(frame.t >= self.reset_at);
            if frame.t < self.start {
                return OdometryOutput {
                    state: OdometryState::Waiting,
                    pose: None,
                    segment,
                };
            }
            if frame.t >= self.reset_at && !self.reset_logged {
                self.reset_logged = true;
                self.log.push(format!("t={:.2} reset", frame.t));
            }
            let g = self
                .sequence
                .ground_truth
                .iter()
                .min_by(|a, b| (a.t - frame.t).abs().total_cmp(&(b.t - frame.t).abs()))
                .unwrap();
            let world = Se3::new(
                UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.7)),
                Vector3::new(1.0, -2.0, 0.5),
            );
            let mut pose = world * g.state.t_wb;
            pose.translation *= 1.02;
            OdometryOutput {
                state: OdometryState::Tracking,
                pose: Some(pose),
                segment,
            }
        }
        fn drain_log(&mut self) -> Vec<String> {
            std::mem::take(&mut self.log)
        }
        fn stage_timings(&self) -> Vec<StageTiming> {
            vec![StageTiming {
                stage: "solve".into(),
                count: 3,
                total_ms: 3.0,
                mean_ms: 1.0,
                max_ms: 1.5,
            }]
        }
    }

    #[test]
    fn vio_report_of_a_ground_truth_odometry() {
        let data = simulate(&SimConfig {
            duration: 8.0,
            ..Default::default()
        });
        let seq = data.sequence;
        let mut odo = GroundTruthOdometry {
            sequence: seq.clone(),
            start: 1.0,
            reset_at: 6.0,
            imu: 0,
            log: Vec::new(),
            reset_logged: false,
        };
        let mut progress = Vec::new();
        let mut logs = 0;
        let run = run_sequence(
            &mut odo,
            &seq,
            1.0,
            &mut |p| progress.push(p.to_string()),
            &mut |_| logs += 1,
        );
        assert_eq!(run.frames, seq.frames.len());
        assert_eq!(run.imu_samples, seq.imu.len());
        assert_eq!(odo.imu, seq.imu.len());
        assert_eq!(run.resets, 1);
        assert_eq!(logs, 1);
        assert!((run.initialized_at_s.unwrap() - 1.0).abs() < 1e-9);
        assert!((8..=10).contains(&progress.len()), "{progress:?}");
        assert!(progress[2].contains("tracking"), "{}", progress[2]);
        let (report, evaluation) = build_report(&run, &seq, "sim", true);
        assert_eq!(report.evaluated_segment, Some(0));
        // Rigidly moved: SE(3) and 4-DoF leave only the 2 % scale; Sim(3) finds it.
        assert!((report.sim3_scale.unwrap() - 1.0 / 1.02).abs() < 1e-9);
        assert!((report.scale_error.unwrap() - 0.02 / 1.02).abs() < 1e-9);
        assert!(report.ate_se3_rmse_m.unwrap() > 1e-3);
        assert!(report.ate_posyaw_rmse_m.unwrap() >= report.ate_se3_rmse_m.unwrap() - 1e-12);
        assert_eq!(report.mean_solve_ms, Some(1.0));
        assert_eq!(report.mean_marginalization_ms, None);
        let json = serde_json::to_value(&report).unwrap();
        for key in [
            "frames",
            "initialized_at_s",
            "resets",
            "ate_se3_rmse_m",
            "ate_posyaw_rmse_m",
            "scale_error",
            "realtime_factor",
            "mean_solve_ms",
            "mean_marginalization_ms",
        ] {
            assert!(json.get(key).is_some(), "{key}");
        }
        let text = format_report(&report);
        assert!(text.contains("ATE SE(3)"), "{text}");
        let dir = std::env::temp_dir().join(format!("vio_report_{}", std::process::id()));
        let files = write_plots(&dir, evaluation.as_ref().unwrap(), "sim").unwrap();
        assert!(files.iter().all(|f| f.exists()));
        let tum = dir.join("traj.txt");
        write_tum(&tum, &run).unwrap();
        let back = vins::eval::read_trajectory(&tum, None).unwrap();
        assert_eq!(back.len(), run.poses.len());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
