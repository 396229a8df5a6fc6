//! First-appearance templates: drift-free refinement of a KLT track.
//!
//! Frame-to-frame Lucas–Kanade re-anchors its window on the previous image at every step, so
//! the sub-pixel error of every step adds up along a track (a random walk plus any bias of the
//! translational model under scale change). A drift-free tracker (Shi–Tomasi's "Good features
//! to track", the KLT of Baker–Matthews' inverse-compositional family) keeps the patch seen at
//! the track's first image, `T(x)`, `x ∈ [−h, h]²` around the detected corner, and aligns it
//! in every later image `I` with an affine warp
//!
//! ```text
//! W(x; A, c) = c + A x,     E = Σ_x [ g·(I(W(x)) − μ_I) − (T(x) − μ_T) ]²
//! ```
//!
//! where `c` is the track's pixel, `A` its accumulated 2×2 shape, and `g = σ_T / σ_I`, `μ`
//! the gain and offset that absorb exposure changes (zero-mean, unit-contrast residual).
//! Gauss–Newton runs inverse-compositionally (Baker & Matthews 2004): with
//! `p = [a₁₁, a₁₂, a₂₁, a₂₂, t_x, t_y]` (`W(x; p) = (I + [a]) x + t`), the steepest-descent
//! images `S(x) = ∇T(x) ∂W/∂p = [T_x x, T_x y, T_y x, T_y y, T_x, T_y]` (minus their window
//! means, the offset's Schur complement) and the Hessian `H = Σ SᵀS` are computed once from
//! the template, each iteration solves
//! `Δp = H⁻¹ Σ Sᵀ e(x)` and updates `W ← W ∘ W(Δp)⁻¹`. The frame-to-frame pyramidal LK stays
//! the predictor (it brings `c` within a fraction of a pixel); the template removes the
//! accumulated error. A track whose normalised residual `√(E/n)/σ_T` grows beyond a bound
//! (occlusion, strong perspective change), whose shape degenerates, or whose refined pixel
//! leaves the predictor by more than a bound, is reported as failed.

use nalgebra::{Matrix6, Vector6};
use serde::{Deserialize, Serialize};

use crate::image::PlaneF32;

/// Options of the first-appearance template refinement (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TemplateOptions {
    /// Odd side of the template (px).
    pub window: usize,
    /// Gauss–Newton iteration cap.
    pub max_iterations: usize,
    /// Stop when the centre moves by at most this (px) and the window's edge by at most three
    /// times this.
    pub epsilon: f32,
    /// Largest normalised residual `√(E/n)/σ_T` (0 = perfect match, ≈ 1.4 = uncorrelated).
    pub max_residual: f32,
    /// Largest distance between the refined pixel and the predictor's (px).
    pub max_correction: f32,
    /// Largest `|ln s|` of the singular values `s` of the shape `A` (a track seen at more than
    /// `e^max_distortion` times or less than its inverse of its first scale fails).
    pub max_distortion: f32,
    /// Smallest template contrast `σ_T` (grey levels) for a template to be kept; corners in
    /// flatter patches are tracked frame to frame only.
    pub min_contrast: f32,
    /// The frame-to-frame step of a track from which on its template refines it (1 = from
    /// the first): over the first steps KLT's accumulated error is still below the scatter of
    /// a six-parameter fit under real perspective change, so the translational KLT result is
    /// kept. Measured (`benchmarks/peers/opencv_klt.py`): on TUM fr1/desk refining from step
    /// 3 or 6 made the offset-removed step error worse (0.710, 0.728 px against KLT's
    /// 0.687); from step 10 the rendered V1_01 error from the first detection is 0.107 px
    /// (from step 3: 0.096, KLT alone 0.328).
    pub first_step: u32,
}

impl Default for TemplateOptions {
    fn default() -> Self {
        Self {
            window: 21,
            max_iterations: 15,
            epsilon: 0.003,
            max_residual: 0.8,
            max_correction: 1.0,
            max_distortion: 0.7,
            min_contrast: 2.0,
            first_step: 10,
        }
    }
}

/// The outcome of [`Template::refine`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemplateFit {
    /// The refined pixel `c` (the template's centre in the image) (px).
    pub point: [f32; 2],
    /// Normalised residual `√(E/n)/σ_T` at the solution.
    pub residual: f32,
    /// Whether the fit passed every check of [`TemplateOptions`]; the template's shape is
    /// updated only then.
    pub ok: bool,
    /// The warped window left the padded image (near the border, or a non-finite guess): the
    /// template could not be compared at all, which says nothing against the track.
    pub outside: bool,
}

/// A track's first-appearance patch with its precomputed inverse-compositional data.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    half: usize,
    /// `T(x) − μ_T`, row-major over the window.
    t: Vec<f32>,
    /// Steepest-descent images `S(x)` (6 per pixel).
    sd: Vec<[f32; 6]>,
    /// `H⁻¹`.
    h_inv: Matrix6<f64>,
    /// `σ_T` (grey levels).
    sigma: f32,
    /// Current shape `A` (row-major).
    shape: [[f32; 2]; 2],
    /// Scratch: the warped patch.
    warped: Vec<f32>,
}

/// Bilinear sample of a padded plane at `(x, y)`; `None` outside the padded area.
#[inline]
fn sample(p: &PlaneF32, x: f32, y: f32) -> Option<f32> {
    let pad = p.pad() as f32;
    if !(x >= -pad && y >= -pad) {
        return None;
    }
    let (xf, yf) = (x.floor(), y.floor());
    if xf + 1.0 >= p.width() as f32 + pad || yf + 1.0 >= p.height() as f32 + pad {
        return None;
    }
    let (ax, ay) = (x - xf, y - yf);
    let i = p.index(xf as isize, yf as isize);
    let d = p.raw();
    let s = p.stride();
    Some(
        (1.0 - ay) * ((1.0 - ax) * d[i] + ax * d[i + 1])
            + ay * ((1.0 - ax) * d[i + s] + ax * d[i + s + 1]),
    )
}

impl Template {
    /// The template of the patch around `point` in `image` with gradients `gx`, `gy` (the
    /// level-0 planes of a [`crate::image::ImagePyramid`] built with gradients); `None` when the
    /// window leaves the padded image, the patch is flatter than
    /// [`TemplateOptions::min_contrast`] or its Hessian is singular.
    pub fn new(
        image: &PlaneF32,
        gx: &PlaneF32,
        gy: &PlaneF32,
        point: [f32; 2],
        options: &TemplateOptions,
    ) -> Option<Self> {
        let win = options.window.max(5) | 1;
        let half = win / 2;
        let n = win * win;
        let mut t = Vec::with_capacity(n);
        let mut grad = Vec::with_capacity(n);
        for r in 0..win {
            let y = point[1] + r as f32 - half as f32;
            for c in 0..win {
                let x = point[0] + c as f32 - half as f32;
                t.push(sample(image, x, y)?);
                grad.push([sample(gx, x, y)?, sample(gy, x, y)?]);
            }
        }
        let mean = t.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let mut ss = 0.0f64;
        for v in &mut t {
            *v -= mean as f32;
            ss += (*v as f64) * (*v as f64);
        }
        let sigma = (ss / n as f64).sqrt() as f32;
        if !(sigma >= options.min_contrast) {
            return None;
        }
        let mut sd = Vec::with_capacity(n);
        let mut mean_sd = [0.0f64; 6];
        for r in 0..win {
            let y = r as f32 - half as f32;
            for c in 0..win {
                let x = c as f32 - half as f32;
                let [tx, ty] = grad[r * win + c];
                let s = [tx * x, tx * y, ty * x, ty * y, tx, ty];
                for k in 0..6 {
                    mean_sd[k] += s[k] as f64 / n as f64;
                }
                sd.push(s);
            }
        }
        // The offset μ is estimated too: its Schur complement removes the mean of every
        // steepest-descent image (without it `H` is too large along the means and the steps
        // too short).
        let mut h = Matrix6::<f64>::zeros();
        for s in &mut sd {
            for k in 0..6 {
                s[k] -= mean_sd[k] as f32;
            }
            let v = Vector6::from_iterator(s.iter().map(|&e| e as f64));
            h += v * v.transpose();
        }
        // A little damping of the shape block keeps nearly one-dimensional patches solvable.
        let damp = 1e-4 * (h[(0, 0)] + h[(1, 1)] + h[(2, 2)] + h[(3, 3)]) / 4.0;
        for k in 0..4 {
            h[(k, k)] += damp;
        }
        let h_inv = h.try_inverse()?;
        if !h_inv.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(Self {
            half,
            t,
            sd,
            h_inv,
            sigma,
            shape: [[1.0, 0.0], [0.0, 1.0]],
            warped: vec![0.0; n],
        })
    }

    /// The current shape `A` (row-major; identity at the first image).
    pub fn shape(&self) -> [[f32; 2]; 2] {
        self.shape
    }

    /// Aligns the template in `image` (a padded level-0 plane) starting from the pixel
    /// `guess` and the last accepted shape; see the module docs. Never panics: a window that
    /// leaves the padded image gives `ok = false`.
    pub fn refine(
        &mut self,
        image: &PlaneF32,
        guess: [f32; 2],
        options: &TemplateOptions,
    ) -> TemplateFit {
        let fail = |residual, outside| TemplateFit {
            point: guess,
            residual,
            ok: false,
            outside,
        };
        let h = self.half as f32;
        let win = 2 * self.half + 1;
        let n = win * win;
        let (mut a, mut c) = (self.shape, guess);
        let pad = image.pad() as f32;
        let (xmax, ymax) = (
            image.width() as f32 + pad - 1.001,
            image.height() as f32 + pad - 1.001,
        );
        let stride = image.stride();
        let data = image.raw();
        let mut residual = f32::INFINITY;
        for _ in 0..options.max_iterations.max(1) {
            // The warped window is the parallelogram spanned by its corners.
            let ex = (a[0][0].abs() + a[0][1].abs()) * h;
            let ey = (a[1][0].abs() + a[1][1].abs()) * h;
            if !(c[0] - ex >= -pad && c[1] - ey >= -pad && c[0] + ex < xmax && c[1] + ey < ymax) {
                return fail(residual, true);
            }
            let (mut sum, mut sum2) = (0.0f32, 0.0f32);
            for r in 0..win {
                let y = r as f32 - h;
                let mut px = c[0] - a[0][0] * h + a[0][1] * y;
                let mut py = c[1] - a[1][0] * h + a[1][1] * y;
                let row = &mut self.warped[r * win..(r + 1) * win];
                for o in row.iter_mut() {
                    let (xf, yf) = (px.floor(), py.floor());
                    let (ax, ay) = (px - xf, py - yf);
                    let i = ((yf + pad) as usize) * stride + (xf + pad) as usize;
                    let v = (1.0 - ay) * ((1.0 - ax) * data[i] + ax * data[i + 1])
                        + ay * ((1.0 - ax) * data[i + stride] + ax * data[i + stride + 1]);
                    *o = v;
                    sum += v;
                    sum2 += v * v;
                    px += a[0][0];
                    py += a[1][0];
                }
            }
            let mean = sum / n as f32;
            let var = (sum2 / n as f32 - mean * mean).max(1e-6);
            let gain = (self.sigma / var.sqrt()).clamp(0.25, 4.0);
            let mut b = [0.0f32; 6];
            let mut ssr = 0.0f32;
            for ((&w, &t), s) in self.warped.iter().zip(&self.t).zip(&self.sd) {
                let e = gain * (w - mean) - t;
                ssr += e * e;
                for k in 0..6 {
                    b[k] += s[k] * e;
                }
            }
            residual = (ssr / n as f32).sqrt() / self.sigma;
            let bv = Vector6::from_iterator(b.iter().map(|&v| v as f64));
            let dp = self.h_inv * bv;
            // W ← W ∘ W(Δp)⁻¹ with W(Δp) = [B | t], B = I + [a]: A ← A B⁻¹, c ← c − A B⁻¹ t.
            let bm = [[1.0 + dp[0], dp[1]], [dp[2], 1.0 + dp[3]]];
            let det = bm[0][0] * bm[1][1] - bm[0][1] * bm[1][0];
            if !(det.abs() > 1e-6) {
                return fail(residual, false);
            }
            let bi = [
                [bm[1][1] / det, -bm[0][1] / det],
                [-bm[1][0] / det, bm[0][0] / det],
            ];
            let a64 = a.map(|r| r.map(f64::from));
            let ab = [
                [
                    a64[0][0] * bi[0][0] + a64[0][1] * bi[1][0],
                    a64[0][0] * bi[0][1] + a64[0][1] * bi[1][1],
                ],
                [
                    a64[1][0] * bi[0][0] + a64[1][1] * bi[1][0],
                    a64[1][0] * bi[0][1] + a64[1][1] * bi[1][1],
                ],
            ];
            let dc = [
                ab[0][0] * dp[4] + ab[0][1] * dp[5],
                ab[1][0] * dp[4] + ab[1][1] * dp[5],
            ];
            a = ab.map(|r| r.map(|v| v as f32));
            c = [c[0] - dc[0] as f32, c[1] - dc[1] as f32];
            if !(c[0].is_finite() && c[1].is_finite()) {
                return fail(residual, false);
            }
            // Converged when the centre and the window's edge (shape change × h) are still.
            let edge = (dp[0].abs() + dp[1].abs()).max(dp[2].abs() + dp[3].abs()) * h as f64;
            let eps = options.epsilon as f64;
            if dc[0] * dc[0] + dc[1] * dc[1] <= eps * eps && edge <= 3.0 * eps {
                break;
            }
        }
        let moved = (c[0] - guess[0]).hypot(c[1] - guess[1]);
        let ok = residual <= options.max_residual
            && moved <= options.max_correction
            && shape_ok(a, options.max_distortion);
        if ok {
            self.shape = a;
        }
        TemplateFit {
            point: if ok { c } else { guess },
            residual,
            ok,
            outside: false,
        }
    }
}

/// Whether both singular values `s` of `a` satisfy `|ln s| ≤ max_log`.
fn shape_ok(a: [[f32; 2]; 2], max_log: f32) -> bool {
    let (p, q, r, s) = (a[0][0], a[0][1], a[1][0], a[1][1]);
    // Singular values of a 2×2 matrix from its Frobenius norm and determinant.
    let f = p * p + q * q + r * r + s * s;
    let det = p * s - q * r;
    if !(det > 0.0) {
        return false;
    }
    let disc = (f * f - 4.0 * det * det).max(0.0).sqrt();
    let s1 = ((f + disc) * 0.5).sqrt();
    let s2 = det / s1;
    s1.ln().abs() <= max_log && s2.ln().abs() <= max_log
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::frontend::tests::blob_texture;
    use crate::image::{warp_affine, ImagePyramid};

    #[test]
    fn template_recovers_an_affine_warp_without_drift() {
        let img = blob_texture(200, 160, 5);
        let opts = TemplateOptions::default();
        let p0 = ImagePyramid::new(&img, 0, 12, true);
        let l0 = &p0.levels[0];
        let a = [[1.015, 0.01], [-0.008, 0.99]];
        let t = [2.3, -1.7];
        let warped = warp_affine(&img, a, t).unwrap();
        let p1 = ImagePyramid::new(&warped, 0, 12, false);
        let mut errs = Vec::new();
        for &(x, y) in &[
            (60.0f32, 50.0f32),
            (100.0, 80.0),
            (140.0, 110.0),
            (80.0, 100.0),
        ] {
            let Some(mut tpl) = Template::new(&l0.image, &l0.gx, &l0.gy, [x, y], &opts) else {
                continue;
            };
            let ex = a[0][0] as f32 * x + a[0][1] as f32 * y + t[0] as f32;
            let ey = a[1][0] as f32 * x + a[1][1] as f32 * y + t[1] as f32;
            // A predictor 0.4 px off.
            let fit = tpl.refine(&p1.levels[0].image, [ex + 0.3, ey - 0.25], &opts);
            assert!(fit.ok, "{fit:?}");
            errs.push((fit.point[0] - ex).hypot(fit.point[1] - ey));
            // The shape of these smooth blobs is weakly determined: it only has to come close
            // (the centre is what must be exact).
            let s = tpl.shape();
            assert!(
                (s[0][0] - 1.015).abs() < 0.01 && (s[1][1] - 0.99).abs() < 0.01,
                "{s:?}"
            );
        }
        assert!(errs.len() >= 3);
        assert!(errs.iter().all(|&e| e < 0.05), "{errs:?}");
    }

    #[test]
    fn template_rejects_a_different_patch() {
        let img = blob_texture(200, 160, 5);
        let other = blob_texture(200, 160, 6);
        let opts = TemplateOptions::default();
        let p0 = ImagePyramid::new(&img, 0, 12, true);
        let l0 = &p0.levels[0];
        let p1 = ImagePyramid::new(&other, 0, 12, false);
        let mut tpl = Template::new(&l0.image, &l0.gx, &l0.gy, [100.0, 80.0], &opts).unwrap();
        let fit = tpl.refine(&p1.levels[0].image, [100.0, 80.0], &opts);
        assert!(!fit.ok);
        assert_eq!(fit.point, [100.0, 80.0]);
        // Far outside the image: a failure, not a panic.
        let far = tpl.refine(&p1.levels[0].image, [1e6, -3.0], &opts);
        assert!(!far.ok && far.outside);
        assert!(!tpl.refine(&p1.levels[0].image, [f32::NAN, 3.0], &opts).ok);
    }
}
