//! The visual front end of VINS-Mono: Shi–Tomasi corners ([`good_features_to_track`]),
//! pyramidal Lucas–Kanade tracking ([`track_klt`]), drift-free refinement against each
//! track's first-appearance patch ([`Template`]) and the per-camera [`FeatureTracker`]
//! that turns images into the [`crate::types::CameraFrame`] tracks the estimator reads.

mod corners;
mod folder;
mod klt;
mod publish_rate;
mod template;
mod tracker;

pub use corners::{
    good_features_to_track, good_features_to_track_in, min_eigenvalue_image, Corner, CornerOptions,
    CornerWorkspace,
};
pub use folder::{euroc_image_files, track_euroc_camera, FrontendError};
pub use klt::{klt_pyramid, track_klt, KltOptions, KltResult, KltWorkspace};
pub use publish_rate::PublishRate;
pub use template::{Template, TemplateFit, TemplateOptions};
pub use tracker::{FeatureTracker, TrackStats, TrackerOptions};

#[cfg(test)]
pub(crate) mod tests;
