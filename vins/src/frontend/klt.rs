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
    spill: Vec<f32>,
}

/// Lanes of the window kernels: window rows are laid out `LANES`-aligned (a 21-pixel row
/// takes 24 slots; the 3 extra columns carry zero gradients, so they add nothing to `G` or
/// `b`) and every row is a whole number of 8-wide vectors.
const LANES: usize = 8;

/// `out[c] = w₀ a[c] + w₁ a[c+1] + w₂ b[c] + w₃ b[c+1]` (one bilinear row) for a row of whole
/// `LANES`-chunks; `a`, `b` have at least `out.len() + 1` elements.
#[inline(always)]
fn interpolate_row(a: &[f32], b: &[f32], w: &[f32; 4], out: &mut [f32]) {
    let n = out.len();
    let (a0, a1, b0, b1) = (&a[..n], &a[1..n + 1], &b[..n], &b[1..n + 1]);
    for ((((o, &p), &q), &r), &s) in out.iter_mut().zip(a0).zip(a1).zip(b0).zip(b1) {
        *o = w[0] * p + w[1] * q + w[2] * r + w[3] * s;
    }
}

/// The rows `base + r·stride` (`r < rows`, `cols + 1` elements each) of `data` interpolated
/// with `w` into `out` (rows of `cols` slots). A row running past the end of `data` (the
/// extra columns of the last rows of a level) is copied to `spill` and reads zeros there.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn interpolate_window(
    data: &[f32],
    base: usize,
    stride: usize,
    rows: usize,
    cols: usize,
    w: &[f32; 4],
    out: &mut [f32],
    spill: &mut Vec<f32>,
) {
    for r in 0..rows {
        let b0 = base + r * stride;
        let b1 = b0 + stride;
        let o = &mut out[r * cols..(r + 1) * cols];
        if b1 + cols < data.len() {
            interpolate_row(&data[b0..b0 + cols + 1], &data[b1..b1 + cols + 1], w, o);
        } else {
            spill.clear();
            spill.resize(2 * (cols + 1), 0.0);
            let (top, bottom) = spill.split_at_mut(cols + 1);
            for (t, v) in top.iter_mut().zip(data.iter().skip(b0)) {
                *t = *v;
            }
            for (t, v) in bottom.iter_mut().zip(data.iter().skip(b1)) {
                *t = *v;
            }
            interpolate_row(top, bottom, w, o);
        }
    }
}

/// Lane-wise sums `Σ a·b` folded to one value in a fixed order (deterministic).
#[inline(always)]
fn fold(acc: &[f32; LANES]) -> f32 {
    let h = [
        acc[0] + acc[4],
        acc[1] + acc[5],
        acc[2] + acc[6],
        acc[3] + acc[7],
    ];
    (h[0] + h[2]) + (h[1] + h[3])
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
    // Window rows in whole vectors: `cols ≥ win` slots, the extra ones with zero gradients.
    let cols = win.div_ceil(LANES) * LANES;
    let slots = win * cols;
    let ws = workspace;
    for v in [&mut ws.i, &mut ws.ix, &mut ws.iy, &mut ws.d] {
        v.clear();
        v.resize(slots, 0.0);
    }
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
            interpolate_window(img, base, stride, win, cols, &w, &mut ws.i, &mut ws.spill);
            interpolate_window(gx, base, stride, win, cols, &w, &mut ws.ix, &mut ws.spill);
            interpolate_window(gy, base, stride, win, cols, &w, &mut ws.iy, &mut ws.spill);
            // The extra slots of every row carry no gradient.
            for r in 0..win {
                ws.ix[r * cols + win..(r + 1) * cols].fill(0.0);
                ws.iy[r * cols + win..(r + 1) * cols].fill(0.0);
            }
            let (mut s11, mut s12, mut s22) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
            for (x, y) in ws.ix.chunks_exact(LANES).zip(ws.iy.chunks_exact(LANES)) {
                for l in 0..LANES {
                    s11[l] += x[l] * x[l];
                    s12[l] += x[l] * y[l];
                    s22[l] += y[l] * y[l];
                }
            }
            let (a11, a12, a22) = (fold(&s11), fold(&s12), fold(&s22));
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
                interpolate_window(jimg, nb, nstride, win, cols, &wj, &mut ws.d, &mut ws.spill);
                let (mut s1, mut s2) = ([0.0f32; LANES], [0.0f32; LANES]);
                for (((d, i), x), y) in ws
                    .d
                    .chunks_exact(LANES)
                    .zip(ws.i.chunks_exact(LANES))
                    .zip(ws.ix.chunks_exact(LANES))
                    .zip(ws.iy.chunks_exact(LANES))
                {
                    for l in 0..LANES {
                        let e = d[l] - i[l];
                        s1[l] += e * x[l];
                        s2[l] += e * y[l];
                    }
                }
                let (b1, b2) = (fold(&s1), fold(&s2));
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
                        interpolate_window(
                            jimg,
                            nb,
                            nstride,
                            win,
                            cols,
                            &wj,
                            &mut ws.d,
                            &mut ws.spill,
                        );
                        let mut e = 0.0f32;
                        for r in 0..win {
                            let o = r * cols;
                            for (jv, iv) in ws.d[o..o + win].iter().zip(&ws.i[o..o + win]) {
                                e += (jv - iv).abs();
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
