//! Online calibration of the camera–IMU rotation `q_bc` from relative rotations (VINS-Mono's
//! `InitialEXRotation::CalibrationExRotation`, the `estimate_extrinsic: 2` path).
//!
//! # Hand-eye equation
//!
//! For consecutive frames `k → k+1` the camera rotation `q_{ck ck+1}` (from the essential matrix,
//! [`relative_rotation`]) and the IMU rotation `q_{bk bk+1}` (the preintegrated `γ`) satisfy
//! `q_{ck ck+1} = q_cb ⊗ q_{bk bk+1} ⊗ q_bc`, i.e.
//!
//! ```text
//! q_{ck ck+1} ⊗ q_cb = q_cb ⊗ q_{bk bk+1}   ⇔   (L(q_{ck ck+1}) − R(q_{bk bk+1})) q_cb = 0
//! ```
//!
//! with the left / right quaternion-product matrices (`[x, y, z, w]` order)
//! `L(q) = [[w I + [v]ₓ, v], [−vᵀ, w]]`, `R(q) = [[w I − [v]ₓ, v], [−vᵀ, w]]`. The pairs are
//! stacked into `A` (4 rows per pair), each weighted by a Huber-like factor
//! `w = min(1, huber_deg / ∠(q_{ck ck+1}, q_bcᵀ-predicted))` where the predicted camera rotation
//! uses the current estimate `q_cb q_{bk bk+1} q_bc`. `q_cb` is the right singular vector of `A`
//! for the smallest singular value (here the eigenvector of `AᵀA`), `q_bc = q_cb⁻¹`.
//!
//! The estimate is accepted once at least `min_frames` pairs were pushed and the second-smallest
//! singular value exceeds `min_condition` (VINS-Mono: `WINDOW_SIZE` pairs, 0.25): rotation about
//! at least two axes makes the null space one-dimensional.

use nalgebra::{Matrix3, Matrix4, SymmetricEigen, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use super::initial_sfm::{correspondences, relative_pose_from_matches};
use super::SfmOptions;
use crate::types::CameraFrame;
use factorgraph::lie::hat;

/// Options of [`ExtrinsicRotationEstimator`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExtrinsicRotationOptions {
    /// Minimum number of rotation pairs before an estimate is returned (VINS-Mono:
    /// `WINDOW_SIZE` = 10).
    pub min_frames: usize,
    /// Minimum second-smallest singular value of the stacked system (VINS-Mono: 0.25).
    pub min_condition: f64,
    /// Angular residual (deg) above which a pair is down-weighted by `huber_deg / residual`
    /// (VINS-Mono: 5).
    pub huber_deg: f64,
}

impl Default for ExtrinsicRotationOptions {
    fn default() -> Self {
        Self {
            min_frames: 10,
            min_condition: 0.25,
            huber_deg: 5.0,
        }
    }
}

impl From<&super::EstimatorConfig> for ExtrinsicRotationOptions {
    fn from(config: &super::EstimatorConfig) -> Self {
        Self {
            min_frames: config.window_size,
            ..Self::default()
        }
    }
}

/// Accumulates rotation pairs and solves the hand-eye rotation (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ExtrinsicRotationEstimator {
    options: ExtrinsicRotationOptions,
    /// `(q_{ck ck+1}, q_{bk bk+1})` pairs.
    pairs: Vec<(UnitQuaternion<f64>, UnitQuaternion<f64>)>,
    q_bc: UnitQuaternion<f64>,
    /// Singular values of the stacked system, ascending.
    singular_values: Vector4<f64>,
}

/// `L(q)` with `q ⊗ p = L(q) p` (`[x, y, z, w]` order).
fn left_matrix(q: &UnitQuaternion<f64>) -> Matrix4<f64> {
    let (w, v) = (q.w, q.imag());
    quaternion_matrix(w * Matrix3::identity() + hat(&v), &v, w)
}

/// `R(q)` with `p ⊗ q = R(q) p` (`[x, y, z, w]` order).
fn right_matrix(q: &UnitQuaternion<f64>) -> Matrix4<f64> {
    let (w, v) = (q.w, q.imag());
    quaternion_matrix(w * Matrix3::identity() - hat(&v), &v, w)
}

fn quaternion_matrix(top_left: Matrix3<f64>, v: &Vector3<f64>, w: f64) -> Matrix4<f64> {
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&top_left);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(v);
    m.fixed_view_mut::<1, 3>(3, 0).copy_from(&(-v.transpose()));
    m[(3, 3)] = w;
    m
}

impl ExtrinsicRotationEstimator {
    /// An empty estimator (current estimate: identity).
    pub fn new(options: ExtrinsicRotationOptions) -> Self {
        Self {
            options,
            pairs: Vec::new(),
            q_bc: UnitQuaternion::identity(),
            singular_values: Vector4::zeros(),
        }
    }

    /// Adds the relative rotations of one frame pair, `q_ck_ck1` from vision and `q_bk_bk1` from
    /// the IMU, re-solves, and returns `Some(q_bc)` (camera → body) once the conditions of the
    /// module docs hold.
    pub fn push(
        &mut self,
        q_ck_ck1: UnitQuaternion<f64>,
        q_bk_bk1: UnitQuaternion<f64>,
    ) -> Option<UnitQuaternion<f64>> {
        self.pairs.push((q_ck_ck1, q_bk_bk1));
        self.solve();
        self.is_converged().then_some(self.q_bc)
    }

    fn solve(&mut self) {
        let mut ata = Matrix4::zeros();
        for (q_c, q_b) in &self.pairs {
            let predicted = self.q_bc.inverse() * q_b * self.q_bc;
            let residual_deg = q_c.angle_to(&predicted).to_degrees();
            let weight = if residual_deg > self.options.huber_deg {
                self.options.huber_deg / residual_deg
            } else {
                1.0
            };
            let a = weight * (left_matrix(q_c) - right_matrix(q_b));
            ata += a.transpose() * a;
        }
        let eigen = SymmetricEigen::new(ata);
        let mut order = [0usize, 1, 2, 3];
        order.sort_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j]));
        let x: Vector4<f64> = eigen.eigenvectors.column(order[0]).into();
        if !x.iter().all(|v| v.is_finite()) || x.norm() == 0.0 {
            return;
        }
        let q_cb =
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(x[3], x[0], x[1], x[2]));
        self.q_bc = q_cb.inverse();
        self.singular_values = Vector4::from_fn(|k, _| eigen.eigenvalues[order[k]].max(0.0).sqrt());
    }

    /// `true` when enough pairs were pushed and the system is well conditioned.
    pub fn is_converged(&self) -> bool {
        self.pairs.len() >= self.options.min_frames && self.condition() > self.options.min_condition
    }

    /// The current estimate of `q_bc` (meaningful once [`is_converged`](Self::is_converged)).
    pub fn estimate(&self) -> UnitQuaternion<f64> {
        self.q_bc
    }

    /// The second-smallest singular value of the stacked system (VINS-Mono's `ric_cov(1)`).
    pub fn condition(&self) -> f64 {
        self.singular_values[1]
    }

    /// Number of pairs pushed.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// No pair pushed yet.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }
}

/// The camera rotation `q_{ca cb}` (camera `b` → camera `a`) between two frames from the essential
/// matrix in RANSAC (VINS-Mono's `solveRelativeR`); `None` with fewer than
/// `max(9, min_relative_pose_inliers)` correspondences or when the relative pose fails.
pub fn relative_rotation(
    a: &CameraFrame,
    b: &CameraFrame,
    options: &SfmOptions,
) -> Option<UnitQuaternion<f64>> {
    let matches = correspondences(a, b);
    if matches.len() < options.min_relative_pose_inliers.max(9) {
        return None;
    }
    let (t_ba, _) = relative_pose_from_matches(&matches, options).ok()?;
    Some(t_ba.rotation.inverse())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::estimator::alignment::tests::preintegrations_for;
    use crate::sim::{simulate, SimConfig};

    #[test]
    fn quaternion_product_matrices() {
        let p = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.1, 0.7));
        let q = UnitQuaternion::from_scaled_axis(Vector3::new(-0.5, 0.2, 0.1));
        let c = |q: &UnitQuaternion<f64>| Vector4::new(q.i, q.j, q.k, q.w);
        assert!((left_matrix(&p) * c(&q) - c(&(p * q))).norm() < 1e-12);
        assert!((right_matrix(&q) * c(&p) - c(&(p * q))).norm() < 1e-12);
    }

    #[test]
    fn recovers_the_simulator_extrinsic_rotation_from_a_figure_eight() {
        const STRIDE: usize = 5;
        let sim = SimConfig {
            duration: 20.0,
            num_landmarks: 800,
            ..SimConfig::default()
        };
        let data = simulate(&sim);
        // Frame pairs STRIDE/20 s apart (keyframe-like), IMU rotations from the preintegration at the
        // true initial gyro bias (as after a static initialisation) or at zero bias.
        let indices: Vec<usize> = (0..400).step_by(STRIDE).collect();
        let options = SfmOptions::default();
        let run = |bias_gyro: Vector3<f64>| {
            let mut pre = preintegrations_for(&data, &sim, &indices);
            for p in &mut pre {
                p.repropagate(factors::imu::ImuBias {
                    accel: Vector3::zeros(),
                    gyro: bias_gyro,
                });
            }
            let mut estimator =
                ExtrinsicRotationEstimator::new(ExtrinsicRotationOptions::default());
            let mut first = None;
            for (k, w) in indices.windows(2).enumerate() {
                let frames = &data.sequence.frames;
                let Some(q_c) = relative_rotation(&frames[w[0]], &frames[w[1]], &options) else {
                    continue;
                };
                if let Some(q_bc) = estimator.push(q_c, pre[k].delta_rotation()) {
                    let err = q_bc.angle_to(&sim.t_bc.rotation).to_degrees();
                    first.get_or_insert((estimator.len(), estimator.condition(), err));
                }
            }
            let last = estimator
                .estimate()
                .angle_to(&sim.t_bc.rotation)
                .to_degrees();
            first.map(|(n, c, e)| (n, c, e, estimator.len(), last))
        };
        let (n, condition, err, n_all, err_all) =
            run(sim.initial_bias_gyro).expect("no converged extrinsic");
        let uncorrected = run(Vector3::zeros());
        println!(
            "extrinsic rotation: first accepted after {n} pairs (condition {condition:.3}), error \
             {err:.3} deg; after {n_all} pairs {err_all:.3} deg; with the gyro bias uncorrected \
             (first n, condition, error, all n, error): {uncorrected:?}"
        );
        // Limited by the 1 px noise of the essential-matrix rotations over 0.25 s baselines: 2.3°
        // at VINS-Mono's acceptance (34 pairs, condition 0.25), 1.2° after all 79 pairs.
        assert!(err < 3.0, "q_bc error {err} deg at acceptance");
        assert!(err_all < 1.5, "q_bc error {err_all} deg after all pairs");
    }

    #[test]
    fn not_converged_before_enough_pairs() {
        let mut e = ExtrinsicRotationEstimator::new(ExtrinsicRotationOptions::default());
        let q_bc = UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 1.2, -0.3));
        for k in 0..9 {
            let q_b = UnitQuaternion::from_scaled_axis(Vector3::new(0.1 * k as f64, 0.05, -0.1));
            assert!(e.push(q_bc.inverse() * q_b * q_bc, q_b).is_none());
        }
        let q_b = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.3, 0.2));
        let got = e.push(q_bc.inverse() * q_b * q_bc, q_b).unwrap();
        assert!(got.angle_to(&q_bc) < 1e-6);
    }
}
