//! A textured-room renderer with exact ground truth, for front-end and end-to-end tests.
//!
//! The scene is an axis-aligned room (seen from inside) with axis-aligned boxes in it; every
//! face carries a real image as texture (mirrored-repeat, `texel_size` metres per texel,
//! trilinear mip-mapping against aliasing). An image is rendered by casting the ray of every
//! pixel (`T_wc · lift(uv)`, any [`crate::camera`] model) and sampling the texture at the hit;
//! per 16 × 16 pixel tile the boxes outside the tile's bounding cone are skipped (exact: the
//! image is the same as intersecting every box). The bearings are cached per camera
//! ([`RayTable`], one array per component); per pose the room and box slabs are taken
//! relative to the camera centre once, the pixels of a tile row run scanline by scanline
//! (coherent texture reads), and each tile's span of a scanline is cast lane-wise (the room
//! exit for all its pixels, then one box at a time: branch-free selects that vectorise),
//! then textured. The level of detail uses a polynomial `log₂` (to ~1e-7, see
//! `log2_above_one`) instead of libm's; everything else is the arithmetic of the exact ray
//! cast in `f32`. Nothing is allocated per pixel.
//! [`Scene::raycast`] gives the exact 3-D point behind any pixel, so the true position of a
//! tracked point in any later image is its projection ([`exact_track`]).
//!
//! [`trajectory`] turns a ground-truth pose file into a smooth trajectory with analytic
//! velocity, acceleration and body rate, from which [`synthesize_sequence`] draws IMU samples
//! with EuRoC noise and bias random walk; [`write_rendered_euroc`] writes an ASL folder.

mod euroc_camera;
pub mod trajectory;

pub use euroc_camera::euroc_cam0;
pub use trajectory::{synthesize_sequence, PoseSpline, SynthesisOptions};

use std::path::Path;

use factorgraph::lie::Se3;
use nalgebra::{Vector2, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, CameraModel};
use crate::dataset::{write_euroc, DatasetError, Sequence};
use crate::image::{pyr_down, GrayImage, PlaneF32};

/// A mip-mapped texture (level 0 = the image, each level `pyrDown` of the previous).
///
/// Level 0 keeps the image's 8-bit grey levels (exact, a quarter of the memory traffic of
/// `f32` for the level most samples read); the coarser levels are `f32`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Texture {
    base: Vec<u8>,
    /// Per level its size and period constants; level 0's texels are in `base`.
    levels: Vec<MipLevel>,
}

/// One mip level: `w × h` texels and `0.5/w`, `0.5/h` (the reciprocal of the mirrored
/// period `2w`, `2h`), computed once instead of per sample.
#[derive(Debug, Clone, PartialEq, Default)]
struct MipLevel {
    w: usize,
    h: usize,
    half_inv_w: f32,
    half_inv_h: f32,
    period_w: f32,
    period_h: f32,
    texels: Vec<f32>,
}

/// `2⁻ˡ` for the mip levels (exact powers of two).
const LEVEL_SCALE: [f32; 9] = [
    1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.015625, 0.0078125, 0.00390625,
];

#[inline]
fn mirror(i: i64, n: usize) -> usize {
    let n = n as i64;
    if (0..n).contains(&i) {
        return i as usize;
    }
    if (n..2 * n).contains(&i) {
        return (2 * n - 1 - i) as usize;
    }
    let p = i.rem_euclid(2 * n);
    (if p < n { p } else { 2 * n - 1 - p }) as usize
}

/// `x − ⌊x / p⌋·p` with `q = x / p` given as `x · (1/p)`: the coordinate reduced to one
/// period `[0, p)` of the mirrored repeat (`x` itself when it is already there).
#[inline(always)]
fn reduce(x: f32, inv_p: f32, p: f32) -> f32 {
    let q = x * inv_p;
    if (0.0..1.0).contains(&q) {
        x
    } else {
        x - q.floor() * p
    }
}

/// Bilinear sample of level `l`'s texel grid `d` (mirrored repeat) at `(u, v)`.
#[inline(always)]
fn bilinear<T: Copy + Into<f32>>(l: &MipLevel, d: &[T], u: f32, v: f32) -> f32 {
    let (w, h) = (l.w, l.h);
    if w == 0 || h == 0 {
        return 0.0;
    }
    let u = reduce(u, l.half_inv_w, l.period_w);
    let v = reduce(v, l.half_inv_h, l.period_h);
    let (uf, vf) = (u.floor(), v.floor());
    let (a, b) = (u - uf, v - vf);
    let (x0, y0) = (uf as i64, vf as i64);
    // Inside one copy (the common case) the mirror is the identity.
    let (xa, xb) = if x0 >= 0 && x0 + 1 < w as i64 {
        (x0 as usize, x0 as usize + 1)
    } else {
        (mirror(x0, w), mirror(x0 + 1, w))
    };
    let (ya, yb) = if y0 >= 0 && y0 + 1 < h as i64 {
        (y0 as usize * w, (y0 as usize + 1) * w)
    } else {
        (mirror(y0, h) * w, mirror(y0 + 1, h) * w)
    };
    let f = |i: usize| -> f32 { d.get(i).map_or(0.0, |&x| x.into()) };
    (1.0 - b) * ((1.0 - a) * f(ya + xa) + a * f(ya + xb))
        + b * ((1.0 - a) * f(yb + xa) + a * f(yb + xb))
}

/// `log₂ x` for `x > 1` (finite), to about `1e-7`: `x = 2ᵉ m` with `m ∈ [√½, √2)`,
/// `log₂ m = (2/ln 2)·atanh(s)`, `s = (m − 1)/(m + 1)`, by its series up to `s⁷`
/// (`|s| ≤ 0.172`, next term below `5e-8`). Replaces `f32::log2` (a libm call, 12 % of the
/// render time) in the renderer's level of detail.
#[inline(always)]
fn log2_above_one(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    if m > std::f32::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    e as f32 + s * (2.885_39 + s2 * (0.961_796_7 + s2 * (0.577_078 + s2 * 0.412_198_6)))
}

impl Texture {
    /// A texture from an image, with mip levels down to 16 px.
    pub fn from_gray(img: &GrayImage) -> Self {
        let mut levels = Vec::new();
        let base: Vec<u8> = (0..img.height())
            .flat_map(|y| img.row(y).iter().copied())
            .collect();
        let mut plane = PlaneF32::from_gray(img, 2);
        loop {
            let (w, h) = (plane.width(), plane.height());
            let mut texels = Vec::new();
            if !levels.is_empty() {
                texels.reserve(w * h);
                for y in 0..h {
                    texels.extend_from_slice(&plane.row_padded(y as isize)[2..2 + w]);
                }
            }
            levels.push(MipLevel {
                w,
                h,
                half_inv_w: 0.5 / w as f32,
                half_inv_h: 0.5 / h as f32,
                period_w: 2.0 * w as f32,
                period_h: 2.0 * h as f32,
                texels,
            });
            if w < 32 || h < 32 || levels.len() >= 8 {
                break;
            }
            plane = pyr_down(&plane, 2);
        }
        Self { base, levels }
    }

    #[inline(always)]
    fn bilinear(&self, level: usize, u: f32, v: f32) -> f32 {
        let Some(l) = self.levels.get(level) else {
            return 0.0;
        };
        if level == 0 {
            bilinear(l, &self.base, u, v)
        } else {
            bilinear(l, &l.texels, u, v)
        }
    }

    /// Trilinear sample at level-0 texel coordinates `(u, v)` (texel centres at integers)
    /// with level of detail `lod ≥ 0` (log₂ of the texel footprint of one pixel).
    #[inline]
    pub fn sample(&self, u: f32, v: f32, lod: f32) -> f32 {
        if self.levels.is_empty() {
            return 0.0;
        }
        let max = (self.levels.len() - 1) as f32;
        let lod = lod.clamp(0.0, max);
        let l0 = lod.floor() as usize;
        let f = lod - l0 as f32;
        // Level l texel centre k sits at level-0 coordinate 2ˡ k (pyrDown keeps even samples).
        let s0 = LEVEL_SCALE[l0.min(LEVEL_SCALE.len() - 1)];
        let v0 = self.bilinear(l0, u * s0, v * s0);
        if f <= 1e-3 || l0 + 1 >= self.levels.len() {
            return v0;
        }
        let s1 = s0 * 0.5;
        let v1 = self.bilinear(l0 + 1, u * s1, v * s1);
        v0 + f * (v1 - v0)
    }
}

/// Lanes of the renderer's span loop (one tile's pixels of one scanline).
const LANES: usize = TILE;

/// `(w, h, 0.5/w, 0.5/h, 2w, 2h)` of level `l` of `texture` as lane values; zeros (a
/// sample of 0) when the level does not exist.
#[inline(always)]
fn level_constants(texture: &Texture, l: usize) -> (i32, i32, f32, f32, f32, f32) {
    match texture.levels.get(l) {
        Some(m) if m.w > 0 && m.h > 0 && m.w < (1 << 30) && m.h < (1 << 30) => (
            m.w as i32,
            m.h as i32,
            m.half_inv_w,
            m.half_inv_h,
            m.period_w,
            m.period_h,
        ),
        _ => (0, 0, 0.0, 0.0, 0.0, 0.0),
    }
}

/// Texel `i` of level `l` (level 0 from the 8-bit base); 0 outside.
#[inline(always)]
fn texel(texture: &Texture, l: usize, i: usize) -> f32 {
    if l == 0 {
        texture.base.get(i).map_or(0.0, |&x| x as f32)
    } else {
        texture
            .levels
            .get(l)
            .and_then(|m| m.texels.get(i))
            .copied()
            .unwrap_or(0.0)
    }
}

/// [`bilinear`] for the lanes where `active`: level `level[i]` of `textures[tex[i]]` at
/// `(u[i], v[i])` (level-`l` texel coordinates), into `out`. The arithmetic (period
/// reduction, floor, mirror, weights, blend) runs lane-wise over fixed-size arrays so that it
/// vectorises; only the four texel loads per lane are scalar. The values are those of
/// [`bilinear`] (the same operations in the same order).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn bilinear_lanes(
    textures: &[&Texture; LANES],
    level: &[u32; LANES],
    active: &[bool; LANES],
    u: &[f32; LANES],
    v: &[f32; LANES],
    out: &mut [f32; LANES],
) {
    let mut w = [0i32; LANES];
    let mut h = [0i32; LANES];
    let mut hiw = [0f32; LANES];
    let mut hih = [0f32; LANES];
    let mut pw = [0f32; LANES];
    let mut ph = [0f32; LANES];
    for i in 0..LANES {
        if active[i] {
            (w[i], h[i], hiw[i], hih[i], pw[i], ph[i]) =
                level_constants(textures[i], level[i] as usize);
        }
    }
    let mut a = [0f32; LANES];
    let mut b = [0f32; LANES];
    let mut x = [[0i32; 2]; LANES];
    let mut y = [[0i32; 2]; LANES];
    let mut odd = [false; LANES];
    for i in 0..LANES {
        let uu = reduce(u[i], hiw[i], pw[i]);
        let vv = reduce(v[i], hih[i], ph[i]);
        let (uf, vf) = (uu.floor(), vv.floor());
        a[i] = uu - uf;
        b[i] = vv - vf;
        // Inside one period [0, 2n) the mirror is `k` or `2n − 1 − k`; anything else (the
        // upper neighbour at 2n, non-finite input) takes the general `mirror` below.
        let (x0, y0) = (uf as i32, vf as i32);
        let m = |k: i32, n: i32| {
            if k < n {
                k
            } else {
                (2 * n - 1).wrapping_sub(k)
            }
        };
        x[i] = [m(x0, w[i]), m(x0.wrapping_add(1), w[i])];
        y[i] = [m(y0, h[i]), m(y0.wrapping_add(1), h[i])];
        let inside = |k: i32, n: i32| k >= 0 && k < 2 * n;
        odd[i] = !(inside(x0, w[i])
            && inside(x0.wrapping_add(1), w[i])
            && inside(y0, h[i])
            && inside(y0.wrapping_add(1), h[i]));
    }
    let mut f = [[0f32; 4]; LANES];
    for i in 0..LANES {
        if !active[i] || w[i] == 0 || h[i] == 0 {
            continue;
        }
        let (wi, hi) = (w[i] as usize, h[i] as usize);
        let (xa, xb, ya, yb) = if odd[i] {
            let uu = reduce(u[i], hiw[i], pw[i]);
            let vv = reduce(v[i], hih[i], ph[i]);
            let (x0, y0) = (uu.floor() as i64, vv.floor() as i64);
            (
                mirror(x0, wi),
                mirror(x0 + 1, wi),
                mirror(y0, hi),
                mirror(y0 + 1, hi),
            )
        } else {
            (
                x[i][0] as usize,
                x[i][1] as usize,
                y[i][0] as usize,
                y[i][1] as usize,
            )
        };
        let (t, l) = (textures[i], level[i] as usize);
        f[i] = [
            texel(t, l, ya * wi + xa),
            texel(t, l, ya * wi + xb),
            texel(t, l, yb * wi + xa),
            texel(t, l, yb * wi + xb),
        ];
    }
    for i in 0..LANES {
        let (a, b, f) = (a[i], b[i], f[i]);
        out[i] = (1.0 - b) * ((1.0 - a) * f[0] + a * f[1]) + b * ((1.0 - a) * f[2] + a * f[3]);
    }
}

/// [`bilinear`] of level `level` of `texture` at `(u[i], v[i])` for the lanes where
/// `active` (0 elsewhere), the level looked up once.
#[inline(always)]
fn bilinear_uniform(
    texture: &Texture,
    level: usize,
    active: &[bool; LANES],
    u: &[f32; LANES],
    v: &[f32; LANES],
    out: &mut [f32; LANES],
) {
    let Some(l) = texture.levels.get(level) else {
        *out = [0.0; LANES];
        return;
    };
    if level == 0 {
        for i in 0..LANES {
            out[i] = if active[i] {
                bilinear(l, &texture.base, u[i], v[i])
            } else {
                0.0
            };
        }
    } else {
        for i in 0..LANES {
            out[i] = if active[i] {
                bilinear(l, &l.texels, u[i], v[i])
            } else {
                0.0
            };
        }
    }
}

/// [`Texture::sample`] lane-wise: lane `i` samples `textures[i]` at `(u[i], v[i])` with
/// level of detail `lod[i]` where `active[i]`, into `out` (the same values as
/// [`Texture::sample`]).
fn sample_lanes(
    textures: &[&Texture; LANES],
    active: &[bool; LANES],
    u: &[f32; LANES],
    v: &[f32; LANES],
    lod: &[f32; LANES],
    out: &mut [f32; LANES],
) {
    let mut levels = [0u32; LANES];
    let mut live = *active;
    for i in 0..LANES {
        levels[i] = textures[i].levels.len() as u32;
        live[i] &= levels[i] > 0;
    }
    let mut l0 = [0u32; LANES];
    let mut frac = [0f32; LANES];
    let mut u0 = [0f32; LANES];
    let mut v0 = [0f32; LANES];
    let mut u1 = [0f32; LANES];
    let mut v1 = [0f32; LANES];
    let mut second = [false; LANES];
    for i in 0..LANES {
        let max = levels[i].saturating_sub(1) as f32;
        let lod = lod[i].clamp(0.0, max);
        let l = lod.floor() as u32;
        l0[i] = l;
        frac[i] = lod - l as f32;
        let s0 = LEVEL_SCALE[(l as usize).min(LEVEL_SCALE.len() - 1)];
        u0[i] = u[i] * s0;
        v0[i] = v[i] * s0;
        let s1 = s0 * 0.5;
        u1[i] = u[i] * s1;
        v1[i] = v[i] * s1;
        second[i] = live[i] && !(frac[i] <= 1e-3 || l + 1 >= levels[i]);
    }
    let mut first = [0f32; LANES];
    let mut next = [0f32; LANES];
    // The common case: every live lane on one texture and one level pair (one face, a slowly
    // varying level of detail). The level is then looked up once and each lane takes the
    // scalar `bilinear` (the same values as `bilinear_lanes`).
    let lead = live.iter().position(|&l| l);
    let uniform = lead.is_some_and(|k| {
        (0..LANES).all(|i| !live[i] || (std::ptr::eq(textures[i], textures[k]) && l0[i] == l0[k]))
    });
    match lead.filter(|_| uniform) {
        Some(k) => {
            let (t, l) = (textures[k], l0[k] as usize);
            bilinear_uniform(t, l, &live, &u0, &v0, &mut first);
            if second.iter().any(|&s| s) {
                bilinear_uniform(t, l + 1, &second, &u1, &v1, &mut next);
            }
        }
        None => {
            bilinear_lanes(textures, &l0, &live, &u0, &v0, &mut first);
            if second.iter().any(|&s| s) {
                let l1 = l0.map(|l| l + 1);
                bilinear_lanes(textures, &l1, &second, &u1, &v1, &mut next);
            }
        }
    }
    for i in 0..LANES {
        let s = if second[i] {
            first[i] + frac[i] * (next[i] - first[i])
        } else {
            first[i]
        };
        out[i] = if live[i] { s } else { 0.0 };
    }
}

/// An axis-aligned box in the room.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SceneBox {
    /// Lower corner (m, world).
    pub min: [f64; 3],
    /// Upper corner (m, world).
    pub max: [f64; 3],
    /// Texture index.
    pub texture: usize,
}

/// A room with boxes; see the module docs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    /// Lower corner of the room (m, world).
    pub room_min: [f64; 3],
    /// Upper corner of the room (m, world).
    pub room_max: [f64; 3],
    /// Texture of each room face, `[−x, +x, −y, +y, −z, +z]`.
    pub room_textures: [usize; 6],
    /// Boxes.
    pub boxes: Vec<SceneBox>,
    /// Textures.
    pub textures: Vec<Texture>,
    /// Metres per texel.
    pub texel_size: f64,
}

/// A ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter (distance for a unit direction).
    pub t: f64,
    /// Hit point (world).
    pub point: Vector3<f64>,
    /// Face: `6·(box index + 1) + face` for boxes, `face` for the room (`face = 2·axis + side`).
    pub surface: usize,
}

impl Scene {
    /// A room enclosing `positions` with `margin` metres on every side (at least
    /// `min_size` across), textured with `images` in turn, with `num_boxes` boxes standing on
    /// the floor along the walls (placed by `seed`, away from the positions by `clearance`).
    pub fn room_around(
        positions: &[Vector3<f64>],
        images: &[GrayImage],
        margin: f64,
        num_boxes: usize,
        seed: u64,
    ) -> Self {
        use rand::Rng;
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in positions {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if positions.is_empty() {
            lo = Vector3::zeros();
            hi = Vector3::zeros();
        }
        let room_min = [
            lo.x - margin,
            lo.y - margin,
            (lo.z - margin).min(lo.z - 1.0),
        ];
        let room_max = [hi.x + margin, hi.y + margin, hi.z + margin.clamp(1.0, 2.0)];
        let textures: Vec<Texture> = images.iter().map(Texture::from_gray).collect();
        let nt = textures.len().max(1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut boxes = Vec::new();
        let clearance = 0.6;
        let mut tries = 0;
        while boxes.len() < num_boxes && tries < 200 * (num_boxes + 1) {
            tries += 1;
            let size = [
                rng.random_range(0.4..1.2),
                rng.random_range(0.4..1.2),
                rng.random_range(0.5..1.6),
            ];
            if room_max[0] - size[0] <= room_min[0] || room_max[1] - size[1] <= room_min[1] {
                break;
            }
            let x = rng.random_range(room_min[0]..room_max[0] - size[0]);
            let y = rng.random_range(room_min[1]..room_max[1] - size[1]);
            let bmin = [x, y, room_min[2]];
            let bmax = [x + size[0], y + size[1], room_min[2] + size[2]];
            let near = positions.iter().any(|p| {
                p.x > bmin[0] - clearance
                    && p.x < bmax[0] + clearance
                    && p.y > bmin[1] - clearance
                    && p.y < bmax[1] + clearance
                    && p.z < bmax[2] + clearance
            });
            if !near {
                boxes.push(SceneBox {
                    min: bmin,
                    max: bmax,
                    texture: (boxes.len() + 6) % nt,
                });
            }
        }
        Self {
            room_min,
            room_max,
            room_textures: [0, 1 % nt, 2 % nt, 3 % nt, 4 % nt, 5 % nt],
            boxes,
            textures,
            texel_size: 0.006,
        }
    }

    /// The first surface hit by the ray `o + t·d`, `t > 0` (exact, `f64`). `None` when the
    /// origin is outside the room or the ray escapes (degenerate direction).
    pub fn raycast(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        let o = [o.x, o.y, o.z];
        let d = [d.x, d.y, d.z];
        let (t, surface) = self.cast(o, d)?;
        Some(Hit {
            t,
            point: Vector3::new(o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]),
            surface,
        })
    }

    #[inline]
    fn cast<T: Float>(&self, o: [T; 3], d: [T; 3]) -> Option<(T, usize)> {
        self.cast_among(o, d, 0..self.boxes.len())
    }

    /// [`Scene::cast`] against the room and the boxes `candidates` only: the slabs are taken
    /// relative to the origin and [`first_hit`] does the rest (the renderer runs the same
    /// [`room_exit`] and [`slab_entry`] in `f32` on its prepared pose).
    #[inline]
    fn cast_among<T: Float>(
        &self,
        o: [T; 3],
        d: [T; 3],
        candidates: impl IntoIterator<Item = usize>,
    ) -> Option<(T, usize)> {
        let rel = |lo: &[f64; 3], hi: &[f64; 3]| -> ([T; 3], [T; 3]) {
            (
                std::array::from_fn(|a| T::from(lo[a]) - o[a]),
                std::array::from_fn(|a| T::from(hi[a]) - o[a]),
            )
        };
        let (room_lo, room_hi) = rel(&self.room_min, &self.room_max);
        if !(0..3).all(|a| room_lo[a] < T::ZERO && room_hi[a] > T::ZERO) {
            return None;
        }
        let boxes = candidates
            .into_iter()
            .filter_map(|k| self.boxes.get(k).map(|b| (k, rel(&b.min, &b.max))));
        first_hit(&room_lo, &room_hi, boxes, d)
    }

    /// The 8 corners of box `k` (world).
    fn box_corners(&self, k: usize) -> Option<[[f64; 3]; 8]> {
        let b = self.boxes.get(k)?;
        Some(std::array::from_fn(|i| {
            [
                if i & 1 == 0 { b.min[0] } else { b.max[0] },
                if i & 2 == 0 { b.min[1] } else { b.max[1] },
                if i & 4 == 0 { b.min[2] } else { b.max[2] },
            ]
        }))
    }
}

/// Minimal float abstraction so that rendering runs in `f32` and exact rays in `f64`.
trait Float:
    Copy
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
{
    const ZERO: Self;
    const ONE: Self;
    const INF: Self;
    const NEG_INF: Self;
    fn from(v: f64) -> Self;
}

impl Float for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const INF: Self = f32::INFINITY;
    const NEG_INF: Self = f32::NEG_INFINITY;
    fn from(v: f64) -> Self {
        v as f32
    }
}

impl Float for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const INF: Self = f64::INFINITY;
    const NEG_INF: Self = f64::NEG_INFINITY;
    fn from(v: f64) -> Self {
        v
    }
}

/// No surface (the ray was not lifted, or it escapes).
const NO_FACE: u32 = u32::MAX;

/// The room exit along `t·d` from an origin strictly inside the room whose faces are at
/// `room_lo < 0 < room_hi` (per axis, relative to the origin): the smallest
/// `t = (hi or lo)_a / d_a` over the axes with `d_a ≠ 0`, and its face `2·axis + side`;
/// `(∞, NO_FACE)` when `d = 0`. Written with selects so that it vectorises over pixels.
#[inline(always)]
fn room_exit<T: Float>(room_lo: &[T; 3], room_hi: &[T; 3], d: [T; 3]) -> (T, u32) {
    let mut best = T::INF;
    let mut face = NO_FACE;
    for a in 0..3 {
        let positive = d[a] > T::ZERO;
        let num = if positive { room_hi[a] } else { room_lo[a] };
        let t = if d[a] != T::ZERO { num / d[a] } else { T::INF };
        let closer = t < best;
        best = if closer { t } else { best };
        let f = 2 * a as u32 + u32::from(positive);
        face = if closer { f } else { face };
    }
    (best, face)
}

/// The slab test of a box `[lo, hi]` (relative to the ray origin) along `t·d`, with
/// `inv = 1/d`: `t_near = max_a min(t₀, t₁)`, `t_far = min_a max(t₀, t₁)`,
/// `t₀,₁ = (lo, hi)_a / d_a` (an axis with `d_a = 0` only checks that the origin is inside
/// its slab). Returns `t_near`, the entry face `2·axis + (t₀ > t₁)`, and whether the ray
/// enters the box ahead (`t_near ≤ t_far`, `t_near > 0`). Select-only, as [`room_exit`].
#[inline(always)]
fn slab_entry<T: Float>(lo: &[T; 3], hi: &[T; 3], d: [T; 3], inv: [T; 3]) -> (T, u32, bool) {
    let mut t_near = T::NEG_INF;
    let mut t_far = T::INF;
    let mut near_face = 0u32;
    let mut miss = false;
    for a in 0..3 {
        let zero = d[a] == T::ZERO;
        miss |= zero && (lo[a] > T::ZERO || hi[a] < T::ZERO);
        let (t0, t1) = (lo[a] * inv[a], hi[a] * inv[a]);
        let ordered = t0 < t1;
        let tn = if zero {
            T::NEG_INF
        } else if ordered {
            t0
        } else {
            t1
        };
        let tf = if zero {
            T::INF
        } else if ordered {
            t1
        } else {
            t0
        };
        let f = 2 * a as u32 + u32::from(!ordered);
        let nearer = tn > t_near;
        t_near = if nearer { tn } else { t_near };
        near_face = if nearer { f } else { near_face };
        t_far = if tf < t_far { tf } else { t_far };
    }
    (
        t_near,
        near_face,
        !miss && t_near <= t_far && t_near > T::ZERO,
    )
}

/// The first surface along the ray `t·d`, `t > 0`, from an origin strictly inside the room
/// (faces at `room_lo < 0 < room_hi`, relative to the origin), among the boxes
/// `(k, (min − o, max − o))`: the room exit ([`room_exit`]), then every box's
/// [`slab_entry`], kept when it is nearer. Returns `t` and the surface (`2·axis + side` for
/// the room, `6·(k + 1) + face` for box `k`); `None` when `d = 0`. The exact `f64` ray cast
/// uses it directly; the renderer runs the same two tests lane-wise over a span of pixels.
#[inline]
fn first_hit<T: Float>(
    room_lo: &[T; 3],
    room_hi: &[T; 3],
    boxes: impl IntoIterator<Item = (usize, ([T; 3], [T; 3]))>,
    d: [T; 3],
) -> Option<(T, usize)> {
    let (mut best, mut face) = room_exit(room_lo, room_hi, d);
    if face == NO_FACE {
        return None;
    }
    let mut boxes = boxes.into_iter().peekable();
    if boxes.peek().is_none() {
        return Some((best, face as usize));
    }
    let inv = [T::ONE / d[0], T::ONE / d[1], T::ONE / d[2]];
    for (k, (lo, hi)) in boxes {
        let (t, f, ahead) = slab_entry(&lo, &hi, d, inv);
        if ahead && t < best {
            best = t;
            face = 6 * (k as u32 + 1) + f;
        }
    }
    Some((best, face as usize))
}

/// Side of the square pixel tiles over which the renderer culls boxes (px).
const TILE: usize = 16;

/// Margin by which a tile's bounding cone is widened (px), so that it contains every pixel
/// ray of the tile also under lens distortion (the rays bend by far less over a tile).
const TILE_MARGIN: f64 = 2.0;

/// The unit bearing of every pixel of a camera (`lift`), row-major; `[0, 0, 0]` where the
/// model cannot lift the pixel. Computed once per camera, with the bounding cone of every
/// `16 × 16` tile (four planes through the centre, inward normals, camera frame) that the
/// renderer uses to skip the boxes a tile cannot see.
#[derive(Debug, Clone, PartialEq)]
pub struct RayTable {
    width: usize,
    height: usize,
    /// The bearings' components, row-major, one vector each (the span loop reads them as
    /// lanes).
    rays: [Vec<f32>; 3],
    pixel_angle: f32,
    tiles_x: usize,
    /// Per tile, the inward normals of its cone's side planes; `None` when a corner could not
    /// be lifted (every box is then intersected).
    cones: Vec<Option<[[f64; 3]; 4]>>,
}

fn lift_unit(camera: &Camera, x: f64, y: f64) -> Option<Vector3<f64>> {
    camera
        .lift(&Vector2::new(x, y))
        .map(|b| b.normalize())
        .ok()
        .filter(|b| b.iter().all(|v| v.is_finite()))
}

/// The inward side-plane normals of the cone through the rays of the corners of a pixel
/// rectangle, `None` when a corner cannot be lifted or the cone is degenerate.
fn tile_cone(camera: &Camera, x0: f64, y0: f64, x1: f64, y1: f64) -> Option<[[f64; 3]; 4]> {
    let c = [
        lift_unit(camera, x0, y0)?,
        lift_unit(camera, x1, y0)?,
        lift_unit(camera, x1, y1)?,
        lift_unit(camera, x0, y1)?,
    ];
    let centre = lift_unit(camera, 0.5 * (x0 + x1), 0.5 * (y0 + y1))?;
    let mut planes = [[0.0; 3]; 4];
    for i in 0..4 {
        let mut n = c[i].cross(&c[(i + 1) % 4]);
        let len = n.norm();
        if !(len > 1e-12) {
            return None;
        }
        n /= len;
        if n.dot(&centre) < 0.0 {
            n = -n;
        }
        // Every corner must be inside the other planes (a convex cone).
        if c.iter().any(|ci| n.dot(ci) < -1e-9) {
            return None;
        }
        planes[i] = [n.x, n.y, n.z];
    }
    Some(planes)
}

impl RayTable {
    /// The bearings of `camera`'s pixels.
    pub fn new(camera: &Camera) -> Self {
        let (w, h) = camera.image_size();
        let (w, h) = (w as usize, h as usize);
        let mut rays: [Vec<f32>; 3] = std::array::from_fn(|_| Vec::with_capacity(w * h));
        for y in 0..h {
            for x in 0..w {
                let b = lift_unit(camera, x as f64, y as f64);
                let b = b.map_or([0.0; 3], |b| [b.x as f32, b.y as f32, b.z as f32]);
                for (r, c) in rays.iter_mut().zip(b) {
                    r.push(c);
                }
            }
        }
        let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let mut cones = Vec::with_capacity(tiles_x * tiles_y);
        for ty in 0..tiles_y {
            for tx in 0..tiles_x {
                let x0 = (tx * TILE) as f64 - TILE_MARGIN;
                let y0 = (ty * TILE) as f64 - TILE_MARGIN;
                let x1 = ((tx * TILE + TILE).min(w) - 1) as f64 + TILE_MARGIN;
                let y1 = ((ty * TILE + TILE).min(h) - 1) as f64 + TILE_MARGIN;
                cones.push(tile_cone(camera, x0, y0, x1, y1));
            }
        }
        Self {
            width: w,
            height: h,
            rays,
            pixel_angle: (1.0 / camera.mean_focal_length()) as f32,
            tiles_x,
            cones,
        }
    }
}

/// Photometric options of [`render_image`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RenderOptions {
    /// Gain on the texture intensity (exposure).
    pub gain: f64,
    /// Gaussian pixel noise (grey levels, σ).
    pub noise_sigma: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Render the tile rows in parallel (rayon); the image is the same either way.
    pub parallel: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            gain: 1.0,
            noise_sigma: 0.0,
            seed: 0,
            parallel: false,
        }
    }
}

/// Reusable buffers of [`render_image_into`] (no allocation per frame once sized).
#[derive(Debug, Clone, Default)]
pub struct RenderWorkspace {
    acc: Vec<f32>,
}

/// The texturing constants of one surface, in `f32`: texture, the face's in-plane axes
/// `(u, v)` and normal axis, its texture origin, the per-face phase offset (so that equal
/// textures do not repeat in phase) and the brightness factor (so that box silhouettes show).
#[derive(Debug, Clone, Copy)]
struct SurfaceShading {
    texture: usize,
    ua: usize,
    va: usize,
    axis: usize,
    origin_u: f32,
    origin_v: f32,
    offset: f32,
    shade: f32,
}

/// One camera pose prepared for the tile loop: `R_wc` and the origin in `f32`, the room and
/// box slabs relative to the origin, the surface table, and the box corners in the camera
/// frame (for the tile cones).
struct PreparedPose {
    r: [[f32; 3]; 3],
    o: [f32; 3],
    /// The origin is strictly inside the room (otherwise every ray misses).
    inside: bool,
    /// `room_min − o`, `room_max − o` per axis (`f32`).
    room_lo: [f32; 3],
    room_hi: [f32; 3],
    /// Per box, `min − o`, `max − o` per axis (`f32`).
    slabs: Vec<([f32; 3], [f32; 3])>,
    /// Indexed by surface (`face` for the room, `6·(box + 1) + face` for boxes).
    surfaces: Vec<SurfaceShading>,
    inv_texel: f32,
    texel_size: f32,
    corners_c: Vec<[[f64; 3]; 8]>,
}

fn surface_shading(scene: &Scene, surface: usize) -> SurfaceShading {
    let (texture, axis, origin) = if surface < 6 {
        (scene.room_textures[surface], surface / 2, &scene.room_min)
    } else {
        let b = &scene.boxes[surface / 6 - 1];
        (b.texture, (surface % 6) / 2, &b.min)
    };
    let (ua, va) = match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    SurfaceShading {
        texture,
        ua,
        va,
        axis,
        origin_u: origin[ua] as f32,
        origin_v: origin[va] as f32,
        offset: (surface * 211 % 997) as f64 as f32,
        shade: 0.85 + 0.05 * (surface % 5) as f32,
    }
}

fn prepare(scene: &Scene, pose: &Se3) -> PreparedPose {
    let rm = pose.rotation_matrix();
    let r: [[f32; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| rm[(i, j)] as f32));
    let o = [
        pose.translation.x as f32,
        pose.translation.y as f32,
        pose.translation.z as f32,
    ];
    let lo: [f32; 3] = std::array::from_fn(|a| scene.room_min[a] as f32);
    let hi: [f32; 3] = std::array::from_fn(|a| scene.room_max[a] as f32);
    let inside = (0..3).all(|a| o[a] > lo[a] && o[a] < hi[a]);
    let slabs = scene
        .boxes
        .iter()
        .map(|b| {
            (
                std::array::from_fn(|a| b.min[a] as f32 - o[a]),
                std::array::from_fn(|a| b.max[a] as f32 - o[a]),
            )
        })
        .collect();
    let surfaces = (0..6 * (scene.boxes.len() + 1))
        .map(|s| surface_shading(scene, s))
        .collect();
    let corners_c = (0..scene.boxes.len())
        .filter_map(|k| scene.box_corners(k))
        .map(|cs| {
            cs.map(|c| {
                let p = pose.inverse_transform_point(&Vector3::new(c[0], c[1], c[2]));
                [p.x, p.y, p.z]
            })
        })
        .collect();
    PreparedPose {
        r,
        o,
        inside,
        room_lo: std::array::from_fn(|a| lo[a] - o[a]),
        room_hi: std::array::from_fn(|a| hi[a] - o[a]),
        slabs,
        surfaces,
        inv_texel: (1.0 / scene.texel_size) as f32,
        texel_size: scene.texel_size as f32,
        corners_c,
    }
}

/// The boxes that the tile's cone may see: a box is skipped when all its corners are outside
/// one of the cone's side planes (the cone is convex, so no ray of the tile can reach it).
fn tile_candidates(cone: Option<&[[f64; 3]; 4]>, pose: &PreparedPose, out: &mut Vec<u16>) {
    for (k, cs) in pose.corners_c.iter().enumerate() {
        let visible = match cone {
            None => true,
            Some(planes) => planes.iter().all(|n| {
                cs.iter()
                    .any(|p| n[0] * p[0] + n[1] * p[1] + n[2] * p[2] >= 0.0)
            }),
        };
        if visible {
            out.push(k as u16);
        }
    }
}

impl PreparedPose {
    /// Adds the intensity (0–255 scale) seen along the pixel bearings `b` (camera frame, at
    /// most [`TILE`] of them, one scanline of one tile) to `out`.
    ///
    /// Per pixel: the world ray `d = R_wc b`, its first hit among the room and the boxes
    /// `candidates` ([`first_hit`]'s slab tests, written here lane-wise over the span so that
    /// they vectorise: the room exit for all pixels, then one box at a time for all pixels),
    /// then `shade · texture` at the hit with a level of detail from the hit distance `t`,
    /// the pixel's angular size `α` and the incidence:
    /// `lod = log₂ max(1, t α / (texel · max(|d_axis|, 0.25)))`.
    fn shade_span(
        &self,
        scene: &Scene,
        b: [&[f32]; 3],
        pixel_angle: f32,
        candidates: &[u16],
        out: &mut [f32],
    ) {
        let n = out
            .len()
            .min(TILE)
            .min(b[0].len())
            .min(b[1].len())
            .min(b[2].len());
        let r = &self.r;
        let mut d = [[0.0f32; TILE]; 3];
        let mut best = [f32::INFINITY; TILE];
        let mut face = [NO_FACE; TILE];
        // The bearings as lanes (zero, i.e. no ray, beyond the span).
        let mut lanes = [[0.0f32; TILE]; 3];
        for (l, src) in lanes.iter_mut().zip(b) {
            l[..n].copy_from_slice(&src[..n]);
        }
        for i in 0..TILE {
            let (x, y, z) = (lanes[0][i], lanes[1][i], lanes[2][i]);
            let valid = !(z == 0.0 && x == 0.0 && y == 0.0);
            let di: [f32; 3] = std::array::from_fn(|a| r[a][0] * x + r[a][1] * y + r[a][2] * z);
            let (t, f) = room_exit(&self.room_lo, &self.room_hi, di);
            for a in 0..3 {
                d[a][i] = di[a];
            }
            best[i] = t;
            face[i] = if valid { f } else { NO_FACE };
        }
        if !candidates.is_empty() {
            let mut inv = [[0.0f32; TILE]; 3];
            for a in 0..3 {
                for i in 0..TILE {
                    inv[a][i] = 1.0 / d[a][i];
                }
            }
            for &k in candidates {
                let k = k as usize;
                let Some((lo, hi)) = self.slabs.get(k) else {
                    continue;
                };
                let box_face = 6 * (k as u32 + 1);
                for i in 0..TILE {
                    let di = [d[0][i], d[1][i], d[2][i]];
                    let inv_i = [inv[0][i], inv[1][i], inv[2][i]];
                    let (t, f, ahead) = slab_entry(lo, hi, di, inv_i);
                    let hit = ahead && t < best[i] && face[i] != NO_FACE;
                    best[i] = if hit { t } else { best[i] };
                    face[i] = if hit { box_face + f } else { face[i] };
                }
            }
        }
        // The hit face's constants per lane (a scalar gather of the surface table).
        let empty = Texture::default();
        let mut textures = [&empty; LANES];
        let mut live = [false; LANES];
        let mut sel = [[0u32; 3]; LANES];
        let mut origin = [[0f32; 2]; LANES];
        let mut offset = [0f32; LANES];
        let mut v_sign = [0f32; LANES];
        let mut shade = [0f32; LANES];
        for i in 0..n {
            let Some(s) = self.surfaces.get(face[i] as usize) else {
                continue;
            };
            let Some(texture) = scene.textures.get(s.texture) else {
                continue;
            };
            textures[i] = texture;
            live[i] = true;
            sel[i] = [s.ua as u32, s.va as u32, s.axis as u32];
            origin[i] = [s.origin_u, s.origin_v];
            offset[i] = s.offset;
            // Image rows run downwards: v grows with −z on the walls (`(o − p)·k =
            // −((p − o)·k)` exactly).
            v_sign[i] = if s.axis == 2 { 1.0 } else { -1.0 };
            shade[i] = s.shade;
        }
        // Texture coordinates and level of detail, lane-wise.
        let o = &self.o;
        let mut u = [0f32; LANES];
        let mut v = [0f32; LANES];
        let mut lod = [0f32; LANES];
        for i in 0..LANES {
            let t = best[i];
            let di = [d[0][i], d[1][i], d[2][i]];
            let p = [o[0] + t * di[0], o[1] + t * di[1], o[2] + t * di[2]];
            let pick = |c: [f32; 3], k: u32| {
                if k == 0 {
                    c[0]
                } else if k == 1 {
                    c[1]
                } else {
                    c[2]
                }
            };
            let [su, sv, sn] = sel[i];
            u[i] = (pick(p, su) - origin[i][0]) * self.inv_texel + offset[i];
            v[i] = v_sign[i] * ((pick(p, sv) - origin[i][1]) * self.inv_texel) + offset[i];
            let cos = pick(di, sn).abs().max(0.25);
            let footprint = t * pixel_angle / (self.texel_size * cos);
            // log₂ 1 = 0: the logarithm only where the footprint exceeds a texel.
            lod[i] = if footprint > 1.0 {
                log2_above_one(footprint)
            } else {
                0.0
            };
        }
        let mut value = [0f32; LANES];
        sample_lanes(&textures, &live, &u, &v, &lod, &mut value);
        for (i, acc) in out.iter_mut().enumerate().take(n) {
            if live[i] {
                *acc += shade[i] * value[i];
            }
        }
    }
}

/// Adds the scene seen from `pose` to the rows `y0..` of `acc` (whole tile rows): first the
/// box candidates of every tile of the row, then the pixels scanline by scanline (coherent
/// texture access), each span of a tile against its tile's candidates.
fn render_tile_rows(
    scene: &Scene,
    rays: &RayTable,
    pose: &PreparedPose,
    tile_row: usize,
    acc: &mut [f32],
) {
    if !pose.inside {
        return;
    }
    let w = rays.width;
    let y0 = tile_row * TILE;
    let rows = acc.len() / w.max(1);
    let mut candidates: Vec<u16> = Vec::with_capacity(rays.tiles_x * scene.boxes.len());
    let mut ranges = Vec::with_capacity(rays.tiles_x);
    for tx in 0..rays.tiles_x {
        let cone = rays
            .cones
            .get(tile_row * rays.tiles_x + tx)
            .and_then(|c| c.as_ref());
        let start = candidates.len();
        tile_candidates(cone, pose, &mut candidates);
        ranges.push(start..candidates.len());
    }
    let [rx, ry, rz] = &rays.rays;
    for dy in 0..rows {
        let y = y0 + dy;
        for (tx, range) in ranges.iter().enumerate() {
            let x0 = tx * TILE;
            let x1 = (x0 + TILE).min(w);
            let span = y * w + x0..y * w + x1;
            pose.shade_span(
                scene,
                [&rx[span.clone()], &ry[span.clone()], &rz[span]],
                rays.pixel_angle,
                &candidates[range.clone()],
                &mut acc[dy * w + x0..dy * w + x1],
            );
        }
    }
}

/// Renders the scene from the camera poses `t_wc` (several poses are averaged: motion blur
/// over the exposure), 8 bits.
pub fn render_image(
    scene: &Scene,
    rays: &RayTable,
    t_wc: &[Se3],
    options: &RenderOptions,
) -> GrayImage {
    let mut out = GrayImage::default();
    render_image_into(
        scene,
        rays,
        t_wc,
        options,
        &mut RenderWorkspace::default(),
        &mut out,
    );
    out
}

/// [`render_image`] into `out`, reusing `workspace` and `out`'s buffers.
///
/// Per pose, every `16 × 16` tile first culls the boxes outside its bounding cone, then each
/// pixel casts its ray (`R_wc · bearing`) against the room and the remaining boxes and
/// samples the hit face's texture trilinearly.
pub fn render_image_into(
    scene: &Scene,
    rays: &RayTable,
    t_wc: &[Se3],
    options: &RenderOptions,
    workspace: &mut RenderWorkspace,
    out: &mut GrayImage,
) {
    let (w, h) = (rays.width, rays.height);
    let acc = &mut workspace.acc;
    acc.clear();
    acc.resize(w * h, 0.0);
    for pose in t_wc {
        let prepared = prepare(scene, pose);
        let chunk = TILE * w.max(1);
        if options.parallel {
            use rayon::prelude::*;
            acc.par_chunks_mut(chunk)
                .enumerate()
                .for_each(|(ty, rows)| render_tile_rows(scene, rays, &prepared, ty, rows));
        } else {
            for (ty, rows) in acc.chunks_mut(chunk).enumerate() {
                render_tile_rows(scene, rays, &prepared, ty, rows);
            }
        }
    }
    let scale = options.gain as f32 / t_wc.len().max(1) as f32;
    if out.width() != w || out.height() != h {
        *out = GrayImage::new(w, h);
    }
    let noise = Normal::new(0.0f32, options.noise_sigma.max(0.0) as f32)
        .ok()
        .filter(|_| options.noise_sigma > 0.0);
    match noise {
        None => {
            for (o, &v) in out.data_mut().iter_mut().zip(acc.iter()) {
                *o = (v * scale).round().clamp(0.0, 255.0) as u8;
            }
        }
        Some(nd) => {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(options.seed);
            for (o, &v) in out.data_mut().iter_mut().zip(acc.iter()) {
                let e: f32 = nd.sample(&mut rng);
                *o = (v * scale + e).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// The exact pixel in the camera at `t_wc_to` of the scene point seen at pixel `uv` from
/// `t_wc_from`; `None` when the ray misses, the point is behind or outside the other
/// camera, or occluded there (the other camera's ray hits something else first).
pub fn exact_track(
    scene: &Scene,
    camera: &Camera,
    t_wc_from: &Se3,
    uv: &Vector2<f64>,
    t_wc_to: &Se3,
) -> Option<Vector2<f64>> {
    let b = camera.lift(uv).ok()?;
    let hit = scene.raycast(&t_wc_from.translation, &(t_wc_from.rotation * b))?;
    exact_projection(scene, camera, &hit.point, t_wc_to)
}

/// The pixel of world point `x` in the camera at `t_wc`, if visible (not occluded).
pub fn exact_projection(
    scene: &Scene,
    camera: &Camera,
    x: &Vector3<f64>,
    t_wc: &Se3,
) -> Option<Vector2<f64>> {
    let p_c = t_wc.inverse_transform_point(x);
    let uv = camera.project(&p_c).ok()?;
    let (w, h) = camera.image_size();
    if uv.x < 0.0 || uv.y < 0.0 || uv.x > w as f64 - 1.0 || uv.y > h as f64 - 1.0 {
        return None;
    }
    let d = x - t_wc.translation;
    let dist = d.norm();
    let hit = scene.raycast(&t_wc.translation, &(d / dist))?;
    ((hit.t - dist).abs() <= 1e-6 * dist.max(1.0) + 1e-6).then_some(uv)
}

/// Writes a rendered sequence as a EuRoC ASL folder: [`write_euroc`] (IMU, ground truth,
/// `cam0/data.csv`, the sensor files from `sequence.camera`, i.e. pinhole-radtan) plus
/// `cam0/data/<ns>.png`, one image per frame time.
pub fn write_rendered_euroc(
    root: &Path,
    sequence: &Sequence,
    images: &[GrayImage],
) -> Result<(), DatasetError> {
    write_euroc(root, sequence)?;
    let dir = root.join("mav0/cam0/data");
    std::fs::create_dir_all(&dir).map_err(|e| DatasetError::Io {
        path: dir.clone(),
        source: e,
    })?;
    for (t, img) in sequence.frame_times.iter().zip(images) {
        let ns = sequence.time_origin_ns + (t * 1e9).round() as i64;
        let path = dir.join(format!("{ns}.png"));
        img.save_png(&path).map_err(|e| DatasetError::Io {
            path: path.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests;
