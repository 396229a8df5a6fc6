//! 256-bit BRIEF descriptors (Calonder et al.) as VINS-Mono computes them (DVision's `BRIEF`):
//! the image is smoothed with a 9×9 Gaussian (σ = 2), and bit `i` of the descriptor of a
//! keypoint `k` is `I(k + a_i) < I(k + b_i)` for the 256 test pairs `(a_i, b_i)` of a pattern
//! inside a `48 × 48` patch. Descriptors are compared by Hamming distance (popcount).
//!
//! # Pattern
//!
//! VINS-Mono ships its pattern as `support_files/brief_pattern.yml`, a GPL-3.0 file: it cannot
//! be bundled with this MIT/Apache crate. [`BriefPattern::generated`] draws our own, seeded and
//! deterministic, with the BRIEF paper's isotropic Gaussian sampling (G II:
//! `a_i, b_i ~ N(0, S²/25)` i.i.d., clamped to the patch); [`BriefPattern::read_vins_mono`]
//! reads VINS-Mono's file at run time for users who have it.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::LoopClosureError;
use crate::image::GrayImage;

/// Number of bits of a descriptor.
pub const BRIEF_BITS: usize = 256;

/// VINS-Mono's (DVision's default) patch size `S` (px).
pub const BRIEF_PATCH_SIZE: usize = 48;

/// A 256-bit binary descriptor, bit `i` in word `i / 64`, position `i % 64`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct Descriptor(pub [u64; 4]);

impl Descriptor {
    /// Hamming distance (number of differing bits, popcount of the XOR).
    #[inline]
    pub fn distance(&self, other: &Descriptor) -> u32 {
        (self.0[0] ^ other.0[0]).count_ones()
            + (self.0[1] ^ other.0[1]).count_ones()
            + (self.0[2] ^ other.0[2]).count_ones()
            + (self.0[3] ^ other.0[3]).count_ones()
    }

    /// Bit `i` (`i < 256`).
    #[inline]
    pub fn bit(&self, i: usize) -> bool {
        (self.0[(i / 64) % 4] >> (i % 64)) & 1 == 1
    }

    /// Sets bit `i` (`i < 256`).
    #[inline]
    pub fn set_bit(&mut self, i: usize) {
        self.0[(i / 64) % 4] |= 1 << (i % 64);
    }
}

/// The 256 test pairs `(x1, y1, x2, y2)` (px, relative to the keypoint).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BriefPattern {
    pairs: Vec<[i8; 4]>,
}

impl Default for BriefPattern {
    /// [`BriefPattern::generated`] with seed 0.
    fn default() -> Self {
        Self::generated(0)
    }
}

impl BriefPattern {
    /// Our own pattern: BRIEF's G II sampling, `N(0, (S/5)²)` per coordinate with
    /// `S` = [`BRIEF_PATCH_SIZE`], rounded and clamped to `[−S/2, S/2]`; equal seeds give
    /// equal patterns.
    pub fn generated(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let half = (BRIEF_PATCH_SIZE / 2) as f64;
        let sigma = BRIEF_PATCH_SIZE as f64 / 5.0;
        let mut draw = || {
            let z: f64 = StandardNormal.sample(&mut rng);
            (sigma * z).round().clamp(-half, half) as i8
        };
        let pairs = (0..BRIEF_BITS)
            .map(|_| [draw(), draw(), draw(), draw()])
            .collect();
        Self { pairs }
    }

    /// The test pairs `(x1, y1, x2, y2)`.
    pub fn pairs(&self) -> &[[i8; 4]] {
        &self.pairs
    }

    /// Largest `|coordinate|` of the pattern (px).
    pub fn radius(&self) -> usize {
        self.pairs
            .iter()
            .flat_map(|p| p.iter())
            .map(|v| v.unsigned_abs() as usize)
            .max()
            .unwrap_or(0)
    }

    /// A pattern from 256 pairs.
    pub fn from_pairs(pairs: Vec<[i8; 4]>) -> Result<Self, LoopClosureError> {
        if pairs.len() != BRIEF_BITS {
            return Err(LoopClosureError::Pattern(format!(
                "expected {BRIEF_BITS} test pairs, got {}",
                pairs.len()
            )));
        }
        Ok(Self { pairs })
    }

    /// Reads VINS-Mono's `brief_pattern.yml` (OpenCV YAML with the lists `x1`, `y1`, `x2`,
    /// `y2` of 256 integers each).
    pub fn read_vins_mono(path: impl AsRef<Path>) -> Result<Self, LoopClosureError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| LoopClosureError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::parse_vins_mono(&text).map_err(|e| match e {
            LoopClosureError::Pattern(m) => {
                LoopClosureError::Pattern(format!("{}: {m}", path.display()))
            }
            other => other,
        })
    }

    /// Parses the text of VINS-Mono's `brief_pattern.yml` (see [`Self::read_vins_mono`]).
    pub fn parse_vins_mono(text: &str) -> Result<Self, LoopClosureError> {
        let mut lists: [Vec<i8>; 4] = Default::default();
        let mut current: Option<usize> = None;
        for (n, line) in text.lines().enumerate() {
            let t = line.trim();
            if t.is_empty() || t.starts_with('%') || t.starts_with('#') || t == "---" {
                continue;
            }
            if let Some(key) = t.strip_suffix(':') {
                current = ["x1", "y1", "x2", "y2"].iter().position(|k| *k == key);
                continue;
            }
            if let (Some(v), Some(k)) = (t.strip_prefix('-'), current) {
                let v: i8 = v.trim().parse().map_err(|_| {
                    LoopClosureError::Pattern(format!("line {}: not a small integer: {t}", n + 1))
                })?;
                lists[k].push(v);
            }
        }
        let n = lists[0].len();
        if lists.iter().any(|l| l.len() != n) {
            return Err(LoopClosureError::Pattern(
                "the lists x1, y1, x2, y2 differ in length".into(),
            ));
        }
        Self::from_pairs(
            (0..n)
                .map(|i| [lists[0][i], lists[1][i], lists[2][i], lists[3][i]])
                .collect(),
        )
    }
}

/// Computes BRIEF descriptors with a pattern (see the module docs).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BriefExtractor {
    pattern: BriefPattern,
}

impl BriefExtractor {
    /// An extractor with `pattern`.
    pub fn new(pattern: BriefPattern) -> Self {
        Self { pattern }
    }

    /// The pattern.
    pub fn pattern(&self) -> &BriefPattern {
        &self.pattern
    }

    /// The smoothed image the tests are read from (9×9 Gaussian, σ = 2, reflect-101 border,
    /// OpenCV's `GaussianBlur(im, Size(9, 9), 2, 2)`).
    pub fn smooth(img: &GrayImage) -> GrayImage {
        gaussian_blur_9x9(img)
    }

    /// Descriptors of the keypoints `(x, y)` (px) in `smoothed` (from [`Self::smooth`]).
    /// Test points outside the image are clamped to the border.
    pub fn compute_smoothed(
        &self,
        smoothed: &GrayImage,
        keypoints: &[[f32; 2]],
    ) -> Vec<Descriptor> {
        let (w, h) = (smoothed.width() as isize, smoothed.height() as isize);
        if w == 0 || h == 0 {
            return vec![Descriptor::default(); keypoints.len()];
        }
        let data = smoothed.data();
        let at = |x: isize, y: isize| data[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
        keypoints
            .iter()
            .map(|k| {
                let (kx, ky) = (k[0].round() as isize, k[1].round() as isize);
                let mut d = Descriptor::default();
                for (i, p) in self.pattern.pairs.iter().enumerate() {
                    let a = at(kx + p[0] as isize, ky + p[1] as isize);
                    let b = at(kx + p[2] as isize, ky + p[3] as isize);
                    if a < b {
                        d.set_bit(i);
                    }
                }
                d
            })
            .collect()
    }

    /// Descriptors of the keypoints `(x, y)` (px) of `img` (smooths it first).
    pub fn compute(&self, img: &GrayImage, keypoints: &[[f32; 2]]) -> Vec<Descriptor> {
        self.compute_smoothed(&Self::smooth(img), keypoints)
    }
}

/// Reflect-101 index (`dcb|abcd|cba`).
#[inline]
fn reflect101(i: isize, n: isize) -> usize {
    if n == 1 {
        return 0;
    }
    let mut i = i;
    while i < 0 || i >= n {
        i = if i < 0 { -i } else { 2 * n - 2 - i };
    }
    i as usize
}

/// Separable 9×9 Gaussian, σ = 2 (OpenCV's `GaussianBlur` kernel, rounded back to 8 bits).
fn gaussian_blur_9x9(img: &GrayImage) -> GrayImage {
    let (w, h) = (img.width(), img.height());
    if w == 0 || h == 0 {
        return img.clone();
    }
    let mut k = [0.0f32; 9];
    let mut sum = 0.0;
    for (i, v) in k.iter_mut().enumerate() {
        let x = i as f32 - 4.0;
        *v = (-x * x / 8.0).exp();
        sum += *v;
    }
    k.iter_mut().for_each(|v| *v /= sum);
    let src = img.data();
    let mut tmp = vec![0.0f32; w * h];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = 0.0;
            for (j, kv) in k.iter().enumerate() {
                acc += kv * row[reflect101(x as isize + j as isize - 4, w as isize)] as f32;
            }
            tmp[y * w + x] = acc;
        }
    }
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (j, kv) in k.iter().enumerate() {
                acc += kv * tmp[reflect101(y as isize + j as isize - 4, h as isize) * w + x];
            }
            out[y * w + x] = acc.round().clamp(0.0, 255.0) as u8;
        }
    }
    GrayImage::from_raw(w, h, out).unwrap_or_default()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn hamming_distance_is_popcount_of_xor() {
        let a = Descriptor([0, u64::MAX, 0b1011, 1 << 63]);
        let b = Descriptor([1, u64::MAX, 0b0001, 0]);
        // Words: 1 + 0 + 2 + 1 differing bits.
        assert_eq!(a.distance(&b), 4);
        assert_eq!(a.distance(&a), 0);
        let mut c = Descriptor::default();
        c.set_bit(200);
        assert!(c.bit(200) && !c.bit(199));
        assert_eq!(c.0[3], 1 << 8);
    }

    #[test]
    fn generated_pattern_is_deterministic_and_inside_the_patch() {
        let p = BriefPattern::generated(7);
        assert_eq!(p, BriefPattern::generated(7));
        assert_ne!(p, BriefPattern::generated(8));
        assert_eq!(p.pairs().len(), BRIEF_BITS);
        assert!(p.radius() <= BRIEF_PATCH_SIZE / 2);
        // Isotropic: the spread is about S/5 in x and y.
        let n = (BRIEF_BITS * 2) as f64;
        let sx = (p
            .pairs()
            .iter()
            .map(|q| (q[0] as f64).powi(2) + (q[2] as f64).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let sy = (p
            .pairs()
            .iter()
            .map(|q| (q[1] as f64).powi(2) + (q[3] as f64).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        assert!(
            (sx - 9.6).abs() < 1.5 && (sy - 9.6).abs() < 1.5,
            "{sx} {sy}"
        );
    }

    #[test]
    fn parses_vins_mono_layout() {
        let mut text = String::from("%YAML:1.0\n");
        for key in ["x1", "y1", "x2", "y2"] {
            text.push_str(&format!("{key}:\n"));
            for i in 0..BRIEF_BITS {
                text.push_str(&format!("  - {}\n", (i % 7) as i32 - 3));
            }
        }
        let p = BriefPattern::parse_vins_mono(&text).unwrap();
        assert_eq!(p.pairs()[4], [1, 1, 1, 1]);
        assert!(BriefPattern::parse_vins_mono("x1:\n  - 1\n").is_err());
        assert!(BriefPattern::parse_vins_mono("x1:\n  - a\n").is_err());
    }

    #[test]
    fn descriptor_bits_follow_the_tests() {
        // Intensity grows with x: every test with x1 < x2 is set, x1 > x2 unset.
        let (w, h) = (100, 100);
        let data = (0..w * h).map(|i| (i % w) as u8 * 2).collect();
        let img = GrayImage::from_raw(w, h, data).unwrap();
        let ex = BriefExtractor::default();
        let d = ex.compute(&img, &[[50.0, 50.0]])[0];
        for (i, p) in ex.pattern().pairs().iter().enumerate() {
            if p[0] < p[2] {
                assert!(d.bit(i));
            } else if p[0] > p[2] {
                assert!(!d.bit(i));
            }
        }
    }
}
