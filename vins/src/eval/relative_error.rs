//! Relative error over sub-trajectories, rpg-style (Zhang & Scaramuzza, "A Tutorial on
//! Quantitative Trajectory Evaluation for Visual(-Inertial) Odometry", IROS 2018).
//!
//! For each sub-trajectory length `L` (by default 10, 20, 30, 40 and 50 % of the reference's
//! path length, truncated to centimetres as rpg_trajectory_evaluation does), every pose `i`
//! starts a sub-trajectory that ends at the pose `j ≥ i` whose travelled reference distance
//! `d_j − d_i` is closest to `L`, kept when `|d_j − d_i − L| < max_distance_ratio · L`. With
//! reference poses `G` and aligned estimate poses `E`, the error of the pair expressed in the
//! (reference) world orientation of the pose `j` is
//!
//! ```text
//! Δ_ij = (G_i⁻¹ G_j)⁻¹ (E_i⁻¹ E_j),   Δ_w = R_E,j Δ_ij R_E,jᵀ
//! e_t = |t(Δ_w)| (m), e_t% = 100 e_t / L, e_R = |Log R(Δ_w)| (deg), e_R/L (deg/m),
//! yaw = |ψ(R(Δ_w))|, gravity = sqrt(θ² + φ²)   (ZYX Euler angles ψ, θ, φ of R(Δ_w), deg)
//! ```
//!
//! Differences from rpg: the estimate passed in is already aligned (rpg uses the raw estimate
//! with the alignment's scale), so the yaw/gravity split is in the reference's world frame,
//! where z is vertical; the norms and angles are the same.

use factorgraph::lie::log_so3;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use super::error::EvalError;
use super::rpe::relative_error_pose;
use super::statistics::Statistics;
use super::trajectory::{nearest_distance_index, Trajectory};

/// Options of [`sub_trajectory_errors`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SubTrajectoryOptions {
    /// Explicit sub-trajectory lengths (m); when empty, `path_fractions` of the path are used.
    pub distances: Vec<f64>,
    /// Fractions of the reference's path length (rpg: 0.1 … 0.5).
    pub path_fractions: Vec<f64>,
    /// Accepted deviation of a sub-trajectory's length, relative to `L` (rpg: 0.2).
    pub max_distance_ratio: f64,
}

impl Default for SubTrajectoryOptions {
    fn default() -> Self {
        Self {
            distances: Vec::new(),
            path_fractions: vec![0.1, 0.2, 0.3, 0.4, 0.5],
            max_distance_ratio: 0.2,
        }
    }
}

impl SubTrajectoryOptions {
    /// Errors for non-positive lengths or fractions, or a negative ratio.
    pub fn validate(&self) -> Result<(), EvalError> {
        if self
            .distances
            .iter()
            .chain(&self.path_fractions)
            .any(|d| !(*d > 0.0) || !d.is_finite())
        {
            return Err(EvalError::InvalidOption(
                "sub-trajectory lengths and fractions must be > 0".into(),
            ));
        }
        if !(self.max_distance_ratio >= 0.0) {
            return Err(EvalError::InvalidOption(
                "max_distance_ratio must be ≥ 0".into(),
            ));
        }
        Ok(())
    }

    /// The lengths `L` (m) for a reference path of `path_length` metres.
    pub fn lengths(&self, path_length: f64) -> Vec<f64> {
        if !self.distances.is_empty() {
            return self.distances.clone();
        }
        self.path_fractions
            .iter()
            .map(|f| (f * path_length * 100.0).trunc() / 100.0)
            .filter(|&l| l > 0.0)
            .collect()
    }
}

/// The errors of every sub-trajectory of one length `L`.
#[derive(Debug, Clone, PartialEq)]
pub struct SubTrajectoryError {
    /// `L` (m).
    pub distance_m: f64,
    /// The pairs `(i, j)`.
    pub pairs: Vec<(usize, usize)>,
    /// `e_t` per pair (m).
    pub translation_m: Vec<f64>,
    /// `e_t%` per pair (% of `L`).
    pub translation_percent: Vec<f64>,
    /// `e_R` per pair (deg).
    pub rotation_deg: Vec<f64>,
    /// `e_R / L` per pair (deg/m).
    pub rotation_deg_per_m: Vec<f64>,
    /// `|ψ|` per pair (deg).
    pub yaw_deg: Vec<f64>,
    /// Roll-pitch error per pair (deg).
    pub gravity_deg: Vec<f64>,
}

/// The statistics of a [`SubTrajectoryError`] (`None` fields when it has no pair).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SubTrajectoryStatistics {
    /// `L` (m).
    pub distance_m: f64,
    /// Number of pairs.
    pub pairs: usize,
    /// Of `translation_m`.
    pub translation_m: Option<Statistics>,
    /// Of `translation_percent`.
    pub translation_percent: Option<Statistics>,
    /// Of `rotation_deg`.
    pub rotation_deg: Option<Statistics>,
    /// Of `rotation_deg_per_m`.
    pub rotation_deg_per_m: Option<Statistics>,
    /// Of `yaw_deg`.
    pub yaw_deg: Option<Statistics>,
    /// Of `gravity_deg`.
    pub gravity_deg: Option<Statistics>,
}

impl SubTrajectoryError {
    /// The statistics of each error kind.
    pub fn statistics(&self) -> SubTrajectoryStatistics {
        SubTrajectoryStatistics {
            distance_m: self.distance_m,
            pairs: self.pairs.len(),
            translation_m: Statistics::compute(&self.translation_m),
            translation_percent: Statistics::compute(&self.translation_percent),
            rotation_deg: Statistics::compute(&self.rotation_deg),
            rotation_deg_per_m: Statistics::compute(&self.rotation_deg_per_m),
            yaw_deg: Statistics::compute(&self.yaw_deg),
            gravity_deg: Statistics::compute(&self.gravity_deg),
        }
    }
}

/// ZYX Euler angles `(ψ, θ, φ)` of `R = R_z(ψ) R_y(θ) R_x(φ)` (rad).
pub fn yaw_pitch_roll(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    let pitch = (-r[(2, 0)]).atan2(r[(2, 1)].hypot(r[(2, 2)]));
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    (yaw, pitch, roll)
}

/// The sub-trajectory errors of an associated, aligned `estimate` for every length of `options`.
pub fn sub_trajectory_errors(
    reference: &Trajectory,
    estimate: &Trajectory,
    options: &SubTrajectoryOptions,
) -> Result<Vec<SubTrajectoryError>, EvalError> {
    options.validate()?;
    if reference.len() != estimate.len() {
        return Err(EvalError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    let distances = reference.accumulated_distances();
    let path_length = distances.last().copied().unwrap_or(0.0);
    let (g, e) = (&reference.poses, &estimate.poses);
    let mut out = Vec::new();
    for length in options.lengths(path_length) {
        let max_diff = options.max_distance_ratio * length;
        let mut result = SubTrajectoryError {
            distance_m: length,
            pairs: Vec::new(),
            translation_m: Vec::new(),
            translation_percent: Vec::new(),
            rotation_deg: Vec::new(),
            rotation_deg_per_m: Vec::new(),
            yaw_deg: Vec::new(),
            gravity_deg: Vec::new(),
        };
        for i in 0..distances.len() {
            let Some(j) = nearest_distance_index(&distances, i, distances[i] + length) else {
                continue;
            };
            if !((distances[j] - (distances[i] + length)).abs() < max_diff) {
                continue;
            }
            let delta = relative_error_pose(&g[i], &g[j], &e[i], &e[j]);
            let r_j = e[j].rotation;
            let t_w = r_j * delta.translation;
            let r_w = r_j * delta.rotation * r_j.inverse();
            let (yaw, pitch, roll) = yaw_pitch_roll(r_w.to_rotation_matrix().matrix());
            let t = t_w.norm();
            let angle = log_so3(&r_w).norm().to_degrees();
            result.pairs.push((i, j));
            result.translation_m.push(t);
            result.translation_percent.push(100.0 * t / length);
            result.rotation_deg.push(angle);
            result.rotation_deg_per_m.push(angle / length);
            result.yaw_deg.push(yaw.abs().to_degrees());
            result.gravity_deg.push(pitch.hypot(roll).to_degrees());
        }
        out.push(result);
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use factorgraph::lie::Se3;
    use nalgebra::{Rotation3, UnitQuaternion, Vector3};

    #[test]
    fn euler_angles_round_trip() {
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.3); // roll, pitch, yaw
        let (y, p, ro) = yaw_pitch_roll(r.matrix());
        assert!((y - 0.3).abs() < 1e-14 && (p + 0.2).abs() < 1e-14 && (ro - 0.1).abs() < 1e-14);
    }

    #[test]
    fn scale_drift_gives_a_fixed_percentage() {
        // 101 poses 1 m apart on a line; the estimate travels 1.02 m per step: 2 % drift.
        let line = |step: f64| -> Vec<Se3> {
            (0..101)
                .map(|i| {
                    Se3::new(
                        UnitQuaternion::identity(),
                        Vector3::new(i as f64 * step, 0.0, 0.0),
                    )
                })
                .collect()
        };
        let stamps: Vec<f64> = (0..101).map(|i| i as f64).collect();
        let reference = Trajectory::new(stamps.clone(), line(1.0)).unwrap();
        let estimate = Trajectory::new(stamps, line(1.02)).unwrap();
        let errors =
            sub_trajectory_errors(&reference, &estimate, &SubTrajectoryOptions::default()).unwrap();
        assert_eq!(
            errors.iter().map(|e| e.distance_m).collect::<Vec<_>>(),
            vec![10.0, 20.0, 30.0, 40.0, 50.0]
        );
        for e in &errors {
            // Starts 0 ..= 100 − L, since later ones cannot reach L within 20 %… except up to 0.2 L short.
            assert!(e.pairs.len() >= 101 - e.distance_m as usize);
            let s = e.statistics();
            let pct = s.translation_percent.unwrap();
            assert!((pct.median - 2.0).abs() < 1e-9, "{pct:?}");
            assert_eq!(s.rotation_deg.unwrap().max, 0.0);
        }
        let explicit = SubTrajectoryOptions {
            distances: vec![5.0],
            ..Default::default()
        };
        let e = sub_trajectory_errors(&reference, &estimate, &explicit).unwrap();
        assert!((e[0].translation_m[0] - 0.1).abs() < 1e-12);
        assert!(SubTrajectoryOptions {
            distances: vec![-1.0],
            ..Default::default()
        }
        .validate()
        .is_err());
    }
}
