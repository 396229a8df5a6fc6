//! [`FeatureTracker`]: VINS-Mono's feature tracker (KLT tracking, optional forward–backward
//! check, fundamental-matrix RANSAC on undistorted points, mask-spread Shi–Tomasi top-up).

use std::collections::HashMap;

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::corners::{good_features_to_track_in, CornerOptions, CornerWorkspace};
use super::klt::{track_klt, KltOptions, KltWorkspace};
use super::publish_rate::PublishRate;
use super::template::{Template, TemplateOptions};
use crate::camera::{Camera, CameraModel};
use crate::geometry::ransac::{ransac, RansacModel, RansacOptions};
use crate::geometry::FundamentalEstimator;
use crate::image::{clahe, ClaheOptions, GrayImage, ImagePyramid, RgbImage};
use crate::types::{CameraFrame, FeatureObservation};

/// Options of [`FeatureTracker`] (defaults: VINS-Mono's EuRoC configuration).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrackerOptions {
    /// Features kept per image (`max_cnt`).
    pub max_features: usize,
    /// Minimum distance between features (px) (`min_dist`).
    pub min_distance: f64,
    /// Shi–Tomasi quality level relative to the strongest corner.
    pub quality_level: f64,
    /// Fundamental-matrix RANSAC threshold (px at [`TrackerOptions::focal_length`])
    /// (`F_threshold`); `≤ 0` disables the check.
    pub f_threshold: f64,
    /// Focal length (px) of the virtual pinhole camera the undistorted points are put on for
    /// the RANSAC threshold (VINS-Mono's `FOCAL_LENGTH` = 460).
    pub focal_length: f64,
    /// Forward–backward check (VINS-Fusion `flow_back`): a track survives when tracking it
    /// back lands within [`TrackerOptions::flow_back_threshold`] of where it started.
    pub flow_back: bool,
    /// Largest forward–backward distance (px).
    pub flow_back_threshold: f32,
    /// Points closer than this to the image edge are dropped (px) (VINS `BORDER_SIZE` = 1).
    pub border: f32,
    /// Optional CLAHE before tracking (VINS-Mono `equalize`).
    pub clahe: Option<ClaheOptions>,
    /// Lucas–Kanade parameters.
    pub klt: KltOptions,
    /// Drift-free refinement of every track against the patch of its first image
    /// ([`Template`]) after the frame-to-frame KLT, from its
    /// [`TemplateOptions::first_step`]-th step on; tracks whose template no longer matches
    /// are dropped (a track whose template window leaves the image keeps its KLT position).
    /// On by default: frame-to-frame KLT drifts like a random walk along a track (rendered
    /// V1_01: median 0.33 px from the first detection against 0.11 px with the template;
    /// OpenCV 0.30). `None` gives OpenCV/VINS-Mono semantics (frame-to-frame KLT only).
    pub template: Option<TemplateOptions>,
    /// Rate (Hz) at which tracked images are published (VINS-Mono `freq`, see
    /// [`PublishRate`]); `≤ 0` publishes every image. Every image is tracked (KLT, the
    /// forward–backward and border checks); the template refinement, the fundamental-matrix
    /// RANSAC, the mask and the new corners run only on published images, as VINS-Mono's
    /// `PUB_THIS_FRAME` (the template removes whatever drift accumulated since the last
    /// published image; in between it would only move the next image's predictor). Default 10
    /// (VINS-Mono's EuRoC configuration, a 20 Hz camera).
    pub publish_rate_hz: f64,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        Self {
            max_features: 150,
            min_distance: 30.0,
            quality_level: 0.01,
            f_threshold: 1.0,
            focal_length: 460.0,
            flow_back: true,
            flow_back_threshold: 0.5,
            border: 1.0,
            clahe: None,
            klt: KltOptions::default(),
            template: Some(TemplateOptions::default()),
            publish_rate_hz: 10.0,
        }
    }
}

/// Counters of one [`FeatureTracker::track`] call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct TrackStats {
    /// Tracks carried over from the previous image.
    pub tracked: usize,
    /// Tracks lost by KLT status, the border or the forward–backward check.
    pub lost_flow: usize,
    /// Tracks whose first-appearance template no longer matched
    /// ([`TrackerOptions::template`]).
    pub lost_template: usize,
    /// Tracks rejected by the fundamental-matrix RANSAC.
    pub lost_ransac: usize,
    /// Tracks dropped by the minimum-distance mask.
    pub lost_mask: usize,
    /// New corners detected.
    pub new: usize,
}

/// The 8-point fundamental-matrix estimator scored as OpenCV's `findFundamentalMat` RANSAC:
/// the larger of the two point-to-epipolar-line distances (px), stricter than Sampson.
struct EpipolarMaxEstimator;

impl RansacModel for EpipolarMaxEstimator {
    type Model = Matrix3<f64>;
    type Datum = (Vector2<f64>, Vector2<f64>);

    fn sample_size(&self) -> usize {
        8
    }

    fn fit(&self, sample: &[Self::Datum]) -> Vec<Self::Model> {
        FundamentalEstimator.fit(sample)
    }

    fn residual(&self, f: &Self::Model, d: &Self::Datum) -> f64 {
        let (x1, x2) = (d.0.push(1.0), d.1.push(1.0));
        let l2 = f * x1;
        let l1 = f.transpose() * x2;
        let e = x2.dot(&l2);
        let d2 = e * e / (l2.x * l2.x + l2.y * l2.y).max(1e-300);
        let d1 = e * e / (l1.x * l1.x + l1.y * l1.y).max(1e-300);
        d1.max(d2).sqrt()
    }

    fn refit(&self, inliers: &[Self::Datum], model: &Self::Model) -> Option<Self::Model> {
        FundamentalEstimator.refit(inliers, model)
    }
}

struct Previous {
    t: f64,
    pyramid: ImagePyramid,
    image: GrayImage,
    /// Normalised point `[x, y]` by id (for velocities).
    normalized: HashMap<u64, Vector2<f64>>,
}

/// VINS-Mono's feature tracker on one camera.
///
/// Per image: KLT from the previous image (optionally checked backwards), border check,
/// fundamental-matrix RANSAC on the undistorted points placed on a virtual pinhole camera of
/// focal length `focal_length`, then — longest tracks first — a minimum-distance mask, and
/// Shi–Tomasi corners outside it up to `max_features`. Tracks keep their id; velocities are
/// `(x_k − x_{k−1}) / Δt` of the normalised points (zero on a track's first image).
pub struct FeatureTracker {
    camera: Camera,
    options: TrackerOptions,
    ids: Vec<u64>,
    counts: Vec<u32>,
    points: Vec<[f32; 2]>,
    templates: Vec<Option<Template>>,
    next_id: u64,
    previous: Option<Previous>,
    spare: Option<ImagePyramid>,
    /// The image buffer of two images ago, reused for the next one.
    spare_image: GrayImage,
    workspace: KltWorkspace,
    corner_workspace: CornerWorkspace,
    /// The minimum-distance mask, reused per image.
    mask: GrayImage,
    stats: TrackStats,
    gate: PublishRate,
}

impl FeatureTracker {
    /// A tracker for images of `camera` (its model undistorts the points).
    pub fn new(camera: Camera, options: TrackerOptions) -> Self {
        Self {
            camera,
            options,
            ids: Vec::new(),
            counts: Vec::new(),
            points: Vec::new(),
            templates: Vec::new(),
            next_id: 0,
            previous: None,
            spare: None,
            spare_image: GrayImage::default(),
            workspace: KltWorkspace::default(),
            corner_workspace: CornerWorkspace::default(),
            mask: GrayImage::default(),
            stats: TrackStats::default(),
            gate: PublishRate::new(options.publish_rate_hz),
        }
    }

    /// The options.
    pub fn options(&self) -> &TrackerOptions {
        &self.options
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Counters of the last [`FeatureTracker::track`] call.
    pub fn last_stats(&self) -> TrackStats {
        self.stats
    }

    /// Current tracks: `(id, pixel, number of images seen)`.
    pub fn tracks(&self) -> impl Iterator<Item = (u64, [f32; 2], u32)> + '_ {
        self.ids
            .iter()
            .zip(&self.points)
            .zip(&self.counts)
            .map(|((&i, &p), &c)| (i, p, c))
    }

    /// Tracks into `image` taken at time `t` (s). Returns the image's features, by increasing
    /// id, when it is published at [`TrackerOptions::publish_rate_hz`]; `None` when it was
    /// only tracked (the tracks move on, no RANSAC and no new corners; see the option).
    pub fn track(&mut self, t: f64, image: &GrayImage) -> Option<CameraFrame> {
        let opts = self.options;
        let mut stats = TrackStats::default();
        let publish = self.gate.accept(t);
        // The image kept for the next call, in the buffer of the image two calls ago.
        let mut img = std::mem::take(&mut self.spare_image);
        match &opts.clahe {
            Some(c) => img = clahe(image, c),
            None => img.assign(image),
        }
        // Reuse the buffers of the pyramid from two images ago.
        let mut pyramid = self.spare.take().unwrap_or_default();
        pyramid.rebuild(&img, opts.klt.max_level, opts.klt.pad(), true);
        let (w, h) = (img.width() as f32, img.height() as f32);
        let mut prev_points = Vec::new();
        if let Some(prev) = &self.previous {
            if !self.points.is_empty() {
                let fwd = track_klt(
                    &prev.pyramid,
                    &pyramid,
                    &self.points,
                    None,
                    &opts.klt,
                    &mut self.workspace,
                );
                let mut keep: Vec<bool> = fwd.iter().map(|r| r.status).collect();
                if opts.flow_back {
                    let cur: Vec<[f32; 2]> = fwd.iter().map(|r| r.point).collect();
                    let back = track_klt(
                        &pyramid,
                        &prev.pyramid,
                        &cur,
                        Some(&self.points),
                        &opts.klt,
                        &mut self.workspace,
                    );
                    for (k, b) in back.iter().enumerate() {
                        let d =
                            (b.point[0] - self.points[k][0]).hypot(b.point[1] - self.points[k][1]);
                        keep[k] &= b.status && d <= opts.flow_back_threshold;
                    }
                }
                let mut next: Vec<[f32; 2]> = fwd.iter().map(|r| r.point).collect();
                stats.lost_flow = keep.iter().filter(|&&k| !k).count();
                // Drift-free positions on published images: each survivor aligned with its
                // first-appearance patch (in between, the frame-to-frame KLT carries it).
                if let (Some(topts), Some(level), true) =
                    (&opts.template, pyramid.levels.first(), publish)
                {
                    for (k, tpl) in self.templates.iter_mut().enumerate() {
                        let due = keep[k] && self.counts[k] >= topts.first_step;
                        let Some(tpl) = tpl.as_mut().filter(|_| due) else {
                            continue;
                        };
                        let fit = tpl.refine(&level.image, next[k], topts);
                        if fit.ok {
                            next[k] = fit.point;
                        } else if !fit.outside {
                            keep[k] = false;
                            stats.lost_template += 1;
                        }
                    }
                }
                let b = opts.border;
                for (k, p) in next.iter().enumerate() {
                    let [x, y] = [p[0].round(), p[1].round()];
                    if keep[k] && !(x >= b && y >= b && x < w - b && y < h - b) {
                        keep[k] = false;
                        stats.lost_flow += 1;
                    }
                }
                prev_points = (0..next.len())
                    .filter(|&k| keep[k])
                    .map(|k| self.points[k])
                    .collect();
                self.points = next;
                self.retain(&keep);
            }
        }
        for c in &mut self.counts {
            *c += 1;
        }
        if publish {
            self.publish_steps(&pyramid, &prev_points, &mut stats);
        }
        stats.tracked = self.points.len() - stats.new;
        // Normalised points of every image (the velocities are image to image, as VINS-Mono's
        // `undistortedPoints`), observations of the published ones.
        let dt = self.previous.as_ref().map(|p| t - p.t).unwrap_or(0.0);
        let mut normalized = HashMap::with_capacity(self.points.len());
        let mut observations = Vec::with_capacity(if publish { self.points.len() } else { 0 });
        for k in 0..self.points.len() {
            let uv = Vector2::new(self.points[k][0] as f64, self.points[k][1] as f64);
            let Ok(n) = self.camera.pixel_to_normalized(&uv) else {
                continue;
            };
            let id = self.ids[k];
            normalized.insert(id, n);
            if !publish {
                continue;
            }
            let velocity = match self.previous.as_ref().and_then(|p| p.normalized.get(&id)) {
                Some(prev) if dt > 0.0 => (n - prev) / dt,
                _ => Vector2::zeros(),
            };
            observations.push(FeatureObservation {
                feature_id: id,
                uv,
                point: Vector3::new(n.x, n.y, 1.0),
                velocity,
            });
        }
        observations.sort_by_key(|o| o.feature_id);
        let old = self.previous.replace(Previous {
            t,
            pyramid,
            image: img,
            normalized,
        });
        if let Some(p) = old {
            self.spare = Some(p.pyramid);
            self.spare_image = p.image;
        }
        self.stats = stats;
        publish.then_some(CameraFrame { t, observations })
    }

    /// The steps of a published image (VINS-Mono `PUB_THIS_FRAME`): fundamental-matrix RANSAC
    /// against `prev_points` (the survivors' pixels in the previous image), the
    /// minimum-distance mask and new Shi–Tomasi corners on level 0 of `pyramid`.
    fn publish_steps(
        &mut self,
        pyramid: &ImagePyramid,
        prev_points: &[[f32; 2]],
        stats: &mut TrackStats,
    ) {
        let opts = self.options;
        let Some(level) = pyramid.levels.first() else {
            return;
        };
        let (w, h) = (level.image.width(), level.image.height());
        if opts.f_threshold > 0.0 && self.points.len() >= 8 {
            let before = self.points.len();
            self.reject_with_f(prev_points, w, h);
            stats.lost_ransac = before - self.points.len();
        }
        let before_mask = self.points.len();
        let mut mask = std::mem::take(&mut self.mask);
        self.set_mask(&mut mask, w, h);
        stats.lost_mask = before_mask - self.points.len();
        let wanted = opts.max_features.saturating_sub(self.points.len());
        if wanted > 0 {
            let options = CornerOptions {
                max_corners: wanted,
                quality_level: opts.quality_level,
                min_distance: opts.min_distance,
                block_size: 3,
            };
            // Level 0 of the pyramid is the image as `f32` with a reflected border.
            let corners = good_features_to_track_in(
                &level.image,
                &options,
                Some(&mask),
                &mut self.corner_workspace,
            );
            stats.new = corners.len();
            for c in corners {
                let template = opts
                    .template
                    .as_ref()
                    .and_then(|t| Template::new(&level.image, &level.gx, &level.gy, [c.x, c.y], t));
                self.templates.push(template);
                self.points.push([c.x, c.y]);
                self.ids.push(self.next_id);
                self.counts.push(1);
                self.next_id += 1;
            }
        }
        self.mask = mask;
    }

    /// The pixel of `uv` undistorted onto a virtual pinhole camera of focal length
    /// `focal_length` centred on the image (VINS-Mono `rejectWithF`).
    fn virtual_pixel(&self, p: [f32; 2], w: usize, h: usize) -> Option<Vector2<f64>> {
        let n = self
            .camera
            .pixel_to_normalized(&Vector2::new(p[0] as f64, p[1] as f64))
            .ok()?;
        let f = self.options.focal_length;
        Some(Vector2::new(
            f * n.x + w as f64 / 2.0,
            f * n.y + h as f64 / 2.0,
        ))
    }

    fn reject_with_f(&mut self, prev_points: &[[f32; 2]], w: usize, h: usize) {
        let mut data = Vec::with_capacity(self.points.len());
        let mut index = Vec::with_capacity(self.points.len());
        for k in 0..self.points.len() {
            if let (Some(a), Some(b)) = (
                self.virtual_pixel(prev_points[k], w, h),
                self.virtual_pixel(self.points[k], w, h),
            ) {
                data.push((a, b));
                index.push(k);
            }
        }
        let options = RansacOptions {
            threshold: crate::geometry::InlierThreshold::Residual(self.options.f_threshold),
            confidence: 0.99,
            max_iterations: 1000,
            ..RansacOptions::default()
        };
        let Ok(result) = ransac(&EpipolarMaxEstimator, &data, &options) else {
            return;
        };
        let mut keep = vec![false; self.points.len()];
        for (j, &k) in index.iter().enumerate() {
            keep[k] = result.inliers[j];
        }
        self.retain(&keep);
    }

    fn retain(&mut self, keep: &[bool]) {
        let mut j = 0;
        for k in 0..self.points.len() {
            if keep[k] {
                self.points[j] = self.points[k];
                self.ids[j] = self.ids[k];
                self.counts[j] = self.counts[k];
                self.templates.swap(j, k);
                j += 1;
            }
        }
        self.points.truncate(j);
        self.ids.truncate(j);
        self.counts.truncate(j);
        self.templates.truncate(j);
    }

    /// VINS-Mono `setMask`: longest tracks first (stable), a track survives when its pixel is
    /// still free, and blocks a disc of radius `min_distance` around itself. `mask` is
    /// resized to `w × h` (reusing its buffer).
    fn set_mask(&mut self, mask: &mut GrayImage, w: usize, h: usize) {
        mask.fill(w, h, 255);
        let mut order: Vec<usize> = (0..self.points.len()).collect();
        order.sort_by(|&a, &b| self.counts[b].cmp(&self.counts[a]));
        let r = self.options.min_distance.max(0.0);
        let ri = r.ceil() as i64;
        let mut keep = vec![false; self.points.len()];
        for &k in &order {
            let [x, y] = self.points[k];
            let (cx, cy) = (x.round() as i64, y.round() as i64);
            let free = cx >= 0
                && cy >= 0
                && (cx as usize) < w
                && (cy as usize) < h
                && mask.data()[cy as usize * w + cx as usize] == 255;
            if !free {
                continue;
            }
            keep[k] = true;
            for dy in -ri..=ri {
                let yy = cy + dy;
                if yy < 0 || yy >= h as i64 {
                    continue;
                }
                let half = ((r * r - (dy * dy) as f64).max(0.0)).sqrt().floor() as i64;
                let x0 = (cx - half).max(0) as usize;
                let x1 = ((cx + half).min(w as i64 - 1)).max(-1);
                if x1 < x0 as i64 {
                    continue;
                }
                let row = yy as usize * w;
                mask.data_mut()[row + x0..=row + x1 as usize].fill(0);
            }
        }
        // Keep the survivors in their stored order (ids stay increasing within the lists).
        self.retain(&keep);
    }

    /// The last image with every track drawn, coloured by age (blue = new, red = ≥ 20
    /// images), as VINS-Mono's debug image; `None` before the first image.
    pub fn debug_image(&self) -> Option<RgbImage> {
        let prev = self.previous.as_ref()?;
        let mut out = RgbImage::from_gray(&prev.image);
        for (k, p) in self.points.iter().enumerate() {
            let a = (self.counts[k] as f64 / 20.0).min(1.0);
            let rgb = [(255.0 * a) as u8, 0, (255.0 * (1.0 - a)) as u8];
            out.disc(p[0] as f64, p[1] as f64, 2, rgb);
        }
        Some(out)
    }
}
