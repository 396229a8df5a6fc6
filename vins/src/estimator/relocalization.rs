//! Relocalisation tightly coupled in the sliding window (VINS-Mono's `setReloFrame` /
//! `relo_Pose`, in its 4-DOF form).
//!
//! A verified loop (or a relocalisation against a loaded map) gives the 3-D points `X_l` of
//! the loop keyframe (its camera frame) matched to feature tracks that are still in the
//! window. The loop keyframe's pose `T_gc,l` in the global (pose-graph / map) frame `g` is
//! held constant, so every match is a fixed point `X_g = T_gc,l X_l`. The estimated quantity
//! is the 4-DOF drift of the VIO world frame `v` into `g`,
//!
//! ```text
//! D = T_gv = (R_z(ψ), t):   X_g = R_z(ψ) X_v + t,
//! ```
//!
//! one block `[ψ, t_x, t_y, t_z]` added to the window problem for its solves. Each window
//! observation of a matched track (normalised ray `m_k` in frame `k`) adds a
//! [`RelocalizationFactor`] on `[T_wb,k, T_bc, D]`:
//!
//! ```text
//! X_v = R_z(ψ)ᵀ (X_g − t),  X_b = R_wbᵀ (X_v − p_wb),  X_c = R_bcᵀ (X_b − t_bc),
//! r   = s · B_k (X_c/|X_c| − m_k/|m_k|)
//! ```
//!
//! (VINS-Mono's unit-sphere error; `B_k` the tangent basis of the observed bearing, `s` the
//! window's square-root information) under the window's visual loss. Roll and pitch of the
//! window are pulled by the map's gravity direction too, yaw and position only through `D`:
//! the window's own gauge (prior or fixed oldest pose) is untouched, and `D` is what the
//! relocalisation reports, to be applied to the live output as `T_gb = D T_vb`
//! ([`Drift::apply`]).
//!
//! The residuals live only during [`SlidingWindow::solve`]: they are added just before and
//! removed just after (never marginalised into the prior). A request stays active for
//! [`RelocalizationOptions::max_solves`] solves, or until fewer than
//! [`RelocalizationOptions::min_residuals`] observations of its tracks remain in the window.
//! With no active request nothing is added: the window solves exactly as without this module.

use std::sync::Arc;

use factorgraph::lie::{hat, rpy_from_quaternion, Se3};
use factorgraph::{CostFunction, Jacobians, ParameterBlockId, ResidualBlockId};
use factors::vision::tangent_basis;
use nalgebra::{Matrix3, Quaternion, SMatrix, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::feature_manager::FeatureManager;
use super::window::{SlidingWindow, WindowError};
use crate::loop_closure::Drift;

/// Options of the tightly coupled relocalisation ([`crate::estimator::Estimator::set_relocalization`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RelocalizationOptions {
    /// Whether requests are accepted (off by default; turned on with loop closure).
    pub enabled: bool,
    /// Window solves a request takes part in (VINS-Mono: 1).
    pub max_solves: usize,
    /// Fewest window observations of the matched tracks for a solve to use the request.
    pub min_residuals: usize,
}

impl Default for RelocalizationOptions {
    fn default() -> Self {
        Self {
            enabled: false,
            max_solves: 3,
            min_residuals: 10,
        }
    }
}

/// One loop-keyframe point matched to a feature track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelocalizationMatch {
    /// Track id of the window feature (the front end's feature id).
    pub track_id: u64,
    /// The point in the loop keyframe's camera frame, `X_l` (m).
    pub p_l: [f64; 3],
}

/// A verified loop handed to the window (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelocalizationRequest {
    /// Image time (s) of the keyframe that found the loop (it has left the window).
    pub query_t: f64,
    /// The loop keyframe's camera pose `T_gc,l` in the global frame (held constant).
    pub t_gc_loop: Se3,
    /// The matches.
    pub matches: Vec<RelocalizationMatch>,
    /// Initial guess of `D = T_gv` (e.g. from the loop's PnP pose).
    pub initial_drift: Drift,
    /// Whether the loop keyframe comes from a loaded map.
    pub to_map: bool,
}

/// What one window solve with a relocalisation gave.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelocalizationResult {
    /// Image time (s) of the newest window frame of the solve.
    pub t: f64,
    /// Image time (s) of the keyframe that found the loop.
    pub query_t: f64,
    /// The estimated drift `D = T_gv` (see the module docs).
    pub drift: Drift,
    /// Relocalisation residual blocks in the solve.
    pub residuals: usize,
    /// Root mean square of their reprojection error after the solve (px at the window's
    /// focal length).
    pub rms_px: f64,
    /// Which solve of the request this is (1, 2, …).
    pub solve: usize,
    /// Whether the loop keyframe comes from a loaded map.
    pub to_map: bool,
}

/// The relocalisation factor (see the module docs).
///
/// **Blocks**: pose `T_wb,k` (7), extrinsic `T_bc` (7), drift `[ψ, t]` (4); tangent sizes
/// `[6, 6, 4]` (`p + δp`, `q ⊗ Exp(δθ)` as the window's decoupled SE(3)). **Residual** (2).
/// Evaluation fails for `X_c = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct RelocalizationFactor {
    p_g: Vector3<f64>,
    bearing: Vector3<f64>,
    basis: SMatrix<f64, 2, 3>,
    sqrt_information: f64,
}

impl RelocalizationFactor {
    /// The fixed point `p_g` (global frame), the observed ray `ray` (any non-zero ray in the
    /// window camera, normalised here) and the scalar square-root information.
    pub fn new(p_g: Vector3<f64>, ray: Vector3<f64>, sqrt_information: f64) -> Self {
        let bearing = ray.normalize();
        Self {
            p_g,
            bearing,
            basis: tangent_basis(&bearing),
            sqrt_information,
        }
    }

    /// `X_v`, `X_b`, `X_c` of the point for the given blocks.
    fn camera_point(&self, pose: &[f64], ext: &[f64], drift: &[f64]) -> Option<Chain> {
        let (p_wb, r_wb) = read_pose(pose)?;
        let (t_bc, r_bc) = read_pose(ext)?;
        if drift.len() < 4 || drift.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let r_z = *UnitQuaternion::from_euler_angles(0.0, 0.0, drift[0])
            .to_rotation_matrix()
            .matrix();
        let t = Vector3::new(drift[1], drift[2], drift[3]);
        let x_v = r_z.transpose() * (self.p_g - t);
        let x_b = r_wb.transpose() * (x_v - p_wb);
        let x_c = r_bc.transpose() * (x_b - t_bc);
        Some(Chain {
            x_v,
            x_b,
            x_c,
            r_wb,
            r_bc,
            r_z,
        })
    }
}

/// The point along the chain `g → v → b → c` and the rotations of the chain.
struct Chain {
    x_v: Vector3<f64>,
    x_b: Vector3<f64>,
    x_c: Vector3<f64>,
    r_wb: Matrix3<f64>,
    r_bc: Matrix3<f64>,
    r_z: Matrix3<f64>,
}

/// `(p, R)` of a `[p, q (x, y, z, w)]` block; `None` if not finite or `q = 0`.
fn read_pose(x: &[f64]) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    if x.len() < 7 || x.iter().take(7).any(|v| !v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(x[6], x[3], x[4], x[5]);
    if q.norm() < 1e-12 {
        return None;
    }
    let r = *UnitQuaternion::from_quaternion(q)
        .to_rotation_matrix()
        .matrix();
    Some((Vector3::new(x[0], x[1], x[2]), r))
}

const SIZES: [usize; 3] = [7, 7, 4];
const TANGENT: [usize; 3] = [6, 6, 4];

fn write<const C: usize>(m: &SMatrix<f64, 2, C>, out: &mut [f64]) {
    for r in 0..2 {
        for c in 0..C {
            out[r * C + c] = m[(r, c)];
        }
    }
}

impl CostFunction for RelocalizationFactor {
    fn num_residuals(&self) -> usize {
        2
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &SIZES
    }
    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&TANGENT)
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        if parameters.len() < 3 || residuals.len() < 2 {
            return false;
        }
        let Some(m) = self.camera_point(parameters[0], parameters[1], parameters[2]) else {
            return false;
        };
        let (x_v, x_b, x_c) = (m.x_v, m.x_b, m.x_c);
        let norm = x_c.norm();
        if !(norm > 0.0 && norm.is_finite()) {
            return false;
        }
        let n = x_c / norm;
        let r = self.basis * (n - self.bearing) * self.sqrt_information;
        residuals[0] = r.x;
        residuals[1] = r.y;
        if !(r.x.is_finite() && r.y.is_finite()) {
            return false;
        }
        let Some(jacobians) = jacobians else {
            return true;
        };
        // ∂r/∂X_c = s B (I − n nᵀ)/|X_c|.
        let g: SMatrix<f64, 2, 3> =
            self.basis * ((Matrix3::identity() - n * n.transpose()) / norm) * self.sqrt_information;
        // ∂X_c/∂X_b = R_bcᵀ, ∂X_b/∂X_v = R_wbᵀ.
        let g_b = g * m.r_bc.transpose();
        let g_v = g_b * m.r_wb.transpose();
        if let Some(Some(out)) = jacobians.get_mut(0) {
            // ∂X_b/∂δp = −R_wbᵀ, ∂X_b/∂δθ = [X_b]×.
            let mut d = SMatrix::<f64, 2, 6>::zeros();
            d.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-g_v));
            d.fixed_view_mut::<2, 3>(0, 3).copy_from(&(g_b * hat(&x_b)));
            write(&d, out);
        }
        if let Some(Some(out)) = jacobians.get_mut(1) {
            // ∂X_c/∂δt_bc = −R_bcᵀ, ∂X_c/∂δθ_bc = [X_c]×.
            let mut d = SMatrix::<f64, 2, 6>::zeros();
            d.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-g_b));
            d.fixed_view_mut::<2, 3>(0, 3).copy_from(&(g * hat(&x_c)));
            write(&d, out);
        }
        if let Some(Some(out)) = jacobians.get_mut(2) {
            // ∂X_v/∂ψ = −e_z × X_v, ∂X_v/∂t = −R_zᵀ.
            let mut d = SMatrix::<f64, 2, 4>::zeros();
            let d_yaw = Vector3::new(x_v.y, -x_v.x, 0.0);
            d.fixed_view_mut::<2, 1>(0, 0).copy_from(&(g_v * d_yaw));
            d.fixed_view_mut::<2, 3>(0, 1)
                .copy_from(&(-g_v * m.r_z.transpose()));
            write(&d, out);
        }
        true
    }
}

/// The drift block values `[ψ, t]` of a [`Drift`].
fn drift_values(d: &Drift) -> [f64; 4] {
    [d.yaw, d.translation[0], d.translation[1], d.translation[2]]
}

fn drift_se3(d: &Drift) -> Se3 {
    Se3::new(d.rotation(), Vector3::from(d.translation))
}

/// An active request and its state.
#[derive(Debug, Clone)]
struct Active {
    request: RelocalizationRequest,
    /// Current estimate of `D`.
    drift: Drift,
    solves: usize,
}

/// The blocks one solve added.
#[derive(Debug, Clone)]
struct Attached {
    drift_block: ParameterBlockId,
    residuals: Vec<(
        ResidualBlockId,
        Arc<RelocalizationFactor>,
        [ParameterBlockId; 3],
    )>,
}

/// The estimator's relocalisation state: options, the active request, results not yet taken.
#[derive(Debug, Clone, Default)]
pub(crate) struct Relocalization {
    pub(crate) options: RelocalizationOptions,
    active: Option<Active>,
    attached: Option<Attached>,
    results: Vec<RelocalizationResult>,
    latest: Option<RelocalizationResult>,
}

impl Relocalization {
    /// Queues a request (replacing an active one). `false` when disabled or empty.
    pub(crate) fn request(&mut self, request: RelocalizationRequest) -> bool {
        if !self.options.enabled || request.matches.is_empty() || !request.t_gc_loop.is_finite() {
            return false;
        }
        let drift = request.initial_drift;
        self.active = Some(Active {
            request,
            drift,
            solves: 0,
        });
        true
    }

    /// Drops the active request and the newest result (estimator reset: its tracks and its
    /// VIO frame are gone).
    pub(crate) fn clear(&mut self) {
        self.active = None;
        self.attached = None;
        self.latest = None;
    }

    /// The results since the last call.
    pub(crate) fn drain(&mut self) -> Vec<RelocalizationResult> {
        std::mem::take(&mut self.results)
    }

    /// The newest result.
    pub(crate) fn latest(&self) -> Option<&RelocalizationResult> {
        self.latest.as_ref()
    }

    /// Before a window solve: adds the drift block and one factor per window observation of
    /// a matched track. Does nothing without an active request.
    pub(crate) fn attach(
        &mut self,
        window: &mut SlidingWindow,
        features: &FeatureManager,
    ) -> Result<(), WindowError> {
        let Some(active) = &self.active else {
            return Ok(());
        };
        let newest = window.frames.len().saturating_sub(1);
        let t_gc = active.request.t_gc_loop;
        let mut observations = Vec::new();
        for m in &active.request.matches {
            let Some(f) = features.feature(m.track_id) else {
                continue;
            };
            let p_g = t_gc.transform_point(&Vector3::from(m.p_l));
            for (k, o) in f.observations.iter().enumerate() {
                let frame = f.start_frame + k;
                if frame <= newest {
                    observations.push((frame, p_g, o.point));
                }
            }
        }
        if observations.len() < self.options.min_residuals.max(1) {
            self.active = None;
            return Ok(());
        }
        let s = window.settings.sqrt_information;
        let loss = window.settings.loss.clone();
        let drift_block = window
            .problem
            .add_parameter_block(&drift_values(&active.drift));
        let mut residuals = Vec::with_capacity(observations.len());
        for (frame, p_g, ray) in observations {
            let blocks = [window.frames[frame].pose, window.extrinsic, drift_block];
            let factor = Arc::new(RelocalizationFactor::new(p_g, ray, s));
            let id =
                window
                    .problem
                    .add_residual_block_arc(factor.clone(), loss.clone(), &blocks)?;
            residuals.push((id, factor, blocks));
        }
        window.extra_variables.push(drift_block);
        self.attached = Some(Attached {
            drift_block,
            residuals,
        });
        Ok(())
    }

    /// After the solve (and a gauge re-anchoring `gauge`, the transform applied to the
    /// window's world frame): reads `D`, removes the block and its residuals, records the
    /// result at image time `t`.
    pub(crate) fn detach(
        &mut self,
        window: &mut SlidingWindow,
        t: f64,
        gauge: Option<&Se3>,
        focal_length: f64,
    ) -> Result<(), WindowError> {
        let Some(attached) = self.attached.take() else {
            return Ok(());
        };
        window
            .extra_variables
            .retain(|b| *b != attached.drift_block);
        let values = window.problem.parameter_values(attached.drift_block)?;
        let solved = Drift {
            yaw: values[0],
            translation: [values[1], values[2], values[3]],
        };
        // Reprojection error after the solve (before the re-anchoring, with the blocks as
        // solved).
        let (mut sum, mut n) = (0.0, 0usize);
        let s = window.settings.sqrt_information;
        for (_, factor, blocks) in &attached.residuals {
            let values: Vec<&[f64]> = blocks
                .iter()
                .filter_map(|b| window.problem.parameter_values(*b).ok())
                .collect();
            let mut r = [0.0; 2];
            if values.len() == 3 && factor.evaluate(&values, &mut r, None) {
                sum += (r[0] * r[0] + r[1] * r[1]) / (s * s);
                n += 1;
            }
        }
        window
            .problem
            .remove_parameter_block(attached.drift_block)?;
        let Some(active) = self.active.as_mut() else {
            return Ok(());
        };
        // The window moved by `g` (X_v' = g X_v): D' = D g⁻¹.
        let drift = match gauge {
            Some(g) => {
                let d = drift_se3(&solved).compose(&g.inverse());
                let (_, _, yaw) = rpy_from_quaternion(&d.rotation);
                Drift {
                    yaw,
                    translation: d.translation.into(),
                }
            }
            None => solved,
        };
        let finite = drift.yaw.is_finite() && drift.translation.iter().all(|v| v.is_finite());
        if !finite {
            self.active = None;
            return Ok(());
        }
        active.drift = drift;
        active.solves += 1;
        let result = RelocalizationResult {
            t,
            query_t: active.request.query_t,
            drift,
            residuals: attached.residuals.len(),
            rms_px: (sum / n.max(1) as f64).sqrt() * focal_length,
            solve: active.solves,
            to_map: active.request.to_map,
        };
        if active.solves >= self.options.max_solves {
            self.active = None;
        }
        self.results.push(result);
        self.latest = Some(result);
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use factorgraph::manifold::Se3Manifold;
    use factorgraph::testing::check_cost_function_jacobians;
    use factorgraph::Manifold;

    fn block(t: &Se3) -> [f64; 7] {
        let q = t.rotation.quaternion();
        let p = t.translation;
        [p.x, p.y, p.z, q.i, q.j, q.k, q.w]
    }

    #[test]
    fn relocalization_factor_jacobians_match_numerical_differences_in_the_tangent_space() {
        let pose = Se3::new(
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7),
            Vector3::new(0.4, -1.0, 1.2),
        );
        let ext = Se3::new(
            UnitQuaternion::from_euler_angles(-1.5, 0.02, -1.58),
            Vector3::new(0.05, -0.02, 0.01),
        );
        let drift = [0.3, 0.5, -0.2, 0.1];
        let d = Drift {
            yaw: drift[0],
            translation: [drift[1], drift[2], drift[3]],
        };
        // A point 3 m in front of the camera, in the global frame, observed 2 px off.
        let t_gc = drift_se3(&d).compose(&pose).compose(&ext);
        let p_g = t_gc.transform_point(&Vector3::new(0.3, -0.2, 3.0));
        let factor = RelocalizationFactor::new(p_g, Vector3::new(0.105, -0.062, 1.0), 460.0);
        let se3 = Se3Manifold::decoupled();
        let manifolds: [Option<&dyn Manifold>; 3] = [Some(&se3), Some(&se3), None];
        let report = check_cost_function_jacobians(
            &factor,
            &manifolds,
            &[&block(&pose), &block(&ext), &drift],
            1e-6,
        );
        assert!(report.ok, "{report}");
        // At the true drift and a perfect observation the residual is zero.
        let x_c = Vector3::new(0.3, -0.2, 3.0);
        let exact = RelocalizationFactor::new(p_g, x_c, 460.0);
        let mut r = [1.0; 2];
        assert!(exact.evaluate(&[&block(&pose), &block(&ext), &drift], &mut r, None));
        assert!(r[0].abs() < 1e-9 && r[1].abs() < 1e-9, "{r:?}");
    }

    struct SimRun {
        results: Vec<RelocalizationResult>,
        states: Vec<(f64, Option<factors::imu::ImuState>)>,
        accepted: bool,
    }

    /// The simulator's figure-eight, estimated in a VIO frame `vio_frame` (truth moved by it),
    /// with a request made at `request_at` (s): the loop keyframe is the true camera at 1 s,
    /// its points the landmarks of the newest frame's tracks (with `point_noise` m of noise),
    /// the initial drift `D_true` perturbed by `guess_error`.
    fn sim_run(
        options: Option<RelocalizationOptions>,
        vio_frame: Se3,
        request_at: Option<f64>,
        guess_error: (f64, Vector3<f64>),
        point_noise: f64,
    ) -> SimRun {
        use crate::estimator::window::tests::sim_config;
        use crate::estimator::{Estimator, TruthInitializer};
        use crate::sim::{simulate, SimConfig};
        use factors::imu::Timestamp;
        use rand::{Rng, SeedableRng};
        let sim = SimConfig {
            duration: 3.5,
            ..Default::default()
        };
        let data = Arc::new(simulate(&sim));
        let truth = data.clone();
        // No time budget and one thread: the solves do not depend on the machine's load, so
        // two runs can be compared bit for bit.
        let config = crate::estimator::EstimatorConfig {
            max_solver_time: 1e9,
            num_threads: 1,
            ..sim_config(&sim)
        };
        let mut est = Estimator::with_initializer(
            config,
            Box::new(TruthInitializer(move |t| {
                truth.ground_truth_at(t).map(|g| {
                    let mut s = g.state;
                    s.t_wb = vio_frame * s.t_wb;
                    s.v_wb = vio_frame.rotation * s.v_wb;
                    s
                })
            })),
        )
        .unwrap();
        if let Some(o) = options {
            est.set_relocalization(o);
        }
        let d_true = Drift::from_poses(&vio_frame, &Se3::identity());
        let t_gc = data
            .ground_truth_at(1.0)
            .unwrap()
            .state
            .t_wb
            .compose(&sim.t_bc);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut imu = data.sequence.imu.iter().peekable();
        let (mut results, mut states, mut accepted) = (Vec::new(), Vec::new(), false);
        let mut requested = false;
        for frame in &data.sequence.frames {
            while let Some(s) = imu.next_if(|s| s.time <= Timestamp::from_seconds(frame.t)) {
                est.push_imu(*s);
            }
            if let Some(s) = imu.next() {
                est.push_imu(*s);
            }
            let r = est.push_frame(frame);
            states.push((frame.t, r.state));
            results.extend(est.drain_relocalizations());
            if request_at.is_some_and(|t| frame.t >= t) && !requested {
                requested = true;
                let matches = frame
                    .observations
                    .iter()
                    .map(|o| {
                        let noise = Vector3::new(
                            rng.random::<f64>() - 0.5,
                            rng.random::<f64>() - 0.5,
                            rng.random::<f64>() - 0.5,
                        ) * (2.0 * point_noise);
                        let p =
                            t_gc.inverse_transform_point(&data.landmarks[o.feature_id as usize]);
                        RelocalizationMatch {
                            track_id: o.feature_id,
                            p_l: (p + noise).into(),
                        }
                    })
                    .collect();
                accepted = est.relocalize(RelocalizationRequest {
                    query_t: frame.t,
                    t_gc_loop: t_gc,
                    matches,
                    initial_drift: Drift {
                        yaw: d_true.yaw + guess_error.0,
                        translation: (Vector3::from(d_true.translation) + guess_error.1).into(),
                    },
                    to_map: true,
                });
            }
        }
        SimRun {
            results,
            states,
            accepted,
        }
    }

    #[test]
    fn window_relocalization_recovers_a_known_yaw_and_position_offset() {
        let vio_frame = Se3::new(
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.8),
            Vector3::new(1.5, -0.7, 0.2),
        );
        let d_true = Drift::from_poses(&vio_frame, &Se3::identity());
        // Guess 3° and 0.25 m off; map points with ±1 cm of noise.
        let run = sim_run(
            Some(RelocalizationOptions {
                enabled: true,
                ..Default::default()
            }),
            vio_frame,
            Some(2.5),
            (3f64.to_radians(), Vector3::new(0.2, -0.1, 0.1)),
            0.01,
        );
        assert!(run.accepted);
        assert_eq!(
            run.results.len(),
            RelocalizationOptions::default().max_solves
        );
        for r in &run.results {
            let yaw = (r.drift.yaw - d_true.yaw).abs().to_degrees();
            let pos =
                (Vector3::from(r.drift.translation) - Vector3::from(d_true.translation)).norm();
            println!(
                "solve {}: {} residuals, rms {:.2} px, drift error {yaw:.4} deg / {pos:.4} m",
                r.solve, r.residuals, r.rms_px
            );
            assert!(r.residuals >= 100, "{r:?}");
            // Measured 0.07° / 9 mm (it includes the window's own VIO error after 2.5 s);
            // tolerance 0.15° and 1.5 cm.
            assert!(yaw < 0.15 && pos < 0.015, "{r:?}");
        }
    }

    #[test]
    fn relocalization_off_or_without_requests_leaves_the_estimator_bit_identical() {
        let vio_frame = Se3::identity();
        let none = (0.0, Vector3::zeros());
        let base = sim_run(None, vio_frame, None, none, 0.0);
        let idle = sim_run(
            Some(RelocalizationOptions {
                enabled: true,
                ..Default::default()
            }),
            vio_frame,
            None,
            none,
            0.0,
        );
        // Off: a request is refused and changes nothing.
        let off = sim_run(None, vio_frame, Some(2.0), none, 0.0);
        assert!(!off.accepted && off.results.is_empty());
        assert!(base.states.iter().filter(|s| s.1.is_some()).count() > 40);
        assert_eq!(base.states, idle.states);
        assert_eq!(base.states, off.states);
    }

    #[test]
    fn relocalization_factor_refuses_degenerate_input() {
        let factor = RelocalizationFactor::new(Vector3::zeros(), Vector3::z(), 1.0);
        let id = block(&Se3::identity());
        let mut r = [0.0; 2];
        // X_c = 0.
        assert!(!factor.evaluate(&[&id, &id, &[0.0; 4]], &mut r, None));
        let nan = [f64::NAN, 0.0, 0.0, 0.0];
        assert!(!factor.evaluate(&[&id, &id, &nan], &mut r, None));
        assert!(!factor.evaluate(&[&id, &id], &mut r, None));
    }
}
