//! Running the tracker over the images of a EuRoC (ASL) folder.

use std::path::{Path, PathBuf};

use super::{FeatureTracker, TrackerOptions};
use crate::camera::{read_euroc_sensor_yaml, CameraError};
use crate::image::{GrayImage, ImageError};
use crate::types::CameraFrame;

/// Errors of [`track_euroc_camera`].
#[derive(Debug, thiserror::Error)]
pub enum FrontendError {
    /// The camera's `sensor.yaml` could not be read.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// An image could not be read.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The image folder could not be listed or holds no images.
    #[error("{path}: {message}")]
    Folder {
        /// The folder.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// The image files of `<root>/mav0/<camera>/data/` as `(timestamp ns, path)`, by time (file
/// names are the nanosecond stamps, as EuRoC).
pub fn euroc_image_files(root: &Path, camera: &str) -> Result<Vec<(i64, PathBuf)>, FrontendError> {
    let dir = root.join("mav0").join(camera).join("data");
    let entries = std::fs::read_dir(&dir).map_err(|e| FrontendError::Folder {
        path: dir.clone(),
        message: e.to_string(),
    })?;
    let mut files: Vec<(i64, PathBuf)> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| {
            let ok = p
                .extension()
                .is_some_and(|e| e == "png" || e == "jpg" || e == "jpeg");
            let ns = p.file_stem()?.to_str()?.parse::<i64>().ok()?;
            ok.then_some((ns, p))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(FrontendError::Folder {
            path: dir,
            message: "no <timestamp ns>.png images".into(),
        });
    }
    Ok(files)
}

/// Tracks every image of `<root>/mav0/<camera>/` (calibration from its `sensor.yaml`) and
/// returns the frames with `t = (stamp − time_origin_ns)·10⁻⁹` s, i.e. on the time axis of a
/// [`crate::dataset::Sequence`] read from the same folder (pass its `time_origin_ns`): the
/// `frames` that `features0/data.csv` would hold. Only the published images are returned
/// ([`TrackerOptions::publish_rate_hz`]: 10 Hz of EuRoC's 20 Hz by default, as VINS-Mono);
/// every image is tracked. Images are decoded one at a time.
pub fn track_euroc_camera(
    root: &Path,
    camera: &str,
    time_origin_ns: i64,
    options: TrackerOptions,
) -> Result<Vec<CameraFrame>, FrontendError> {
    let sensor = read_euroc_sensor_yaml(root.join("mav0").join(camera).join("sensor.yaml"))?;
    let mut tracker = FeatureTracker::new(sensor.camera, options);
    let mut frames = Vec::new();
    for (ns, path) in euroc_image_files(root, camera)? {
        let img = GrayImage::load(&path)?;
        if let Some(frame) = tracker.track((ns - time_origin_ns) as f64 * 1e-9, &img) {
            frames.push(frame);
        }
    }
    Ok(frames)
}
