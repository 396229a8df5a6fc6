//! `vio`: run the visual-inertial estimator on a EuRoC folder (IMU + feature tracks), write the
//! trajectory, and evaluate it against the ground truth.
//!
//! ```text
//! cargo run --release -p benchmarks --bin vio -- <EuRoC folder> [--config FILE] [--out traj.txt]
//!     [--json FILE] [--plot DIR] [--simulate-tracks [--seed N] [--write-tracks DIR]
//!     [--outlier-fraction F] [--pixel-noise PX] [--track-length MIN,MAX] [--features N]]
//!     [--time-range A,B] [--max-solver-time S] [--threads N] [--truth-init] [--vins-mono-noise]
//!     [--nees] [--gauge-reanchoring] [--refine-extrinsic] [--estimate-td] [--states FILE]
//!     [--max-iterations N] [--imu-noise-scale K] [--imu-walk-scale K] [--gyro-walk-scale K]
//!     [--pixel-sigma PX] [--count-anchor-noise] [--rate HZ]
//!     [--quiet] [--loop-closure [--vocabulary FILE] [--brief-pattern FILE] [--load-map FILE]
//!     [--save-map FILE] [--no-window-relocalization]]
//! ```
//!
//! Without `--config` the IMU is weighted with the folder's `imu0/sensor.yaml` densities, the
//! white-noise ones × 3.2 (`vio_support::DATASHEET_WHITE_NOISE_INFLATION`, measured against the
//! ground truth); `--imu-noise-scale` / `--imu-walk-scale` multiply the densities in use.
//! `--states` writes every output frame's full state (p, q, v, b_a, b_g) for error analyses.
//!
//! `--rate HZ` hands the estimator frames at VINS-Mono's publishing rule for `freq` = HZ
//! (`vins::frontend::PublishRate`; the frames in between are dropped, the IMU is kept). Without
//! it the rate is the `freq` of `--config` (10 in VINS-Mono's EuRoC files), else every frame;
//! the JSON reports it as `publish_rate_hz`.
//!
//! `--loop-closure` runs the global estimator (`vins::loop_closure`, see
//! `benchmarks::vio_support::loop_closure`) on the keyframes the estimator marginalises, with
//! the folder's cam0 images, and reports loops and the loop-corrected ATE
//! (`ate_se3_rmse_m_loop`, …); `--out` then also writes `<out>_loop.txt`. Verified loops also
//! enter the estimator's window as relocalisation residuals (`window_relocalizations`,
//! `first_window_relocalization_s`) unless `--no-window-relocalization`; the live output
//! corrected with the window's drift is evaluated (`ate_se3_rmse_m_live`, …) and written to
//! `<out>_live.txt`.
//!
//! `--nees` computes the covariance of the latest pose from the window after every solve and
//! reports its NEES against the ground truth (`nees_latest_pose` in the JSON: mean, median and
//! the fraction inside the two-sided 95 % χ²₆ band; `nees_latest_position` and
//! `nees_latest_rotation` the same for its position and its rotation alone, 3 dof each). With `--truth-init` the estimate is in the
//! ground truth's frame; otherwise each segment is aligned to the ground truth by the yaw and
//! position of its first output pose (the 4-DOF gauge fixed at initialisation).
//!
//! The folder is read with `vins::dataset::read_euroc` (`mav0/imu0`, `mav0/features0`, ground
//! truth, `cam0/sensor.yaml`). `--simulate-tracks` replaces the feature tracks by
//! `vins::sim::replay_euroc`: the recorded IMU and ground truth, with tracks simulated through
//! the folder's cam0 calibration (1 px noise, 5 % outlier tracks, 5–40 frame tracks, 150
//! features). A folder with cam0 images but no `features0/` is tracked first by the image front
//! end (`vins::frontend::track_euroc_camera`, VINS-Mono's feature tracker). Without `--config` the estimator uses its EuRoC defaults with the folder's
//! `T_bc` and the IMU noise densities of its `imu0/sensor.yaml` (`--vins-mono-noise`: VINS-Mono's
//! per-sample values instead); `--config` reads VINS-Mono's own YAML (its unknown keys are listed).

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use benchmarks::vio_support::loop_closure::{LoopClosureRun, LoopClosureSettings};
use benchmarks::vio_support::CovariancePose;
use benchmarks::vio_support::{
    build_report, crop_sequence, default_config, format_report, publish_frames, publish_rate,
    run_sequence, write_plots, write_states, write_tum, EstimatorOdometry, VioRun,
};
use clap::Parser;
use factorgraph::lie::Se3;
use factors::imu::ImuState;
use nalgebra::{DMatrix, DVector, Matrix6};
use vins::dataset::{read_euroc, write_euroc, CameraFrame, GroundTruthState, Sequence};
use vins::estimator::{
    gauge_correction, nees, pose_error, read_vins_mono_config_full, Estimator, EstimatorConfig,
    NeesSummary, TruthInitializer, WindowInitializer,
};
use vins::frontend::{track_euroc_camera, TrackerOptions};
use vins::sim::{interpolate_ground_truth, replay_euroc, ReplayConfig};

#[derive(Parser, Debug)]
#[command(
    name = "vio",
    about = "Run the sliding-window visual-inertial estimator on a EuRoC folder (IMU + feature \
             tracks in mav0/features0, or the image front end on mav0/cam0 when there are none, or simulated tracks along the ground truth with \
             --simulate-tracks); print progress, write the trajectory (TUM), and evaluate it \
             against the ground truth (ATE SE(3) / 4-DoF, Sim(3) scale, RPE) with JSON and SVG \
             plots."
)]
struct Args {
    /// The EuRoC folder (the one containing `mav0/`).
    folder: PathBuf,
    /// VINS-Mono configuration file (OpenCV YAML, e.g. VINS-Mono's euroc_config.yaml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the trajectory (TUM: t x y z qx qy qz qw; all segments) here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write every output frame's full state (CSV: t, p_wb, q_wb, v_wb, b_a, b_g, segment) here.
    #[arg(long)]
    states: Option<PathBuf>,
    /// Write the JSON report here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write SVG plots (top view, ATE over time) into this folder.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Simulate the feature tracks from the ground truth and cam0 calibration (real IMU).
    #[arg(long)]
    simulate_tracks: bool,
    /// Hand frames to the estimator at this rate (Hz), as VINS-Mono's feature tracker
    /// publishes at `freq` (10 Hz in its EuRoC configuration); 0 hands over every frame.
    /// The frames in between are dropped with their tracks; the IMU is kept. Default: the
    /// `freq` of `--config` when it has one, else every frame.
    #[arg(long)]
    rate: Option<f64>,
    /// Seed of the simulated tracks.
    #[arg(long, default_value_t = 13)]
    seed: u64,
    /// Write the sequence with the simulated tracks (EuRoC layout) into this folder.
    #[arg(long)]
    write_tracks: Option<PathBuf>,
    /// Only use the data in `[A, B]` seconds since the first IMU sample.
    #[arg(long, value_delimiter = ',')]
    time_range: Vec<f64>,
    /// Fraction of outlier tracks of the simulated tracks.
    #[arg(long, default_value_t = 0.05)]
    outlier_fraction: f64,
    /// Track lengths `MIN,MAX` (frames) of the simulated tracks.
    #[arg(long, value_delimiter = ',', default_values_t = [5, 40])]
    track_length: Vec<usize>,
    /// Features per frame of the simulated tracks.
    #[arg(long, default_value_t = 150)]
    features: usize,
    /// Pixel noise of the simulated tracks (px).
    #[arg(long, default_value_t = 1.0)]
    pixel_noise: f64,
    /// Wall-time budget of one window solve (s) instead of the configuration's (e.g. a large
    /// value under valgrind, where the default 0.04 s would cut every solve short).
    #[arg(long)]
    max_solver_time: Option<f64>,
    /// Solver threads (1: deterministic).
    #[arg(long)]
    threads: Option<usize>,
    /// Initialise the window from the ground truth instead of SfM + visual-inertial alignment
    /// (measures the back end alone; not a VIO result).
    #[arg(long)]
    truth_init: bool,
    /// With `--truth-init`: also take the accelerometer bias from the ground truth (by default
    /// it starts at zero, as VINS-Mono's initialiser leaves it).
    #[arg(long)]
    truth_accel_bias: bool,
    /// Print only the summary (no progress or log lines).
    #[arg(long)]
    quiet: bool,
    /// Without `--config`: weight the IMU with VINS-Mono's `acc_n, gyr_n, acc_w, gyr_w` of the
    /// defaults instead of the noise densities of the folder's `imu0/sensor.yaml`.
    #[arg(long)]
    vins_mono_noise: bool,
    /// Run loop closure (place recognition + 4-DOF pose graph) on the marginalised keyframes
    /// with the folder's cam0 images.
    #[arg(long)]
    loop_closure: bool,
    /// With `--loop-closure`: vocabulary file (default: trained on the folder's images).
    #[arg(long)]
    vocabulary: Option<PathBuf>,
    /// With `--loop-closure`: VINS-Mono's brief_pattern.yml (default: our generated pattern).
    #[arg(long)]
    brief_pattern: Option<PathBuf>,
    /// With `--loop-closure`: a saved map to relocalise against.
    #[arg(long)]
    load_map: Option<PathBuf>,
    /// With `--loop-closure`: save the map here at the end.
    #[arg(long)]
    save_map: Option<PathBuf>,
    /// With `--loop-closure`: keep verified loops out of the estimator's window (pose graph
    /// only; by default their matches also enter the window solves, tightly coupled).
    #[arg(long)]
    no_window_relocalization: bool,
    /// Report the NEES of the latest pose against the ground truth (computes the window's
    /// covariance after every solve).
    #[arg(long)]
    nees: bool,
    /// Re-anchor the window's yaw and position after each solve (VINS-Mono's `double2vector`;
    /// off by default, see `EstimatorConfig::reanchor_gauge`).
    #[arg(long)]
    gauge_reanchoring: bool,
    /// Estimate the camera–IMU extrinsic in the window from the configured guess (VINS-Mono's
    /// `estimate_extrinsic: 1`).
    #[arg(long)]
    refine_extrinsic: bool,
    /// Estimate the camera–IMU time offset online (`estimate_td: 1`).
    #[arg(long)]
    estimate_td: bool,
    /// Iteration budget of one window solve instead of the configuration's (VINS-Mono: 8).
    #[arg(long)]
    max_iterations: Option<usize>,
    /// Multiply the IMU white-noise densities (σ_a, σ_g) of the configuration by this factor.
    /// Without `--config` they already are the folder's datasheet values × 3.2
    /// (`DATASHEET_WHITE_NOISE_INFLATION`): 0.3125 gives the datasheet values.
    #[arg(long)]
    imu_noise_scale: Option<f64>,
    /// Multiply the IMU bias random-walk densities (σ_ba, σ_bg) of the configuration by this
    /// factor.
    #[arg(long)]
    imu_walk_scale: Option<f64>,
    /// Multiply the gyroscope bias random-walk density (σ_bg) alone by this factor (on top of
    /// `--imu-walk-scale`).
    #[arg(long)]
    gyro_walk_scale: Option<f64>,
    /// The estimator's feature noise (px, `EstimatorConfig::pixel_sigma`) instead of the
    /// configuration's (VINS-Mono: 1.5; the simulated tracks have `--pixel-noise`, 1 px).
    #[arg(long)]
    pixel_sigma: Option<f64>,
    /// Weight the projection residuals for the anchor observation's noise as well
    /// (`EstimatorConfig::count_anchor_noise`).
    #[arg(long)]
    count_anchor_noise: bool,
}

/// The NEES of every pose of `poses` against the ground truth (see the module docs for the
/// frame): `aligned = false` compares in the ground truth's frame, `true` aligns each segment by
/// the yaw and position of its first pose.
fn nees_summary(
    poses: &[CovariancePose],
    ground_truth: &[GroundTruthState],
    aligned: bool,
) -> [NeesSummary; 3] {
    let mut values = [Vec::with_capacity(poses.len()), Vec::new(), Vec::new()];
    let mut alignment: Option<(u32, Se3)> = None;
    for p in poses {
        let Some(reference) = interpolate_ground_truth(ground_truth, p.t) else {
            continue;
        };
        let g = match alignment {
            _ if !aligned => Se3::identity(),
            Some((segment, g)) if segment == p.segment => g,
            _ => {
                let g = gauge_correction(&reference, &p.pose);
                alignment = Some((p.segment, g));
                g
            }
        };
        // δp is in the world frame: rotated with the alignment; δθ (body) is not.
        let mut rotate = Matrix6::identity();
        rotate
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(g.rotation.to_rotation_matrix().matrix());
        let c = rotate * p.covariance * rotate.transpose();
        let e = pose_error(&(g * p.pose), &reference);
        // The whole pose (6 dof), its position (3) and its rotation (3) on their own.
        for (k, (offset, n)) in [(0, 6), (0, 3), (3, 3)].into_iter().enumerate() {
            if let Some(v) = nees(
                &DVector::from_column_slice(&e.as_slice()[offset..offset + n]),
                &DMatrix::from_fn(n, n, |i, j| c[(offset + i, offset + j)]),
            ) {
                values[k].push(v);
            }
        }
    }
    [
        NeesSummary::new(&values[0], 6),
        NeesSummary::new(&values[1], 3),
        NeesSummary::new(&values[2], 3),
    ]
}

/// An initialiser that reads the ground truth at the frame times (`--truth-init`: the back end
/// alone, not a VIO result). The accelerometer bias starts at zero, as VINS-Mono's
/// initialisation ignores it; the gyroscope bias and velocity are the ground truth's.
fn truth_initializer(
    ground_truth: Vec<GroundTruthState>,
    accel_bias: bool,
) -> Box<dyn WindowInitializer> {
    let truth = move |t: f64| {
        let pose = interpolate_ground_truth(&ground_truth, t)?;
        let i = ground_truth
            .partition_point(|g| g.t < t)
            .min(ground_truth.len().checked_sub(1)?);
        let g = &ground_truth[i];
        ((g.t - t).abs() <= 0.1).then_some(ImuState {
            t_wb: pose,
            ..g.state
        })
    };
    if !accel_bias {
        return Box::new(TruthInitializer(truth));
    }
    Box::new(
        move |frames: &[CameraFrame],
              _: &mut [factors::imu::ImuPreintegration],
              _: &EstimatorConfig| {
            frames
                .iter()
                .map(|f| truth(f.t).ok_or_else(|| format!("no ground truth at {:.3} s", f.t)))
                .collect::<Result<Vec<ImuState>, String>>()
        },
    )
}

fn emit(quiet: bool, text: &str) {
    if !quiet {
        let _ = writeln!(std::io::stdout().lock(), "{text}");
    }
}

/// Reads the folder's data and hands back the frames published at `rate` Hz (0: every frame):
/// without feature tracks on disk the front end runs and publishes at that rate itself, else
/// the recorded or simulated frames are thinned by the same rule.
fn load(args: &Args, rate: f64) -> Result<Sequence, String> {
    let mut published = false;
    let mut sequence = read_euroc(&args.folder).map_err(|e| e.to_string())?;
    let range = match args.time_range.as_slice() {
        [a, b] if a < b => Some([*a, *b]),
        [] => None,
        _ => return Err("--time-range needs A,B with A < B".into()),
    };
    if args.simulate_tracks {
        if !sequence.frames.is_empty() {
            emit(
                args.quiet,
                "note: the folder has feature tracks; --simulate-tracks replaces them",
            );
        }
        let config = ReplayConfig {
            seed: args.seed,
            time_range: range,
            outlier_fraction: args.outlier_fraction,
            pixel_sigma: args.pixel_noise,
            features_per_frame: args.features,
            track_length: match args.track_length.as_slice() {
                [a, b] => [*a, *b],
                _ => return Err("--track-length needs MIN,MAX".into()),
            },
            ..ReplayConfig::default()
        };
        let data = replay_euroc(&sequence, &config).map_err(|e| e.to_string())?;
        let outliers = data.tracks.iter().filter(|t| t.outlier).count();
        let mean_len = data.tracks.iter().map(|t| t.length).sum::<usize>() as f64
            / data.tracks.len().max(1) as f64;
        let mean_features = data
            .sequence
            .frames
            .iter()
            .map(|f| f.observations.len())
            .sum::<usize>() as f64
            / data.sequence.frames.len().max(1) as f64;
        emit(
            args.quiet,
            &format!(
                "simulated tracks: {} frames at {} Hz, {:.1} features/frame, {} tracks (mean length {:.1} frames, {} outlier tracks = {:.1} %), seed {}",
                data.sequence.frames.len(),
                config.camera_rate,
                mean_features,
                data.tracks.len(),
                mean_len,
                outliers,
                100.0 * outliers as f64 / data.tracks.len().max(1) as f64,
                args.seed
            ),
        );
        if let Some(dir) = &args.write_tracks {
            write_euroc(dir, &data.sequence).map_err(|e| e.to_string())?;
            emit(args.quiet, &format!("wrote {}", dir.display()));
        }
        sequence = data.sequence;
    } else {
        if sequence.frames.is_empty() {
            let has_images = args.folder.join("mav0/cam0/data").is_dir();
            if !has_images {
                return Err(format!(
                    "{}: no feature tracks (mav0/features0/data.csv) and no images (mav0/cam0/data); \
                     pass --simulate-tracks to replay the recorded IMU and ground truth with \
                     simulated tracks",
                    args.folder.display()
                ));
            }
            // No tracks on disk: run the image front end (VINS-Mono's feature tracker) on cam0;
            // it tracks every image and publishes at `--rate` (VINS-Mono's `freq`).
            let started = Instant::now();
            published = true;
            sequence.frames = track_euroc_camera(
                &args.folder,
                "cam0",
                sequence.time_origin_ns,
                TrackerOptions {
                    publish_rate_hz: rate,
                    ..TrackerOptions::default()
                },
            )
            .map_err(|e| e.to_string())?;
            emit(
                args.quiet,
                &format!(
                    "front end: tracked {} cam0 images in {:.2} s",
                    sequence.frames.len(),
                    started.elapsed().as_secs_f64()
                ),
            );
        }
        if let Some(r) = range {
            sequence = crop_sequence(&sequence, r);
        }
    }
    Ok(if published {
        sequence
    } else {
        publish(sequence, rate, args.quiet)
    })
}

/// The IMU sample period (s) VINS-Mono's per-sample noise values are converted at (EuRoC: 200 Hz).
const IMU_PERIOD_S: f64 = 0.005;

/// Keeps the frames VINS-Mono's publishing rule passes at `rate` Hz (every frame for 0).
fn publish(mut sequence: Sequence, rate: f64, quiet: bool) -> Sequence {
    let before = publish_frames(&mut sequence, rate);
    if rate > 0.0 {
        emit(
            quiet,
            &format!(
                "publish rate {rate} Hz: {} of {before} frames go to the estimator",
                sequence.frames.len(),
            ),
        );
    }
    sequence
}

/// The estimator's configuration.
fn configuration(args: &Args, sequence: &Sequence) -> Result<EstimatorConfig, String> {
    let mut config = match &args.config {
        Some(path) => {
            let full = read_vins_mono_config_full(path).map_err(|e| e.to_string())?;
            let parts: Vec<String> = full
                .not_used
                .iter()
                .map(|(k, p)| format!("{} ({})", k.key, p.name()))
                .collect();
            emit(
                args.quiet,
                &format!(
                    "config {}: {} keys used; not used by the estimator: {}",
                    path.display(),
                    full.used.len(),
                    if parts.is_empty() {
                        "none".into()
                    } else {
                        parts.join(", ")
                    }
                ),
            );
            for w in &full.warnings {
                eprintln!("warning: {w}");
            }
            if !full.unknown.is_empty() {
                let keys: Vec<String> = full
                    .unknown
                    .iter()
                    .map(|k| format!("{} (line {})", k.key, k.line))
                    .collect();
                eprintln!(
                    "warning: {}: unknown keys, ignored: {}",
                    path.display(),
                    keys.join(", ")
                );
            }
            full.config
        }
        None => {
            let (c, notes) = default_config(sequence, args.vins_mono_noise);
            for note in notes {
                emit(args.quiet, &note);
            }
            c
        }
    };
    if let Some(n) = args.threads {
        config.num_threads = n.max(1);
    }
    if let Some(t) = args.max_solver_time {
        config.max_solver_time = t;
    }
    if let Some(n) = args.max_iterations {
        config.max_num_iterations = n.max(1);
    }
    config.report_covariance |= args.nees;
    config.reanchor_gauge |= args.gauge_reanchoring;
    if args.refine_extrinsic {
        config.extrinsic_mode = vins::estimator::ExtrinsicMode::Refine;
    }
    config.estimate_td |= args.estimate_td;
    config.count_anchor_noise |= args.count_anchor_noise;
    if let Some(px) = args.pixel_sigma {
        if !(px.is_finite() && px > 0.0) {
            return Err(format!(
                "--pixel-sigma must be finite and positive, got {px}"
            ));
        }
        config.pixel_sigma = px;
    }
    if args.imu_noise_scale.is_some()
        || args.imu_walk_scale.is_some()
        || args.gyro_walk_scale.is_some()
    {
        let mut n = config.imu_noise_densities(IMU_PERIOD_S);
        let (white, walk, gyro_walk) = (
            args.imu_noise_scale.unwrap_or(1.0),
            args.imu_walk_scale.unwrap_or(1.0),
            args.gyro_walk_scale.unwrap_or(1.0),
        );
        if ![white, walk, gyro_walk]
            .iter()
            .all(|k| k.is_finite() && *k > 0.0)
        {
            return Err(format!(
                "--imu-noise-scale, --imu-walk-scale and --gyro-walk-scale must be finite and positive, got {white}, {walk} and {gyro_walk}"
            ));
        }
        n.accel_noise_density *= white;
        n.gyro_noise_density *= white;
        n.accel_random_walk *= walk;
        n.gyro_random_walk *= walk * gyro_walk;
        config.imu_noise = Some(n);
    }
    Ok(config)
}

fn run(args: &Args) -> Result<(), String> {
    let rate = publish_rate(args.rate, args.config.as_deref())?;
    let sequence = load(args, rate)?;
    let config = configuration(args, &sequence)?;
    let t_bc = config.t_bc;
    let estimator = if args.truth_init {
        if sequence.ground_truth.is_empty() {
            return Err("--truth-init needs ground truth".into());
        }
        emit(
            args.quiet,
            "note: --truth-init: the window is initialised from the ground truth (back end only)",
        );
        Estimator::with_initializer(
            config,
            truth_initializer(sequence.ground_truth.clone(), args.truth_accel_bias),
        )
    } else {
        Estimator::new(config)
    }
    .map_err(|e| e.to_string())?;
    let mut odometry = EstimatorOdometry::with_loop_closure(
        estimator,
        loop_closure(args, &sequence, args.simulate_tracks, t_bc)?,
    );
    odometry.record_states = args.states.is_some();
    let quiet = args.quiet;
    let run = run_sequence(
        &mut odometry,
        &sequence,
        1.0,
        &mut |p| emit(quiet, &p.to_string()),
        &mut |line| emit(quiet, &format!("  | {line}")),
    );
    let name = args.folder.display().to_string();
    let (mut report, evaluation) = build_report(&run, &sequence, &name, args.simulate_tracks);
    report.truth_initialization = args.truth_init;
    report.publish_rate_hz = rate;
    let _ = write!(std::io::stdout().lock(), "{}", format_report(&report));
    if args.refine_extrinsic || args.estimate_td {
        let (t_bc, guess) = (
            odometry.estimator.extrinsic(),
            odometry.estimator.config().t_bc,
        );
        println!(
            "estimated T_bc: p_bc {:?} m, {:.3}° / {:.4} m from the configured one; t_d {:.5} s",
            t_bc.translation.as_slice(),
            t_bc.rotation.angle_to(&guess.rotation).to_degrees(),
            (t_bc.translation - guess.translation).norm(),
            odometry.estimator.td()
        );
    }
    let nees = (args.nees && !sequence.ground_truth.is_empty()).then(|| {
        nees_summary(
            &odometry.covariance_poses,
            &sequence.ground_truth,
            !args.truth_init,
        )
    });
    if let Some([s, position, rotation]) = &nees {
        println!(
            "NEES of the latest pose (6 dof, {} poses): mean {:.2}, median {:.2}, {:.1} % inside the 95 % band [{:.2}, {:.2}], {:.1} % above",
            s.count,
            s.mean,
            s.median,
            100.0 * s.fraction_in_band_95,
            s.band_95[0],
            s.band_95[1],
            100.0 * s.fraction_above_band_95
        );
        for (name, p) in [("position", position), ("rotation", rotation)] {
            println!(
                "  its {name} alone (3 dof): mean {:.2}, median {:.2}, {:.1} % inside [{:.2}, {:.2}]",
                p.mean,
                p.median,
                100.0 * p.fraction_in_band_95,
                p.band_95[0],
                p.band_95[1]
            );
        }
    }
    if let Some(path) = &args.states {
        write_states(path, &odometry.states).map_err(|e| format!("{}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.out {
        write_tum(path, &run).map_err(|e| e.to_string())?;
        println!("wrote {}", path.display());
    }
    let loop_report = match odometry.loop_closure.take() {
        Some(lc) => Some(finish_loop_closure(args, lc, &run, &sequence, &name)?),
        None => None,
    };
    if let Some(path) = &args.json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        let mut value = serde_json::to_value(&report).map_err(|e| e.to_string())?;
        if let (Some(extra), Some(map)) = (loop_report, value.as_object_mut()) {
            map.extend(extra);
        }
        if let (Some(summaries), Some(object)) = (&nees, value.as_object_mut()) {
            for (key, s) in [
                "nees_latest_pose",
                "nees_latest_position",
                "nees_latest_rotation",
            ]
            .into_iter()
            .zip(summaries)
            {
                object.insert(
                    key.into(),
                    serde_json::to_value(s).map_err(|e| e.to_string())?,
                );
            }
        }
        let text = serde_json::to_string_pretty(&value).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(dir) = &args.plot {
        match &evaluation {
            Some(e) => {
                for f in write_plots(dir, e, &name).map_err(|e| e.to_string())? {
                    println!("wrote {}", f.display());
                }
            }
            None => eprintln!("warning: no evaluation, no plots written"),
        }
    }
    Ok(())
}

/// The loop closure of `--loop-closure` (refused without images: `--simulate-tracks`).
fn loop_closure(
    args: &Args,
    sequence: &Sequence,
    simulated: bool,
    t_bc: factorgraph::lie::Se3,
) -> Result<Option<LoopClosureRun>, String> {
    if !args.loop_closure {
        return Ok(None);
    }
    if simulated {
        return Err(
            "--loop-closure needs the cam0 images of the keyframes; --simulate-tracks has no \
             images (run on a folder with mav0/cam0/data, e.g. one written by the render runner)"
                .into(),
        );
    }
    let settings = LoopClosureSettings {
        vocabulary: args.vocabulary.clone(),
        brief_pattern: args.brief_pattern.clone(),
        load_map: args.load_map.clone(),
        save_map: args.save_map.clone(),
        window_relocalization: !args.no_window_relocalization,
    };
    let lc = LoopClosureRun::new(&args.folder, sequence.time_origin_ns, t_bc, &settings)?;
    emit(
        args.quiet,
        &format!("loop closure: vocabulary {}", lc.vocabulary_source()),
    );
    Ok(Some(lc))
}

/// Final pose graph, the loop-corrected trajectory and its evaluation; the JSON keys.
fn finish_loop_closure(
    args: &Args,
    lc: LoopClosureRun,
    run: &VioRun,
    sequence: &Sequence,
    name: &str,
) -> Result<serde_json::Map<String, serde_json::Value>, String> {
    let (corrected, live, lc_report) = lc.finish(run)?;
    let (with_loops, _) = build_report(&corrected, sequence, name, false);
    let (live_report, _) = build_report(&live, sequence, name, false);
    let s = &lc_report.summary;
    let show = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.4} m"));
    println!(
        "loop closure: {} keyframes, {} loops ({} relocalisations, first at {}), {} rejected candidates; \
         ATE SE(3) {} with loops (VIO {}), 4-DoF {}",
        s.keyframes,
        s.loops,
        s.relocalizations,
        s.first_relocalization_t
            .map_or("n/a".to_string(), |t| format!("{t:.2} s")),
        s.rejected_candidates,
        show(with_loops.ate_se3_rmse_m),
        show(build_report(run, sequence, name, false).0.ate_se3_rmse_m),
        show(with_loops.ate_posyaw_rmse_m),
    );
    println!(
        "window relocalisation: {} window solves with a loop ({} against the map, first at {}); \
         live output corrected with the window drift: ATE SE(3) {}, 4-DoF {}",
        lc_report.window_relocalizations,
        lc_report.window_map_relocalizations,
        lc_report
            .first_window_relocalization_t
            .map_or("n/a".to_string(), |t| format!("{t:.2} s")),
        show(live_report.ate_se3_rmse_m),
        show(live_report.ate_posyaw_rmse_m),
    );
    if let Some(path) = &args.out {
        let stem = path
            .file_stem()
            .map_or_else(Default::default, |s| s.to_string_lossy().into_owned());
        let loop_path = path.with_file_name(format!("{stem}_loop.txt"));
        write_tum(&loop_path, &corrected).map_err(|e| e.to_string())?;
        println!("wrote {}", loop_path.display());
        let live_path = path.with_file_name(format!("{stem}_live.txt"));
        write_tum(&live_path, &live).map_err(|e| e.to_string())?;
        println!("wrote {}", live_path.display());
    }
    if let Some(m) = &lc_report.saved_map {
        println!("wrote {m}");
    }
    let mut out = serde_json::Map::new();
    let mut put = |k: &str, v: serde_json::Value| {
        out.insert(k.to_string(), v);
    };
    put("loops", s.loops.into());
    put("relocalizations", s.relocalizations.into());
    put(
        "window_relocalizations",
        lc_report.window_relocalizations.into(),
    );
    put(
        "first_window_relocalization_s",
        serde_json::json!(lc_report.first_window_relocalization_t),
    );
    put(
        "first_relocalization_s",
        serde_json::json!(s.first_relocalization_t),
    );
    put(
        "ate_se3_rmse_m_loop",
        serde_json::json!(with_loops.ate_se3_rmse_m),
    );
    put(
        "ate_posyaw_rmse_m_loop",
        serde_json::json!(with_loops.ate_posyaw_rmse_m),
    );
    put(
        "ate_se3_rmse_m_live",
        serde_json::json!(live_report.ate_se3_rmse_m),
    );
    put(
        "ate_posyaw_rmse_m_live",
        serde_json::json!(live_report.ate_posyaw_rmse_m),
    );
    put(
        "scale_error_loop",
        serde_json::json!(with_loops.scale_error),
    );
    put(
        "loop_closure",
        serde_json::to_value(&lc_report).map_err(|e| e.to_string())?,
    );
    Ok(out)
}

fn main() -> ExitCode {
    match run(&Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
