//! Timestamp association of an estimate with a reference, as evo's `associate_trajectories`.
//!
//! The estimate's stamps are shifted by `time_offset` (`t_est + offset` is compared with
//! `t_ref`). Starting from the trajectory with fewer poses (so that none of its poses is lost),
//! each of its poses is matched with the closest pose in time of the other one when
//! `|Δt| ≤ max_time_difference`; at equal distance the earlier pose wins. A pose of the longer
//! trajectory may serve several matches (evo does the same).
//!
//! With `interpolate`, the longer trajectory is instead *resampled* by
//! [`interpolate_at`] at the matched stamps of the shorter
//! one (linear position, slerp rotation): the pairs are the same, the poses are exactly
//! simultaneous. Trajectories without stamps (KITTI) are associated by index.

use serde::{Deserialize, Serialize};

use super::error::EvalError;
use super::interpolation::interpolate_at;
use super::trajectory::Trajectory;

/// How to associate an estimate with a reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AssociationOptions {
    /// Largest accepted `|t_ref − (t_est + time_offset)|` (s); evo's `--t_max_diff`.
    pub max_time_difference: f64,
    /// Added to the estimate's stamps before matching (s); evo's `--t_offset`.
    pub time_offset: f64,
    /// Interpolate the longer trajectory at the shorter one's stamps instead of taking its
    /// nearest pose.
    pub interpolate: bool,
}

impl Default for AssociationOptions {
    fn default() -> Self {
        Self {
            max_time_difference: 0.01,
            time_offset: 0.0,
            interpolate: false,
        }
    }
}

impl AssociationOptions {
    /// Errors for a negative or non-finite tolerance or a non-finite offset.
    pub fn validate(&self) -> Result<(), EvalError> {
        if !(self.max_time_difference >= 0.0) || !self.max_time_difference.is_finite() {
            return Err(EvalError::InvalidOption(format!(
                "max_time_difference must be finite and ≥ 0, got {}",
                self.max_time_difference
            )));
        }
        if !self.time_offset.is_finite() {
            return Err(EvalError::InvalidOption(
                "time_offset must be finite".into(),
            ));
        }
        Ok(())
    }
}

/// Two trajectories of equal length whose poses `k` belong together.
#[derive(Debug, Clone, PartialEq)]
pub struct Association {
    /// The matched (or interpolated) reference poses, in the reference's time.
    pub reference: Trajectory,
    /// The matched (or interpolated) estimate poses, in the estimate's own time.
    pub estimate: Trajectory,
    /// Index in the input reference of each pair (the nearest pose when interpolating).
    pub reference_indices: Vec<usize>,
    /// Index in the input estimate of each pair (the nearest pose when interpolating).
    pub estimate_indices: Vec<usize>,
    /// Poses of the input reference.
    pub reference_poses: usize,
    /// Poses of the input estimate.
    pub estimate_poses: usize,
    /// Whether the pairs were associated by index (no stamps).
    pub by_index: bool,
}

impl Association {
    /// Number of pairs.
    pub fn matched(&self) -> usize {
        self.reference.len()
    }
}

/// Indices `(short, long)` of matching stamps: for each stamp of `short`, the nearest stamp of
/// `long + offset_long` within `max_diff` (evo's `matching_time_indices`).
pub fn matching_time_indices(
    short: &[f64],
    long: &[f64],
    max_diff: f64,
    offset_long: f64,
) -> (Vec<usize>, Vec<usize>) {
    let shifted: Vec<f64> = long.iter().map(|t| t + offset_long).collect();
    let mut out_short = Vec::with_capacity(short.len());
    let mut out_long = Vec::with_capacity(short.len());
    if shifted.is_empty() {
        return (out_short, out_long);
    }
    if !shifted.windows(2).all(|w| w[0] <= w[1]) {
        // Unsorted: linear search for the first smallest difference.
        for (i, &t) in short.iter().enumerate() {
            let mut best = (f64::INFINITY, 0);
            for (j, &s) in shifted.iter().enumerate() {
                let d = (s - t).abs();
                if d < best.0 {
                    best = (d, j);
                }
            }
            if best.0 <= max_diff {
                out_short.push(i);
                out_long.push(best.1);
            }
        }
        return (out_short, out_long);
    }
    let (first, last) = (shifted[0], shifted[shifted.len() - 1]);
    for (i, &t) in short.iter().enumerate() {
        if t < first - max_diff || t > last + max_diff {
            continue;
        }
        // numpy searchsorted(side = "right"): first index with stamp > t, clamped.
        let upper = shifted.partition_point(|&s| s <= t).min(shifted.len() - 1);
        let diff_ub = shifted[upper] - t;
        let diff_lb = if upper > 0 {
            t - shifted[upper - 1]
        } else {
            f64::INFINITY
        };
        let best = if diff_ub <= max_diff && diff_ub < diff_lb {
            upper
        } else if diff_lb <= max_diff && diff_lb <= diff_ub {
            upper - 1
        } else {
            continue;
        };
        out_short.push(i);
        out_long.push(best);
    }
    (out_short, out_long)
}

/// Associates `estimate` with `reference`; see the module documentation.
///
/// Errors: [`EvalError::NoMatches`] when no pair is found, [`EvalError::InvalidOption`] for bad
/// options, [`EvalError::InvalidTrajectory`] when interpolating an unsorted trajectory.
pub fn associate(
    reference: &Trajectory,
    estimate: &Trajectory,
    options: &AssociationOptions,
) -> Result<Association, EvalError> {
    options.validate()?;
    if reference.indexed || estimate.indexed {
        let n = reference.len().min(estimate.len());
        if n == 0 {
            return Err(no_matches(options));
        }
        let ids: Vec<usize> = (0..n).collect();
        return Ok(Association {
            reference: reference.head(n),
            estimate: estimate.head(n),
            reference_indices: ids.clone(),
            estimate_indices: ids,
            reference_poses: reference.len(),
            estimate_poses: estimate.len(),
            by_index: true,
        });
    }
    // As evo: start from the shorter one; the offset moves the estimate's stamps.
    let estimate_longer = estimate.len() > reference.len();
    let (short, long, offset_long) = if estimate_longer {
        (reference, estimate, options.time_offset)
    } else {
        (estimate, reference, -options.time_offset)
    };
    let (ids_short, ids_long) = matching_time_indices(
        &short.timestamps,
        &long.timestamps,
        options.max_time_difference,
        offset_long,
    );
    if ids_short.is_empty() {
        return Err(no_matches(options));
    }
    let short_matched = short.select(&ids_short);
    let long_matched = if options.interpolate {
        if !long.is_sorted() {
            return Err(EvalError::InvalidTrajectory(
                "cannot interpolate a trajectory whose stamps are not sorted".into(),
            ));
        }
        let mut poses = Vec::with_capacity(ids_short.len());
        let mut stamps = Vec::with_capacity(ids_short.len());
        for (&i, &j) in ids_short.iter().zip(&ids_long) {
            // The short stamp in the long trajectory's own time.
            let t = short.timestamps[i] - offset_long;
            let pose = interpolate_at(long, t).unwrap_or(long.poses[j]);
            poses.push(pose);
            stamps.push(t.clamp(long.timestamps[0], long.timestamps[long.len() - 1]));
        }
        Trajectory {
            timestamps: stamps,
            poses,
            indexed: false,
        }
    } else {
        long.select(&ids_long)
    };
    let (reference_m, estimate_m, ref_ids, est_ids) = if estimate_longer {
        (short_matched, long_matched, ids_short, ids_long)
    } else {
        (long_matched, short_matched, ids_long, ids_short)
    };
    Ok(Association {
        reference: reference_m,
        estimate: estimate_m,
        reference_indices: ref_ids,
        estimate_indices: est_ids,
        reference_poses: reference.len(),
        estimate_poses: estimate.len(),
        by_index: false,
    })
}

fn no_matches(options: &AssociationOptions) -> EvalError {
    EvalError::NoMatches {
        max_time_difference: options.max_time_difference,
        time_offset: options.time_offset,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use factorgraph::lie::Se3;
    use nalgebra::{UnitQuaternion, Vector3};

    fn line(stamps: &[f64]) -> Trajectory {
        let poses = stamps
            .iter()
            .map(|&t| Se3::new(UnitQuaternion::identity(), Vector3::new(t, 0.0, 0.0)))
            .collect();
        Trajectory::new(stamps.to_vec(), poses).unwrap()
    }

    #[test]
    fn matches_nearest_within_tolerance() {
        let (s, l) = matching_time_indices(
            &[0.0, 1.0, 2.004, 5.0],
            &[0.0, 0.5, 1.009, 2.0, 2.01],
            0.01,
            0.0,
        );
        assert_eq!(s, vec![0, 1, 2]);
        assert_eq!(l, vec![0, 2, 3]);
        // Ties go to the earlier pose.
        let (_, l) = matching_time_indices(&[1.0], &[0.5, 1.5], 0.5, 0.0);
        assert_eq!(l, vec![0]);
        // Unsorted stamps still match.
        let (s, l) = matching_time_indices(&[1.0, 2.0], &[2.0, 0.0, 1.0], 0.01, 0.0);
        assert_eq!((s, l), (vec![0, 1], vec![2, 0]));
    }

    #[test]
    fn offset_shifts_the_estimate() {
        let reference = line(&[10.0, 10.1, 10.2, 10.3, 10.4]);
        let estimate = line(&[0.0, 0.1, 0.2]);
        assert!(matches!(
            associate(&reference, &estimate, &AssociationOptions::default()),
            Err(EvalError::NoMatches { .. })
        ));
        let options = AssociationOptions {
            time_offset: 10.1,
            ..Default::default()
        };
        let a = associate(&reference, &estimate, &options).unwrap();
        assert_eq!(a.matched(), 3);
        assert_eq!(a.reference_indices, vec![1, 2, 3]);
        assert_eq!(a.estimate_indices, vec![0, 1, 2]);
        // Longer estimate: the offset still applies to the estimate.
        let a = associate(
            &estimate,
            &reference,
            &AssociationOptions {
                time_offset: -10.1,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(a.reference_indices, vec![0, 1, 2]);
        assert_eq!(a.estimate_indices, vec![1, 2, 3]);
    }

    #[test]
    fn interpolation_resamples_the_longer_trajectory() {
        let reference = line(&[0.0, 0.01, 0.02, 0.03, 0.04, 0.05]);
        let estimate = line(&[0.015, 0.034]);
        let options = AssociationOptions {
            interpolate: true,
            ..Default::default()
        };
        let a = associate(&reference, &estimate, &options).unwrap();
        assert_eq!(a.matched(), 2);
        assert!((a.reference.poses[0].translation.x - 0.015).abs() < 1e-15);
        assert!((a.reference.poses[1].translation.x - 0.034).abs() < 1e-15);
        assert_eq!(a.reference.timestamps, vec![0.015, 0.034]);
    }

    #[test]
    fn indexed_trajectories_pair_by_index() {
        let k = Trajectory::from_poses(vec![Se3::identity(); 4]);
        let a = associate(&k, &k.head(3), &AssociationOptions::default()).unwrap();
        assert!(a.by_index);
        assert_eq!(a.matched(), 3);
        assert!(AssociationOptions {
            max_time_difference: -1.0,
            ..Default::default()
        }
        .validate()
        .is_err());
    }
}
