//! `vio --loop-closure`: the global estimator ([`vins::loop_closure::GlobalEstimator`]) on the
//! keyframes the estimator marginalises, with the folder's cam0 images; the loop-corrected
//! trajectory; map save and load.
//!
//! Verified loops also go back to the estimator's window (tightly coupled relocalisation,
//! `vins::estimator::RelocalizationRequest`) unless `--no-window-relocalization`; the window
//! solves that used one are counted (`window_relocalizations`), and the live output corrected
//! with the newest drift they estimated is kept ([`LoopClosureRun::record_live`]: the pose the
//! run would publish at that moment, `T_gb = D T_vb`).
//!
//! Without `--vocabulary`, a vocabulary is trained on every n-th cam0 image of the folder
//! itself (at most [`TRAINING_IMAGES`]): in-sample, which the run prints.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use factorgraph::lie::Se3;
use serde::{Deserialize, Serialize};
use vins::camera::read_euroc_sensor_yaml;
use vins::estimator::{Estimator, RelocalizationOptions};
use vins::frontend::euroc_image_files;
use vins::image::GrayImage;
use vins::loop_closure::{
    fast9, BriefExtractor, BriefPattern, Drift, FastOptions, GlobalEstimator,
    GlobalEstimatorSummary, LoopDetector, LoopDetectorOptions, LoopMap, Vocabulary,
    VocabularyOptions,
};

use super::driver::{RunPose, VioRun};

/// Images a vocabulary is trained on when none is given.
pub const TRAINING_IMAGES: usize = 60;

/// The files of a loop-closure run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoopClosureSettings {
    /// Vocabulary file (the `vocabulary` runner's output); trained on the folder if `None`.
    pub vocabulary: Option<PathBuf>,
    /// VINS-Mono's `brief_pattern.yml` (our generated pattern, seed 0, if `None`; it must be
    /// the vocabulary's).
    pub brief_pattern: Option<PathBuf>,
    /// Map to relocalise against.
    pub load_map: Option<PathBuf>,
    /// Where to save the map at the end.
    pub save_map: Option<PathBuf>,
    /// Send verified loops to the estimator's window (tightly coupled relocalisation).
    pub window_relocalization: bool,
}

/// The loop-closure part of the `vio` JSON report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LoopClosureReport {
    /// Counts of the global estimator.
    pub summary: GlobalEstimatorSummary,
    /// Where the vocabulary came from.
    pub vocabulary: String,
    /// Words of the vocabulary.
    pub vocabulary_words: usize,
    /// Final pose-graph update time (s).
    pub final_update_s: f64,
    /// The saved map, if any.
    pub saved_map: Option<String>,
    /// Window solves that used a relocalisation request (0 with `--no-window-relocalization`).
    pub window_relocalizations: usize,
    /// Of which against keyframes of the loaded map.
    pub window_map_relocalizations: usize,
    /// Image time (s) of the first window solve with a request against the map.
    pub first_window_relocalization_t: Option<f64>,
}

/// The global estimator of a `vio` run and the folder's images by time.
#[derive(Debug)]
pub struct LoopClosureRun {
    global: GlobalEstimator,
    images: Vec<(f64, PathBuf)>,
    settings: LoopClosureSettings,
    vocabulary: String,
    vocabulary_words: usize,
    window: WindowCounts,
    /// The newest window drift `(segment, D)`.
    live_drift: Option<(u32, Drift)>,
    /// The live output corrected with it.
    live: Vec<RunPose>,
}

/// Counts of the window relocalisations.
#[derive(Debug, Default)]
struct WindowCounts {
    solves: usize,
    map_solves: usize,
    first_map_t: Option<f64>,
}

fn train_vocabulary(
    images: &[(f64, PathBuf)],
    extractor: &BriefExtractor,
) -> Result<Vocabulary, String> {
    let step = images.len().div_ceil(TRAINING_IMAGES).max(1);
    let mut descriptors = Vec::new();
    for (_, path) in images.iter().step_by(step) {
        let img = GrayImage::load(path).map_err(|e| e.to_string())?;
        let mut corners = fast9(&img, &FastOptions::default());
        corners.sort_by_key(|k| std::cmp::Reverse(k.score));
        corners.truncate(500);
        let kps: Vec<[f32; 2]> = corners.iter().map(|k| [k.x as f32, k.y as f32]).collect();
        descriptors.push(extractor.compute(&img, &kps));
    }
    Vocabulary::train(
        &descriptors,
        &VocabularyOptions {
            branching: 10,
            depth: 4,
            ..Default::default()
        },
    )
    .map_err(|e| e.to_string())
}

impl LoopClosureRun {
    /// Reads the folder's cam0 calibration and image list, the vocabulary (or trains one),
    /// the BRIEF pattern and the map to load. `t_bc` is the estimator's extrinsic.
    pub fn new(
        folder: &Path,
        time_origin_ns: i64,
        t_bc: Se3,
        settings: &LoopClosureSettings,
    ) -> Result<Self, String> {
        let sensor = read_euroc_sensor_yaml(folder.join("mav0/cam0/sensor.yaml"))
            .map_err(|e| e.to_string())?;
        let images: Vec<(f64, PathBuf)> = euroc_image_files(folder, "cam0")
            .map_err(|e| e.to_string())?
            .into_iter()
            .map(|(ns, p)| ((ns - time_origin_ns) as f64 * 1e-9, p))
            .collect();
        let pattern = match &settings.brief_pattern {
            Some(p) => BriefPattern::read_vins_mono(p).map_err(|e| e.to_string())?,
            None => BriefPattern::generated(0),
        };
        let extractor = BriefExtractor::new(pattern);
        let (vocabulary, source) = match &settings.vocabulary {
            Some(p) => (
                Vocabulary::load(p).map_err(|e| e.to_string())?,
                p.display().to_string(),
            ),
            None => {
                let n = images.len().min(TRAINING_IMAGES);
                (
                    train_vocabulary(&images, &extractor)?,
                    format!("trained on {n} cam0 images of this sequence (in-sample)"),
                )
            }
        };
        let vocabulary_words = vocabulary.num_words();
        let mut detector = LoopDetector::new(
            sensor.camera,
            t_bc,
            Arc::new(vocabulary),
            extractor,
            LoopDetectorOptions::default(),
        );
        if let Some(p) = &settings.load_map {
            let map = LoopMap::load(p).map_err(|e| e.to_string())?;
            detector
                .load_map(&map)
                .map_err(|e| format!("{}: {e}", p.display()))?;
        }
        Ok(Self {
            global: GlobalEstimator::new(detector),
            images,
            settings: settings.clone(),
            vocabulary: source,
            vocabulary_words,
            window: WindowCounts::default(),
            live_drift: None,
            live: Vec::new(),
        })
    }

    /// Turns the estimator's window relocalisation on or off as the settings say.
    pub fn configure(&self, estimator: &mut Estimator) {
        estimator.set_relocalization(RelocalizationOptions {
            enabled: self.settings.window_relocalization,
            ..Default::default()
        });
    }

    /// Where the vocabulary came from.
    pub fn vocabulary_source(&self) -> &str {
        &self.vocabulary
    }

    fn image_at(&self, t: f64) -> Option<&PathBuf> {
        let i = self.images.partition_point(|(ti, _)| *ti < t - 1e-3);
        self.images
            .get(i)
            .filter(|(ti, _)| (ti - t).abs() <= 1e-3)
            .map(|(_, p)| p)
    }

    /// Processes the keyframes the estimator marginalised (and counts the window solves that
    /// used a relocalisation); verified loops go back to its window when enabled. Returns log
    /// lines (loops, relocalisations, problems).
    pub fn process(&mut self, estimator: &mut Estimator) -> Vec<String> {
        let mut log = Vec::new();
        for r in estimator.drain_relocalizations() {
            self.live_drift = Some((estimator.segment(), r.drift));
            self.window.solves += 1;
            if r.to_map {
                self.window.map_solves += 1;
                self.window.first_map_t.get_or_insert(r.t);
            }
        }
        for kf in estimator.drain_keyframes() {
            let image = self
                .image_at(kf.t)
                .ok_or_else(|| format!("no cam0 image at {:.3} s", kf.t))
                .and_then(|p| GrayImage::load(p).map_err(|e| e.to_string()));
            let image = match image {
                Ok(i) => i,
                Err(e) => {
                    self.global.skip_keyframe();
                    log.push(format!(
                        "[{:9.3} s] loop closure: keyframe skipped: {e}",
                        kf.t
                    ));
                    continue;
                }
            };
            match self.global.add_keyframe(&kf, &image) {
                Ok(r) => {
                    if self.settings.window_relocalization {
                        if let Some(request) = self.global.relocalization_request(&kf, &r) {
                            estimator.relocalize(request);
                        }
                    }
                    if let (Some(e), Some(v)) = (r.loop_edge, r.verified.as_ref()) {
                        let what = if r.relocalization {
                            "relocalised against map keyframe"
                        } else {
                            "loop to keyframe"
                        };
                        log.push(format!(
                            "[{:9.3} s] loop closure: keyframe {} {what} {} ({} PnP inliers, |t| {:.2} m)",
                            kf.t,
                            e.j,
                            e.i,
                            v.pnp_inliers,
                            e.t_ij.translation.norm()
                        ));
                    }
                }
                Err(e) => log.push(format!("[{:9.3} s] loop closure: {e}", kf.t)),
            }
        }
        log
    }

    /// Records an output pose of the estimator (at image time `t`, in `segment`) corrected
    /// with the newest window drift of its segment (unchanged without one).
    pub fn record_live(&mut self, t: f64, segment: u32, pose: &Se3) {
        let pose = match self.live_drift {
            Some((s, d)) if s == segment => {
                let (p, q) = d.apply(&pose.translation, &pose.rotation);
                Se3::new(q, p)
            }
            _ => *pose,
        };
        self.live.push(RunPose { t, pose, segment });
    }

    /// Final pose-graph update; the run with every pose loop-corrected, and the live output
    /// corrected with the window drift known at each frame ([`Self::record_live`]); the map
    /// saved if asked.
    pub fn finish(mut self, run: &VioRun) -> Result<(VioRun, VioRun, LoopClosureReport), String> {
        let started = std::time::Instant::now();
        let update = self.global.finish().map_err(|e| e.to_string())?;
        let final_update_s = started.elapsed().as_secs_f64();
        let mut corrected = run.clone();
        corrected.poses = run
            .poses
            .iter()
            .map(|p| RunPose {
                pose: self.global.correct(&update, p.t, p.segment, &p.pose),
                ..*p
            })
            .collect();
        let live = VioRun {
            poses: std::mem::take(&mut self.live),
            ..run.clone()
        };
        let mut saved_map = None;
        if let Some(path) = &self.settings.save_map {
            let map = self
                .global
                .detector_mut()
                .to_map()
                .map_err(|e| e.to_string())?;
            map.save(path).map_err(|e| e.to_string())?;
            saved_map = Some(path.display().to_string());
        }
        Ok((
            corrected,
            live,
            LoopClosureReport {
                summary: self.global.summary().clone(),
                vocabulary: self.vocabulary,
                vocabulary_words: self.vocabulary_words,
                final_update_s,
                saved_map,
                window_relocalizations: self.window.solves,
                window_map_relocalizations: self.window.map_solves,
                first_window_relocalization_t: self.window.first_map_t,
            },
        ))
    }
}
