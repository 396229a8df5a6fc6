//! Shi–Tomasi corners with OpenCV `goodFeaturesToTrack` semantics.

use crate::image::{reflect101, GrayImage, PlaneF32};
use serde::{Deserialize, Serialize};

/// Options of [`good_features_to_track`] (VINS-Mono: quality 0.01, `MIN_DIST` 30).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CornerOptions {
    /// Largest number of corners returned (0 = no limit).
    pub max_corners: usize,
    /// Corners weaker than `quality_level · max λ_min` are dropped.
    pub quality_level: f64,
    /// Minimum Euclidean distance between returned corners (px).
    pub min_distance: f64,
    /// Side of the structure-tensor window (px).
    pub block_size: usize,
}

impl Default for CornerOptions {
    fn default() -> Self {
        Self {
            max_corners: 150,
            quality_level: 0.01,
            min_distance: 30.0,
            block_size: 3,
        }
    }
}

/// A detected corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Column (px).
    pub x: f32,
    /// Row (px).
    pub y: f32,
    /// Minimum eigenvalue of the structure tensor (OpenCV `cornerMinEigenVal` scale).
    pub response: f32,
}

/// Reusable buffers of [`good_features_to_track_in`] (no allocation per image once sized).
#[derive(Debug, Clone, Default)]
pub struct CornerWorkspace {
    /// `λ_min` per pixel (row-major) of the last call.
    eig: Vec<f32>,
    /// Horizontal box sums of `gx²`, `gx gy`, `gy²` per pixel.
    hxx: Vec<f32>,
    hxy: Vec<f32>,
    hyy: Vec<f32>,
    /// One row of the three products with `r` reflected pixels on each side.
    products: [Vec<f32>; 3],
    /// Vertical sums of one row.
    column: [Vec<f32>; 3],
    /// Thresholded local maxima `(λ_min, pixel index)`.
    candidates: Vec<(f32, u32)>,
    /// The image as a plane with a one-pixel reflected border (for the image entry points).
    plane: PlaneF32,
}

/// The minimum eigenvalue of the structure tensor at every pixel (OpenCV
/// `cornerMinEigenVal(blockSize, ksize = 3)`): Sobel gradients scaled by
/// `1/(4·blockSize·255)`, `M = Σ_block [gx² gxgy; gxgy gy²]` (reflect-101 border),
/// `λ_min = (a + c)/2 − √(((a − c)/2)² + b²)`.
pub fn min_eigenvalue_image(img: &GrayImage, block_size: usize) -> Vec<f32> {
    let mut ws = CornerWorkspace::default();
    ws.plane.assign_gray(img, 1);
    let plane = std::mem::take(&mut ws.plane);
    min_eigenvalue_into(&plane, block_size, &mut ws);
    ws.eig
}

/// [`min_eigenvalue_image`] of the interior of `plane` (a border of at least one reflected
/// pixel, as every [`crate::image::ImagePyramid`] level has) into `ws.eig`. Each source row
/// is read once per use from the plane (no per-row conversion), the box sums run over
/// padded rows without per-pixel border branches (the additions in the same order as the
/// direct sum, so the values are the same), and no buffer is allocated once sized.
fn min_eigenvalue_into(plane: &PlaneF32, block_size: usize, ws: &mut CornerWorkspace) {
    let (w, h) = (plane.width(), plane.height());
    if w < 2 || h < 2 || plane.pad() < 1 {
        ws.eig.clear();
        ws.eig.resize(w * h, 0.0);
        return;
    }
    // Every element of these buffers is written below: only their length is set.
    ws.eig.resize(w * h, 0.0);
    let block = block_size.max(1) | 1;
    let r = block / 2;
    let scale = 1.0 / (4.0 * block as f32 * 255.0);
    for buf in [&mut ws.hxx, &mut ws.hxy, &mut ws.hyy] {
        buf.resize(w * h, 0.0);
    }
    for p in ws.products.iter_mut() {
        p.clear();
        p.resize(w + 2 * r, 0.0);
    }
    let pad = plane.pad();
    for y in 0..h {
        let (up, mid, dn) = (
            &plane.row_padded(y as isize - 1)[pad - 1..pad + w + 1],
            &plane.row_padded(y as isize)[pad - 1..pad + w + 1],
            &plane.row_padded(y as isize + 1)[pad - 1..pad + w + 1],
        );
        let [px, pp, py] = &mut ws.products;
        let (px, pp, py) = (&mut px[r..r + w], &mut pp[r..r + w], &mut py[r..r + w]);
        for x in 0..w {
            let c = x + 1;
            let gx = (up[c + 1] - up[c - 1] + dn[c + 1] - dn[c - 1]
                + 2.0 * (mid[c + 1] - mid[c - 1]))
                * scale;
            let gy =
                (dn[c - 1] - up[c - 1] + dn[c + 1] - up[c + 1] + 2.0 * (dn[c] - up[c])) * scale;
            px[x] = gx * gx;
            py[x] = gy * gy;
            pp[x] = gx * gy;
        }
        let o = y * w;
        for (src, dst) in ws
            .products
            .iter_mut()
            .zip([&mut ws.hxx, &mut ws.hxy, &mut ws.hyy])
        {
            for k in 0..r {
                src[r - 1 - k] = src[r + reflect101(-(k as isize) - 1, w)];
                src[r + w + k] = src[r + reflect101((w + k) as isize, w)];
            }
            let dst = &mut dst[o..o + w];
            dst.fill(0.0);
            for k in 0..=2 * r {
                for (d, &v) in dst.iter_mut().zip(&src[k..k + w]) {
                    *d += v;
                }
            }
        }
    }
    for c in ws.column.iter_mut() {
        c.clear();
        c.resize(w, 0.0);
    }
    let [a, b, c] = &mut ws.column;
    for y in 0..h {
        a.fill(0.0);
        b.fill(0.0);
        c.fill(0.0);
        for k in 0..=2 * r {
            let yy = reflect101(y as isize + k as isize - r as isize, h) * w;
            for (sum, src) in [(&mut *a, &ws.hxx), (&mut *b, &ws.hxy), (&mut *c, &ws.hyy)] {
                for (s, &v) in sum.iter_mut().zip(&src[yy..yy + w]) {
                    *s += v;
                }
            }
        }
        let dst = &mut ws.eig[y * w..(y + 1) * w];
        for (((e, &sa), &sb), &sc) in dst.iter_mut().zip(&*a).zip(&*b).zip(&*c) {
            let (aa, bb, cc) = (sa * 0.5, sb, sc * 0.5);
            *e = (aa + cc) - ((aa - cc) * (aa - cc) + bb * bb).sqrt();
        }
    }
}

/// Shi–Tomasi corners as OpenCV `goodFeaturesToTrack` (no Harris): `λ_min` per pixel
/// ([`min_eigenvalue_image`]), values below `quality_level · max λ_min` dropped, 3×3
/// non-maximum suppression on rows/columns `1..size−1`, pixels where `mask` is zero skipped,
/// strongest first (ties: the later pixel first, as OpenCV), then greedily accepted when no
/// accepted corner lies closer than `min_distance`, up to `max_corners`.
///
/// `mask`, when given, must have the image's size (otherwise it is ignored).
pub fn good_features_to_track(
    img: &GrayImage,
    options: &CornerOptions,
    mask: Option<&GrayImage>,
) -> Vec<Corner> {
    let mut ws = CornerWorkspace::default();
    ws.plane.assign_gray(img, 1);
    let plane = std::mem::take(&mut ws.plane);
    good_features_to_track_in(&plane, options, mask, &mut ws)
}

/// [`good_features_to_track`] on the interior of `plane` (the image as `f32` with a
/// reflected border of at least one pixel, e.g. level 0 of the tracker's
/// [`crate::image::ImagePyramid`]), reusing the buffers of `ws`. The result is the same as
/// [`good_features_to_track`] on the image the plane holds.
pub fn good_features_to_track_in(
    plane: &PlaneF32,
    options: &CornerOptions,
    mask: Option<&GrayImage>,
    ws: &mut CornerWorkspace,
) -> Vec<Corner> {
    let (w, h) = (plane.width(), plane.height());
    if w < 3 || h < 3 || plane.pad() < 1 {
        return Vec::new();
    }
    let mask = mask.filter(|m| m.width() == w && m.height() == h);
    min_eigenvalue_into(plane, options.block_size, ws);
    let eig = &ws.eig;
    // OpenCV takes the maximum inside the mask only (`minMaxLoc(eig, …, mask)`): with the
    // strongest regions masked by existing tracks, weaker corners elsewhere qualify.
    let max_val = match mask {
        Some(m) => eig
            .iter()
            .zip(m.data())
            .filter(|(_, &mv)| mv != 0)
            .map(|(&e, _)| e)
            .fold(0.0f32, f32::max),
        None => eig.iter().copied().fold(0.0f32, f32::max),
    };
    if !(max_val > 0.0) {
        return Vec::new();
    }
    let thresh = (options.quality_level * max_val as f64) as f32;
    // Candidates: thresholded local maxima (3×3 dilation equality).
    let cand = &mut ws.candidates;
    cand.clear();
    for y in 1..h - 1 {
        let (up, mid, dn) = (
            &eig[(y - 1) * w..y * w],
            &eig[y * w..(y + 1) * w],
            &eig[(y + 1) * w..(y + 2) * w],
        );
        let mrow = mask.map(|m| m.row(y));
        for x in 1..w - 1 {
            let v = mid[x];
            if !(v > thresh) {
                continue;
            }
            if let Some(m) = mrow {
                if m[x] == 0 {
                    continue;
                }
            }
            // Dilation over the thresholded image: neighbours below the threshold count as 0.
            let nb = [
                up[x - 1],
                up[x],
                up[x + 1],
                mid[x - 1],
                mid[x + 1],
                dn[x - 1],
                dn[x],
                dn[x + 1],
            ];
            if nb.iter().all(|&n| n <= v || n <= thresh) {
                cand.push((v, (y * w + x) as u32));
            }
        }
    }
    cand.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
    let mut corners = Vec::new();
    let min_d = options.min_distance;
    if min_d < 1.0 {
        for &(v, i) in cand.iter() {
            if options.max_corners > 0 && corners.len() >= options.max_corners {
                break;
            }
            let (x, y) = ((i as usize % w) as f32, (i as usize / w) as f32);
            corners.push(Corner { x, y, response: v });
        }
        return corners;
    }
    // Grid of cell size min_distance, as OpenCV.
    let cell = min_d.floor().max(1.0) as usize;
    let gw = w.div_ceil(cell);
    let gh = h.div_ceil(cell);
    let mut grid: Vec<Vec<(f32, f32)>> = vec![Vec::new(); gw * gh];
    let min_d2 = (min_d * min_d) as f32;
    for &(v, i) in cand.iter() {
        let (xi, yi) = (i as usize % w, i as usize / w);
        let (x, y) = (xi as f32, yi as f32);
        let (cx, cy) = (xi / cell, yi / cell);
        let mut good = true;
        'outer: for gy in cy.saturating_sub(1)..=(cy + 1).min(gh - 1) {
            for gx in cx.saturating_sub(1)..=(cx + 1).min(gw - 1) {
                for &(px, py) in &grid[gy * gw + gx] {
                    let (dx, dy) = (px - x, py - y);
                    if dx * dx + dy * dy < min_d2 {
                        good = false;
                        break 'outer;
                    }
                }
            }
        }
        if good {
            grid[cy * gw + cx].push((x, y));
            corners.push(Corner { x, y, response: v });
            if options.max_corners > 0 && corners.len() >= options.max_corners {
                break;
            }
        }
    }
    corners
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// A dark image with bright squares: corners at the square corners.
    fn squares() -> GrayImage {
        let (w, h) = (120, 90);
        let mut img = GrayImage::new(w, h);
        for (x0, y0) in [(20usize, 20usize), (70, 40)] {
            for y in y0..y0 + 25 {
                for x in x0..x0 + 25 {
                    img.data_mut()[y * w + x] = 200;
                }
            }
        }
        img
    }

    #[test]
    fn finds_square_corners_with_min_distance_and_mask() {
        let img = squares();
        let opts = CornerOptions {
            max_corners: 100,
            quality_level: 0.1,
            min_distance: 10.0,
            block_size: 3,
        };
        let c = good_features_to_track(&img, &opts, None);
        assert_eq!(c.len(), 8, "{c:?}");
        for a in &c {
            // Each corner within 2 px of a true square corner.
            let ok = [(20.0, 20.0), (44.0, 20.0), (20.0, 44.0), (44.0, 44.0)]
                .iter()
                .chain([(70.0, 40.0), (94.0, 40.0), (70.0, 64.0), (94.0, 64.0)].iter())
                .any(|&(x, y): &(f32, f32)| (a.x - x).abs() <= 2.0 && (a.y - y).abs() <= 2.0);
            assert!(ok, "{a:?}");
        }
        for (i, a) in c.iter().enumerate() {
            for b in &c[i + 1..] {
                assert!((a.x - b.x).hypot(a.y - b.y) >= 10.0);
            }
        }
        // Responses sorted strongest first.
        assert!(c.windows(2).all(|p| p[0].response >= p[1].response));
        // A mask hiding the left square leaves 4.
        let mut mask = GrayImage::from_raw(120, 90, vec![255; 120 * 90]).unwrap();
        for y in 0..90 {
            for x in 0..60 {
                mask.data_mut()[y * 120 + x] = 0;
            }
        }
        let c = good_features_to_track(&img, &opts, Some(&mask));
        assert_eq!(c.len(), 4);
        let c = good_features_to_track(
            &img,
            &CornerOptions {
                max_corners: 3,
                ..opts
            },
            None,
        );
        assert_eq!(c.len(), 3);
    }
}
