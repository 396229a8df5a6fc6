//! Aligning an estimate to its reference: the transform `S_re` from the estimate's world frame
//! `e` to the reference's world frame `r`.
//!
//! Applied to an estimate pose `T_eb = (R_eb, p_eb)`:
//!
//! ```text
//! T_rb = (R_re R_eb,  s R_re p_eb + t_re)
//! ```
//!
//! | method | finds | from |
//! |---|---|---|
//! | `None` | identity | – |
//! | `FirstPose` | `T_re = T_rb0 T_eb0⁻¹` (evo `--align_origin`) | first pose |
//! | `Se3` | `R, t` minimising `Σ |p_r − (R p_e + t)|²` (Umeyama, `s = 1`) | positions |
//! | `Sim3` | `s, R, t` minimising `Σ |p_r − (s R p_e + t)|²` (Umeyama) | positions |
//! | `PosYaw` | `R = R_z(θ), t` (4 DoF: the unobservable directions of VIO) | positions |
//!
//! Each method can use the first `n` pairs only (evo `--n_to_align`, rpg `align_num_frames`).
//! The 4-DoF fit has a closed form: with centred positions `a_i = p_e,i − μ_e`,
//! `b_i = p_r,i − μ_r`,
//!
//! ```text
//! θ = atan2( Σ (a_x b_y − a_y b_x),  Σ (a_x b_x + a_y b_y) ),   t = μ_r − R_z(θ) μ_e
//! ```
//!
//! (maximising `Σ b_iᵀ R_z(θ) a_i`). With `n = 1` (first pose only) the yaw is that of the
//! first poses' relative rotation `R_rb0 R_eb0ᵀ`, projected onto a rotation about z, as rpg
//! and OpenVINS do.

use std::fmt;
use std::str::FromStr;

use factorgraph::lie::Se3;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::error::EvalError;
use super::trajectory::Trajectory;
use crate::geometry::kabsch::umeyama;
use crate::geometry::GeometryError;

/// How an estimate is aligned to its reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AlignmentMethod {
    /// No alignment.
    None,
    /// The first estimate pose onto the first reference pose.
    FirstPose,
    /// Rigid (SE(3)) Umeyama alignment of the positions (evo `-a`).
    #[default]
    Se3,
    /// Similarity (Sim(3)) Umeyama alignment of the positions (evo `-as`).
    Sim3,
    /// Position and yaw (4 DoF), for visual-inertial estimates.
    PosYaw,
}

impl AlignmentMethod {
    /// Short name: `none`, `first`, `se3`, `sim3`, `posyaw`.
    pub fn name(self) -> &'static str {
        match self {
            AlignmentMethod::None => "none",
            AlignmentMethod::FirstPose => "first",
            AlignmentMethod::Se3 => "se3",
            AlignmentMethod::Sim3 => "sim3",
            AlignmentMethod::PosYaw => "posyaw",
        }
    }
}

impl fmt::Display for AlignmentMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for AlignmentMethod {
    type Err = EvalError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "none" => Ok(AlignmentMethod::None),
            "first" | "first_pose" | "first-pose" | "origin" => Ok(AlignmentMethod::FirstPose),
            "se3" => Ok(AlignmentMethod::Se3),
            "sim3" => Ok(AlignmentMethod::Sim3),
            "posyaw" | "pos_yaw" | "4dof" => Ok(AlignmentMethod::PosYaw),
            _ => Err(EvalError::InvalidOption(format!(
                "unknown alignment {s:?} (expected none, first, se3, sim3 or posyaw)"
            ))),
        }
    }
}

/// Alignment method and the number of leading pairs it uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct AlignmentOptions {
    /// The method.
    pub method: AlignmentMethod,
    /// Use only the first `n` associated pairs (`None`: all of them).
    pub num_poses: Option<usize>,
}

/// A similarity `S_re = (s, R_re, t_re)` from the estimate's world to the reference's world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// The method that produced it.
    pub method: AlignmentMethod,
    /// `(R_re, t_re)`.
    pub transform: Se3,
    /// `s` (1 except for [`AlignmentMethod::Sim3`]).
    pub scale: f64,
    /// Number of pairs the fit used.
    pub poses_used: usize,
}

impl Alignment {
    /// The identity alignment.
    pub fn identity() -> Self {
        Self {
            method: AlignmentMethod::None,
            transform: Se3::identity(),
            scale: 1.0,
            poses_used: 0,
        }
    }

    /// `T_rb = (R_re R_eb, s R_re p_eb + t_re)`.
    pub fn apply_pose(&self, pose: &Se3) -> Se3 {
        Se3::new(
            self.transform.rotation * pose.rotation,
            self.scale * (self.transform.rotation * pose.translation) + self.transform.translation,
        )
    }

    /// The estimate expressed in the reference's world frame.
    pub fn apply(&self, estimate: &Trajectory) -> Trajectory {
        Trajectory {
            timestamps: estimate.timestamps.clone(),
            poses: estimate.poses.iter().map(|p| self.apply_pose(p)).collect(),
            indexed: estimate.indexed,
        }
    }
}

/// Fits the alignment of an associated `estimate` to `reference` (same length, pair `k` ↔ `k`).
///
/// Errors: [`EvalError::LengthMismatch`], [`EvalError::NotEnoughPoses`] (none for `FirstPose`,
/// fewer than 3 for Umeyama, fewer than 2 for position+yaw over several poses) and
/// [`EvalError::Alignment`] for degenerate geometry (collinear positions for SE(3)/Sim(3), all
/// positions on a vertical line for position+yaw).
pub fn align(
    reference: &Trajectory,
    estimate: &Trajectory,
    options: &AlignmentOptions,
) -> Result<Alignment, EvalError> {
    if reference.len() != estimate.len() {
        return Err(EvalError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    let n = options
        .num_poses
        .map_or(reference.len(), |n| n.min(reference.len()));
    if options.num_poses == Some(0) {
        return Err(EvalError::InvalidOption("num_poses must be ≥ 1".into()));
    }
    let method = options.method;
    let (transform, scale) = match method {
        AlignmentMethod::None => return Ok(Alignment::identity()),
        AlignmentMethod::FirstPose => {
            let (r0, e0) = first_pair(reference, estimate, "first-pose alignment")?;
            (r0.compose(&e0.inverse()), 1.0)
        }
        AlignmentMethod::Se3 | AlignmentMethod::Sim3 => {
            let src: Vec<Vector3<f64>> =
                estimate.poses[..n].iter().map(|p| p.translation).collect();
            let dst: Vec<Vector3<f64>> =
                reference.poses[..n].iter().map(|p| p.translation).collect();
            let s = umeyama(&src, &dst, method == AlignmentMethod::Sim3).map_err(|e| match e {
                GeometryError::NotEnoughData { needed, got } => EvalError::NotEnoughPoses {
                    what: "Umeyama alignment",
                    needed,
                    got,
                },
                e => EvalError::Alignment(e),
            })?;
            let r = Rotation3::from_matrix_unchecked(s.rotation_matrix());
            (
                Se3::new(UnitQuaternion::from_rotation_matrix(&r), s.translation),
                s.scale,
            )
        }
        AlignmentMethod::PosYaw if n == 1 => {
            let (r0, e0) = first_pair(reference, estimate, "position+yaw alignment")?;
            let relative = (r0.rotation * e0.rotation.inverse()).to_rotation_matrix();
            let yaw = best_yaw(relative.matrix());
            let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            (Se3::new(rz, r0.translation - rz * e0.translation), 1.0)
        }
        AlignmentMethod::PosYaw => {
            let (r, t) = position_yaw(&reference.poses[..n], &estimate.poses[..n])?;
            (Se3::new(r, t), 1.0)
        }
    };
    Ok(Alignment {
        method,
        transform,
        scale,
        poses_used: if method == AlignmentMethod::FirstPose {
            1
        } else {
            n
        },
    })
}

fn first_pair(
    reference: &Trajectory,
    estimate: &Trajectory,
    what: &'static str,
) -> Result<(Se3, Se3), EvalError> {
    match (reference.poses.first(), estimate.poses.first()) {
        (Some(r), Some(e)) => Ok((*r, *e)),
        _ => Err(EvalError::NotEnoughPoses {
            what,
            needed: 1,
            got: 0,
        }),
    }
}

/// `θ` maximising `tr(R_z(θ)ᵀ M)`: `atan2(M₁₀ − M₀₁, M₀₀ + M₁₁)`.
fn best_yaw(m: &Matrix3<f64>) -> f64 {
    (m[(1, 0)] - m[(0, 1)]).atan2(m[(0, 0)] + m[(1, 1)])
}

/// The closed-form 4-DoF fit of the module documentation.
fn position_yaw(
    reference: &[Se3],
    estimate: &[Se3],
) -> Result<(UnitQuaternion<f64>, Vector3<f64>), EvalError> {
    let n = reference.len();
    if n < 2 {
        return Err(EvalError::NotEnoughPoses {
            what: "position+yaw alignment",
            needed: 2,
            got: n,
        });
    }
    let mean = |poses: &[Se3]| poses.iter().map(|p| p.translation).sum::<Vector3<f64>>() / n as f64;
    let (mu_r, mu_e) = (mean(reference), mean(estimate));
    let (mut cross, mut dot, mut spread) = (0.0, 0.0, 0.0);
    for (r, e) in reference.iter().zip(estimate) {
        let (b, a) = (r.translation - mu_r, e.translation - mu_e);
        cross += a.x * b.y - a.y * b.x;
        dot += a.x * b.x + a.y * b.y;
        spread += a.x * a.x + a.y * a.y + b.x * b.x + b.y * b.y;
    }
    if !(cross.hypot(dot) > 1e-12 * spread) || spread <= f64::MIN_POSITIVE {
        return Err(EvalError::Alignment(GeometryError::Degenerate(
            "no horizontal motion: the yaw is unobservable",
        )));
    }
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), cross.atan2(dot));
    Ok((rz, mu_r - rz * mu_e))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    fn wiggly(n: usize) -> Trajectory {
        let poses = (0..n)
            .map(|i| {
                let t = i as f64 * 0.1;
                Se3::exp(&Vector6::new(
                    t.cos() * 3.0,
                    (2.0 * t).sin(),
                    0.3 * t,
                    0.1 * t,
                    -0.2,
                    t,
                ))
            })
            .collect();
        Trajectory::new((0..n).map(|i| i as f64).collect(), poses).unwrap()
    }

    fn transformed(t: &Trajectory, s: &Alignment) -> Trajectory {
        s.apply(t)
    }

    #[test]
    fn recovers_each_kind_of_transform() {
        let estimate = wiggly(60);
        let truth = Alignment {
            method: AlignmentMethod::Sim3,
            transform: Se3::exp(&Vector6::new(1.0, -2.0, 0.5, 0.3, -0.4, 1.2)),
            scale: 1.7,
            poses_used: 0,
        };
        let reference = transformed(&estimate, &truth);
        let a = align(
            &reference,
            &estimate,
            &AlignmentOptions {
                method: AlignmentMethod::Sim3,
                num_poses: None,
            },
        )
        .unwrap();
        assert!((a.scale - 1.7).abs() < 1e-9);
        assert!(a.transform.rotation.angle_to(&truth.transform.rotation) < 1e-9);
        assert!((a.transform.translation - truth.transform.translation).norm() < 1e-9);

        let rigid = Alignment {
            scale: 1.0,
            ..truth
        };
        let reference = transformed(&estimate, &rigid);
        for method in [AlignmentMethod::Se3, AlignmentMethod::FirstPose] {
            let a = align(
                &reference,
                &estimate,
                &AlignmentOptions {
                    method,
                    num_poses: None,
                },
            )
            .unwrap();
            assert_eq!(a.scale, 1.0);
            assert!(
                a.transform.rotation.angle_to(&rigid.transform.rotation) < 1e-9,
                "{method}"
            );
            assert!(
                (a.transform.translation - rigid.transform.translation).norm() < 1e-9,
                "{method}"
            );
        }

        let yaw = Alignment {
            transform: Se3::new(
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -2.5),
                Vector3::new(4.0, 5.0, -1.0),
            ),
            scale: 1.0,
            ..truth
        };
        let reference = transformed(&estimate, &yaw);
        for num_poses in [None, Some(1), Some(2)] {
            let a = align(
                &reference,
                &estimate,
                &AlignmentOptions {
                    method: AlignmentMethod::PosYaw,
                    num_poses,
                },
            )
            .unwrap();
            assert!(
                a.transform.rotation.angle_to(&yaw.transform.rotation) < 1e-9,
                "{num_poses:?}"
            );
            assert!((a.transform.translation - yaw.transform.translation).norm() < 1e-9);
        }
    }

    #[test]
    fn uses_only_the_first_poses_when_asked() {
        let estimate = wiggly(40);
        let truth = Alignment {
            method: AlignmentMethod::Se3,
            transform: Se3::exp(&Vector6::new(0.1, 0.2, 0.3, 0.0, 0.0, 0.7)),
            scale: 1.0,
            poses_used: 0,
        };
        let mut reference = transformed(&estimate, &truth);
        for p in &mut reference.poses[20..] {
            p.translation.x += 5.0; // a large error after the aligned part
        }
        let a = align(
            &reference,
            &estimate,
            &AlignmentOptions {
                method: AlignmentMethod::Se3,
                num_poses: Some(20),
            },
        )
        .unwrap();
        assert_eq!(a.poses_used, 20);
        assert!((a.transform.translation - truth.transform.translation).norm() < 1e-9);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let estimate = wiggly(10);
        assert!(matches!(
            align(
                &estimate.head(2),
                &estimate.head(2),
                &AlignmentOptions::default()
            ),
            Err(EvalError::NotEnoughPoses { .. })
        ));
        assert!(matches!(
            align(&estimate, &estimate.head(3), &AlignmentOptions::default()),
            Err(EvalError::LengthMismatch { .. })
        ));
        let vertical = Trajectory::new(
            vec![0.0, 1.0, 2.0],
            (0..3)
                .map(|i| Se3::new(UnitQuaternion::identity(), Vector3::new(1.0, 2.0, i as f64)))
                .collect(),
        )
        .unwrap();
        assert!(matches!(
            align(
                &vertical,
                &vertical,
                &AlignmentOptions {
                    method: AlignmentMethod::PosYaw,
                    num_poses: None
                }
            ),
            Err(EvalError::Alignment(_))
        ));
        assert!(matches!(
            align(
                &vertical,
                &vertical,
                &AlignmentOptions {
                    method: AlignmentMethod::Se3,
                    num_poses: None
                }
            ),
            Err(EvalError::Alignment(_))
        ));
        let none = align(
            &vertical,
            &vertical,
            &AlignmentOptions {
                method: AlignmentMethod::None,
                num_poses: None,
            },
        )
        .unwrap();
        assert_eq!(none.scale, 1.0);
        assert!("bogus".parse::<AlignmentMethod>().is_err());
        assert_eq!(
            "posyaw".parse::<AlignmentMethod>().unwrap(),
            AlignmentMethod::PosYaw
        );
    }
}
