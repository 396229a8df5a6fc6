//! Relative pose error, evo-style (`evo_rpe`): the error of the motion between pose pairs.
//!
//! For a pair `(i, j)` with reference poses `Q` and estimate poses `P` (TUM RGB-D benchmark,
//! Sturm et al. 2012):
//!
//! ```text
//! E_ij = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j),   e_t = |t(E_ij)| (m),   e_R = |Log R(E_ij)| · 180/π (deg)
//! ```
//!
//! Pairs are chosen on the estimate's poses (evo's default; `pairs_from_reference` switches):
//!
//! - **frames**: consecutive `(0, δ), (δ, 2δ), …`, or all `(i, i + δ)` with `all_pairs`;
//! - **metres**: consecutive — a new pair ends where the path travelled since the last pair's
//!   end reaches `δ`; all pairs — for each `i`, the `j > i` whose path distance from `i` is
//!   closest to `δ`, kept when within `δ · relative_tolerance`;
//! - **degrees**: consecutive — where the summed rotation angle of the steps since the last
//!   pair reaches `δ`; all pairs — every `(i, j)` with `|∠(R_iᵀ R_j) − δ| ≤ δ · relative_tolerance`
//!   (quadratic in the number of poses).
//!
//! The RPE is invariant to a rigid alignment of the estimate; a Sim(3) alignment's scale does
//! change it, so pass the aligned estimate.

use std::fmt;
use std::str::FromStr;

use factorgraph::lie::{log_so3, Se3};
use serde::{Deserialize, Serialize};

use super::error::EvalError;
use super::statistics::Statistics;
use super::trajectory::{nearest_distance_index, Trajectory};

/// The unit of the RPE step `δ`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DeltaUnit {
    /// Poses (an integer count).
    #[default]
    Frames,
    /// Metres of travelled path.
    Meters,
    /// Degrees of rotation.
    Degrees,
}

impl DeltaUnit {
    /// `f`, `m` or `deg` (evo's `--delta_unit` letters are `f`, `m`, `d`).
    pub fn name(self) -> &'static str {
        match self {
            DeltaUnit::Frames => "f",
            DeltaUnit::Meters => "m",
            DeltaUnit::Degrees => "deg",
        }
    }
}

impl fmt::Display for DeltaUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DeltaUnit {
    type Err = EvalError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "f" | "frames" => Ok(DeltaUnit::Frames),
            "m" | "meters" | "metres" => Ok(DeltaUnit::Meters),
            "d" | "deg" | "degrees" => Ok(DeltaUnit::Degrees),
            _ => Err(EvalError::InvalidOption(format!(
                "unknown delta unit {s:?} (expected f, m or deg)"
            ))),
        }
    }
}

/// Options of [`relative_pose_error`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RpeOptions {
    /// The step `δ` (frames, metres or degrees).
    pub delta: f64,
    /// The unit of `δ`.
    pub unit: DeltaUnit,
    /// All pairs `(i, i + δ)` instead of consecutive, non-overlapping ones.
    pub all_pairs: bool,
    /// Accepted relative deviation from `δ` of a pair in all-pairs metres/degrees mode.
    pub relative_tolerance: f64,
    /// Choose the pairs on the reference's path instead of the estimate's.
    pub pairs_from_reference: bool,
}

impl Default for RpeOptions {
    fn default() -> Self {
        Self {
            delta: 1.0,
            unit: DeltaUnit::Frames,
            all_pairs: false,
            relative_tolerance: 0.1,
            pairs_from_reference: false,
        }
    }
}

impl RpeOptions {
    /// Errors for `δ ≤ 0`, a non-integer frame count, an angle over 180° or a negative tolerance.
    pub fn validate(&self) -> Result<(), EvalError> {
        if !(self.delta > 0.0) || !self.delta.is_finite() {
            return Err(EvalError::InvalidOption(format!(
                "RPE delta must be > 0, got {}",
                self.delta
            )));
        }
        if self.unit == DeltaUnit::Frames && self.delta.fract() != 0.0 {
            return Err(EvalError::InvalidOption(format!(
                "RPE delta in frames must be an integer, got {}",
                self.delta
            )));
        }
        if self.unit == DeltaUnit::Degrees && self.delta > 180.0 {
            return Err(EvalError::InvalidOption(
                "RPE delta angle must be ≤ 180°".into(),
            ));
        }
        if !(self.relative_tolerance >= 0.0) {
            return Err(EvalError::InvalidOption(
                "relative_tolerance must be ≥ 0".into(),
            ));
        }
        Ok(())
    }
}

/// The relative errors of every selected pair and their statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct RelativePoseError {
    /// The options used.
    pub options: RpeOptions,
    /// The pairs `(i, j)` (indices into the associated trajectories).
    pub pairs: Vec<(usize, usize)>,
    /// `e_t` of each pair (m).
    pub translation_m: Vec<f64>,
    /// `e_R` of each pair (deg).
    pub rotation_deg: Vec<f64>,
    /// Statistics of `translation_m`.
    pub translation: Statistics,
    /// Statistics of `rotation_deg`.
    pub rotation: Statistics,
}

/// `E_ij = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)`.
pub fn relative_error_pose(q_i: &Se3, q_j: &Se3, p_i: &Se3, p_j: &Se3) -> Se3 {
    let q_rel = q_i.inverse().compose(q_j);
    let p_rel = p_i.inverse().compose(p_j);
    q_rel.inverse().compose(&p_rel)
}

/// The pairs `(i, j)` of `poses` for the step of `options` (see the module documentation).
pub fn rpe_pairs(poses: &[Se3], options: &RpeOptions) -> Vec<(usize, usize)> {
    let n = poses.len();
    let mut pairs = Vec::new();
    match (options.unit, options.all_pairs) {
        (DeltaUnit::Frames, all) => {
            let delta = options.delta as usize;
            if all {
                pairs.extend((0..n.saturating_sub(delta)).map(|i| (i, i + delta)));
            } else {
                let ids: Vec<usize> = (0..n).step_by(delta.max(1)).collect();
                pairs.extend(ids.windows(2).map(|w| (w[0], w[1])));
            }
        }
        (DeltaUnit::Meters, false) => {
            let mut start = 0;
            let mut path = 0.0;
            for i in 1..n {
                path += (poses[i].translation - poses[i - 1].translation).norm();
                if path >= options.delta {
                    pairs.push((start, i));
                    start = i;
                    path = 0.0;
                }
            }
        }
        (DeltaUnit::Meters, true) => {
            let mut distances = Vec::with_capacity(n);
            let mut sum = 0.0;
            for i in 0..n {
                if i > 0 {
                    sum += (poses[i].translation - poses[i - 1].translation).norm();
                }
                distances.push(sum);
            }
            let tolerance = options.delta * options.relative_tolerance;
            for i in 0..n.saturating_sub(1) {
                if let Some(j) =
                    nearest_distance_index(&distances, i + 1, distances[i] + options.delta)
                {
                    if ((distances[j] - distances[i]) - options.delta).abs() <= tolerance {
                        pairs.push((i, j));
                    }
                }
            }
        }
        (DeltaUnit::Degrees, false) => {
            let delta = options.delta.to_radians();
            let mut start = 0;
            let mut accumulated = 0.0;
            for i in 1..n {
                accumulated += angle(&poses[i - 1], &poses[i]);
                if accumulated >= delta {
                    pairs.push((start, i));
                    start = i;
                    accumulated = 0.0;
                }
            }
        }
        (DeltaUnit::Degrees, true) => {
            let delta = options.delta.to_radians();
            let tolerance = delta * options.relative_tolerance;
            for i in 0..n {
                for j in i + 1..n {
                    if (angle(&poses[i], &poses[j]) - delta).abs() <= tolerance {
                        pairs.push((i, j));
                    }
                }
            }
        }
    }
    pairs
}

fn angle(a: &Se3, b: &Se3) -> f64 {
    log_so3(&(a.rotation.inverse() * b.rotation)).norm()
}

/// The RPE of an associated (and, for Sim(3), aligned) `estimate` against `reference`.
///
/// Errors: invalid options, [`EvalError::LengthMismatch`], and [`EvalError::NotEnoughPoses`]
/// when `δ` selects no pair.
pub fn relative_pose_error(
    reference: &Trajectory,
    estimate: &Trajectory,
    options: &RpeOptions,
) -> Result<RelativePoseError, EvalError> {
    options.validate()?;
    if reference.len() != estimate.len() {
        return Err(EvalError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    let pairs = rpe_pairs(
        if options.pairs_from_reference {
            &reference.poses
        } else {
            &estimate.poses
        },
        options,
    );
    let (q, p) = (&reference.poses, &estimate.poses);
    let mut translation_m = Vec::with_capacity(pairs.len());
    let mut rotation_deg = Vec::with_capacity(pairs.len());
    for &(i, j) in &pairs {
        let e = relative_error_pose(&q[i], &q[j], &p[i], &p[j]);
        translation_m.push(e.translation.norm());
        rotation_deg.push(log_so3(&e.rotation).norm().to_degrees());
    }
    let none = || EvalError::NotEnoughPoses {
        what: "relative pose error (no pose pair for this delta)",
        needed: 2,
        got: reference.len(),
    };
    Ok(RelativePoseError {
        options: *options,
        translation: Statistics::compute(&translation_m).ok_or_else(none)?,
        rotation: Statistics::compute(&rotation_deg).ok_or_else(none)?,
        pairs,
        translation_m,
        rotation_deg,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn straight(n: usize, step: f64) -> Vec<Se3> {
        (0..n)
            .map(|i| {
                Se3::new(
                    UnitQuaternion::identity(),
                    Vector3::new(i as f64 * step, 0.0, 0.0),
                )
            })
            .collect()
    }

    #[test]
    fn pair_selection_matches_evo() {
        let poses = straight(10, 0.5);
        let frames = RpeOptions {
            delta: 3.0,
            ..Default::default()
        };
        assert_eq!(rpe_pairs(&poses, &frames), vec![(0, 3), (3, 6), (6, 9)]);
        let all = RpeOptions {
            all_pairs: true,
            ..frames
        };
        assert_eq!(rpe_pairs(&poses, &all).len(), 7);
        let meters = RpeOptions {
            delta: 1.0,
            unit: DeltaUnit::Meters,
            ..Default::default()
        };
        assert_eq!(
            rpe_pairs(&poses, &meters),
            vec![(0, 2), (2, 4), (4, 6), (6, 8)]
        );
        let meters_all = RpeOptions {
            all_pairs: true,
            ..meters
        };
        assert_eq!(rpe_pairs(&poses, &meters_all).len(), 8);
        assert_eq!(rpe_pairs(&poses, &meters_all)[0], (0, 2));
        let turning: Vec<Se3> = (0..10)
            .map(|i| {
                Se3::new(
                    UnitQuaternion::from_axis_angle(
                        &Vector3::z_axis(),
                        (10.0 * i as f64).to_radians(),
                    ),
                    Vector3::zeros(),
                )
            })
            .collect();
        let degrees = RpeOptions {
            delta: 25.0,
            unit: DeltaUnit::Degrees,
            ..Default::default()
        };
        assert_eq!(rpe_pairs(&turning, &degrees), vec![(0, 3), (3, 6), (6, 9)]);
        let degrees_all = RpeOptions {
            all_pairs: true,
            delta: 30.0,
            ..degrees
        };
        assert_eq!(rpe_pairs(&turning, &degrees_all).len(), 7);
    }

    #[test]
    fn constant_drift_gives_constant_errors() {
        let reference =
            Trajectory::new((0..20).map(|i| i as f64).collect(), straight(20, 1.0)).unwrap();
        // The estimate travels 1.1 m per step: 0.1 m error per step.
        let estimate =
            Trajectory::new((0..20).map(|i| i as f64).collect(), straight(20, 1.1)).unwrap();
        let rpe = relative_pose_error(&reference, &estimate, &RpeOptions::default()).unwrap();
        assert_eq!(rpe.pairs.len(), 19);
        assert!((rpe.translation.rmse - 0.1).abs() < 1e-12);
        assert!((rpe.translation.std).abs() < 1e-12);
        assert_eq!(rpe.rotation.max, 0.0);
        let bad = RpeOptions {
            delta: 1.5,
            ..Default::default()
        };
        assert!(relative_pose_error(&reference, &estimate, &bad).is_err());
        let long = RpeOptions {
            delta: 50.0,
            ..Default::default()
        };
        assert!(matches!(
            relative_pose_error(&reference, &estimate, &long),
            Err(EvalError::NotEnoughPoses { .. })
        ));
    }
}
