//! The motion initialiser: vision-only SfM ([`solve_sfm`]) + visual-inertial alignment
//! ([`align_visual_inertial`]) → an initial window of metric states in a world frame with
//! gravity on `−z` (VINS-Mono's `Estimator::initialStructure` + `visualInitialAlign`).
//!
//! # World frame
//!
//! `R_{w c0}` is the rotation that takes the refined gravity `g_c0` to `[0, 0, −g]`, followed by
//! the yaw rotation that makes the **yaw of body frame 0 zero**: VINS-Mono's
//! `R0 = ypr2R(−yaw(R0 R_{c0 b0}), 0, 0) · g2R(g)` (VINS-Mono's `g` points up, ours down; the
//! resulting frame is the same). The yaw is unobservable; any other choice differs by a
//! rotation about `z`. Positions are relative to body 0 (VINS-Mono subtracts
//! `s p̄_{c0 c0} − R_{c0 b0} p_bc`, so `p_{w b0} = 0`):
//!
//! ```text
//! p_{c0 bk} = s p̄_{c0 ck} − R_{c0 bk} p_bc,      R_{c0 bk} = R_{c0 ck} R_bcᵀ
//! p_{w bk}  = R_{w c0} (p_{c0 bk} − p_{c0 b0}),   q_{w bk} = q_{w c0} q_{c0 bk}
//! v_{w bk}  = R_{w c0} v_{c0 bk},                 X_w = R_{w c0} (s X̄_c0 − p_{c0 b0})
//! ```
//!
//! The gyroscope bias of every state is the estimated one; the accelerometer bias is the
//! preintegrations' linearisation value (zero unless set), ignored during initialisation as in
//! VINS-Mono.

use std::collections::HashMap;

use factorgraph::lie::{rpy_from_quaternion, Se3};
use factors::imu::{ImuBias, ImuPreintegration, ImuState};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::types::CameraFrame;

use super::{
    align_visual_inertial, refine_initial_window, solve_sfm, AlignmentOptions, EstimatorConfig,
    InitialBaOptions, InitializationError, SfmOptions, SfmSolution, VisualInertialAlignment,
};

/// The initialised window (frames in the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct InitialWindow {
    /// One state per frame (world, gravity on `−z`, yaw of frame 0 zero, `p_{w b0} = 0`).
    pub states: Vec<ImuState>,
    /// Triangulated landmarks in the world frame, by feature id.
    pub landmarks_w: HashMap<u64, Vector3<f64>>,
    /// Metric scale of the SfM.
    pub scale: f64,
    /// Refined gravity in the SfM reference camera frame `c0`.
    pub gravity_c0: Vector3<f64>,
    /// The rotation `q_{w c0}` from the SfM frame to the world.
    pub q_w_c0: UnitQuaternion<f64>,
    /// The SfM reference frame index.
    pub reference: usize,
    /// RMS reprojection error (px) of the SfM.
    pub sfm_reprojection_rms_px: f64,
    /// Relative standard deviation of the alignment's scale
    /// ([`VisualInertialAlignment::scale_relative_std`]).
    pub scale_relative_std: f64,
}

/// `q_{w c0}`: takes `gravity_c0` to `−z` and zeroes the yaw of `q_{w c0} q_{c0 b0}` (see the
/// module docs).
pub fn world_from_gravity(
    gravity_c0: &Vector3<f64>,
    q_c0_b0: &UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    let down = -Vector3::z();
    let tilt = UnitQuaternion::rotation_between(gravity_c0, &down).unwrap_or_else(|| {
        // g_c0 antiparallel to −z: half a turn about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let (_, _, yaw) = rpy_from_quaternion(&(tilt * q_c0_b0));
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw) * tilt
}

/// Expresses an SfM solution and its alignment in the world frame (see the module docs).
pub fn window_from_alignment(
    sfm: &SfmSolution,
    alignment: &VisualInertialAlignment,
    preintegrations: &[ImuPreintegration],
    config: &EstimatorConfig,
) -> InitialWindow {
    let q_bc = config.t_bc.rotation;
    let p_bc = config.t_bc.translation;
    let s = alignment.scale;
    let q_c0_b: Vec<UnitQuaternion<f64>> = sfm
        .poses_c0_ck
        .iter()
        .map(|p| p.rotation * q_bc.inverse())
        .collect();
    let p_c0_b: Vec<Vector3<f64>> = sfm
        .poses_c0_ck
        .iter()
        .zip(&q_c0_b)
        .map(|(p, q)| s * p.translation - q * p_bc)
        .collect();
    let q_w_c0 = world_from_gravity(&alignment.gravity_c0, &q_c0_b[0]);
    let origin = p_c0_b[0];
    let bias_accel = preintegrations
        .first()
        .map_or(Vector3::zeros(), |p| p.linearization_bias().accel);
    let states = (0..sfm.poses_c0_ck.len())
        .map(|k| {
            ImuState::new(
                Se3::new(q_w_c0 * q_c0_b[k], q_w_c0 * (p_c0_b[k] - origin)),
                q_w_c0 * alignment.velocities_c0[k],
                ImuBias {
                    accel: bias_accel,
                    gyro: alignment.bias_gyro,
                },
            )
        })
        .collect();
    let landmarks_w = sfm
        .points_c0
        .iter()
        .map(|(id, x)| (*id, q_w_c0 * (s * x - origin)))
        .collect();
    InitialWindow {
        states,
        landmarks_w,
        scale: s,
        gravity_c0: alignment.gravity_c0,
        q_w_c0,
        reference: sfm.reference,
        sfm_reprojection_rms_px: sfm.reprojection_rms_px,
        scale_relative_std: alignment.scale_relative_std,
    }
}

/// Initialises a window from motion: SfM of `frames` (oldest first), alignment with
/// `preintegrations[k]` (frame `k` → `k+1`, re-propagated in place with the estimated gyroscope
/// bias), world frame with gravity on `−z` and the yaw of frame 0 zero.
///
/// Options come from `config` ([`SfmOptions::from`], [`AlignmentOptions::from`]); the extrinsic
/// `config.t_bc` is used as given. Errors: those of [`solve_sfm`] and [`align_visual_inertial`].
pub fn initialize_window(
    frames: &[CameraFrame],
    preintegrations: &mut [ImuPreintegration],
    config: &EstimatorConfig,
) -> Result<InitialWindow, InitializationError> {
    initialize_window_with(
        frames,
        preintegrations,
        config,
        &SfmOptions::from(config),
        &AlignmentOptions::from(config),
    )
}

/// [`initialize_window`] with explicit SfM and alignment options.
pub fn initialize_window_with(
    frames: &[CameraFrame],
    preintegrations: &mut [ImuPreintegration],
    config: &EstimatorConfig,
    sfm_options: &SfmOptions,
    alignment_options: &AlignmentOptions,
) -> Result<InitialWindow, InitializationError> {
    if preintegrations.len() + 1 != frames.len() {
        return Err(InitializationError::InvalidInput(format!(
            "{} frames need {} preintegrations, got {}",
            frames.len(),
            frames.len().saturating_sub(1),
            preintegrations.len()
        )));
    }
    let sfm = solve_sfm(frames, sfm_options)?;
    let alignment = align_visual_inertial(
        &sfm.poses_c0_ck,
        preintegrations,
        &config.t_bc,
        config.g_norm,
        alignment_options,
    )?;
    Ok(window_from_alignment(
        &sfm,
        &alignment,
        preintegrations,
        config,
    ))
}

/// Options of [`MotionInitializer`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionInitializerOptions {
    /// Time (s) of earlier frames, before the estimator's window, kept and used with the window
    /// (0: the window only). The scale is observed through changes of acceleration: a window of
    /// 0.5 s (10 keyframes at 20 Hz) does not carry enough of them.
    pub history_s: f64,
    /// Largest number of earlier frames kept.
    pub max_history_frames: usize,
    /// Shortest time span (s) of an attempted initialisation window.
    pub min_span_s: f64,
    /// The visual-inertial bundle adjustment of the initialised span
    /// ([`refine_initial_window`]; `max_iterations = 0` skips it). Off by default: on the
    /// simulator it brings the scale of long spans within 1–2 % (`tests/vio_initialization.rs`),
    /// but on the V1_01 replay (real IMU) the window it hands over led to outlier resets 4–5 s
    /// later, which the aligned window does not.
    pub refinement: InitialBaOptions,
    /// An alignment whose scale has a larger relative standard deviation than this
    /// ([`VisualInertialAlignment::scale_relative_std`]) is refused (the window does not observe
    /// the scale yet; VINS-Mono accepts any positive scale).
    pub max_scale_relative_std: f64,
    /// Estimate the accelerometer bias in the alignment
    /// ([`AlignmentOptions::estimate_accel_bias`]).
    pub estimate_accel_bias: bool,
}

impl Default for MotionInitializerOptions {
    fn default() -> Self {
        Self {
            history_s: 1.5,
            max_history_frames: 40,
            min_span_s: 0.0,
            refinement: InitialBaOptions {
                max_iterations: 0,
                ..InitialBaOptions::default()
            },
            max_scale_relative_std: 0.1,
            estimate_accel_bias: false,
        }
    }
}

/// The motion initialiser with memory: the estimator hands it its (short) window at every
/// attempt; it keeps the frames that left the window since the previous attempt, with the
/// preintegrations between them, and initialises on the longer span `history + window`
/// ([`initialize_window`]), falling back to the window alone when the SfM cannot reach the oldest
/// frames. An alignment whose scale is too uncertain is refused
/// ([`InitializationError::ScaleNotObservable`]). The window's states are returned, in the world
/// frame of the whole span.
///
/// Frames are matched by time: the window of an attempt must start with a frame of the previous
/// attempt's window (the estimator drops frames at the front or the second-newest); otherwise
/// (a reset, a first attempt) the history is cleared.
#[derive(Debug, Clone, Default)]
pub struct MotionInitializer {
    options: MotionInitializerOptions,
    /// Earlier frames, oldest first; `history_pre[k]` goes from `history[k]` to the next frame
    /// (`history[k+1]`, or the first frame of `last_window`).
    history: Vec<CameraFrame>,
    history_pre: Vec<ImuPreintegration>,
    /// The previous attempt's window and preintegrations.
    last_window: Vec<CameraFrame>,
    last_pre: Vec<ImuPreintegration>,
}

/// What one [`MotionInitializer::initialize`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionInitialization {
    /// The initialised span (history + window); its last `window_states.len()` states are the
    /// window's.
    pub span: InitialWindow,
    /// Number of earlier frames used before the window.
    pub history_frames: usize,
    /// Time (s) of the span's first frame.
    pub span_start_t: f64,
    /// One state per window frame.
    pub window_states: Vec<ImuState>,
}

impl MotionInitializer {
    /// An initialiser with `options` and no history.
    pub fn new(options: MotionInitializerOptions) -> Self {
        Self {
            options,
            ..Self::default()
        }
    }

    /// The options.
    pub fn options(&self) -> &MotionInitializerOptions {
        &self.options
    }

    /// Number of earlier frames currently kept.
    pub fn history_len(&self) -> usize {
        self.history.len()
    }

    /// Forgets the earlier frames.
    pub fn clear(&mut self) {
        self.history.clear();
        self.history_pre.clear();
        self.last_window.clear();
        self.last_pre.clear();
    }

    /// Moves the frames of the previous window that are before `frames[0]` into the history.
    fn update_history(&mut self, frames: &[CameraFrame], preintegrations: &[ImuPreintegration]) {
        let first_t = frames.first().map(|f| f.t);
        let k = self.last_window.iter().position(|f| Some(f.t) == first_t);
        match k {
            Some(k) if self.last_pre.len() + 1 == self.last_window.len() => {
                self.history.extend(self.last_window.drain(..k));
                self.history_pre.extend(self.last_pre.drain(..k));
            }
            _ => {
                self.history.clear();
                self.history_pre.clear();
            }
        }
        // Bound the history by time and count.
        if let Some(t0) = first_t {
            let old = self
                .history
                .iter()
                .take_while(|f| t0 - f.t > self.options.history_s)
                .count()
                .max(
                    self.history
                        .len()
                        .saturating_sub(self.options.max_history_frames),
                );
            self.history.drain(..old);
            self.history_pre.drain(..old);
        }
        self.last_window = frames.to_vec();
        self.last_pre = preintegrations.to_vec();
    }

    /// Initialises the window `frames` (oldest first) with `preintegrations[k]` (frame `k → k+1`,
    /// re-propagated in place with the estimated gyroscope bias), using the earlier frames kept
    /// from previous calls (see the type docs). Errors: those of [`initialize_window`] on the
    /// window alone when every longer span failed too.
    pub fn initialize(
        &mut self,
        frames: &[CameraFrame],
        preintegrations: &mut [ImuPreintegration],
        config: &EstimatorConfig,
    ) -> Result<MotionInitialization, InitializationError> {
        if preintegrations.len() + 1 != frames.len() || frames.is_empty() {
            return Err(InitializationError::InvalidInput(format!(
                "{} frames need {} preintegrations, got {}",
                frames.len(),
                frames.len().saturating_sub(1),
                preintegrations.len()
            )));
        }
        self.update_history(frames, preintegrations);
        let n = frames.len();
        let h = self.history.len();
        let all_frames: Vec<CameraFrame> = self.history.iter().chain(frames).cloned().collect();
        let all_pre: Vec<ImuPreintegration> = self
            .history_pre
            .iter()
            .chain(preintegrations.iter())
            .cloned()
            .collect();
        // Start candidates: the whole history, then the window alone.
        let mut starts: Vec<usize> = vec![0, h];
        starts.dedup();
        let mut last_error = None;
        for start in starts {
            let span = all_frames[all_frames.len() - 1].t - all_frames[start].t;
            if span < self.options.min_span_s {
                continue;
            }
            let mut pre = all_pre[start..].to_vec();
            let alignment_options = AlignmentOptions {
                estimate_accel_bias: self.options.estimate_accel_bias,
                ..AlignmentOptions::from(config)
            };
            let attempt = initialize_window_with(
                &all_frames[start..],
                &mut pre,
                config,
                &SfmOptions::from(config),
                &alignment_options,
            )
            .and_then(|w| {
                if w.scale_relative_std <= self.options.max_scale_relative_std {
                    Ok(w)
                } else {
                    Err(InitializationError::ScaleNotObservable {
                        relative_std: w.scale_relative_std,
                        max_relative_std: self.options.max_scale_relative_std,
                    })
                }
            });
            match attempt {
                Ok(mut window) => {
                    // A failed refinement leaves the aligned window as it is.
                    let _ = refine_initial_window(
                        &all_frames[start..],
                        &pre,
                        &mut window,
                        config,
                        &self.options.refinement,
                    );
                    let offset = h - start;
                    for (dst, src) in preintegrations.iter_mut().zip(&pre[offset..]) {
                        *dst = src.clone();
                    }
                    let window_states = window.states[offset..].to_vec();
                    debug_assert_eq!(window_states.len(), n);
                    return Ok(MotionInitialization {
                        span: window,
                        history_frames: offset,
                        span_start_t: all_frames[start].t,
                        window_states,
                    });
                }
                // The longest span's reason is the one that matters.
                Err(e) => {
                    last_error.get_or_insert(e);
                }
            }
        }
        Err(last_error.unwrap_or_else(|| {
            InitializationError::InvalidInput("no initialisation span long enough".into())
        }))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::estimator::alignment::tests::preintegrations_for;
    use crate::sim::{simulate, SimConfig};

    /// 4-DOF (yaw + translation) least-squares alignment of `est` onto `truth` positions.
    fn align_4dof(
        est: &[Vector3<f64>],
        truth: &[Vector3<f64>],
    ) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let n = est.len() as f64;
        let ce: Vector3<f64> = est.iter().sum::<Vector3<f64>>() / n;
        let ct: Vector3<f64> = truth.iter().sum::<Vector3<f64>>() / n;
        let (mut sc, mut ss) = (0.0, 0.0);
        for (e, t) in est.iter().zip(truth) {
            let (e, t) = (e - ce, t - ct);
            sc += e.x * t.x + e.y * t.y;
            ss += e.x * t.y - e.y * t.x;
        }
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), ss.atan2(sc));
        (yaw, ct - yaw * ce)
    }

    #[test]
    fn world_frame_puts_gravity_on_minus_z_and_zeroes_the_yaw_of_body_0() {
        let g = Vector3::new(1.0, -3.0, 9.2).normalize() * 9.81;
        let q_c0_b0 = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, 1.1, -0.7));
        let q = world_from_gravity(&g, &q_c0_b0);
        assert!((q * g - Vector3::new(0.0, 0.0, -9.81)).norm() < 1e-9);
        let (_, _, yaw) = rpy_from_quaternion(&(q * q_c0_b0));
        assert!(yaw.abs() < 1e-12);
    }

    /// Errors of `initialize_window` on a simulated window against the truth after a 4-DOF
    /// alignment: (scale error, max position m, max rotation deg, max velocity m/s, b_g error,
    /// median landmark error m, the window).
    fn run_initialization(
        sim: &SimConfig,
        stride: usize,
    ) -> (f64, f64, f64, f64, f64, f64, InitialWindow) {
        let data = simulate(sim);
        let indices: Vec<usize> = (0..11).map(|k| stride * k).collect();
        let frames: Vec<CameraFrame> = indices
            .iter()
            .map(|&f| data.sequence.frames[f].clone())
            .collect();
        let mut pre = preintegrations_for(&data, sim, &indices);
        let config = EstimatorConfig {
            t_bc: sim.t_bc,
            g_norm: sim.gravity.norm(),
            focal_length: sim.camera.focal_length(),
            pixel_sigma: sim.pixel_sigma.max(0.5),
            ..EstimatorConfig::default()
        };
        let init = initialize_window(&frames, &mut pre, &config).unwrap();
        let truth: Vec<ImuState> = indices
            .iter()
            .map(|&f| {
                data.ground_truth_at(data.sequence.frames[f].t)
                    .unwrap()
                    .state
            })
            .collect();
        let est_p: Vec<Vector3<f64>> = init.states.iter().map(|s| s.t_wb.translation).collect();
        let tru_p: Vec<Vector3<f64>> = truth.iter().map(|s| s.t_wb.translation).collect();
        let (yaw, t) = align_4dof(&est_p, &tru_p);
        let (mut pos, mut rot, mut vel): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for (e, tr) in init.states.iter().zip(&truth) {
            pos = pos.max((yaw * e.t_wb.translation + t - tr.t_wb.translation).norm());
            rot = rot.max(
                (yaw * e.t_wb.rotation)
                    .angle_to(&tr.t_wb.rotation)
                    .to_degrees(),
            );
            vel = vel.max((yaw * e.v_wb - tr.v_wb).norm());
        }
        let mut lm_err: Vec<f64> = init
            .landmarks_w
            .iter()
            .map(|(id, x)| (yaw * x + t - data.landmarks[*id as usize]).norm())
            .collect();
        lm_err.sort_by(f64::total_cmp);
        let lm_median = lm_err[lm_err.len() / 2];
        let bg_err = (init.states[0].bias.gyro - truth[0].bias.gyro).norm();
        let extent = (tru_p[10] - tru_p[0]).norm();
        let scale_err = ((est_p[10] - est_p[0]).norm() / extent - 1.0).abs();
        (scale_err, pos, rot, vel, bg_err, lm_median, init)
    }

    #[test]
    fn initialize_window_is_exact_without_noise() {
        // No IMU or pixel noise, no accelerometer bias (VINS-Mono ignores it), the simulator's
        // gyro bias kept: checks every frame convention of the chain.
        let sim = SimConfig {
            duration: 3.0,
            initial_bias_accel: Vector3::zeros(),
            ..SimConfig::default()
        }
        .noise_free();
        let (scale, pos, rot, vel, bg, lm, init) = run_initialization(&sim, 2);
        println!(
            "initialize_window (noise-free): scale error {:.2e}, position {pos:.2e} m, rotation \
             {rot:.2e} deg, velocity {vel:.2e} m/s, b_g error {bg:.2e}, landmarks {lm:.2e} m",
            scale
        );
        assert!(init.states[0].t_wb.translation.norm() < 1e-12);
        assert!(
            scale < 1e-3 && pos < 2e-3 && rot < 0.01 && vel < 5e-3,
            "{scale} {pos} {rot} {vel}"
        );
        assert!(bg < 1e-4 && lm < 5e-3, "{bg} {lm}");
    }

    #[test]
    fn initialize_window_matches_the_truth_after_a_4dof_alignment() {
        // A 2 s window (11 frames 0.2 s apart) with 1 px noise, EuRoC IMU noise and the
        // simulator's accelerometer bias (0.11 m/s², ignored as in VINS-Mono): the alignment is
        // limited by the SfM's noise-limited poses (~1 cm, ~0.2°) and the ignored bias (≈10 % of
        // scale on exact poses); the result is a coarse initial guess for the window
        // optimisation. The bounds guard against regressions, they are not targets.
        let sim = SimConfig {
            duration: 3.0,
            ..SimConfig::default()
        };
        let (scale, pos, rot, vel, bg, lm, init) = run_initialization(&sim, 4);
        println!(
            "initialize_window (1 px, EuRoC IMU, b_a 0.11): scale {:.4} (error {:.1} %), max \
             position error {pos:.4} m, rotation {rot:.4} deg, velocity {vel:.4} m/s, b_g error \
             {bg:.2e}, {} landmarks (median error {lm:.4} m)",
            init.scale,
            100.0 * scale,
            init.landmarks_w.len()
        );
        assert!(init.states[0].t_wb.translation.norm() < 1e-12);
        assert!(scale < 0.25, "scale {scale}");
        assert!(pos < 0.5, "position {pos}");
        assert!(rot < 3.0, "rotation {rot}");
        assert!(vel < 0.8, "velocity {vel}");
        assert!(bg < 3e-3, "b_g {bg}");
        assert!(lm < 1.5, "landmarks {lm}");
    }

    #[test]
    fn motion_initializer_uses_the_frames_that_left_the_window() {
        // The estimator's pattern: 11-frame windows sliding by 2 frames between attempts (all
        // frames keyframes). After 10 slides the history holds the 20 frames before the window
        // (1 s at 20 Hz, inside `history_s`).
        let sim = SimConfig {
            duration: 2.0,
            ..SimConfig::default()
        };
        let data = simulate(&sim);
        let config = EstimatorConfig {
            t_bc: sim.t_bc,
            g_norm: sim.gravity.norm(),
            focal_length: sim.camera.focal_length(),
            pixel_sigma: sim.pixel_sigma.max(0.5),
            ..EstimatorConfig::default()
        };
        let mut initializer = MotionInitializer::new(MotionInitializerOptions {
            max_scale_relative_std: f64::INFINITY,
            ..MotionInitializerOptions::default()
        });
        let mut last = None;
        for k in 0..=10 {
            let indices: Vec<usize> = (2 * k..2 * k + 11).collect();
            let frames: Vec<CameraFrame> = indices
                .iter()
                .map(|&f| data.sequence.frames[f].clone())
                .collect();
            let mut pre = preintegrations_for(&data, &sim, &indices);
            last = Some((
                initializer.initialize(&frames, &mut pre, &config),
                indices,
                pre,
            ));
        }
        let (result, indices, pre) = last.unwrap();
        let init = result.unwrap();
        assert_eq!(initializer.history_len(), 20);
        assert_eq!(init.history_frames, 20);
        assert_eq!(init.span_start_t, data.sequence.frames[0].t);
        assert_eq!(init.window_states.len(), 11);
        // The window's preintegrations were re-propagated at the estimated gyroscope bias.
        assert_eq!(
            pre[0].linearization_bias().gyro,
            init.window_states[0].bias.gyro
        );
        let truth: Vec<ImuState> = indices
            .iter()
            .map(|&f| {
                data.ground_truth_at(data.sequence.frames[f].t)
                    .unwrap()
                    .state
            })
            .collect();
        let est = (init.window_states[10].t_wb.translation
            - init.window_states[0].t_wb.translation)
            .norm();
        let tru = (truth[10].t_wb.translation - truth[0].t_wb.translation).norm();
        println!(
            "MotionInitializer over 1.5 s (window 0.5 s): scale error {:.2} %, σ_s/s {:.1} %",
            100.0 * (est / tru - 1.0),
            100.0 * init.span.scale_relative_std
        );
        assert!((est / tru - 1.0).abs() < 0.3, "scale {}", est / tru);
        // A window that does not continue the previous one clears the history.
        let indices: Vec<usize> = (31..41).collect();
        let frames: Vec<CameraFrame> = indices
            .iter()
            .map(|&f| data.sequence.frames[f].clone())
            .collect();
        let mut pre = preintegrations_for(&data, &sim, &indices);
        let _ = initializer.initialize(&frames, &mut pre, &config);
        assert_eq!(initializer.history_len(), 0);
    }
}
