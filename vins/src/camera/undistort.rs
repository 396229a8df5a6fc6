//! Radial-tangential distortion (OpenCV's `k1 k2 p1 p2 k3`) and its iterative inverse.
//!
//! ```text
//! r² = x² + y²,   d = 1 + k1 r² + k2 r⁴ + k3 r⁶
//! x_d = x d + 2 p1 x y + p2 (r² + 2 x²)
//! y_d = y d + p1 (r² + 2 y²) + 2 p2 x y
//! ```
//!
//! The inverse solves `distort(x) = x_d` by Newton's method with the analytic 2×2 Jacobian,
//! halving steps that do not decrease the residual, from `x₀ = x_d`.

use super::CameraError;
use factorgraph::Scalar;

/// `(x_d, y_d)` of a normalised point `(x, y)`; `k = [k1, k2, p1, p2, k3]`.
pub(crate) fn distort_radtan<T: Scalar>(k: &[T], x: T, y: T) -> (T, T) {
    let (k1, k2, p1, p2, k3) = (k[0], k[1], k[2], k[3], k[4]);
    let x2 = x * x;
    let y2 = y * y;
    let xy = x * y;
    let r2 = x2 + y2;
    let radial = T::one() + r2 * (k1 + r2 * (k2 + r2 * k3));
    let xd = x * radial + p1 * xy * 2.0 + p2 * (r2 + x2 * 2.0);
    let yd = y * radial + p1 * (r2 + y2 * 2.0) + p2 * xy * 2.0;
    (xd, yd)
}

/// Distortion and its Jacobian `∂(x_d, y_d)/∂(x, y)` (row-major 2×2).
pub(crate) fn distort_with_jacobian(k: &[f64; 5], x: f64, y: f64) -> ((f64, f64), [f64; 4]) {
    let [k1, k2, p1, p2, k3] = *k;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    // ∂radial/∂r² = k1 + 2 k2 r² + 3 k3 r⁴
    let dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
    let jxx = radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x;
    let jxy = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y;
    let jyx = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y;
    let jyy = radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x;
    (distort_radtan(k, x, y), [jxx, jxy, jyx, jyy])
}

/// Solves `distort(x, y) = (xd, yd)`. `scale_px` (the focal length) converts the normalised
/// residual to pixels: the iteration stops below `1e-12` px and fails above `1e-10` px.
pub(crate) fn undistort_radtan(
    model: &'static str,
    k: &[f64; 5],
    xd: f64,
    yd: f64,
    scale_px: f64,
) -> Result<(f64, f64), CameraError> {
    if !(xd.is_finite() && yd.is_finite()) {
        return Err(CameraError::OutsideDomain { model });
    }
    if k.iter().all(|&c| c == 0.0) {
        return Ok((xd, yd));
    }
    let scale = scale_px.abs().max(1.0);
    let (mut x, mut y) = (xd, yd);
    let residual = |x: f64, y: f64| {
        let (dx, dy) = distort_radtan(k, x, y);
        ((dx - xd).hypot(dy - yd)) * scale
    };
    let mut err = residual(x, y);
    for _ in 0..100 {
        if err < 1e-12 {
            break;
        }
        let ((dx, dy), j) = distort_with_jacobian(k, x, y);
        let (ex, ey) = (dx - xd, dy - yd);
        let det = j[0] * j[3] - j[1] * j[2];
        if det.abs() < 1e-300 || !det.is_finite() {
            break;
        }
        let sx = (j[3] * ex - j[1] * ey) / det;
        let sy = (-j[2] * ex + j[0] * ey) / det;
        let mut t = 1.0;
        let mut improved = false;
        for _ in 0..30 {
            let (nx, ny) = (x - t * sx, y - t * sy);
            let e = residual(nx, ny);
            if e < err {
                x = nx;
                y = ny;
                err = e;
                improved = true;
                break;
            }
            t *= 0.5;
        }
        if !improved {
            break;
        }
    }
    if err.is_finite() && err <= 1e-10 {
        Ok((x, y))
    } else {
        Err(CameraError::NotConverged {
            model,
            residual_px: err,
        })
    }
}
