//! Scaramuzza's omnidirectional model (OCamCalib; CamOdoCal's `scaramuzza`, its `OCAMCamera`),
//! in CamOdoCal's convention (no `x`–`y` swap of the original MATLAB toolbox).
//!
//! ```text
//! θ = atan2(−Z, √(X² + Y²))                      (elevation; −π/2 on the optical axis)
//! ρ(θ) = Σ_{i<20} p_i θ^i                          (inverse polynomial, pixels)
//! (x, y) = (X, Y) ρ(θ) / √(X² + Y²)
//! u = c x + d y + cx,   v = e x + y + cy          (affine "stretch" A = [[c, d], [e, 1]])
//! ```
//!
//! Intrinsics `[ac, ad, ae, cx, cy, p0 … p19]` (CamOdoCal's `affine_parameters` then
//! `inv_poly_parameters`): this model has no focal length, so unlike the other models the first
//! four entries are not `fx fy cx cy`; [`CameraModel::mean_focal_length`] is the image scale at
//! the centre, `ρ'(−π/2) (|c| + 1)/2`.
//!
//! The forward polynomial `f(φ) = Σ_{i<5} a_i φ^i` (`poly_parameters`) maps the radius `φ` of
//! an affine-corrected pixel `(x, y) = A⁻¹(u − cx, v − cy)` to the ray `(x, y, −f(φ))`. It is
//! only an approximate inverse of `ρ` (OCamCalib fits both to the same data), so
//! CamOdoCal's lift is exact only to that fit (typically 0.1 px). Here it gives the start of a
//! safeguarded Newton iteration on `ρ(θ) = φ` (bracketed on `θ ∈ [−π/2, π/2]`), so that
//! `project(lift(uv)) = uv` to below `1e-10` px. CamOdoCal's lift also takes the ray's `x, y`
//! before the affine correction; with `A = I` (the usual case) the two agree.
//!
//! Near the axis the projection uses `ρ/√(X² + Y²) → ρ'(−π/2)/Z` (first order, exact value
//! and derivative on the axis when `ρ(−π/2) = 0`, as a calibration of the image centre gives).

use super::jacobian::{project_f64, project_with_jets};
use super::{CameraError, CameraModel, Projection, ProjectionModel};
use factorgraph::Scalar;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

const NAME: &str = "SCARAMUZZA";
/// Coefficients of the inverse polynomial `ρ(θ)` (CamOdoCal's `SCARAMUZZA_INV_POLY_SIZE`).
pub const INV_POLY_SIZE: usize = 20;
/// Coefficients of the forward polynomial `f(φ)` (CamOdoCal's `SCARAMUZZA_POLY_SIZE`).
pub const POLY_SIZE: usize = 5;
/// Number of intrinsics: affine `c, d, e`, centre, inverse polynomial.
const NUM: usize = 5 + INV_POLY_SIZE;
/// Below this `(X² + Y²)/Z²` the on-axis series is used.
const SMALL_R2: f64 = 1e-20;

const NAMES: [&str; NUM] = [
    "ac", "ad", "ae", "cx", "cy", "p0", "p1", "p2", "p3", "p4", "p5", "p6", "p7", "p8", "p9",
    "p10", "p11", "p12", "p13", "p14", "p15", "p16", "p17", "p18", "p19",
];

/// Scaramuzza (OCamCalib) omnidirectional camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scaramuzza {
    /// `[ac, ad, ae, cx, cy, p0 … p19]`.
    intrinsics: [f64; NUM],
    /// The forward polynomial `a0 … a4` (the start of [`CameraModel::lift`]; zero if unknown).
    poly: [f64; POLY_SIZE],
    /// `(width, height)`.
    image_size: (u32, u32),
}

/// `Σ p_i t^i` and its derivative (Horner).
fn poly_and_derivative(p: &[f64], t: f64) -> (f64, f64) {
    let (mut v, mut d) = (0.0, 0.0);
    for &c in p.iter().rev() {
        d = d * t + v;
        v = v * t + c;
    }
    (v, d)
}

/// The coefficients in powers of `θ` of a polynomial `Σ b_j α^j` in the angle from the optical
/// axis `α = θ + π/2` (binomial expansion), truncated to [`INV_POLY_SIZE`].
pub(crate) fn theta_polynomial_from_axis_angle(b: &[f64]) -> [f64; INV_POLY_SIZE] {
    let mut out = [0.0; INV_POLY_SIZE];
    for (j, &bj) in b.iter().enumerate().take(INV_POLY_SIZE) {
        // (θ + h)^j = Σ_i C(j, i) θ^i h^(j−i)
        let mut binom = 1.0;
        for (i, o) in out.iter_mut().enumerate().take(j + 1) {
            *o += bj * binom * FRAC_PI_2.powi((j - i) as i32);
            binom = binom * (j - i) as f64 / (i + 1) as f64;
        }
    }
    out
}

impl Scaramuzza {
    /// A camera from CamOdoCal's parameters: the affine `(c, d, e)`, the centre `(cx, cy)`, the
    /// inverse polynomial `p0 … p19` and the forward polynomial `a0 … a4`.
    pub fn new(
        affine: [f64; 3],
        center: (f64, f64),
        inv_poly: [f64; INV_POLY_SIZE],
        poly: [f64; POLY_SIZE],
        image_size: (u32, u32),
    ) -> Result<Self, CameraError> {
        let mut k = [0.0; NUM];
        k[..3].copy_from_slice(&affine);
        k[3] = center.0;
        k[4] = center.1;
        k[5..].copy_from_slice(&inv_poly);
        let mut camera = Self::from_intrinsics(&k, image_size)?;
        if let Some(i) = poly.iter().position(|v| !v.is_finite()) {
            return Err(CameraError::InvalidIntrinsics {
                model: NAME,
                message: format!("forward polynomial coefficient a{i} is not finite"),
            });
        }
        camera.poly = poly;
        Ok(camera)
    }

    /// The forward polynomial `a0 … a4` (`poly_parameters`).
    pub fn poly(&self) -> &[f64; POLY_SIZE] {
        &self.poly
    }

    /// The inverse polynomial `p0 … p19` (`inv_poly_parameters`).
    pub fn inv_poly(&self) -> &[f64] {
        &self.intrinsics[5..]
    }

    /// `ρ(θ)` and `ρ'(θ)`.
    fn rho(&self, theta: f64) -> (f64, f64) {
        poly_and_derivative(self.inv_poly(), theta)
    }

    /// `θ` with `ρ(θ) = phi` on the first increasing branch from `−π/2`, to `tol` pixels.
    fn solve_theta(&self, phi: f64, start: Option<f64>, tol: f64) -> Result<f64, CameraError> {
        let g = |t: f64| self.rho(t).0 - phi;
        // Bracket: the first sign change of ρ − φ above −π/2.
        let mut lo = -FRAC_PI_2;
        if g(lo) >= 0.0 {
            return Ok(lo);
        }
        let steps = 256;
        let mut hi = None;
        for k in 1..=2 * steps {
            let t = -FRAC_PI_2 + std::f64::consts::PI * k as f64 / (2 * steps) as f64;
            if g(t) >= 0.0 {
                hi = Some(t);
                break;
            }
            lo = t;
        }
        let Some(mut hi) = hi else {
            return Err(CameraError::OutsideDomain { model: NAME });
        };
        let mut t = match start {
            Some(s) if s > lo && s < hi => s,
            _ => 0.5 * (lo + hi),
        };
        let mut err = f64::INFINITY;
        for _ in 0..200 {
            let (r, dr) = self.rho(t);
            let e = r - phi;
            err = e.abs();
            if err < tol {
                return Ok(t);
            }
            if e < 0.0 {
                lo = t;
            } else {
                hi = t;
            }
            let newton = t - e / dr;
            t = if dr > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo <= f64::EPSILON * hi.abs().max(1.0) {
                break;
            }
        }
        let e = (self.rho(t).0 - phi).abs();
        if e <= 100.0 * tol {
            Ok(t)
        } else {
            Err(CameraError::NotConverged {
                model: NAME,
                residual_px: e.min(err),
            })
        }
    }
}

impl CameraModel for Scaramuzza {
    super::camera_model_accessors!(NAME, &NAMES, { 3 + NUM });

    /// Affine correction, then `ρ(θ) = φ` solved for `θ` (see the module docs); the bearing is
    /// `(x cos θ / φ, y cos θ / φ, −sin θ)`. Pixels within `ρ(−π/2)` of the centre lift to the
    /// optical axis.
    fn lift(&self, uv: &Vector2<f64>) -> Result<Vector3<f64>, CameraError> {
        let [c, d, e, cx, cy] = [
            self.intrinsics[0],
            self.intrinsics[1],
            self.intrinsics[2],
            self.intrinsics[3],
            self.intrinsics[4],
        ];
        let (xc, yc) = (uv.x - cx, uv.y - cy);
        if !(xc.is_finite() && yc.is_finite()) {
            return Err(CameraError::OutsideDomain { model: NAME });
        }
        let inv = 1.0 / (c - d * e);
        let x = inv * (xc - d * yc);
        let y = inv * (-e * xc + c * yc);
        let phi = x.hypot(y);
        if !(phi > 1e-300) {
            return Ok(Vector3::new(0.0, 0.0, 1.0));
        }
        // The forward polynomial's ray (x, y, −f(φ)) gives the start θ₀ = atan2(f(φ), φ).
        let start = self
            .poly
            .iter()
            .any(|a| *a != 0.0)
            .then(|| poly_and_derivative(&self.poly, phi).0.atan2(phi));
        // ρ is in the affine-corrected pixels; the image scale is at most max(|c|, 1) + |d|.
        let scale = c.abs().max(1.0) + d.abs() + e.abs();
        let theta = self.solve_theta(phi, start, 1e-12 / scale)?;
        let (s, co) = theta.sin_cos();
        Ok(Vector3::new(co * x / phi, co * y / phi, -s))
    }

    fn mean_focal_length(&self) -> f64 {
        let (_, slope) = self.rho(-FRAC_PI_2);
        0.5 * slope * (self.intrinsics[0].abs() + 1.0)
    }
}

impl ProjectionModel for Scaramuzza {
    const NUM_INTRINSICS: usize = NUM;

    fn project_generic<T: Scalar>(k: &[T], p: &[T; 3]) -> Option<[T; 2]> {
        let r2 = p[0] * p[0] + p[1] * p[1];
        let z = p[2];
        let horner = |t: T| {
            let mut v = T::zero();
            for c in k[5..NUM].iter().rev() {
                v = v * t + *c;
            }
            v
        };
        // s = ρ(θ)/√(X² + Y²); on the axis ρ'(−π/2)/Z (module docs).
        let s = if r2.value() > SMALL_R2 * z.value() * z.value() {
            let r = r2.sqrt();
            let theta = (-z).atan2(r);
            horner(theta) / r
        } else if z.value() > 0.0 {
            let mut slope = T::zero();
            let mut v = T::zero();
            let t = T::from_f64(-FRAC_PI_2);
            for c in k[5..NUM].iter().rev() {
                slope = slope * t + v;
                v = v * t + *c;
            }
            slope / z
        } else {
            return None;
        };
        let (x, y) = (p[0] * s, p[1] * s);
        Some([k[0] * x + k[1] * y + k[3], k[2] * x + y + k[4]])
    }

    fn from_intrinsics(intrinsics: &[f64], image_size: (u32, u32)) -> Result<Self, CameraError> {
        let invalid = |message: String| CameraError::InvalidIntrinsics {
            model: NAME,
            message,
        };
        if intrinsics.len() != NUM {
            return Err(invalid(format!(
                "expected {NUM} values (ac ad ae cx cy p0…p19), got {}",
                intrinsics.len()
            )));
        }
        if let Some(i) = intrinsics.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!("{} is not finite", NAMES[i])));
        }
        let [c, d, e] = [intrinsics[0], intrinsics[1], intrinsics[2]];
        if !((c - d * e).abs() > 1e-12) {
            return Err(invalid(format!(
                "singular affine matrix [[c, d], [e, 1]] (c − d e = {})",
                c - d * e
            )));
        }
        let mut k = [0.0; NUM];
        k.copy_from_slice(intrinsics);
        let camera = Self {
            intrinsics: k,
            poly: [0.0; POLY_SIZE],
            image_size,
        };
        if !(camera.mean_focal_length() > 0.0) {
            return Err(invalid(
                "zero or negative image scale ρ'(−π/2) of the inverse polynomial (no focal length)"
                    .to_string(),
            ));
        }
        Ok(camera)
    }

    /// A pinhole as this model: `ρ(α) = fy tan α` in the angle from the axis `α = θ + π/2`,
    /// its Taylor series to `α⁹` (1 % short of `tan` at 57°), `c = fx/fy`, `d = e = 0`; the
    /// forward polynomial `f(φ) = −fy` (the pinhole ray `(x, y, fy)`).
    fn from_pinhole(fx: f64, fy: f64, cx: f64, cy: f64, image_size: (u32, u32)) -> Self {
        let tan_series = [
            0.0,
            1.0,
            0.0,
            1.0 / 3.0,
            0.0,
            2.0 / 15.0,
            0.0,
            17.0 / 315.0,
            0.0,
            62.0 / 2835.0,
        ];
        let b: Vec<f64> = tan_series.iter().map(|t| t * fy).collect();
        let inv_poly = theta_polynomial_from_axis_angle(&b);
        let mut k = [0.0; NUM];
        k[0] = fx / fy;
        k[3] = cx;
        k[4] = cy;
        k[5..].copy_from_slice(&inv_poly);
        Self {
            intrinsics: k,
            poly: [-fy, 0.0, 0.0, 0.0, 0.0],
            image_size,
        }
    }
}
