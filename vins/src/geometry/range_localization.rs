//! Localisation from **ranges** to known landmarks, in 2-D and 3-D, with the pose
//! disambiguation from known moves.
//!
//! # Conventions
//!
//! Poses are `T_wb` (body in world): `p_w = R_wb p_b + p_wb`, as [`Se2`] / [`Se3`] of
//! `factorgraph::lie`. A range is `r_i = |l_i − p_wb|`. A move (odometry) between times `t`
//! and `t+1` is the relative pose `T_{b_t b_{t+1}} = (R_Δ, p_Δ)` in the body frame at `t`, so
//!
//! ```text
//! p_{t+1} − p_t = R_t p_Δ,        R_{t+1} = R_t R_Δ.
//! ```
//!
//! # Methods
//!
//! * [`localize_two_ranges_2d`]: two landmarks `l₁, l₂` at distance `d`, law of cosines
//!   `a = (d² + r₁² − r₂²) / 2d` along `n = (l₂ − l₁)/d`, `h = √(r₁² − a²)`, the two mirror
//!   positions `l₁ + a n ± h n⊥`.
//! * [`disambiguate_pose_2d`]: positions at `t` and `t+1` (two candidates each) and one
//!   move; every pair with `|p_{t+1} − p_t| = |p_Δ|` gives the heading from
//!   `p_{t+1} − p_t = R(θ_t) p_Δ`: `θ_t = atan2(p_Δ × Δ, p_Δ · Δ)`.
//! * [`localize_three_ranges_3d`]: the spheres 1–2 meet in a circle (centre
//!   `o₁₂ = l₁ + a₁₂ n₁₂`, radius `r₁₂ = √(r₁² − a₁₂²)`, normal `n₁₂`, law of cosines as
//!   above), so do spheres 2–3. The 3×3 system `n₁₂ᵀ o = n₁₂ᵀ o₁₂`, `n₂₃ᵀ o = n₂₃ᵀ o₂₃`,
//!   `n_pᵀ o = n_pᵀ l₁` (`n_p = n₁₂ × n₂₃`, the landmark plane) gives the point `o` of the
//!   intersection line of the two circle planes in the landmark plane; the two solutions are
//!   `o₁₂ + r₁₂ R(n₁₂, ±θ) (o − o₁₂)/‖o − o₁₂‖` with `cos θ = ‖o − o₁₂‖ / r₁₂`, i.e.
//!   `o ± √(r₁₂² − ‖o − o₁₂‖²) n̂_p`: mirror images through the landmark plane.
//! * [`orientation_from_two_moves`]: with `Δ₁ = p_{t+1} − p_t = R_t p_Δ₁` and
//!   `Δ₂ = p_{t+2} − p_{t+1} = R_t R_Δ₁ p_Δ₂`,
//!   `R_t = [Δ₁, Δ₂, Δ₁×Δ₂] U⁻¹`, `U = [p_Δ₁, R_Δ₁ p_Δ₂, p_Δ₁ × R_Δ₁ p_Δ₂]` (projected onto
//!   SO(3) for noisy data; `U` must be non-singular: the two moves must not be parallel).
//! * [`localize_ranges_and_moves_3d`]: the eight combinations of the three two-fold position
//!   candidates, each scored by `‖M − R U‖_F` of the fit above.
//! * [`trilaterate_3d`] (`n ≥ 4` non-coplanar landmarks): the linear system from differences
//!   of `|p|² − 2 l_iᵀ p + |l_i|² = r_i²`, then refined on `½ Σ (|p − l_i| − r_i)²` with the
//!   project's solver ([`RangeCost`], [`refine_position_from_ranges`]).
//!
//! # What ranges cannot resolve
//!
//! * **Mirror images.** Every range is preserved by the reflection through the line of two
//!   landmarks (2-D) or the plane of three (3-D). One move removes the *mixed* candidate
//!   pairs (their step length differs from `|p_Δ|`), but the fully mirrored trajectory, with
//!   its own heading, explains the ranges and the move equally well: a single 2-D move, or two
//!   3-D moves, leave two hypotheses (both returned, sorted by residual). They are told apart
//!   by one more move that leaves the span of the previous ones (a second, non-parallel move in
//!   2-D; a third, non-coplanar one in 3-D), by a landmark off the line / plane, or by knowing
//!   the side of it the robot is on.
//! * **Range-only odometry** (ranges to *unknown* points at two times): `n` points give `2n`
//!   ranges but add `3n` (3-D) / `2n` (2-D) unknown coordinates to the 6 (3) of the motion —
//!   more unknowns than equations for every `n`, so no function is offered for it.
//! * **Bearing-only 2-D odometry** (bearings to unknown points at two times): each point adds
//!   2 unknowns and gives 2 bearings, so the 3 motion parameters are never determined (and the
//!   scale of the translation never is, for any number of points). Not offered either.

use super::error::{GeometryError, Result};
use super::least_squares::{self, Tolerances};
use super::linalg::nearest_rotation;
use factorgraph::lie::{wrap_angle, Se2, Se3};
use factorgraph::{CostFunction, Jacobians, Problem};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Relative tolerance of the degeneracy tests (collinear, coincident landmarks).
const DEGENERACY_TOL: f64 = 1e-9;

/// Options of the pose disambiguation ([`disambiguate_pose_2d`],
/// [`localize_ranges_and_moves_3d`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeLocalizationOptions {
    /// A hypothesis is kept when its residual (see [`PoseHypothesis2d::residual`],
    /// [`PoseHypothesis3d::residual`]) is at most this, in the units of the positions
    /// (default 0.05).
    pub consistency_tolerance: f64,
    /// Relative slack on `r₁₂² − ‖o − o₁₂‖²` (resp. `r₁² − a²`) below zero still accepted as a
    /// tangency (noisy ranges of spheres that barely touch), default 1e-3.
    pub tangency_tolerance: f64,
}

impl Default for RangeLocalizationOptions {
    fn default() -> Self {
        Self {
            consistency_tolerance: 0.05,
            tangency_tolerance: 1e-3,
        }
    }
}

/// A planar pose hypothesis `T_wb` at time `t` with its consistency residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseHypothesis2d {
    /// `T_wb` at time `t`.
    pub pose: Se2,
    /// `| |p_{t+1} − p_t| − |p_Δ| |` (units of the positions).
    pub residual: f64,
}

/// A 3-D pose hypothesis `T_wb` at time `t` with its consistency residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseHypothesis3d {
    /// `T_wb` at time `t`.
    pub pose: Se3,
    /// `‖[Δ₁, Δ₂, Δ₁×Δ₂] − R U‖_F / (|p_Δ₁| + |p_Δ₂|)` (units of the positions).
    pub residual: f64,
}

/// Position fix from ranges with its fit quality.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeFix {
    /// `p_wb`.
    pub position: Vector3<f64>,
    /// RMS range residual `sqrt(mean (|p − l_i| − r_i)²)`.
    pub rms: f64,
    /// Number of solver iterations of the refinement.
    pub iterations: usize,
}

fn check_range(r: f64) -> Result<()> {
    if r.is_finite() && r >= 0.0 {
        Ok(())
    } else {
        Err(GeometryError::InvalidInput("range must be finite and ≥ 0"))
    }
}

/// Distance `a` along the axis from `l₁` and squared radius `r₁² − a²` of the circle where
/// the spheres (circles) `(l₁, r₁)` and `(l₂, r₂)` meet, law of cosines.
fn cosine_split(d: f64, r1: f64, r2: f64) -> (f64, f64) {
    let a = (d * d + r1 * r1 - r2 * r2) / (2.0 * d);
    (a, r1 * r1 - a * a)
}

/// Clamps a squared height that is slightly negative (tangency under noise) to zero.
fn clamp_height_sq(h2: f64, scale_sq: f64, tolerance: f64) -> Result<f64> {
    if h2 >= 0.0 {
        Ok(h2)
    } else if h2 >= -tolerance * scale_sq {
        Ok(0.0)
    } else {
        Err(GeometryError::NoSolution)
    }
}

/// The two positions at ranges `r₁`, `r₂` from the landmarks `l₁`, `l₂` (law of cosines, see
/// the module docs); the first lies to the left of `l₁ → l₂`. Errors: coincident landmarks
/// ([`GeometryError::Degenerate`]), circles that do not meet ([`GeometryError::NoSolution`]),
/// non-finite input.
pub fn localize_two_ranges_2d(
    l1: &Vector2<f64>,
    l2: &Vector2<f64>,
    r1: f64,
    r2: f64,
) -> Result<[Vector2<f64>; 2]> {
    check_range(r1)?;
    check_range(r2)?;
    if !(l1.iter().chain(l2.iter()).all(|x| x.is_finite())) {
        return Err(GeometryError::InvalidInput("non-finite landmark"));
    }
    let axis = l2 - l1;
    let d = axis.norm();
    let scale = d.max(r1).max(r2);
    if d <= DEGENERACY_TOL * scale || d == 0.0 {
        return Err(GeometryError::Degenerate("coincident landmarks"));
    }
    let n = axis / d;
    let (a, h2) = cosine_split(d, r1, r2);
    let h = clamp_height_sq(
        h2,
        scale * scale,
        RangeLocalizationOptions::default().tangency_tolerance,
    )?
    .sqrt();
    let n_perp = Vector2::new(-n.y, n.x);
    let foot = l1 + a * n;
    Ok([foot + h * n_perp, foot - h * n_perp])
}

/// Heading `θ_t` with `Δ = R(θ_t) p_Δ` (`atan2(p_Δ × Δ, p_Δ · Δ)`) and the length mismatch
/// `| |Δ| − |p_Δ| |`.
fn heading_from_step(delta: &Vector2<f64>, p_delta: &Vector2<f64>) -> (f64, f64) {
    let cross = p_delta.x * delta.y - p_delta.y * delta.x;
    let theta = cross.atan2(p_delta.dot(delta));
    (wrap_angle(theta), (delta.norm() - p_delta.norm()).abs())
}

/// Planar pose at time `t` from ranges to two landmarks at `t` and `t+1` and the move
/// `T_{b_t b_{t+1}}` between them (see the module docs). Returns the hypotheses whose step
/// length matches `|p_Δ|` within [`RangeLocalizationOptions::consistency_tolerance`], best
/// first — normally two mirror images (ranges and one move cannot tell them apart; see the
/// module docs). Errors: those of [`localize_two_ranges_2d`], a zero-length move
/// ([`GeometryError::Degenerate`]: no heading), no consistent pair
/// ([`GeometryError::NoSolution`]).
pub fn disambiguate_pose_2d(
    landmarks: &[Vector2<f64>; 2],
    ranges_t: [f64; 2],
    ranges_t1: [f64; 2],
    odometry: &Se2,
    options: &RangeLocalizationOptions,
) -> Result<Vec<PoseHypothesis2d>> {
    let [l1, l2] = landmarks;
    let at_t = localize_two_ranges_2d(l1, l2, ranges_t[0], ranges_t[1])?;
    let at_t1 = localize_two_ranges_2d(l1, l2, ranges_t1[0], ranges_t1[1])?;
    let p_delta = odometry.translation;
    if !p_delta.iter().all(|x| x.is_finite()) || p_delta.norm() <= DEGENERACY_TOL {
        return Err(GeometryError::Degenerate(
            "move without translation: no heading",
        ));
    }
    let mut hypotheses: Vec<PoseHypothesis2d> = Vec::with_capacity(4);
    for p_t in &at_t {
        for p_t1 in &at_t1 {
            let (theta, residual) = heading_from_step(&(p_t1 - p_t), &p_delta);
            if residual <= options.consistency_tolerance {
                hypotheses.push(PoseHypothesis2d {
                    pose: Se2::new(p_t.x, p_t.y, theta),
                    residual,
                });
            }
        }
    }
    finish(hypotheses, |h| h.residual)
}

fn finish<H>(mut hypotheses: Vec<H>, key: impl Fn(&H) -> f64) -> Result<Vec<H>> {
    if hypotheses.is_empty() {
        return Err(GeometryError::NoSolution);
    }
    hypotheses.sort_by(|a, b| key(a).total_cmp(&key(b)));
    Ok(hypotheses)
}

/// The two positions at ranges `ranges[i]` from three landmarks (intersection of two circles,
/// see the module docs), mirror images through the landmark plane; the first lies on the side
/// of `n_p = (l₂ − l₁) × (l₃ − l₂)`. Errors: coincident or collinear landmarks
/// ([`GeometryError::Degenerate`]), spheres without a common point
/// ([`GeometryError::NoSolution`]), non-finite input.
pub fn localize_three_ranges_3d(
    landmarks: &[Vector3<f64>; 3],
    ranges: [f64; 3],
    options: &RangeLocalizationOptions,
) -> Result<[Vector3<f64>; 2]> {
    for r in ranges {
        check_range(r)?;
    }
    if !landmarks.iter().all(|l| l.iter().all(|x| x.is_finite())) {
        return Err(GeometryError::InvalidInput("non-finite landmark"));
    }
    let [l1, l2, l3] = landmarks;
    let scale = landmarks
        .iter()
        .map(|l| (l - l1).norm())
        .chain(ranges)
        .fold(0.0_f64, f64::max);
    let circle = |la: &Vector3<f64>, lb: &Vector3<f64>, ra: f64, rb: f64| {
        let axis = lb - la;
        let d = axis.norm();
        if d <= DEGENERACY_TOL * scale || d == 0.0 {
            return Err(GeometryError::Degenerate("coincident landmarks"));
        }
        let n = axis / d;
        let (a, r_sq) = cosine_split(d, ra, rb);
        Ok((la + a * n, r_sq, n))
    };
    let (o12, r12_sq, n12) = circle(l1, l2, ranges[0], ranges[1])?;
    let (o23, _, n23) = circle(l2, l3, ranges[1], ranges[2])?;
    let n_p = n12.cross(&n23);
    if n_p.norm() <= 1e-6 {
        return Err(GeometryError::Degenerate("collinear landmarks"));
    }
    let n_p = n_p.normalize();
    let a = Matrix3::from_rows(&[n12.transpose(), n23.transpose(), n_p.transpose()]);
    let b = Vector3::new(n12.dot(&o12), n23.dot(&o23), n_p.dot(l1));
    let o = a
        .lu()
        .solve(&b)
        .ok_or(GeometryError::Degenerate("collinear landmarks"))?;
    let h2 = clamp_height_sq(
        r12_sq - (o - o12).norm_squared(),
        scale * scale,
        options.tangency_tolerance,
    )?;
    let h = h2.sqrt();
    Ok([o + h * n_p, o - h * n_p])
}

/// `R_t = [Δ₁, Δ₂, Δ₁×Δ₂] U⁻¹` with `U = [p_Δ₁, R_Δ₁ p_Δ₂, p_Δ₁ × R_Δ₁ p_Δ₂]` (see the module
/// docs), projected onto SO(3); returns `R_t` and the fit residual `‖M − R_t U‖_F`.
/// `delta1 = p_{t+1} − p_t`, `delta2 = p_{t+2} − p_{t+1}` in the world; `move1 = T_{b_t b_{t+1}}`,
/// `p_delta2` the translation of `T_{b_{t+1} b_{t+2}}`. Errors: parallel or zero moves
/// (singular `U`, [`GeometryError::Degenerate`]), non-finite input.
pub fn orientation_from_two_moves(
    delta1: &Vector3<f64>,
    delta2: &Vector3<f64>,
    move1: &Se3,
    p_delta2: &Vector3<f64>,
) -> Result<(UnitQuaternion<f64>, f64)> {
    let u1 = move1.translation;
    let u2 = move1.rotation * p_delta2;
    let u3 = u1.cross(&u2);
    let scale = u1.norm() * u2.norm();
    if !(scale.is_finite() && u3.norm() > 1e-9 * scale && scale > 0.0) {
        return Err(GeometryError::Degenerate(
            "parallel or zero moves: the orientation about them is unobservable",
        ));
    }
    let u = Matrix3::from_columns(&[u1, u2, u3]);
    let m = Matrix3::from_columns(&[*delta1, *delta2, delta1.cross(delta2)]);
    if !m.iter().all(|x| x.is_finite()) {
        return Err(GeometryError::InvalidInput(
            "non-finite position difference",
        ));
    }
    let u_inv = u
        .try_inverse()
        .ok_or(GeometryError::Degenerate("parallel moves"))?;
    let r = nearest_rotation(&(m * u_inv))?;
    let residual = (m - r * u).norm();
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok((q, residual))
}

/// 3-D pose at time `t` from ranges to three landmarks at `t`, `t+1`, `t+2` and the two moves
/// `T_{b_t b_{t+1}}`, `T_{b_{t+1} b_{t+2}}` (see the module docs). All eight combinations of the
/// position candidates are fitted with [`orientation_from_two_moves`]; those whose residual
/// (normalised by `|p_Δ₁| + |p_Δ₂|`, times the step scale) is within
/// [`RangeLocalizationOptions::consistency_tolerance`] are returned, best first — for three
/// landmarks the fully mirrored trajectory always remains (see the module docs). Errors: those
/// of [`localize_three_ranges_3d`] and [`orientation_from_two_moves`], no consistent
/// combination ([`GeometryError::NoSolution`]).
pub fn localize_ranges_and_moves_3d(
    landmarks: &[Vector3<f64>; 3],
    ranges: &[[f64; 3]; 3],
    moves: &[Se3; 2],
    options: &RangeLocalizationOptions,
) -> Result<Vec<PoseHypothesis3d>> {
    let candidates = [
        localize_three_ranges_3d(landmarks, ranges[0], options)?,
        localize_three_ranges_3d(landmarks, ranges[1], options)?,
        localize_three_ranges_3d(landmarks, ranges[2], options)?,
    ];
    let step = moves[0].translation.norm() + moves[1].translation.norm();
    let mut hypotheses = Vec::with_capacity(8);
    for p0 in &candidates[0] {
        for p1 in &candidates[1] {
            for p2 in &candidates[2] {
                let (q, fit) = orientation_from_two_moves(
                    &(p1 - p0),
                    &(p2 - p1),
                    &moves[0],
                    &moves[1].translation,
                )?;
                // ‖M − R U‖ has units of length²: divide by the step scale.
                let residual = fit / step;
                if residual <= options.consistency_tolerance {
                    hypotheses.push(PoseHypothesis3d {
                        pose: Se3::new(q, *p0),
                        residual,
                    });
                }
            }
        }
    }
    // Tangent spheres give two equal candidates: drop duplicates.
    hypotheses.dedup_by(|a, b| (a.pose.translation - b.pose.translation).norm() < 1e-12);
    finish(hypotheses, |h| h.residual)
}

/// Range residual `r = |p − l| − ρ` of one landmark, parameter block `p_wb` (3, Euclidean),
/// analytic Jacobian `∂r/∂p = (p − l)ᵀ / |p − l|`. Not evaluable at `p = l`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeCost {
    /// The landmark `l` (world).
    pub landmark: Vector3<f64>,
    /// The measured range `ρ`.
    pub range: f64,
}

impl CostFunction for RangeCost {
    fn num_residuals(&self) -> usize {
        1
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[3]
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let Some(&[x, y, z]) = parameters.first().and_then(|p| p.get(..3)) else {
            return false;
        };
        let d = Vector3::new(x, y, z) - self.landmark;
        let norm = d.norm();
        if !(norm > 0.0 && norm.is_finite()) {
            return false;
        }
        residuals[0] = norm - self.range;
        if let Some(j) = jacobians.and_then(|j| j.get_mut(0)?.as_deref_mut()) {
            for k in 0..3 {
                j[k] = d[k] / norm;
            }
        }
        true
    }
}

fn check_landmarks_ranges(landmarks: &[Vector3<f64>], ranges: &[f64], needed: usize) -> Result<()> {
    if landmarks.len() != ranges.len() {
        return Err(GeometryError::LengthMismatch {
            left: landmarks.len(),
            right: ranges.len(),
        });
    }
    if landmarks.len() < needed {
        return Err(GeometryError::NotEnoughData {
            needed,
            got: landmarks.len(),
        });
    }
    if !landmarks.iter().all(|l| l.iter().all(|x| x.is_finite())) {
        return Err(GeometryError::InvalidInput("non-finite landmark"));
    }
    ranges.iter().try_for_each(|r| check_range(*r))
}

/// Minimises `½ Σ (|p − l_i| − r_i)²` from `initial` on the project's solver (one
/// [`RangeCost`] per landmark, Levenberg–Marquardt, dense QR). Errors: fewer than 3 landmarks,
/// mismatched lengths, non-finite input, a start on a landmark.
pub fn refine_position_from_ranges(
    landmarks: &[Vector3<f64>],
    ranges: &[f64],
    initial: &Vector3<f64>,
) -> Result<RangeFix> {
    check_landmarks_ranges(landmarks, ranges, 3)?;
    let mut problem = Problem::new();
    let block = problem.add_parameter_block(initial.as_slice());
    for (l, r) in landmarks.iter().zip(ranges) {
        problem
            .add_residual_block(
                RangeCost {
                    landmark: *l,
                    range: *r,
                },
                None,
                &[block],
            )
            .map_err(|_| GeometryError::InvalidInput("range residual rejected"))?;
    }
    let options = least_squares::dense_options(&Tolerances::tight(50));
    let summary = least_squares::solve(&mut problem, &options)?;
    let p = problem
        .parameter_values(block)
        .ok()
        .and_then(|v| v.get(..3))
        .map(Vector3::from_column_slice)
        .ok_or(GeometryError::Numerical("position block missing"))?;
    let rms = (landmarks
        .iter()
        .zip(ranges)
        .map(|(l, r)| ((p - l).norm() - r).powi(2))
        .sum::<f64>()
        / landmarks.len() as f64)
        .sqrt();
    Ok(RangeFix {
        position: p,
        rms,
        iterations: summary.num_iterations(),
    })
}

/// Least-squares 3-D trilateration from `n ≥ 4` non-coplanar landmarks: the linear solution
/// of the differenced sphere equations (see the module docs) refined with
/// [`refine_position_from_ranges`]. Errors: fewer than 4 landmarks, coplanar landmarks
/// ([`GeometryError::Degenerate`]: the mirror image through their plane fits equally well —
/// use [`localize_three_ranges_3d`] and pick a side, or refine from a known side with
/// [`refine_position_from_ranges`]), non-finite input.
pub fn trilaterate_3d(landmarks: &[Vector3<f64>], ranges: &[f64]) -> Result<RangeFix> {
    check_landmarks_ranges(landmarks, ranges, 4)?;
    let n = landmarks.len() as f64;
    let mean: Vector3<f64> = landmarks.iter().sum::<Vector3<f64>>() / n;
    let q: Vec<Vector3<f64>> = landmarks.iter().map(|l| l - mean).collect();
    let mean_q2 = q.iter().map(|v| v.norm_squared()).sum::<f64>() / n;
    let mean_r2 = ranges.iter().map(|r| r * r).sum::<f64>() / n;
    // |p' − q_i|² = r_i² minus its mean: 2 q_iᵀ p' = |q_i|² − mean|q|² − r_i² + mean r².
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (qi, ri) in q.iter().zip(ranges) {
        let b = 0.5 * (qi.norm_squared() - mean_q2 - ri * ri + mean_r2);
        ata += qi * qi.transpose();
        atb += qi * b;
    }
    let eig = ata.symmetric_eigen();
    let (lmin, lmax) = eig
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(lo, hi), &e| {
            (lo.min(e), hi.max(e))
        });
    if !(lmax > 0.0 && lmin > 1e-12 * lmax) {
        return Err(GeometryError::Degenerate(
            "coplanar landmarks: mirror ambiguity through their plane",
        ));
    }
    let p0 = ata
        .try_inverse()
        .ok_or(GeometryError::Degenerate("coplanar landmarks"))?
        * atb
        + mean;
    refine_position_from_ranges(landmarks, ranges, &p0)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::test_util::{gauss, gauss3, rng};
    use super::*;
    use factorgraph::lie::exp_so3;
    use factorgraph::testing::check_cost_function_jacobians;
    use rand::Rng;

    fn ranges_to(landmarks: &[Vector3<f64>], p: &Vector3<f64>) -> Vec<f64> {
        landmarks.iter().map(|l| (l - p).norm()).collect()
    }

    #[test]
    fn two_ranges_2d_exact_and_degenerate() {
        let mut r = rng(1);
        for _ in 0..100 {
            let l1 = Vector2::new(r.random_range(-5.0..5.0), r.random_range(-5.0..5.0));
            let l2 = Vector2::new(r.random_range(-5.0..5.0), r.random_range(-5.0..5.0));
            let p = Vector2::new(r.random_range(-5.0..5.0), r.random_range(-5.0..5.0));
            let sols = localize_two_ranges_2d(&l1, &l2, (p - l1).norm(), (p - l2).norm()).unwrap();
            let best = sols
                .iter()
                .map(|s| (s - p).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1e-9, "{best}");
            for s in sols {
                assert!(((s - l1).norm() - (p - l1).norm()).abs() < 1e-9);
            }
        }
        let l = Vector2::new(1.0, 2.0);
        assert!(matches!(
            localize_two_ranges_2d(&l, &l, 1.0, 1.0),
            Err(GeometryError::Degenerate(_))
        ));
        assert_eq!(
            localize_two_ranges_2d(&Vector2::zeros(), &Vector2::new(1.0, 0.0), 0.2, 0.2),
            Err(GeometryError::NoSolution)
        );
        assert!(localize_two_ranges_2d(&l, &Vector2::zeros(), -1.0, 1.0).is_err());
        assert!(localize_two_ranges_2d(&l, &Vector2::zeros(), f64::NAN, 1.0).is_err());
    }

    #[test]
    fn pose_2d_from_one_move_keeps_the_truth_and_its_mirror() {
        let mut r = rng(2);
        let opts = RangeLocalizationOptions::default();
        for _ in 0..100 {
            let landmarks = [Vector2::new(-3.0, 4.0), Vector2::new(4.0, 3.5)];
            let pose = Se2::new(
                r.random_range(-2.0..2.0),
                r.random_range(-2.0..2.0),
                r.random_range(-3.1..3.1),
            );
            let odo = Se2::new(r.random_range(0.5..1.5), r.random_range(-0.5..0.5), 0.3);
            let next = pose.compose(&odo);
            let rt = landmarks.map(|l| (l - pose.translation).norm());
            let rt1 = landmarks.map(|l| (l - next.translation).norm());
            let hyps = disambiguate_pose_2d(&landmarks, rt, rt1, &odo, &opts).unwrap();
            // The truth and its mirror image; mixed pairs are rejected.
            assert_eq!(hyps.len(), 2);
            let best = hyps
                .iter()
                .map(|h| {
                    (h.pose.translation - pose.translation).norm()
                        + wrap_angle(h.pose.angle - pose.angle).abs()
                })
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1e-9, "{best}");
        }
        let z = Se2::identity();
        let lm = [Vector2::new(-3.0, 4.0), Vector2::new(4.0, 3.5)];
        assert!(matches!(
            disambiguate_pose_2d(&lm, [5.0, 5.3], [5.0, 5.3], &z, &opts),
            Err(GeometryError::Degenerate(_))
        ));
    }

    fn random_landmarks(r: &mut rand_chacha::ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                Vector3::new(
                    r.random_range(-5.0..5.0),
                    r.random_range(-5.0..5.0),
                    r.random_range(2.0..6.0),
                )
            })
            .collect()
    }

    #[test]
    fn three_ranges_3d_exact_noise_and_degenerate() {
        let mut r = rng(3);
        let opts = RangeLocalizationOptions::default();
        for noise in [0.0, 1e-3, 1e-2] {
            let mut worst = 0.0_f64;
            for _ in 0..100 {
                let lm = random_landmarks(&mut r, 3);
                let p = gauss3(&mut r, 1.0);
                let mut rg = ranges_to(&lm, &p);
                rg.iter_mut().for_each(|x| *x += noise * gauss(&mut r));
                let Ok(sols) =
                    localize_three_ranges_3d(&[lm[0], lm[1], lm[2]], [rg[0], rg[1], rg[2]], &opts)
                else {
                    assert!(noise > 0.0);
                    continue;
                };
                let best = sols
                    .iter()
                    .map(|s| (s - p).norm())
                    .fold(f64::INFINITY, f64::min);
                worst = worst.max(best);
            }
            if noise == 0.0 {
                assert!(worst < 1e-9, "{worst}");
            } else {
                assert!(worst > 1e-9 && worst < 1e4 * noise, "{noise}: {worst}");
            }
        }
        let col = [
            Vector3::zeros(),
            Vector3::new(1.0, 1.0, 1.0),
            Vector3::new(2.0, 2.0, 2.0),
        ];
        assert!(matches!(
            localize_three_ranges_3d(&col, [2.0, 2.0, 2.0], &opts),
            Err(GeometryError::Degenerate(_))
        ));
        let lm = [Vector3::zeros(), Vector3::x(), Vector3::y()];
        assert_eq!(
            localize_three_ranges_3d(&lm, [0.1, 0.1, 0.1], &opts),
            Err(GeometryError::NoSolution)
        );
    }

    #[test]
    fn orientation_from_two_moves_exact_and_degenerate() {
        let mut r = rng(4);
        for _ in 0..100 {
            let q_t = exp_so3(&gauss3(&mut r, 1.5));
            let m1 = Se3::new(exp_so3(&gauss3(&mut r, 0.5)), gauss3(&mut r, 1.0));
            let p2 = gauss3(&mut r, 1.0);
            let d1 = q_t * m1.translation;
            let d2 = q_t * (m1.rotation * p2);
            let (q, res) = orientation_from_two_moves(&d1, &d2, &m1, &p2).unwrap();
            assert!(q.angle_to(&q_t) < 1e-9 && res < 1e-9);
        }
        let m = Se3::new(UnitQuaternion::identity(), Vector3::x());
        assert!(matches!(
            orientation_from_two_moves(&Vector3::x(), &Vector3::x(), &m, &Vector3::x()),
            Err(GeometryError::Degenerate(_))
        ));
    }

    #[test]
    fn pose_3d_from_ranges_and_two_moves() {
        let mut r = rng(5);
        let opts = RangeLocalizationOptions::default();
        for _ in 0..50 {
            let lm = random_landmarks(&mut r, 3);
            let lm = [lm[0], lm[1], lm[2]];
            let t0 = Se3::new(exp_so3(&gauss3(&mut r, 1.0)), gauss3(&mut r, 1.0));
            let moves = [
                Se3::new(exp_so3(&gauss3(&mut r, 0.3)), gauss3(&mut r, 0.7)),
                Se3::new(exp_so3(&gauss3(&mut r, 0.3)), gauss3(&mut r, 0.7)),
            ];
            let t1 = t0.compose(&moves[0]);
            let t2 = t1.compose(&moves[1]);
            let rg = [t0, t1, t2].map(|t| {
                let v = ranges_to(&lm, &t.translation);
                [v[0], v[1], v[2]]
            });
            let hyps = localize_ranges_and_moves_3d(&lm, &rg, &moves, &opts).unwrap();
            let best = hyps
                .iter()
                .map(|h| {
                    (h.pose.translation - t0.translation).norm()
                        + h.pose.rotation.angle_to(&t0.rotation)
                })
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1e-8, "{best}");
            assert!(hyps.len() <= 2, "{}", hyps.len());
        }
    }

    #[test]
    fn range_cost_gradient_and_trilateration() {
        let mut r = rng(6);
        for _ in 0..10 {
            let cost = RangeCost {
                landmark: gauss3(&mut r, 3.0),
                range: 2.0,
            };
            let x = gauss3(&mut r, 3.0);
            let report = check_cost_function_jacobians(&cost, &[None], &[x.as_slice()], 1e-7);
            assert!(report.ok, "{report}");
        }
        for noise in [0.0, 1e-3] {
            for _ in 0..20 {
                let lm = random_landmarks(&mut r, 8);
                let p = gauss3(&mut r, 1.0);
                let mut rg = ranges_to(&lm, &p);
                rg.iter_mut().for_each(|x| *x += noise * gauss(&mut r));
                let fix = trilaterate_3d(&lm, &rg).unwrap();
                let err = (fix.position - p).norm();
                if noise == 0.0 {
                    assert!(err < 1e-9 && fix.rms < 1e-9, "{err}");
                } else {
                    assert!(err < 100.0 * noise, "{err}");
                }
            }
        }
        let flat: Vec<_> = (0..5)
            .map(|i| Vector3::new(i as f64, (i * i) as f64, 0.0))
            .collect();
        assert!(matches!(
            trilaterate_3d(&flat, &[1.0; 5]),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            trilaterate_3d(&flat[..3], &[1.0; 3]),
            Err(GeometryError::NotEnoughData { .. })
        ));
    }
}
