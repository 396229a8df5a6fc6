//! Closed-form 2-D localisation of a robot from known landmarks.
//!
//! # Conventions
//!
//! A planar pose is an [`Se2`] `T_wb` (body → world): `p_w = R(θ) p_b + t`, i.e. the robot
//! sits at `t` in the world with heading `θ = angle` (angle of its body x-axis,
//! counter-clockwise).
//! Measurements are taken in the body frame:
//!
//! * relative position `z_i = R(θ)ᵀ (l_i − t)`;
//! * range `r_i = |l_i − t|`;
//! * bearing `β_i = atan2(z_i.y, z_i.x)`, i.e. `l_i − t ∥ (cos(θ+β_i), sin(θ+β_i))`.
//!
//! # Methods
//!
//! * [`localize_from_relative_positions`] / [`localize_range_bearing`] (≥ 2 landmarks):
//!   2-D Procrustes, `θ = atan2(Σ z̃_i × l̃_i, Σ z̃_i · l̃_i)` on centred vectors,
//!   `t = l̄ − R(θ) z̄`.
//! * [`trilaterate`] (≥ 3 ranges, position only): subtracting the mean of
//!   `|p|² − 2 l_iᵀp + |l_i|² = r_i²` gives the linear system
//!   `2 (l_i − l̄)ᵀ p = |l_i|² − mean|l|² − r_i² + mean r²`, solved in least squares.
//! * [`resection_bearings`] (≥ 3 bearings, three-point resection): with `c = cosθ,
//!   s = sinθ, (−v, u) = R(θ)ᵀ t`, every bearing gives one *linear homogeneous* equation
//!   `(sβ lx − cβ ly) c + (cβ lx + sβ ly) s + cβ u + sβ v = 0`; the null vector of the
//!   `n×4` system is scaled to `c² + s² = 1` and its sign fixed by requiring the landmarks in
//!   front along their bearings.

use super::error::{GeometryError, Result};
use super::linalg::right_singular;
use factorgraph::lie::Se2;
use nalgebra::{DMatrix, Matrix2, Rotation2, Vector2};

/// Relative tolerance for rank / spread tests.
const DEGENERACY_TOL: f64 = 1e-9;

/// Range and bearing of a landmark measured in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeBearing {
    /// Distance to the landmark (> 0).
    pub range: f64,
    /// Bearing in radians relative to the body x-axis.
    pub bearing: f64,
}

fn finite2(v: &Vector2<f64>) -> bool {
    v.x.is_finite() && v.y.is_finite()
}

fn check_lengths(a: usize, b: usize, needed: usize) -> Result<()> {
    if a != b {
        return Err(GeometryError::LengthMismatch { left: a, right: b });
    }
    if a < needed {
        return Err(GeometryError::NotEnoughData { needed, got: a });
    }
    Ok(())
}

/// Pose from `n ≥ 2` landmarks whose relative positions `z_i = R(θ)ᵀ (l_i − t)` were
/// measured (least-squares 2-D Procrustes). Errors: coincident landmarks or coincident
/// measurements ([`GeometryError::Degenerate`]).
pub fn localize_from_relative_positions(
    landmarks: &[Vector2<f64>],
    observed: &[Vector2<f64>],
) -> Result<Se2> {
    check_lengths(landmarks.len(), observed.len(), 2)?;
    if !landmarks.iter().chain(observed).all(finite2) {
        return Err(GeometryError::InvalidInput(
            "non-finite landmark or measurement",
        ));
    }
    let n = landmarks.len() as f64;
    let lm: Vector2<f64> = landmarks.iter().sum::<Vector2<f64>>() / n;
    let zm: Vector2<f64> = observed.iter().sum::<Vector2<f64>>() / n;
    let (mut dot, mut cross, mut spread_l, mut spread_z) = (0.0, 0.0, 0.0, 0.0);
    for (l, z) in landmarks.iter().zip(observed) {
        let (a, b) = (z - zm, l - lm);
        dot += a.dot(&b);
        cross += a.x * b.y - a.y * b.x;
        spread_l += b.norm_squared();
        spread_z += a.norm_squared();
    }
    let scale = lm.norm().max(zm.norm()).max(1.0);
    if spread_l <= (DEGENERACY_TOL * scale).powi(2) {
        return Err(GeometryError::Degenerate("coincident landmarks"));
    }
    if spread_z <= (DEGENERACY_TOL * scale).powi(2) {
        return Err(GeometryError::Degenerate("coincident measurements"));
    }
    let heading = cross.atan2(dot);
    let r = Rotation2::new(heading).into_inner();
    let t = lm - r * zm;
    Ok(Se2::new(t.x, t.y, heading))
}

/// Pose from two (or more) landmarks observed with range and bearing:
/// `z_i = r_i (cos β_i, sin β_i)` then [`localize_from_relative_positions`].
pub fn localize_range_bearing(
    landmarks: &[Vector2<f64>],
    measurements: &[RangeBearing],
) -> Result<Se2> {
    check_lengths(landmarks.len(), measurements.len(), 2)?;
    let mut observed = Vec::with_capacity(measurements.len());
    for m in measurements {
        if !(m.range.is_finite() && m.range > 0.0 && m.bearing.is_finite()) {
            return Err(GeometryError::InvalidInput("range must be > 0 and finite"));
        }
        observed.push(m.range * Vector2::new(m.bearing.cos(), m.bearing.sin()));
    }
    localize_from_relative_positions(landmarks, &observed)
}

/// Robot position from ranges to `n ≥ 3` landmarks (linearised closed form, see module
/// docs). Ranges give no heading. Errors: collinear or coincident landmarks
/// ([`GeometryError::Degenerate`]: the mirror image about the line is equally valid).
pub fn trilaterate(landmarks: &[Vector2<f64>], ranges: &[f64]) -> Result<Vector2<f64>> {
    check_lengths(landmarks.len(), ranges.len(), 3)?;
    if !landmarks.iter().all(finite2) || !ranges.iter().all(|r| r.is_finite() && *r >= 0.0) {
        return Err(GeometryError::InvalidInput(
            "non-finite landmark or negative range",
        ));
    }
    let n = landmarks.len() as f64;
    let lm: Vector2<f64> = landmarks.iter().sum::<Vector2<f64>>() / n;
    // Work relative to the centroid for conditioning: q_i = l_i − l̄, p' = p − l̄.
    let q: Vec<Vector2<f64>> = landmarks.iter().map(|l| l - lm).collect();
    let mean_q2 = q.iter().map(|v| v.norm_squared()).sum::<f64>() / n;
    let mean_r2 = ranges.iter().map(|r| r * r).sum::<f64>() / n;
    let mut ata = Matrix2::zeros();
    let mut atb = Vector2::zeros();
    for (qi, ri) in q.iter().zip(ranges) {
        let b = 0.5 * (qi.norm_squared() - mean_q2 - ri * ri + mean_r2);
        ata += qi * qi.transpose();
        atb += qi * b;
    }
    // Closed-form eigenvalues of the symmetric 2×2 scatter matrix.
    let mean = 0.5 * (ata[(0, 0)] + ata[(1, 1)]);
    let dev = (0.5 * (ata[(0, 0)] - ata[(1, 1)])).hypot(ata[(0, 1)]);
    let (lmin, lmax) = (mean - dev, mean + dev);
    if lmax <= 0.0 || lmin <= DEGENERACY_TOL * lmax {
        return Err(GeometryError::Degenerate(
            "collinear or coincident landmarks",
        ));
    }
    let p = ata.try_inverse().ok_or(GeometryError::Degenerate(
        "collinear or coincident landmarks",
    ))? * atb;
    Ok(p + lm)
}

/// Three-point (or `n ≥ 3`) resection from bearings only (linear closed form, see module
/// docs). Errors: [`GeometryError::Degenerate`] when the robot lies on the circle through
/// the landmarks (the "danger circle"; for collinear landmarks: on their line) or when
/// landmarks coincide — the pose is then not unique.
pub fn resection_bearings(landmarks: &[Vector2<f64>], bearings: &[f64]) -> Result<Se2> {
    check_lengths(landmarks.len(), bearings.len(), 3)?;
    if !landmarks.iter().all(finite2) || !bearings.iter().all(|b| b.is_finite()) {
        return Err(GeometryError::InvalidInput(
            "non-finite landmark or bearing",
        ));
    }
    let n = landmarks.len() as f64;
    let lm: Vector2<f64> = landmarks.iter().sum::<Vector2<f64>>() / n;
    let spread = (landmarks
        .iter()
        .map(|l| (l - lm).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    if spread <= DEGENERACY_TOL * lm.norm().max(1.0) {
        return Err(GeometryError::Degenerate("coincident landmarks"));
    }
    // Normalised landmarks l' = (l − l̄)/σ: the heading is unchanged, p = σ p' + l̄.
    let normed: Vec<Vector2<f64>> = landmarks.iter().map(|l| (l - lm) / spread).collect();
    let mut a = DMatrix::zeros(landmarks.len(), 4);
    for (i, (l, b)) in normed.iter().zip(bearings).enumerate() {
        let (sb, cb) = b.sin_cos();
        a[(i, 0)] = sb * l.x - cb * l.y;
        a[(i, 1)] = cb * l.x + sb * l.y;
        a[(i, 2)] = cb;
        a[(i, 3)] = sb;
    }
    let (v, s) = right_singular(&a)?;
    if s[2] <= DEGENERACY_TOL * s[0] {
        return Err(GeometryError::Degenerate(
            "robot on the circle through the landmarks (or coincident landmarks)",
        ));
    }
    let x = v.column(3);
    let norm = x[0].hypot(x[1]);
    if norm <= DEGENERACY_TOL {
        return Err(GeometryError::Degenerate("heading unobservable"));
    }
    let (c, s_, u, w) = (x[0] / norm, x[1] / norm, x[2] / norm, x[3] / norm);
    let r = Matrix2::new(c, -s_, s_, c);
    let p = r * Vector2::new(-w, u);
    // Sign: the landmarks must lie in front along their bearing rays.
    let mut heading = s_.atan2(c);
    let front: f64 = normed
        .iter()
        .zip(bearings)
        .map(|(l, b)| {
            let d = Vector2::new((heading + b).cos(), (heading + b).sin());
            (l - p).dot(&d)
        })
        .sum();
    if front < 0.0 {
        heading += std::f64::consts::PI;
    }
    let t = spread * p + lm;
    Ok(Se2::new(t.x, t.y, heading))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::test_util::{gauss, rng};
    use super::*;

    fn landmarks() -> Vec<Vector2<f64>> {
        vec![
            Vector2::new(10.0, 2.0),
            Vector2::new(-3.0, 8.0),
            Vector2::new(4.0, -6.0),
        ]
    }

    fn truth() -> Se2 {
        Se2::new(1.5, -0.7, 2.5)
    }

    fn bearing(p: &Se2, l: &Vector2<f64>) -> f64 {
        let z = p.inverse_transform_point(l);
        z.y.atan2(z.x)
    }

    #[test]
    fn two_landmarks_range_bearing_exact_noise_and_degenerate() {
        let t = truth();
        let lms = landmarks();
        let meas: Vec<_> = lms[..2]
            .iter()
            .map(|l| RangeBearing {
                range: (l - t.translation).norm(),
                bearing: bearing(&t, l),
            })
            .collect();
        let est = localize_range_bearing(&lms[..2], &meas).unwrap();
        assert!((est.angle - t.angle).abs() < 1e-12);
        assert!((est.translation - t.translation).norm() < 1e-12);
        // Noise on bearings (σ and 4σ): the position error grows roughly 4×.
        let mut errs = Vec::new();
        for sigma in [1e-3, 4e-3] {
            let mut r = rng(21);
            let mut e = 0.0;
            for _ in 0..200 {
                let noisy: Vec<_> = meas
                    .iter()
                    .map(|m| RangeBearing {
                        range: m.range,
                        bearing: m.bearing + sigma * gauss(&mut r),
                    })
                    .collect();
                e += (localize_range_bearing(&lms[..2], &noisy)
                    .unwrap()
                    .translation
                    - t.translation)
                    .norm();
            }
            errs.push(e / 200.0);
        }
        println!("MEASURE range-bearing pos err sigma 1e-3/4e-3: {errs:?}");
        let ratio = errs[1] / errs[0];
        assert!((ratio - 4.0).abs() < 0.8, "{errs:?} {ratio}");
        let same = [lms[0], lms[0]];
        assert!(matches!(
            localize_range_bearing(&same, &meas),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            localize_range_bearing(&lms[..1], &meas[..1]),
            Err(GeometryError::NotEnoughData { needed: 2, got: 1 })
        ));
    }

    #[test]
    fn trilateration_exact_noise_and_collinear() {
        let t = truth();
        let lms = landmarks();
        let ranges: Vec<f64> = lms.iter().map(|l| (l - t.translation).norm()).collect();
        let p = trilaterate(&lms, &ranges).unwrap();
        assert!(
            (p - t.translation).norm() < 1e-12,
            "{}",
            (p - t.translation).norm()
        );
        let mut errs = Vec::new();
        for sigma in [1e-3, 1e-2] {
            let mut r = rng(22);
            let mut e = 0.0;
            for _ in 0..200 {
                let noisy: Vec<f64> = ranges.iter().map(|x| x + sigma * gauss(&mut r)).collect();
                e += (trilaterate(&lms, &noisy).unwrap() - t.translation).norm();
            }
            errs.push(e / 200.0);
        }
        println!("MEASURE loc2d noise errs: {errs:?}");
        assert!((errs[1] / errs[0] - 10.0).abs() < 2.0, "{errs:?}");
        let line = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(3.0, 3.0),
        ];
        assert!(matches!(
            trilaterate(&line, &[1.0, 2.0, 3.0]),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            trilaterate(&line[..2], &[1.0, 2.0]),
            Err(GeometryError::NotEnoughData { .. })
        ));
    }

    #[test]
    fn resection_exact_noise_and_danger_circle() {
        let t = truth();
        let lms = landmarks();
        let b: Vec<f64> = lms.iter().map(|l| bearing(&t, l)).collect();
        let est = resection_bearings(&lms, &b).unwrap();
        assert!(factorgraph::lie::wrap_angle(est.angle - t.angle).abs() < 1e-12);
        assert!(
            (est.translation - t.translation).norm() < 1e-11,
            "{}",
            (est.translation - t.translation).norm()
        );
        // Collinear landmarks with the robot off their line are fine for resection.
        let line = [
            Vector2::new(-5.0, 5.0),
            Vector2::new(0.0, 6.0),
            Vector2::new(7.0, 7.4),
        ];
        let bl: Vec<f64> = line.iter().map(|l| bearing(&t, l)).collect();
        let est_l = resection_bearings(&line, &bl).unwrap();
        assert!((est_l.translation - t.translation).norm() < 1e-10);
        let mut errs = Vec::new();
        for sigma in [1e-4, 1e-3] {
            let mut r = rng(23);
            let mut e = 0.0;
            for _ in 0..200 {
                let noisy: Vec<f64> = b.iter().map(|x| x + sigma * gauss(&mut r)).collect();
                e += (resection_bearings(&lms, &noisy).unwrap().translation - t.translation).norm();
            }
            errs.push(e / 200.0);
        }
        println!("MEASURE resection noise errs: {errs:?}");
        assert!((errs[1] / errs[0] - 10.0).abs() < 2.0, "{errs:?}");
        // Danger circle: robot on the circle through the three landmarks.
        let centre = Vector2::new(1.0, 2.0);
        let on_circle = |a: f64| centre + 5.0 * Vector2::new(a.cos(), a.sin());
        let circ = [on_circle(0.3), on_circle(2.0), on_circle(4.0)];
        let c = on_circle(5.5);
        let robot = Se2::new(c.x, c.y, 0.4);
        let bc: Vec<f64> = circ.iter().map(|l| bearing(&robot, l)).collect();
        assert!(matches!(
            resection_bearings(&circ, &bc),
            Err(GeometryError::Degenerate(_))
        ));
        let coincident = [lms[0]; 3];
        assert!(matches!(
            resection_bearings(&coincident, &b),
            Err(GeometryError::Degenerate(_))
        ));
    }
}
