//! Measurement of the motion initialiser (vision-only SfM + visual-inertial alignment) on the
//! windows the estimator actually hands it, stage by stage, against the ground truth.
//!
//! The estimator is run with a recording initialiser that refuses every window (so it keeps
//! sliding as it does while the real initialiser fails); every recorded window is then given to
//! [`solve_sfm`], [`align_visual_inertial`] (on the SfM poses and on the exact poses) and
//! [`initialize_window`], and compared with the truth:
//!
//! - SfM: largest rotation error (deg) and largest position error after a similarity
//!   (% of the window's extent);
//! - gyroscope bias error (rad/s);
//! - scale error (%) against the similarity from the SfM positions to the true positions, gravity
//!   direction error (deg), largest velocity error (m/s), of the alignment on the SfM poses and
//!   (`exact`) on the true poses;
//! - the initialised window's scale error.
//!
//! Rerun (tables printed):
//! `cargo test --release -p vins --test vio_initialization -- --include-ignored --nocapture`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::{Arc, Mutex};

use factorgraph::lie::Se3;
use factorgraph::testing::{shared_data, shared_data_available};
use factors::imu::{ImuBias, ImuPreintegration, ImuState};
use nalgebra::Vector3;
use vins::dataset::{read_euroc, CameraFrame, Sequence};
use vins::estimator::{
    align_visual_inertial, initialize_window, solve_sfm, AlignmentOptions, Estimator,
    EstimatorConfig, EstimatorStatus, EventKind, FrameResult, InitialBaOptions, MotionInitializer,
    MotionInitializerOptions, SfmOptions, VisualInertialInitializer, WindowInitializer,
};
use vins::geometry::umeyama;
use vins::sim::{interpolate_ground_truth, replay_euroc, simulate, ReplayConfig, SimConfig};

/// One window the estimator asked to initialise.
#[derive(Clone)]
struct Window {
    frames: Vec<CameraFrame>,
    preintegrations: Vec<ImuPreintegration>,
}

/// Records every window and refuses it.
struct Recorder(Arc<Mutex<Vec<Window>>>);

impl WindowInitializer for Recorder {
    fn initialize(
        &mut self,
        frames: &[CameraFrame],
        preintegrations: &mut [ImuPreintegration],
        _: &EstimatorConfig,
    ) -> Result<Vec<ImuState>, String> {
        self.0.lock().unwrap().push(Window {
            frames: frames.to_vec(),
            preintegrations: preintegrations.to_vec(),
        });
        Err("recording".into())
    }
}

/// Drives `estimator` over the frames of `sequence` up to `t_end` as the `vio` runner does
/// (every IMU sample up to and including the first one at or after the frame, then the frame),
/// calls `on_frame` after each frame, and returns the events (outlier removals left out).
fn drive(
    estimator: &mut Estimator,
    sequence: &Sequence,
    t_end: f64,
    mut on_frame: impl FnMut(&Estimator, &FrameResult),
) -> Vec<String> {
    let mut imu = sequence.imu.iter();
    let mut events = Vec::new();
    for frame in sequence.frames.iter().filter(|f| f.t <= t_end) {
        for s in imu.by_ref() {
            let _ = estimator.push_imu(*s);
            if s.time.as_seconds() >= frame.t {
                break;
            }
        }
        let r = estimator.push_frame(frame);
        on_frame(estimator, &r);
        for e in estimator.drain_events() {
            if !matches!(e.kind, EventKind::OutliersRemoved { .. }) {
                events.push(e.to_string());
            }
        }
    }
    events
}

/// Feeds `sequence` up to `t_end` to an estimator with `initializer`, as the `vio` runner does;
/// returns the time of the first successful initialisation and the number of resets.
fn feed(
    sequence: &Sequence,
    config: &EstimatorConfig,
    initializer: Box<dyn WindowInitializer>,
    t_end: f64,
) -> (Option<f64>, u32, Vec<String>, Estimator) {
    let mut estimator = Estimator::with_initializer(config.clone(), initializer).unwrap();
    let mut initialized = None;
    let events = drive(&mut estimator, sequence, t_end, |_, r| {
        if matches!(r.status, EstimatorStatus::Tracking) {
            initialized.get_or_insert(r.t);
        }
    });
    let segment = estimator.segment();
    (initialized, segment, events, estimator)
}

/// The windows the estimator hands its initialiser until `t_end`.
fn recorded_windows(sequence: &Sequence, config: &EstimatorConfig, t_end: f64) -> Vec<Window> {
    let store = Arc::new(Mutex::new(Vec::new()));
    let _ = feed(sequence, config, Box::new(Recorder(store.clone())), t_end);
    let windows = store.lock().unwrap().clone();
    windows
}

/// Stage errors of one window (NaN where a stage failed).
#[derive(Debug, Clone, Default)]
struct Row {
    t0: f64,
    span: f64,
    sfm: String,
    sfm_rot_deg: f64,
    sfm_pos_pct: f64,
    bg_err: f64,
    scale_pct: f64,
    gravity_deg: f64,
    velocity: f64,
    exact_scale_pct: f64,
    exact_gravity_deg: f64,
    init: String,
    init_scale_pct: f64,
    /// Per [`MotionInitializer`] variant: span (s), scale error (%), gravity error (deg), note.
    variants: Vec<(f64, f64, f64, String)>,
}

/// Compares one window with `truth(t)`.
fn measure(
    w: &Window,
    config: &EstimatorConfig,
    truth: &dyn Fn(f64) -> Option<ImuState>,
    motion: &mut [MotionInitializer],
) -> Row {
    let nan = f64::NAN;
    let mut row = Row {
        t0: w.frames[0].t,
        span: w.frames[w.frames.len() - 1].t - w.frames[0].t,
        sfm_rot_deg: nan,
        sfm_pos_pct: nan,
        bg_err: nan,
        scale_pct: nan,
        gravity_deg: nan,
        velocity: nan,
        exact_scale_pct: nan,
        exact_gravity_deg: nan,
        init_scale_pct: nan,
        ..Row::default()
    };
    let states: Vec<ImuState> = w.frames.iter().map(|f| truth(f.t).unwrap()).collect();
    let t_wc: Vec<Se3> = states.iter().map(|s| s.t_wb * config.t_bc).collect();
    let gravity_w = Vector3::new(0.0, 0.0, -config.g_norm);
    let aligned = |poses: &[Se3], l: usize, pre: &mut [ImuPreintegration], true_scale: f64| {
        let r_w_c0 = t_wc[l].rotation;
        align_visual_inertial(
            poses,
            pre,
            &config.t_bc,
            config.g_norm,
            &AlignmentOptions::from(config),
        )
        .map(|a| {
            let g_true = r_w_c0.inverse() * gravity_w;
            let v = a
                .velocities_c0
                .iter()
                .zip(&states)
                .map(|(v, s)| (r_w_c0 * v - s.v_wb).norm())
                .fold(0.0, f64::max);
            (
                100.0 * (a.scale / true_scale - 1.0),
                a.gravity_c0.angle(&g_true).to_degrees(),
                v,
                (a.bias_gyro - states[0].bias.gyro).norm(),
            )
        })
    };
    for m in motion.iter_mut() {
        let mut pre = w.preintegrations.clone();
        row.variants
            .push(match m.initialize(&w.frames, &mut pre, config) {
                Ok(init) => {
                    let n = init.window_states.len() - 1;
                    let est = (init.window_states[n].t_wb.translation
                        - init.window_states[0].t_wb.translation)
                        .norm();
                    let tru = (states[n].t_wb.translation - states[0].t_wb.translation).norm();
                    // Gravity: the world z of the estimate against the truth, through body 0's
                    // attitude (the yaw difference rotates about z).
                    let q_err =
                        init.window_states[0].t_wb.rotation * states[0].t_wb.rotation.inverse();
                    let tilt = (q_err * Vector3::z()).angle(&Vector3::z()).to_degrees();
                    (
                        w.frames[n].t - init.span_start_t,
                        100.0 * (est / tru - 1.0),
                        tilt,
                        format!(
                            "h={} σ={:.1}%",
                            init.history_frames,
                            100.0 * init.span.scale_relative_std
                        ),
                    )
                }
                Err(e) => (nan, nan, nan, format!("{e}").chars().take(30).collect()),
            });
    }
    // Exact poses in the frame of camera 0, unit scale.
    let exact: Vec<Se3> = t_wc.iter().map(|t| t_wc[0].inverse() * *t).collect();
    let mut pre = w.preintegrations.clone();
    if let Ok((s, g, _, _)) = aligned(&exact, 0, &mut pre, 1.0) {
        row.exact_scale_pct = s;
        row.exact_gravity_deg = g;
    }
    match solve_sfm(&w.frames, &SfmOptions::from(config)) {
        Err(e) => row.sfm = format!("{e}").chars().take(40).collect(),
        Ok(sfm) => {
            let l = sfm.reference;
            let truth_c0: Vec<Se3> = t_wc.iter().map(|t| t_wc[l].inverse() * *t).collect();
            row.sfm_rot_deg = sfm
                .poses_c0_ck
                .iter()
                .zip(&truth_c0)
                .map(|(e, t)| e.rotation.angle_to(&t.rotation).to_degrees())
                .fold(0.0, f64::max);
            let est: Vec<Vector3<f64>> = sfm.poses_c0_ck.iter().map(|p| p.translation).collect();
            let tru: Vec<Vector3<f64>> = truth_c0.iter().map(|p| p.translation).collect();
            let sim = umeyama(&est, &tru, true).unwrap();
            let extent = tru
                .iter()
                .flat_map(|a| tru.iter().map(move |b| (a - b).norm()))
                .fold(0.0, f64::max);
            row.sfm_pos_pct = 100.0
                * est
                    .iter()
                    .zip(&tru)
                    .map(|(e, t)| (sim.transform_point(e) - t).norm())
                    .fold(0.0, f64::max)
                / extent;
            row.sfm = format!("ok l={l}");
            let mut pre = w.preintegrations.clone();
            match aligned(&sfm.poses_c0_ck, l, &mut pre, sim.scale) {
                Ok((s, g, v, bg)) => {
                    row.scale_pct = s;
                    row.gravity_deg = g;
                    row.velocity = v;
                    row.bg_err = bg;
                }
                Err(e) => row.init = format!("{e}").chars().take(40).collect(),
            }
            let mut pre = w.preintegrations.clone();
            match initialize_window(&w.frames, &mut pre, config) {
                Ok(init) => {
                    let n = init.states.len() - 1;
                    let est =
                        (init.states[n].t_wb.translation - init.states[0].t_wb.translation).norm();
                    let tru = (states[n].t_wb.translation - states[0].t_wb.translation).norm();
                    row.init_scale_pct = 100.0 * (est / tru - 1.0);
                    row.init = "ok".into();
                }
                Err(e) => {
                    if row.init.is_empty() {
                        row.init = format!("{e}").chars().take(40).collect();
                    }
                }
            }
        }
    }
    row
}

fn print_table(name: &str, rows: &[Row]) {
    println!("{name}: {} windows", rows.len());
    if let Some(first) = rows
        .iter()
        .find(|r| r.variants.last().is_some_and(|v| v.1.is_finite()))
    {
        let v = first.variants.last().unwrap();
        println!(
            "first window accepted by the default initialiser: ends at {:.2} s, span {:.2} s, \
             scale error {:.2} %, gravity error {:.2} deg",
            first.t0 + first.span,
            v.0,
            v.1,
            v.2
        );
    }
    println!(
        "{:>6} {:>5} | {:>9} {:>6} {:>6} | {:>8} | {:>8} {:>6} {:>6} | {:>8} {:>6} | {:>8} | variants (span s, scale %, gravity deg) | note",
        "t0", "span", "sfm", "rot°", "pos%", "bg err", "scale%", "g°", "v m/s", "exact s%", "g°",
        "init s%"
    );
    for r in rows {
        println!(
            "{:6.2} {:5.2} | {:>9} {:6.3} {:6.2} | {:8.1e} | {:8.1} {:6.2} {:6.3} | {:8.2} {:6.3} | {:8.1} | {} | {}",
            r.t0,
            r.span,
            if r.sfm.starts_with("ok") { &r.sfm } else { "FAIL" },
            r.sfm_rot_deg,
            r.sfm_pos_pct,
            r.bg_err,
            r.scale_pct,
            r.gravity_deg,
            r.velocity,
            r.exact_scale_pct,
            r.exact_gravity_deg,
            r.init_scale_pct,
            r.variants
                .iter()
                .map(|v| format!("{:4.2} {:6.1} {:5.2} {:>12}", v.0, v.1, v.2, v.3))
                .collect::<Vec<_>>()
                .join(" | "),
            if r.sfm.starts_with("ok") { &r.init } else { &r.sfm }
        );
    }
}

/// The [`MotionInitializer`] variants of the tables (all with 1.5 s of history): alignment only;
/// alignment with the accelerometer bias; alignment and visual-inertial refinement without the
/// scale gate; the defaults (with the gate; the last variant is summarised).
fn variants() -> Vec<MotionInitializer> {
    let plain = MotionInitializerOptions {
        max_scale_relative_std: f64::INFINITY,
        ..MotionInitializerOptions::default()
    };
    vec![
        MotionInitializer::new(plain),
        MotionInitializer::new(MotionInitializerOptions {
            estimate_accel_bias: true,
            ..plain
        }),
        MotionInitializer::new(MotionInitializerOptions {
            refinement: InitialBaOptions::default(),
            ..plain
        }),
        MotionInitializer::new(MotionInitializerOptions::default()),
    ]
}

/// The truth of a recorded sequence at `t`: pose interpolated as the replay does, velocity and
/// biases linearly between the ground-truth states.
fn sequence_truth(sequence: &Sequence, t: f64) -> Option<ImuState> {
    let gt = &sequence.ground_truth;
    let pose = interpolate_ground_truth(gt, t)?;
    let i = gt.partition_point(|g| g.t <= t).clamp(1, gt.len() - 1);
    let (a, b) = (&gt[i - 1], &gt[i]);
    let s = ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0);
    Some(ImuState::new(
        pose,
        a.state.v_wb * (1.0 - s) + b.state.v_wb * s,
        ImuBias {
            accel: a.state.bias.accel * (1.0 - s) + b.state.bias.accel * s,
            gyro: a.state.bias.gyro * (1.0 - s) + b.state.bias.gyro * s,
        },
    ))
}

#[test]
#[ignore = "measurement: prints the stage table of the simulator's figure-eight windows"]
fn initializer_stages_on_the_simulated_figure_eight() {
    let sim = SimConfig {
        duration: 6.0,
        ..SimConfig::default()
    };
    let data = simulate(&sim);
    let config = sim.estimator_config();
    let windows = recorded_windows(&data.sequence, &config, 6.0);
    let truth = |t: f64| data.ground_truth_at(t).map(|g| g.state);
    let mut motion = variants();
    let rows: Vec<Row> = windows
        .iter()
        .map(|w| measure(w, &config, &truth, &mut motion))
        .collect();
    print_table("simulator figure-eight (1 px, EuRoC IMU, b_a 0.11)", &rows);
}

/// The V1_01 replay over 3–21 s (real IMU and ground truth, simulated tracks) and the EuRoC
/// configuration with its camera extrinsic; `None` without `../shared/data`.
fn v1_01_replay() -> Option<(Sequence, EstimatorConfig)> {
    if !shared_data_available() {
        return None;
    }
    let recorded = read_euroc(&shared_data("vio/euroc_V1_01_easy_micro")).unwrap();
    let data = replay_euroc(
        &recorded,
        &ReplayConfig {
            time_range: Some([3.0, 21.0]),
            ..ReplayConfig::default()
        },
    )
    .unwrap();
    let sequence = data.sequence;
    let config = EstimatorConfig {
        t_bc: sequence.camera.unwrap().t_bc,
        ..EstimatorConfig::default()
    };
    Some((sequence, config))
}

#[test]
#[ignore = "measurement: prints the stage table of the V1_01 replay windows"]
fn initializer_stages_on_the_v1_01_replay() {
    let Some((sequence, config)) = v1_01_replay() else {
        println!("skipped: ../shared/data is absent");
        return;
    };
    let windows = recorded_windows(&sequence, &config, 12.0);
    let truth = |t: f64| sequence_truth(&sequence, t);
    let mut motion = variants();
    let rows: Vec<Row> = windows
        .iter()
        .map(|w| measure(w, &config, &truth, &mut motion))
        .collect();
    print_table("V1_01 replay 3-21 s (real IMU, 1 px, 5 % outliers)", &rows);
}

/// Initialiser settings compared end to end: the defaults, with the visual-inertial refinement,
/// with a stricter scale gate.
fn option_variants() -> Vec<(&'static str, MotionInitializerOptions)> {
    let default = MotionInitializerOptions::default();
    vec![
        ("defaults", default),
        (
            "with refinement",
            MotionInitializerOptions {
                refinement: InitialBaOptions::default(),
                ..default
            },
        ),
        (
            "gate 5 %",
            MotionInitializerOptions {
                max_scale_relative_std: 0.05,
                ..default
            },
        ),
    ]
}

/// The estimator with its own initialiser on `sequence`: the time of the first initialisation,
/// the scale error (%) of the window it produced against `truth` (ratio of the window's path
/// lengths), the resets, and the events (outlier removals left out).
fn self_initialization(
    sequence: &Sequence,
    config: &EstimatorConfig,
    options: MotionInitializerOptions,
    truth: &dyn Fn(f64) -> Option<ImuState>,
    t_end: f64,
) -> (Option<f64>, f64, u32, Vec<String>) {
    let mut estimator = Estimator::with_initializer(
        config.clone(),
        Box::new(VisualInertialInitializer::new(options)),
    )
    .unwrap();
    let (mut initialized, mut scale_pct) = (None, f64::NAN);
    let events = drive(&mut estimator, sequence, t_end, |estimator, r| {
        if matches!(r.status, EstimatorStatus::Tracking) && initialized.is_none() {
            initialized = Some(r.t);
            let states = estimator.window_states();
            let path = |p: &[Vector3<f64>]| p.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>();
            let est: Vec<Vector3<f64>> = states.iter().map(|(_, s)| s.t_wb.translation).collect();
            let tru: Vec<Vector3<f64>> = states
                .iter()
                .map(|(t, _)| truth(*t).unwrap().t_wb.translation)
                .collect();
            scale_pct = 100.0 * (path(&est) / path(&tru) - 1.0);
        }
    });
    (initialized, scale_pct, estimator.segment(), events)
}

#[test]
#[ignore = "measurement: the estimator's own initialisation on the V1_01 replay"]
fn self_initialization_on_the_v1_01_replay() {
    let Some((sequence, config)) = v1_01_replay() else {
        println!("skipped: ../shared/data is absent");
        return;
    };
    let truth = |t: f64| sequence_truth(&sequence, t);
    for (name, options) in option_variants() {
        let (init, scale, resets, events) =
            self_initialization(&sequence, &config, options, &truth, 21.0);
        println!(
            "V1_01 replay 3-21 s, {name}: initialised at {init:?} s, initial window scale error \
             {scale:.2} %, resets {resets}"
        );
        for e in events
            .iter()
            .filter(|e| !e.contains("initialisation failed"))
        {
            println!("  | {e}");
        }
    }
}

#[test]
#[ignore = "measurement: the estimator's own initialisation on the simulator's figure-eight"]
fn self_initialization_on_the_simulated_figure_eight() {
    let sim = SimConfig {
        duration: 6.0,
        ..SimConfig::default()
    };
    let data = simulate(&sim);
    let config = sim.estimator_config();
    let truth = |t: f64| data.ground_truth_at(t).map(|g| g.state);
    for (name, options) in option_variants() {
        let (init, scale, resets, events) =
            self_initialization(&data.sequence, &config, options, &truth, 6.0);
        println!(
            "figure-eight, {name}: initialised at {init:?} s, initial window scale error \
             {scale:.2} %, resets {resets}"
        );
        for e in events
            .iter()
            .filter(|e| !e.contains("initialisation failed"))
        {
            println!("  | {e}");
        }
    }
}
