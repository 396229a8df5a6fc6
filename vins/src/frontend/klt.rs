//! Pyramidal Lucas–Kanade (Bouguet) optical flow with OpenCV `calcOpticalFlowPyrLK` semantics.

use crate::image::{ImagePyramid, PyramidLevel};
use serde::{Deserialize, Serialize};

/// Options of [`track_klt`] (VINS-Mono: 21×21 window, `maxLevel` 3, 30 iterations, ε 0.01).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KltOptions {
    /// Odd window side (px).
    pub window: usize,
    /// Coarsest pyramid level used (0 = no pyramid); OpenCV `maxLevel`.
    pub max_level: usize,
    /// Iteration cap per level.
    pub max_iterations: usize,
    /// Stop when the update is at most this long (px).
    pub epsilon: f32,
    /// A point fails when `λ_min(G)/N` (OpenCV's scale: gradients of the 8-bit image by
    /// raw Scharr, `G` scaled by 2⁻²⁰) is below this; OpenCV's default `1e-4`.
    pub min_eigen_threshold: f32,
}

impl Default for KltOptions {
    fn default() -> Self {
        Self {
            window: 21,
            max_level: 3,
            max_iterations: 30,
            epsilon: 0.01,
            min_eigen_threshold: 1e-4,
        }
    }
}

impl KltOptions {
    /// The reflected border each pyramid level needs for this window (`window/2 + 2`).
    pub fn pad(&self) -> usize {
        self.window / 2 + 2
    }
}

/// The flow of one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KltResult {
    /// Position in the second image (px).
    pub point: [f32; 2],
    /// Whether the point was tracked (inside the image, well-conditioned).
    pub status: bool,
    /// Mean absolute intensity difference over the window at the solution (0–255 scale).
    pub error: f32,
}

/// Reusable buffers (one window of intensities and gradients).
#[derive(Debug, Default, Clone)]
pub struct KltWorkspace {
    i: Vec<f32>,
    ix: Vec<f32>,
    iy: Vec<f32>,
    d: Vec<f32>,
}

/// `out[c] = w₀ a[c] + w₁ a[c+1] + w₂ b[c] + w₃ b[c+1]` (one bilinear row; `a`, `b` have
/// `out.len() + 1` elements). Written as zipped slices so that it vectorises.
#[inline]
fn interpolate_row(a: &[f32], b: &[f32], w: &[f32; 4], out: &mut [f32]) {
    let n = out.len();
    let (a0, a1, b0, b1) = (&a[..n], &a[1..n + 1], &b[..n], &b[1..n + 1]);
    for ((((o, &p), &q), &r), &s) in out.iter_mut().zip(a0).zip(a1).zip(b0).zip(b1) {
        *o = w[0] * p + w[1] * q + w[2] * r + w[3] * s;
    }
}

/// `Σ a·b` with eight independent partial sums (vectorisable; the summation order is fixed,
/// so results are deterministic).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Bilinear weights and base index of the window whose top-left corner is at `(x, y)`;
/// `None` when the window plus one pixel does not fit in the padded level.
#[inline]
fn window_at(level: &PyramidLevel, x: f32, y: f32, win: usize) -> Option<(usize, [f32; 4])> {
    let p = &level.image;
    let pad = p.pad() as isize;
    let (xf, yf) = (x.floor(), y.floor());
    if !(xf.is_finite() && yf.is_finite()) {
        return None;
    }
    let (xi, yi) = (xf as isize, yf as isize);
    let lim_x = p.width() as isize + pad - 1 - win as isize;
    let lim_y = p.height() as isize + pad - 1 - win as isize;
    if xi < -pad || yi < -pad || xi > lim_x || yi > lim_y {
        return None;
    }
    let (ax, ay) = (x - xf, y - yf);
    let w = [
        (1.0 - ax) * (1.0 - ay),
        ax * (1.0 - ay),
        (1.0 - ax) * ay,
        ax * ay,
    ];
    Some((p.index(xi, yi), w))
}

/// Tracks `points` of `prev` into `next` (Bouguet's pyramidal LK as OpenCV):
/// coarse to fine from `min(max_level, levels − 1)`, at each level Gauss–Newton on
/// `Σ_W (J(x + d) − I(x)) ∇I(x)` with the gradient of the *first* image (inverse
/// compositional), `G = Σ_W ∇I ∇Iᵀ`, `d ← d − G⁻¹ b`, stopping at `max_iterations` or
/// `|Δd| ≤ ε` (and halving an oscillating last step); the solution is doubled down to the
/// next level. `guesses` (OpenCV `OPTFLOW_USE_INITIAL_FLOW`) are the starting positions in
/// `next` at level 0.
///
/// `prev` must have been built with gradients and a border of at least
/// [`KltOptions::pad`]; points whose window leaves the padded image or whose `G` is
/// ill-conditioned get `status = false`.
pub fn track_klt(
    prev: &ImagePyramid,
    next: &ImagePyramid,
    points: &[[f32; 2]],
    guesses: Option<&[[f32; 2]]>,
    options: &KltOptions,
    workspace: &mut KltWorkspace,
) -> Vec<KltResult> {
    let win = options.window.max(3) | 1;
    let n = win * win;
    workspace.i.resize(n, 0.0);
    workspace.ix.resize(n, 0.0);
    workspace.iy.resize(n, 0.0);
    workspace.d.resize(n, 0.0);
    let levels = prev.levels.len().min(next.levels.len());
    let ok_pyr = levels > 0
        && prev.levels[0].gx.width() == prev.levels[0].image.width()
        && prev.levels[0].image.pad() >= options.pad().min(win / 2 + 2);
    if !ok_pyr {
        return points
            .iter()
            .map(|&p| KltResult {
                point: p,
                status: false,
                error: 0.0,
            })
            .collect();
    }
    let top = options.max_level.min(levels - 1);
    let half = (win / 2) as f32;
    let eps2 = options.epsilon * options.epsilon;
    // OpenCV's G is Σ(32 g)²·2⁻²⁰ = Σ g²/1024 with g in intensity/px.
    let eig_scale = 1.0 / (1024.0 * n as f32);
    let det_min = f32::EPSILON * 1024.0 * 1024.0;
    let mut out = Vec::with_capacity(points.len());
    for (k, &p) in points.iter().enumerate() {
        let mut status = true;
        let mut error = 0.0f32;
        let start = guesses.and_then(|g| g.get(k).copied());
        let s_top = 1.0 / (1u32 << top) as f32;
        let mut next_pt = match start {
            Some(g) => [g[0] * s_top, g[1] * s_top],
            None => [p[0] * s_top, p[1] * s_top],
        };
        for level in (0..=top).rev() {
            let scale = 1.0 / (1u32 << level) as f32;
            let (lp, ln) = (&prev.levels[level], &next.levels[level]);
            let px = p[0] * scale - half;
            let py = p[1] * scale - half;
            let Some((base, w)) = window_at(lp, px, py, win) else {
                if level == 0 {
                    status = false;
                }
                if level > 0 {
                    next_pt = [next_pt[0] * 2.0, next_pt[1] * 2.0];
                }
                continue;
            };
            let stride = lp.image.stride();
            let (img, gx, gy) = (lp.image.raw(), lp.gx.raw(), lp.gy.raw());
            for r in 0..win {
                let b0 = base + r * stride;
                let b1 = b0 + stride;
                let o = r * win;
                interpolate_row(
                    &img[b0..b0 + win + 1],
                    &img[b1..b1 + win + 1],
                    &w,
                    &mut workspace.i[o..o + win],
                );
                interpolate_row(
                    &gx[b0..b0 + win + 1],
                    &gx[b1..b1 + win + 1],
                    &w,
                    &mut workspace.ix[o..o + win],
                );
                interpolate_row(
                    &gy[b0..b0 + win + 1],
                    &gy[b1..b1 + win + 1],
                    &w,
                    &mut workspace.iy[o..o + win],
                );
            }
            let a11 = dot(&workspace.ix, &workspace.ix);
            let a12 = dot(&workspace.ix, &workspace.iy);
            let a22 = dot(&workspace.iy, &workspace.iy);
            let det = a11 * a22 - a12 * a12;
            let min_eig = (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt()) * 0.5;
            if min_eig * eig_scale < options.min_eigen_threshold || det < det_min {
                if level == 0 {
                    status = false;
                }
                if level > 0 {
                    next_pt = [next_pt[0] * 2.0, next_pt[1] * 2.0];
                }
                continue;
            }
            let inv_det = 1.0 / det;
            let mut nx = next_pt[0] - half;
            let mut ny = next_pt[1] - half;
            let mut prev_delta = [0.0f32; 2];
            let nstride = ln.image.stride();
            let jimg = ln.image.raw();
            for j in 0..options.max_iterations {
                let Some((nb, wj)) = window_at(ln, nx, ny, win) else {
                    if level == 0 {
                        status = false;
                    }
                    break;
                };
                for r in 0..win {
                    let r0 = nb + r * nstride;
                    let r1 = r0 + nstride;
                    let o = r * win;
                    interpolate_row(
                        &jimg[r0..r0 + win + 1],
                        &jimg[r1..r1 + win + 1],
                        &wj,
                        &mut workspace.d[o..o + win],
                    );
                }
                for (d, i) in workspace.d.iter_mut().zip(&workspace.i) {
                    *d -= i;
                }
                let b1 = dot(&workspace.d, &workspace.ix);
                let b2 = dot(&workspace.d, &workspace.iy);
                let dx = (a12 * b2 - a22 * b1) * inv_det;
                let dy = (a12 * b1 - a11 * b2) * inv_det;
                nx += dx;
                ny += dy;
                if dx * dx + dy * dy <= eps2 {
                    break;
                }
                if j > 0 && (dx + prev_delta[0]).abs() < 0.01 && (dy + prev_delta[1]).abs() < 0.01 {
                    nx -= dx * 0.5;
                    ny -= dy * 0.5;
                    break;
                }
                prev_delta = [dx, dy];
            }
            next_pt = [nx + half, ny + half];
            if level == 0 && status {
                match window_at(ln, nx, ny, win) {
                    Some((nb, wj)) => {
                        let mut e = 0.0f32;
                        for r in 0..win {
                            let r0 = nb + r * nstride;
                            let r1 = r0 + nstride;
                            let o = r * win;
                            for c in 0..win {
                                let jv = wj[0] * jimg[r0 + c]
                                    + wj[1] * jimg[r0 + c + 1]
                                    + wj[2] * jimg[r1 + c]
                                    + wj[3] * jimg[r1 + c + 1];
                                e += (jv - workspace.i[o + c]).abs();
                            }
                        }
                        error = e / n as f32;
                    }
                    None => status = false,
                }
            }
            if level > 0 {
                next_pt = [next_pt[0] * 2.0, next_pt[1] * 2.0];
            }
        }
        out.push(KltResult {
            point: next_pt,
            status,
            error,
        });
    }
    out
}

/// Builds the pyramid [`track_klt`] needs for `options` (gradients included, so the same
/// pyramid serves as `next` now and `prev` for the following image).
pub fn klt_pyramid(img: &crate::image::GrayImage, options: &KltOptions) -> ImagePyramid {
    ImagePyramid::new(img, options.max_level, options.pad(), true)
}
