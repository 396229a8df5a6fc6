//! FAST-9 corners (Rosten & Drummond) with OpenCV's `FAST(img, kps, threshold, true)` semantics.
//!
//! A pixel `p` (rows and columns `3..size−3`) is a corner when 9 contiguous pixels of the
//! Bresenham circle of radius 3 around it (16 pixels) are all brighter than `I_p + t` or all
//! darker than `I_p − t`. Its score is OpenCV's: the largest threshold for which it is still a
//! corner, `max over the 16 arcs of 9 of min over the arc of d − 1`, with `d = I_x − I_p`
//! (brighter arcs) or `d = I_p − I_x` (darker arcs). Non-maximum suppression keeps a corner
//! whose score is strictly greater than that of its 8 neighbours (non-corners score 0).

use serde::{Deserialize, Serialize};

use crate::image::GrayImage;

/// Options of [`fast9`] (VINS-Mono's keyframe corners: threshold 20, suppression on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct FastOptions {
    /// Intensity threshold `t` (grey levels).
    pub threshold: u8,
    /// 3×3 non-maximum suppression on the score.
    pub nonmax_suppression: bool,
}

impl Default for FastOptions {
    fn default() -> Self {
        Self {
            threshold: 20,
            nonmax_suppression: true,
        }
    }
}

/// A FAST corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FastCorner {
    /// Column (px).
    pub x: usize,
    /// Row (px).
    pub y: usize,
    /// OpenCV's FAST score (see the module docs).
    pub score: u8,
}

/// The circle of radius 3, clockwise from the top, as `(dx, dy)` (OpenCV's order).
const CIRCLE: [(isize, isize); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// Whether a 16-bit circular mask holds 9 contiguous set bits.
#[inline]
fn has_arc9(mask: u16) -> bool {
    let m = (mask as u32) | ((mask as u32) << 16);
    let mut run = m;
    for s in 1..9 {
        run &= m >> s;
    }
    run != 0
}

/// OpenCV's score of a corner from the 16 differences `I_x − I_p`.
fn score(d: &[i16; 16]) -> u8 {
    let mut best = 0i16;
    for start in 0..16 {
        let mut bright = i16::MAX;
        let mut dark = i16::MAX;
        for k in 0..9 {
            let v = d[(start + k) % 16];
            bright = bright.min(v);
            dark = dark.min(-v);
        }
        best = best.max(bright).max(dark);
    }
    (best - 1).clamp(0, 255) as u8
}

/// FAST-9 corners of `img` in raster order (see the module docs). Images smaller than 7×7
/// give no corners.
pub fn fast9(img: &GrayImage, options: &FastOptions) -> Vec<FastCorner> {
    let (w, h) = (img.width(), img.height());
    if w < 7 || h < 7 {
        return Vec::new();
    }
    let data = img.data();
    let t = options.threshold as i16;
    let offsets: [isize; 16] = std::array::from_fn(|k| CIRCLE[k].1 * w as isize + CIRCLE[k].0);
    let mut scores = vec![0u8; w * h];
    let mut corners = Vec::new();
    let mut d = [0i16; 16];
    for y in 3..h - 3 {
        for x in 3..w - 3 {
            let c = y * w + x;
            let p = data[c] as i16;
            let at = |k: usize| data[(c as isize + offsets[k]) as usize] as i16;
            // Any 9-arc contains two consecutive compass pixels (0, 4, 8, 12).
            let compass = [at(0), at(4), at(8), at(12)];
            let nb = compass.iter().filter(|&&v| v > p + t).count();
            let nd = compass.iter().filter(|&&v| v < p - t).count();
            if nb < 2 && nd < 2 {
                continue;
            }
            let (mut bright, mut dark) = (0u16, 0u16);
            for k in 0..16 {
                let v = at(k);
                d[k] = v - p;
                if v > p + t {
                    bright |= 1 << k;
                } else if v < p - t {
                    dark |= 1 << k;
                }
            }
            if has_arc9(bright) || has_arc9(dark) {
                // A corner scores at least t (its arc passes t), so never 0 for t ≥ 1.
                let s = score(&d).max(1);
                scores[c] = s;
                corners.push(FastCorner { x, y, score: s });
            }
        }
    }
    if !options.nonmax_suppression {
        return corners;
    }
    corners
        .into_iter()
        .filter(|k| {
            let s = k.score;
            let c = k.y * w + k.x;
            [
                c - w - 1,
                c - w,
                c - w + 1,
                c - 1,
                c + 1,
                c + w - 1,
                c + w,
                c + w + 1,
            ]
            .iter()
            .all(|&n| scores[n] < s)
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Brute-force reference: the definition, every arc, every pixel.
    fn is_corner(img: &GrayImage, x: usize, y: usize, t: i16) -> bool {
        let p = img.get(x, y).unwrap() as i16;
        let v: Vec<i16> = CIRCLE
            .iter()
            .map(|&(dx, dy)| {
                img.get((x as isize + dx) as usize, (y as isize + dy) as usize)
                    .unwrap() as i16
            })
            .collect();
        (0..16).any(|s| (0..9).all(|k| v[(s + k) % 16] > p + t))
            || (0..16).any(|s| (0..9).all(|k| v[(s + k) % 16] < p - t))
    }

    fn noise_image(w: usize, h: usize, seed: u64) -> GrayImage {
        let mut s = seed;
        let data = (0..w * h)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (s >> 56) as u8
            })
            .collect();
        GrayImage::from_raw(w, h, data).unwrap()
    }

    #[test]
    fn detection_matches_the_definition() {
        let img = noise_image(40, 30, 3);
        let opts = FastOptions {
            threshold: 30,
            nonmax_suppression: false,
        };
        let got: Vec<(usize, usize)> = fast9(&img, &opts).iter().map(|k| (k.x, k.y)).collect();
        let mut want = Vec::new();
        for y in 3..27 {
            for x in 3..37 {
                if is_corner(&img, x, y, 30) {
                    want.push((x, y));
                }
            }
        }
        assert!(!want.is_empty());
        assert_eq!(got, want);
        // The score is the largest threshold that keeps the corner.
        for k in fast9(&img, &opts) {
            assert!(is_corner(&img, k.x, k.y, k.score as i16));
            assert!(!is_corner(&img, k.x, k.y, k.score as i16 + 1));
        }
    }

    #[test]
    fn square_corner_is_found_once_with_suppression() {
        // A bright square on a dark background, brighter towards its corner (so that the
        // scores differ: equal scores suppress each other, as in OpenCV): FAST fires there.
        let mut img = GrayImage::new(40, 40);
        for y in 15..40 {
            for x in 15..40 {
                img.data_mut()[y * 40 + x] = (230 - (x - 15) - (y - 15)) as u8;
            }
        }
        let all = fast9(
            &img,
            &FastOptions {
                threshold: 20,
                nonmax_suppression: false,
            },
        );
        let nms = fast9(&img, &FastOptions::default());
        assert!(!all.is_empty());
        assert!(nms.len() <= all.len());
        assert!(nms
            .iter()
            .all(|k| k.x.abs_diff(15) <= 2 && k.y.abs_diff(15) <= 2));
        assert!(!nms.is_empty());
        // No two suppressed corners are 8-neighbours.
        for a in &nms {
            for b in &nms {
                if a != b {
                    assert!(a.x.abs_diff(b.x) > 1 || a.y.abs_diff(b.y) > 1);
                }
            }
        }
        assert!(fast9(&GrayImage::new(6, 6), &FastOptions::default()).is_empty());
    }
}
