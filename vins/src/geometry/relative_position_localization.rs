//! 3-D localisation from **relative positions** of known landmarks (a stereo camera, a
//! lidar, an RGB-D sensor: each landmark measured as a 3-D point in the body frame).
//!
//! # Conventions
//!
//! The pose is `T_wb = (R_wb, p_wb)` (body in world, [`Se3`]); a measurement is
//! `z_i = R_wbᵀ (l_i − p_wb)`. Differences cancel the position:
//! `m_ij = l_j − l_i = R_wb (z_j − z_i) = R_wb z_ij`.
//!
//! # Methods
//!
//! * [`localize_relative_positions_3d`] (three landmarks, closed form):
//!   `[m₁₂, m₁₃, m₁₂×m₁₃] = R [z₁₂, z₁₃, z₁₂×z₁₃]`, so
//!   `R = [m₁₂, m₁₃, m₁₂×m₁₃] [z₁₂, z₁₃, z₁₂×z₁₃]⁻¹` (projected onto SO(3) when the data are
//!   noisy) and `p = mean_i (l_i − R z_i)`. Collinear landmarks leave the rotation about their
//!   line free: reported as degenerate.
//! * [`localize_relative_positions_kabsch`] (`n ≥ 3`, least squares): Kabsch alignment of the
//!   measured points onto the landmarks, minimising `Σ |l_i − (R z_i + p)|²`
//!   ([`kabsch`](super::kabsch())).

use super::error::{GeometryError, Result};
use super::kabsch::kabsch;
use super::linalg::nearest_rotation;
use factorgraph::lie::Se3;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

fn finite(points: &[Vector3<f64>]) -> bool {
    points.iter().all(|p| p.iter().all(|x| x.is_finite()))
}

fn to_se3(r: &Matrix3<f64>, p: Vector3<f64>) -> Se3 {
    Se3::new(
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)),
        p,
    )
}

/// `T_wb` from the body-frame positions `z_i` of three landmarks `l_i` (closed form, see the
/// module docs). Errors: collinear or coincident landmarks / measurements
/// ([`GeometryError::Degenerate`]), non-finite input.
pub fn localize_relative_positions_3d(
    landmarks: &[Vector3<f64>; 3],
    measurements: &[Vector3<f64>; 3],
) -> Result<Se3> {
    if !finite(landmarks) || !finite(measurements) {
        return Err(GeometryError::InvalidInput(
            "non-finite landmark or measurement",
        ));
    }
    let [l1, l2, l3] = landmarks;
    let [z1, z2, z3] = measurements;
    let (m12, m13) = (l2 - l1, l3 - l1);
    let (z12, z13) = (z2 - z1, z3 - z1);
    let (mc, zc) = (m12.cross(&m13), z12.cross(&z13));
    let scale = z12.norm() * z13.norm();
    if !(scale > 0.0 && zc.norm() > 1e-9 * scale) {
        return Err(GeometryError::Degenerate(
            "collinear landmarks: rotation about their line unobservable",
        ));
    }
    let m = Matrix3::from_columns(&[m12, m13, mc]);
    let z = Matrix3::from_columns(&[z12, z13, zc]);
    let z_inv = z
        .try_inverse()
        .ok_or(GeometryError::Degenerate("collinear landmarks"))?;
    let r = nearest_rotation(&(m * z_inv))?;
    let p = landmarks
        .iter()
        .zip(measurements)
        .map(|(l, z)| l - r * z)
        .sum::<Vector3<f64>>()
        / 3.0;
    Ok(to_se3(&r, p))
}

/// `T_wb` from the body-frame positions of `n ≥ 3` landmarks in least squares (Kabsch, see the
/// module docs). Errors: those of [`kabsch`](super::kabsch()) (too few, mismatched, non-finite,
/// collinear).
pub fn localize_relative_positions_kabsch(
    landmarks: &[Vector3<f64>],
    measurements: &[Vector3<f64>],
) -> Result<Se3> {
    let fit = kabsch(measurements, landmarks)?;
    Ok(to_se3(&fit.rotation_matrix(), fit.translation))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::test_util::{gauss3, rng};
    use super::*;
    use factorgraph::lie::exp_so3;

    #[test]
    fn closed_form_and_kabsch_exact_noisy_degenerate() {
        let mut r = rng(11);
        for noise in [0.0, 1e-3, 1e-2] {
            let (mut worst3, mut worstn) = (0.0_f64, 0.0_f64);
            for _ in 0..100 {
                let t_wb = Se3::new(exp_so3(&gauss3(&mut r, 2.0)), gauss3(&mut r, 3.0));
                let inv = t_wb.inverse();
                let lm: Vec<Vector3<f64>> = (0..10).map(|_| gauss3(&mut r, 4.0)).collect();
                let z: Vec<Vector3<f64>> = lm
                    .iter()
                    .map(|l| inv.act(l) + gauss3(&mut r, noise))
                    .collect();
                let a = localize_relative_positions_3d(&[lm[0], lm[1], lm[2]], &[z[0], z[1], z[2]])
                    .unwrap();
                let b = localize_relative_positions_kabsch(&lm, &z).unwrap();
                let err = |e: &Se3| {
                    (e.translation - t_wb.translation).norm() + e.rotation.angle_to(&t_wb.rotation)
                };
                worst3 = worst3.max(err(&a));
                worstn = worstn.max(err(&b));
            }
            if noise == 0.0 {
                assert!(worst3 < 1e-9 && worstn < 1e-9, "{worst3} {worstn}");
            } else {
                assert!(worst3 > 1e-9 && worst3 < 1e3 * noise, "{worst3}");
                assert!(
                    worstn < worst3,
                    "least squares over 10 beats 3: {worstn} {worst3}"
                );
            }
        }
        let col = [Vector3::zeros(), Vector3::x(), 2.0 * Vector3::x()];
        assert!(matches!(
            localize_relative_positions_3d(&col, &col),
            Err(GeometryError::Degenerate(_))
        ));
        let nan = [Vector3::repeat(f64::NAN); 3];
        assert!(localize_relative_positions_3d(&nan, &col).is_err());
    }
}
