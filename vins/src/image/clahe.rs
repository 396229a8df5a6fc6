//! Contrast-limited adaptive histogram equalisation (OpenCV `createCLAHE` semantics).

use super::{reflect101, GrayImage};
use serde::{Deserialize, Serialize};

/// Options of [`clahe`] (VINS-Mono's `EQUALIZE` uses clip 3, 8×8 tiles).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClaheOptions {
    /// Clip limit relative to a flat histogram (`clip = max(1, limit·tile_area/256)`).
    pub clip_limit: f64,
    /// Tiles `[columns, rows]`.
    pub tiles: [usize; 2],
}

impl Default for ClaheOptions {
    fn default() -> Self {
        Self {
            clip_limit: 3.0,
            tiles: [8, 8],
        }
    }
}

/// CLAHE as OpenCV: the image is padded (reflect-101) to a multiple of the tile grid, each
/// tile's histogram is clipped at `clip` and the excess redistributed uniformly (remainder
/// spread with a stride), each tile's lookup table is `LUT(v) = sat(cdf(v)·255/area)`, and
/// every pixel blends the LUTs of the four nearest tile centres bilinearly.
pub fn clahe(img: &GrayImage, options: &ClaheOptions) -> GrayImage {
    let (w, h) = (img.width(), img.height());
    let tx = options.tiles[0].max(1);
    let ty = options.tiles[1].max(1);
    if w == 0 || h == 0 {
        return img.clone();
    }
    let tw = w.div_ceil(tx);
    let th = h.div_ceil(ty);
    let area = (tw * th) as f64;
    let clip = if options.clip_limit > 0.0 {
        ((options.clip_limit * area / 256.0) as usize).max(1)
    } else {
        usize::MAX
    };
    let lut_scale = 255.0 / area;
    let mut luts = vec![0u8; tx * ty * 256];
    let data = img.data();
    for j in 0..ty {
        for i in 0..tx {
            let mut hist = [0usize; 256];
            for y in j * th..(j + 1) * th {
                let yy = reflect101(y as isize, h);
                let row = &data[yy * w..(yy + 1) * w];
                let (x0, x1) = (i * tw, (i + 1) * tw);
                if x1 <= w {
                    for &v in &row[x0..x1] {
                        hist[v as usize] += 1;
                    }
                } else {
                    for x in x0..x1 {
                        hist[row[reflect101(x as isize, w)] as usize] += 1;
                    }
                }
            }
            if clip != usize::MAX {
                let mut clipped = 0usize;
                for c in hist.iter_mut() {
                    if *c > clip {
                        clipped += *c - clip;
                        *c = clip;
                    }
                }
                let batch = clipped / 256;
                let residual = clipped - batch * 256;
                for c in hist.iter_mut() {
                    *c += batch;
                }
                if let Some(step) = 256usize.checked_div(residual) {
                    let step = step.max(1);
                    let mut k = 0;
                    let mut left = residual;
                    while k < 256 && left > 0 {
                        hist[k] += 1;
                        k += step;
                        left -= 1;
                    }
                }
            }
            let lut = &mut luts[(j * tx + i) * 256..(j * tx + i + 1) * 256];
            let mut sum = 0usize;
            for (v, l) in lut.iter_mut().enumerate() {
                sum += hist[v];
                *l = (sum as f64 * lut_scale).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    // Per-column tile indices and weights.
    let inv_tw = 1.0 / tw as f32;
    let inv_th = 1.0 / th as f32;
    let cols: Vec<(usize, usize, f32)> = (0..w)
        .map(|x| {
            let txf = x as f32 * inv_tw - 0.5;
            let t1 = txf.floor() as isize;
            let xa = txf - t1 as f32;
            let a = t1.max(0) as usize;
            let b = ((t1 + 1) as usize).min(tx - 1);
            (a, b, xa)
        })
        .collect();
    let mut out = GrayImage::new(w, h);
    for y in 0..h {
        let tyf = y as f32 * inv_th - 0.5;
        let t1 = tyf.floor() as isize;
        let ya = tyf - t1 as f32;
        let r1 = t1.max(0) as usize;
        let r2 = ((t1 + 1) as usize).min(ty - 1);
        let row = img.row(y);
        let dst = &mut out.data_mut()[y * w..(y + 1) * w];
        for x in 0..w {
            let v = row[x] as usize;
            let (c1, c2, xa) = cols[x];
            let l = |r: usize, c: usize| luts[(r * tx + c) * 256 + v] as f32;
            let top = l(r1, c1) * (1.0 - xa) + l(r1, c2) * xa;
            let bot = l(r2, c1) * (1.0 - xa) + l(r2, c2) * xa;
            dst[x] = (top * (1.0 - ya) + bot * ya).round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn clahe_stretches_low_contrast_and_keeps_order() {
        let (w, h) = (256, 128);
        let data: Vec<u8> = (0..w * h).map(|i| 100 + ((i % w) / 8) as u8).collect();
        let img = GrayImage::from_raw(w, h, data).unwrap();
        let out = clahe(&img, &ClaheOptions::default());
        let row = out.row(60);
        let span = row.iter().max().unwrap() - row.iter().min().unwrap();
        // The input spans 31 grey levels along a row.
        assert!(span > 35, "contrast not increased: {span}");
        // Non-decreasing along the ramp.
        for x in 1..w {
            assert!(row[x] + 1 >= row[x - 1], "{x}: {} {}", row[x - 1], row[x]);
        }
        // A constant image stays (nearly) constant.
        let flat = GrayImage::from_raw(w, h, vec![77; w * h]).unwrap();
        let o = clahe(&flat, &ClaheOptions::default());
        let (mn, mx) = (
            o.data().iter().min().unwrap(),
            o.data().iter().max().unwrap(),
        );
        assert!(mx - mn <= 1);
    }
}
