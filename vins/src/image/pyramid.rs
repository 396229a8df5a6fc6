//! Gaussian pyramids (OpenCV `pyrDown`) and 3×3 gradient kernels on padded planes.

use super::{GrayImage, PlaneF32};

/// One pyramid level: the image and, when requested, its Scharr gradients (intensity/px).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PyramidLevel {
    /// The level's image.
    pub image: PlaneF32,
    /// `∂I/∂x` (Scharr, normalised by 1/32); empty when gradients were not requested.
    pub gx: PlaneF32,
    /// `∂I/∂y` (Scharr, normalised by 1/32); empty when gradients were not requested.
    pub gy: PlaneF32,
}

/// A Gaussian image pyramid, level 0 = full resolution, level `l` of size
/// `⌈w/2ˡ⌉ × ⌈h/2ˡ⌉` (OpenCV's `buildOpticalFlowPyramid` without its size cut-off).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImagePyramid {
    /// The levels, finest first.
    pub levels: Vec<PyramidLevel>,
}

impl ImagePyramid {
    /// Builds `max_level + 1` levels with a reflected border of `pad ≥ 2` pixels per level,
    /// and the Scharr gradients of every level when `gradients`. Levels stop early when a
    /// level would be smaller than `2·pad` pixels in either direction.
    pub fn new(img: &GrayImage, max_level: usize, pad: usize, gradients: bool) -> Self {
        let mut p = Self::default();
        p.rebuild(img, max_level, pad, gradients);
        p
    }

    /// [`ImagePyramid::new`] into `self`, reusing its buffers (no allocation when the image
    /// size is unchanged).
    pub fn rebuild(&mut self, img: &GrayImage, max_level: usize, pad: usize, gradients: bool) {
        let pad = pad.max(2);
        let mut n = 1;
        let (mut w, mut h) = (img.width(), img.height());
        while n <= max_level && w.div_ceil(2) >= 2 * pad && h.div_ceil(2) >= 2 * pad {
            w = w.div_ceil(2);
            h = h.div_ceil(2);
            n += 1;
        }
        self.levels.resize_with(n, PyramidLevel::default);
        let mut tmp = Vec::new();
        for level in 0..n {
            let (done, rest) = self.levels.split_at_mut(level);
            let cur = &mut rest[0];
            match done.last() {
                None => cur.image.assign_gray(img, pad),
                Some(prev) => pyr_down_into(&prev.image, &mut cur.image, pad, &mut tmp),
            }
            if gradients {
                derivative3_into(
                    &cur.image,
                    [3.0, 10.0],
                    1.0 / 32.0,
                    &mut cur.gx,
                    &mut cur.gy,
                );
            } else {
                cur.gx = PlaneF32::default();
                cur.gy = PlaneF32::default();
            }
        }
    }
}

/// OpenCV `pyrDown`: 5×5 Gaussian `[1 4 6 4 1]ᵀ[1 4 6 4 1]/256`, then every second pixel;
/// output `⌈w/2⌉ × ⌈h/2⌉` with a border of `pad` pixels. The source border must be ≥ 2.
pub fn pyr_down(src: &PlaneF32, pad: usize) -> PlaneF32 {
    let mut dst = PlaneF32::default();
    pyr_down_into(src, &mut dst, pad, &mut Vec::new());
    dst
}

/// [`pyr_down`] into `dst` (reusing its allocation and the scratch row buffer `tmp`).
pub fn pyr_down_into(src: &PlaneF32, dst: &mut PlaneF32, pad: usize, tmp: &mut Vec<f32>) {
    assert!(
        src.pad() >= 2,
        "pyr_down needs a source border of at least 2"
    );
    let (w, h) = (src.width(), src.height());
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    dst.reshape(dw, dh, pad);
    // Horizontal pass on the rows that the vertical pass reads: tmp row r ↔ source row r − 2.
    let rows = 2 * dh + 3;
    tmp.clear();
    tmp.resize(rows * dw, 0.0);
    let sp = src.pad();
    for r in 0..rows {
        let y = r as isize - 2;
        let row = src.row_padded(y);
        let out = &mut tmp[r * dw..(r + 1) * dw];
        for (x, o) in out.iter_mut().enumerate() {
            let c = 2 * x + sp;
            *o = row[c - 2] + row[c + 2] + 4.0 * (row[c - 1] + row[c + 1]) + 6.0 * row[c];
        }
    }
    let scale = 1.0 / 256.0;
    let dstride = dst.stride();
    let dpad = dst.pad();
    let data = dst.raw_mut();
    for y in 0..dh {
        let r = 2 * y + 2;
        let (t0, t1, t2, t3, t4) = (
            &tmp[(r - 2) * dw..(r - 1) * dw],
            &tmp[(r - 1) * dw..r * dw],
            &tmp[r * dw..(r + 1) * dw],
            &tmp[(r + 1) * dw..(r + 2) * dw],
            &tmp[(r + 2) * dw..(r + 3) * dw],
        );
        let out = &mut data[(y + dpad) * dstride + dpad..(y + dpad) * dstride + dpad + dw];
        for x in 0..dw {
            out[x] = (t0[x] + t4[x] + 4.0 * (t1[x] + t3[x]) + 6.0 * t2[x]) * scale;
        }
    }
    dst.fill_border();
}

/// Separable 3×3 derivative `(smooth ⊗ diff)` over the whole padded plane (the outermost ring
/// of the border is zero): `gx = Σ s(j)·(I(x+1, y+j) − I(x−1, y+j))·scale`, and `gy` likewise.
fn derivative3(src: &PlaneF32, s: [f32; 2], scale: f32) -> (PlaneF32, PlaneF32) {
    let mut gx = PlaneF32::default();
    let mut gy = PlaneF32::default();
    derivative3_into(src, s, scale, &mut gx, &mut gy);
    (gx, gy)
}

fn derivative3_into(src: &PlaneF32, s: [f32; 2], scale: f32, gx: &mut PlaneF32, gy: &mut PlaneF32) {
    let (w, h, pad) = (src.width(), src.height(), src.pad());
    gx.reshape(w, h, pad);
    gy.reshape(w, h, pad);
    let stride = src.stride();
    let rows = h + 2 * pad;
    let d = src.raw();
    let (a, b) = (s[0], s[1]);
    {
        let gxd = gx.raw_mut();
        for r in 1..rows.saturating_sub(1) {
            let (up, mid, dn) = (
                &d[(r - 1) * stride..r * stride],
                &d[r * stride..(r + 1) * stride],
                &d[(r + 1) * stride..(r + 2) * stride],
            );
            let out = &mut gxd[r * stride..(r + 1) * stride];
            for c in 1..stride - 1 {
                let v = a * (up[c + 1] - up[c - 1] + dn[c + 1] - dn[c - 1])
                    + b * (mid[c + 1] - mid[c - 1]);
                out[c] = v * scale;
            }
        }
    }
    {
        let gyd = gy.raw_mut();
        for r in 1..rows.saturating_sub(1) {
            let (up, dn) = (
                &d[(r - 1) * stride..r * stride],
                &d[(r + 1) * stride..(r + 2) * stride],
            );
            let out = &mut gyd[r * stride..(r + 1) * stride];
            for c in 1..stride - 1 {
                let v = a * (dn[c - 1] - up[c - 1] + dn[c + 1] - up[c + 1]) + b * (dn[c] - up[c]);
                out[c] = v * scale;
            }
        }
    }
}

/// Scharr gradients `[3 10 3]ᵀ ⊗ [−1 0 1] / 32` (intensity/px), as OpenCV's LK uses.
pub fn scharr_gradients(src: &PlaneF32) -> (PlaneF32, PlaneF32) {
    derivative3(src, [3.0, 10.0], 1.0 / 32.0)
}

/// Sobel gradients `[1 2 1]ᵀ ⊗ [−1 0 1]` times `scale`.
pub fn sobel3_gradients(src: &PlaneF32, scale: f32) -> (PlaneF32, PlaneF32) {
    derivative3(src, [1.0, 2.0], scale)
}

impl PlaneF32 {
    /// All elements, border included, mutable (call [`PlaneF32::fill_border`] after writing
    /// the interior).
    pub fn raw_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> GrayImage {
        let mut img = GrayImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                img.data_mut()[y * w + x] = (2 * x + 3 * y) as u8;
            }
        }
        img
    }

    #[test]
    fn pyramid_sizes_and_constant_preserved() {
        let img = GrayImage::from_raw(75, 48, vec![100; 75 * 48]).unwrap();
        let p = ImagePyramid::new(&img, 3, 2, true);
        let sizes: Vec<_> = p
            .levels
            .iter()
            .map(|l| (l.image.width(), l.image.height()))
            .collect();
        assert_eq!(sizes, vec![(75, 48), (38, 24), (19, 12), (10, 6)]);
        for l in &p.levels {
            assert!((l.image.at(3, 2) - 100.0).abs() < 1e-4);
            assert!(l.gx.at(2, 2).abs() < 1e-5);
        }
    }

    #[test]
    fn scharr_on_ramp_is_the_slope() {
        let img = ramp(20, 20);
        let plane = PlaneF32::from_gray(&img, 3);
        let (gx, gy) = scharr_gradients(&plane);
        assert!((gx.at(5, 7) - 2.0).abs() < 1e-5);
        assert!((gy.at(5, 7) - 3.0).abs() < 1e-5);
        // pyrDown of a ramp is a ramp with twice the slope (interior).
        let down = pyr_down(&plane, 3);
        assert!((down.at(4, 4) - down.at(3, 4) - 4.0).abs() < 1e-4);
    }
}
