//! Gray images for the visual front end: an 8-bit image type with PNG/JPEG input and PNG
//! output (through the `image` crate), padded `f32` planes, image pyramids (OpenCV `pyrDown`),
//! bilinear sampling, Sobel/Scharr gradients and CLAHE.
//!
//! Pixel convention (as OpenCV): pixel `(x, y)` is the sample at the *centre* of column `x`,
//! row `y`; sub-pixel positions interpolate between centres, so `(0.0, 0.0)` is the centre of
//! the top-left pixel.

mod clahe;
mod pyramid;

pub use clahe::{clahe, ClaheOptions};
pub use pyramid::{
    pyr_down, pyr_down_into, scharr_gradients, sobel3_gradients, ImagePyramid, PyramidLevel,
};

use std::path::{Path, PathBuf};

/// Errors of image input/output and construction.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The file could not be read, decoded or encoded.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the decoder/encoder reported.
        message: String,
    },
    /// The pixel buffer does not match `width × height`.
    #[error("pixel buffer has {len} bytes, expected width {width} × height {height}")]
    BadBuffer {
        /// Buffer length.
        len: usize,
        /// Width (px).
        width: usize,
        /// Height (px).
        height: usize,
    },
}

/// An 8-bit single-channel image, row-major without padding.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct GrayImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl GrayImage {
    /// A black image.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    /// An image from a row-major buffer of `width·height` bytes.
    pub fn from_raw(width: usize, height: usize, data: Vec<u8>) -> Result<Self, ImageError> {
        if data.len() != width * height {
            return Err(ImageError::BadBuffer {
                len: data.len(),
                width,
                height,
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Reads a PNG or JPEG file (colour images are converted to luma).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ImageError> {
        let path = path.as_ref();
        let img = image::ImageReader::open(path)
            .map_err(|e| io(path, e))?
            .with_guessed_format()
            .map_err(|e| io(path, e))?
            .decode()
            .map_err(|e| io(path, e))?
            .into_luma8();
        let (w, h) = img.dimensions();
        Self::from_raw(w as usize, h as usize, img.into_raw())
    }

    /// Writes a PNG file.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), ImageError> {
        let path = path.as_ref();
        image::save_buffer_with_format(
            path,
            &self.data,
            self.width as u32,
            self.height as u32,
            image::ExtendedColorType::L8,
            image::ImageFormat::Png,
        )
        .map_err(|e| io(path, e))
    }

    /// Makes `self` a copy of `src`, reusing its buffer (no allocation when it is large
    /// enough).
    pub fn assign(&mut self, src: &GrayImage) {
        self.width = src.width;
        self.height = src.height;
        self.data.clear();
        self.data.extend_from_slice(&src.data);
    }

    /// Makes `self` a `width × height` image of `value` everywhere, reusing its buffer.
    pub fn fill(&mut self, width: usize, height: usize, value: u8) {
        self.width = width;
        self.height = height;
        self.data.clear();
        self.data.resize(width * height, value);
    }

    /// Width (px).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (px).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row-major pixels.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// Row-major pixels, mutable.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// Row `y`.
    pub fn row(&self, y: usize) -> &[u8] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Pixel `(x, y)`; `None` outside the image.
    pub fn get(&self, x: usize, y: usize) -> Option<u8> {
        (x < self.width && y < self.height).then(|| self.data[y * self.width + x])
    }

    /// Bilinear sample at sub-pixel `(x, y)` with replicated borders.
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        if self.width == 0 || self.height == 0 {
            return 0.0;
        }
        let xm = (self.width - 1) as f32;
        let ym = (self.height - 1) as f32;
        let x = x.clamp(0.0, xm);
        let y = y.clamp(0.0, ym);
        let x0 = (x.floor() as usize).min(self.width.saturating_sub(2));
        let y0 = (y.floor() as usize).min(self.height.saturating_sub(2));
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let (ax, ay) = (x - x0 as f32, y - y0 as f32);
        let p = |xx: usize, yy: usize| self.data[yy * self.width + xx] as f32;
        (1.0 - ay) * ((1.0 - ax) * p(x0, y0) + ax * p(x1, y0))
            + ay * ((1.0 - ax) * p(x0, y1) + ax * p(x1, y1))
    }
}

/// `J(x) = I(A⁻¹(x − t))`: the image moved by the affine map `x ↦ A x + t` (pixel
/// centres, bilinear, replicated borders, rounded to 8 bits); a point `p` of `img` is at
/// `A p + t` in the result. `None` when `A` is singular.
pub fn warp_affine(img: &GrayImage, a: [[f64; 2]; 2], t: [f64; 2]) -> Option<GrayImage> {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    if !(det.abs() > 1e-12) {
        return None;
    }
    let inv = [
        [a[1][1] / det, -a[0][1] / det],
        [-a[1][0] / det, a[0][0] / det],
    ];
    let mut out = GrayImage::new(img.width(), img.height());
    for y in 0..img.height() {
        for x in 0..img.width() {
            let (dx, dy) = (x as f64 - t[0], y as f64 - t[1]);
            let sx = inv[0][0] * dx + inv[0][1] * dy;
            let sy = inv[1][0] * dx + inv[1][1] * dy;
            let v = img.sample(sx as f32, sy as f32);
            out.data[y * img.width() + x] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    Some(out)
}

fn io(path: &Path, e: impl std::fmt::Display) -> ImageError {
    ImageError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// An RGB image (for debug drawings), row-major `[r, g, b]` triples.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RgbImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl RgbImage {
    /// The gray image as RGB.
    pub fn from_gray(gray: &GrayImage) -> Self {
        let data = gray.data().iter().flat_map(|&v| [v, v, v]).collect();
        Self {
            width: gray.width(),
            height: gray.height(),
            data,
        }
    }

    /// Width (px).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (px).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Sets pixel `(x, y)`; silently ignores pixels outside the image.
    pub fn put(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = 3 * (y as usize * self.width + x as usize);
            self.data[i..i + 3].copy_from_slice(&rgb);
        }
    }

    /// A filled disc of radius `r` (px) at `(x, y)`.
    pub fn disc(&mut self, x: f64, y: f64, r: i64, rgb: [u8; 3]) {
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        for dy in -r..=r {
            for dx in -r..=r {
                if dx * dx + dy * dy <= r * r {
                    self.put(cx + dx, cy + dy, rgb);
                }
            }
        }
    }

    /// A line segment from `a` to `b` (px).
    pub fn line(&mut self, a: [f64; 2], b: [f64; 2], rgb: [u8; 3]) {
        let n = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as usize).clamp(1, 4096);
        for i in 0..=n {
            let s = i as f64 / n as f64;
            let x = a[0] + s * (b[0] - a[0]);
            let y = a[1] + s * (b[1] - a[1]);
            self.put(x.round() as i64, y.round() as i64, rgb);
        }
    }

    /// Writes a PNG file.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), ImageError> {
        let path = path.as_ref();
        image::save_buffer_with_format(
            path,
            &self.data,
            self.width as u32,
            self.height as u32,
            image::ExtendedColorType::Rgb8,
            image::ImageFormat::Png,
        )
        .map_err(|e| io(path, e))
    }
}

/// A single-channel `f32` plane with a border of `pad` pixels on every side (filled by
/// reflection, OpenCV's `BORDER_REFLECT_101`), so that windows near the edge need no bounds
/// checks. Pixel `(x, y)` for `x ∈ [−pad, width + pad)` is at
/// `data[(y + pad)·stride + x + pad]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlaneF32 {
    width: usize,
    height: usize,
    pad: usize,
    stride: usize,
    data: Vec<f32>,
}

/// `BORDER_REFLECT_101` index into `[0, n)` (`n ≥ 1`).
#[inline]
pub(crate) fn reflect101(i: isize, n: usize) -> usize {
    if n == 1 {
        return 0;
    }
    let n = n as isize;
    let period = 2 * (n - 1);
    let mut i = i.rem_euclid(period);
    if i >= n {
        i = period - i;
    }
    i as usize
}

impl PlaneF32 {
    /// A zero plane.
    pub fn zeros(width: usize, height: usize, pad: usize) -> Self {
        let stride = width + 2 * pad;
        Self {
            width,
            height,
            pad,
            stride,
            data: vec![0.0; stride * (height + 2 * pad)],
        }
    }

    /// Resizes to `width × height` with border `pad`, keeping the allocation; contents are
    /// zero when the layout changes, unspecified otherwise.
    pub fn reshape(&mut self, width: usize, height: usize, pad: usize) {
        if self.width == width && self.height == height && self.pad == pad {
            return;
        }
        self.width = width;
        self.height = height;
        self.pad = pad;
        self.stride = width + 2 * pad;
        self.data.clear();
        self.data.resize(self.stride * (height + 2 * pad), 0.0);
    }

    /// The image as `f32` with a reflected border of `pad` pixels.
    pub fn from_gray(img: &GrayImage, pad: usize) -> Self {
        let mut p = Self::default();
        p.assign_gray(img, pad);
        p
    }

    /// [`PlaneF32::from_gray`] into `self`, reusing its allocation.
    pub fn assign_gray(&mut self, img: &GrayImage, pad: usize) {
        self.reshape(img.width(), img.height(), pad);
        let p = self;
        for y in 0..img.height() {
            let dst = p.row_mut(y as isize);
            for (d, &s) in dst[pad..pad + img.width()].iter_mut().zip(img.row(y)) {
                *d = s as f32;
            }
        }
        p.fill_border();
    }

    /// Refills the border from the interior (`BORDER_REFLECT_101`).
    pub fn fill_border(&mut self) {
        let (w, h, pad, stride) = (self.width, self.height, self.pad, self.stride);
        if w == 0 || h == 0 || pad == 0 {
            return;
        }
        for y in 0..h {
            let base = (y + pad) * stride;
            for k in 0..pad {
                let left = reflect101(k as isize - pad as isize, w);
                self.data[base + k] = self.data[base + pad + left];
                let right = reflect101((w + k) as isize, w);
                self.data[base + pad + w + k] = self.data[base + pad + right];
            }
        }
        for k in 0..pad {
            let src_top = reflect101(k as isize - pad as isize, h) + pad;
            let src_bot = reflect101((h + k) as isize, h) + pad;
            let dst_top = k;
            let dst_bot = pad + h + k;
            self.data
                .copy_within(src_top * stride..(src_top + 1) * stride, dst_top * stride);
            self.data
                .copy_within(src_bot * stride..(src_bot + 1) * stride, dst_bot * stride);
        }
    }

    /// Width (px).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (px).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Border width (px).
    pub fn pad(&self) -> usize {
        self.pad
    }

    /// Elements per row (`width + 2·pad`).
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// All elements, border included.
    pub fn raw(&self) -> &[f32] {
        &self.data
    }

    /// Index of pixel `(x, y)` in [`PlaneF32::raw`] (`x, y ∈ [−pad, size + pad)`).
    #[inline]
    pub fn index(&self, x: isize, y: isize) -> usize {
        ((y + self.pad as isize) as usize) * self.stride + (x + self.pad as isize) as usize
    }

    /// Row `y` including its border (`2·pad + width` elements; pixel `x` at `x + pad`).
    pub fn row_padded(&self, y: isize) -> &[f32] {
        let s = (y + self.pad as isize) as usize * self.stride;
        &self.data[s..s + self.stride]
    }

    fn row_mut(&mut self, y: isize) -> &mut [f32] {
        let s = (y + self.pad as isize) as usize * self.stride;
        &mut self.data[s..s + self.stride]
    }

    /// Pixel `(x, y)` (inside the padded area).
    #[inline]
    pub fn at(&self, x: isize, y: isize) -> f32 {
        self.data[self.index(x, y)]
    }

    /// Bilinear sample at `(x, y)`, clamped to the padded area.
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let lo = -(self.pad as f32);
        let x = x.clamp(lo, self.width as f32 + self.pad as f32 - 1.001);
        let y = y.clamp(lo, self.height as f32 + self.pad as f32 - 1.001);
        let (xf, yf) = (x.floor(), y.floor());
        let (ax, ay) = (x - xf, y - yf);
        let i = self.index(xf as isize, yf as isize);
        let d = &self.data;
        (1.0 - ay) * ((1.0 - ax) * d[i] + ax * d[i + 1])
            + ay * ((1.0 - ax) * d[i + self.stride] + ax * d[i + self.stride + 1])
    }

    /// The interior rounded and saturated to 8 bits.
    pub fn to_gray(&self) -> GrayImage {
        let mut out = GrayImage::new(self.width, self.height);
        for y in 0..self.height {
            let src = &self.row_padded(y as isize)[self.pad..self.pad + self.width];
            let dst = &mut out.data[y * self.width..(y + 1) * self.width];
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = s.round().clamp(0.0, 255.0) as u8;
            }
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_matches_opencv() {
        // OpenCV BORDER_REFLECT_101: gfedcb|abcdefgh|gfedcba
        let n = 8;
        assert_eq!(reflect101(-1, n), 1);
        assert_eq!(reflect101(-2, n), 2);
        assert_eq!(reflect101(8, n), 6);
        assert_eq!(reflect101(9, n), 5);
        assert_eq!(reflect101(3, n), 3);
    }

    #[test]
    fn plane_border_and_sampling() {
        let mut img = GrayImage::new(5, 4);
        for y in 0..4 {
            for x in 0..5 {
                img.data_mut()[y * 5 + x] = (10 * x + y) as u8;
            }
        }
        let p = PlaneF32::from_gray(&img, 3);
        assert_eq!(p.at(-1, 0), p.at(1, 0));
        assert_eq!(p.at(5, 2), p.at(3, 2));
        assert_eq!(p.at(2, -2), p.at(2, 2));
        assert_eq!(p.at(-3, -3), p.at(3, 3));
        // Bilinear on a linear ramp is exact.
        assert!((p.sample(1.25, 2.5) - (12.5 + 2.5)).abs() < 1e-5);
        assert!((img.sample(1.25, 2.5) - 15.0).abs() < 1e-5);
        assert_eq!(p.to_gray(), img);
    }

    #[test]
    fn bad_buffer_is_an_error() {
        assert!(GrayImage::from_raw(3, 3, vec![0; 8]).is_err());
    }
}
