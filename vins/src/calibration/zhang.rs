//! Zhang's closed-form start (Zhang 2000): intrinsics from the homographies of a planar target,
//! then the pose of every view.
//!
//! With `H = [h1 h2 h3] ∝ K [r1 r2 t]` (board plane `z = 0` to pixels) and `B = K⁻ᵀ K⁻¹`,
//! orthonormality of `r1, r2` gives two linear constraints per view on
//! `b = (B11, B12, B22, B13, B23, B33)`:
//!
//! ```text
//! v12ᵀ b = 0,   (v11 − v22)ᵀ b = 0,
//! v_ij = (h1i h1j, h1i h2j + h2i h1j, h2i h2j, h3i h1j + h1i h3j, h3i h2j + h2i h3j, h3i h3j)
//! ```
//!
//! plus the zero-skew row `B12 = 0` (the camera models have no skew). `b` is the null vector
//! of the stacked system, and
//!
//! ```text
//! cy = (B12 B13 − B11 B23)/(B11 B22 − B12²),   λ = B33 − (B13² + cy (B12 B13 − B11 B23))/B11
//! fx = √(λ/B11),   fy = √(λ B11/(B11 B22 − B12²)),   cx = −B13 fx²/λ
//! ```
//!
//! When this fails (too few or near-parallel views give `λ/B11 ≤ 0`), the principal point is
//! taken at the image centre and only the focal lengths are solved for, as OpenCV's
//! `initIntrinsicParams2D` does.

use super::CalibrationError;
use nalgebra::{DMatrix, Matrix3, Vector3};

/// `(fx, fy, cx, cy)`.
pub type PinholeIntrinsics = (f64, f64, f64, f64);

fn v_ij(h: &Matrix3<f64>, i: usize, j: usize) -> [f64; 6] {
    let hi = h.column(i);
    let hj = h.column(j);
    [
        hi[0] * hj[0],
        hi[0] * hj[1] + hi[1] * hj[0],
        hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2],
        hi[2] * hj[1] + hi[1] * hj[2],
        hi[2] * hj[2],
    ]
}

/// Zhang's closed form with zero skew (see the module docs); falls back to the image-centre
/// principal point. `homographies` map the board plane (board units) to pixels.
pub fn zhang_intrinsics(
    homographies: &[Matrix3<f64>],
    image_size: (u32, u32),
) -> Result<PinholeIntrinsics, CalibrationError> {
    if homographies.is_empty() {
        return Err(CalibrationError::NotEnoughData("no homography".into()));
    }
    if homographies.len() >= 2 {
        if let Some(k) = closed_form(homographies) {
            return Ok(k);
        }
    }
    centred_focal(homographies, image_size)
}

fn closed_form(homographies: &[Matrix3<f64>]) -> Option<PinholeIntrinsics> {
    let n = homographies.len();
    let mut a = DMatrix::<f64>::zeros(2 * n + 1, 6);
    for (k, h) in homographies.iter().enumerate() {
        let h = h / h.norm();
        let v12 = v_ij(&h, 0, 1);
        let v11 = v_ij(&h, 0, 0);
        let v22 = v_ij(&h, 1, 1);
        for c in 0..6 {
            a[(2 * k, c)] = v12[c];
            a[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    // Zero skew, weighted like a view's rows.
    a[(2 * n, 1)] = 1.0;
    let svd = a.svd(false, true);
    let vt = svd.v_t?;
    let s = &svd.singular_values;
    let imin = (0..s.len()).min_by(|&i, &j| s[i].total_cmp(&s[j]))?;
    let mut b: Vec<f64> = vt.row(imin).iter().copied().collect();
    if b[0] < 0.0 {
        b.iter_mut().for_each(|x| *x = -*x);
    }
    let [b11, b12, b22, b13, b23, b33] = [b[0], b[1], b[2], b[3], b[4], b[5]];
    let den = b11 * b22 - b12 * b12;
    if !(den > 0.0 && b11 > 0.0) {
        return None;
    }
    let cy = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + cy * (b12 * b13 - b11 * b23)) / b11;
    let fx2 = lambda / b11;
    let fy2 = lambda * b11 / den;
    if !(fx2 > 0.0 && fy2 > 0.0) {
        return None;
    }
    let (fx, fy) = (fx2.sqrt(), fy2.sqrt());
    let cx = -b13 * fx * fx / lambda;
    [fx, fy, cx, cy]
        .iter()
        .all(|v| v.is_finite())
        .then_some((fx, fy, cx, cy))
}

/// Principal point at the image centre; `1/fx², 1/fy²` from the two constraints of every view
/// in least squares (OpenCV's `initIntrinsicParams2D`).
fn centred_focal(
    homographies: &[Matrix3<f64>],
    image_size: (u32, u32),
) -> Result<PinholeIntrinsics, CalibrationError> {
    let cx = (image_size.0 as f64 - 1.0) * 0.5;
    let cy = (image_size.1 as f64 - 1.0) * 0.5;
    let shift = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
    let mut rows = Vec::new();
    let mut rhs = Vec::new();
    for h in homographies {
        let h = shift * h;
        let (h1, h2) = (h.column(0).into_owned(), h.column(1).into_owned());
        // With K = diag(fx, fy, 1): r ∝ (h_x/fx, h_y/fy, h_z). Unknowns (1/fx², 1/fy²).
        rows.push([h1.x * h2.x, h1.y * h2.y]);
        rhs.push(-h1.z * h2.z);
        rows.push([h1.x * h1.x - h2.x * h2.x, h1.y * h1.y - h2.y * h2.y]);
        rhs.push(-(h1.z * h1.z - h2.z * h2.z));
    }
    let a = DMatrix::from_fn(rows.len(), 2, |r, c| rows[r][c]);
    let b = nalgebra::DVector::from_vec(rhs);
    let x = a
        .svd(true, true)
        .solve(&b, 1e-14)
        .map_err(|e| CalibrationError::Initialization(e.to_string()))?;
    if !(x[0] > 0.0 && x[1] > 0.0) {
        return Err(CalibrationError::Initialization(
            "views do not determine the focal length (fronto-parallel or parallel boards)".into(),
        ));
    }
    Ok((1.0 / x[0].sqrt(), 1.0 / x[1].sqrt(), cx, cy))
}

/// `K` of `(fx, fy, cx, cy)`.
pub fn camera_matrix(k: PinholeIntrinsics) -> Matrix3<f64> {
    Matrix3::new(k.0, 0.0, k.2, 0.0, k.1, k.3, 0.0, 0.0, 1.0)
}

/// Maps a pixel through `K⁻¹`.
pub(crate) fn normalize_pixel(k: PinholeIntrinsics, u: f64, v: f64) -> Vector3<f64> {
    Vector3::new((u - k.2) / k.0, (v - k.3) / k.1, 1.0)
}
