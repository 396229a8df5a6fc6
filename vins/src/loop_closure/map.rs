//! The saved map of the global estimator (VINS-Mono's `savePoseGraph` / `loadPoseGraph`):
//! keyframes with their features, descriptors, direct index, bag-of-words vector and
//! corrected pose, and the loop edges; reloaded into a new run to relocalise against it
//! ([`super::LoopDetector::load_map`]).
//!
//! File: `b"VLMP"`, the format version (`u32`, little endian), then the [`LoopMap`] in
//! postcard. Sequential edges are not stored: they follow from the keyframes' order and
//! segments. Poses are `T_wb` in the map frame (the first run's corrected world frame).

use std::path::Path;

use factorgraph::lie::Se3;
use serde::{Deserialize, Serialize};

use super::brief::BriefPattern;
use super::pose_graph::LoopEdge;
use super::verification::KeyframeFeatures;
use super::vocabulary::BowVector;
use super::LoopClosureError;

const MAGIC: &[u8; 4] = b"VLMP";
/// Version of the map file format this build reads and writes.
pub const MAP_FORMAT_VERSION: u32 = 1;

/// One keyframe of a map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapKeyframe {
    /// Time stamp (s) in the run that made it.
    pub time: f64,
    /// Segment of that run.
    pub segment: usize,
    /// Corrected `T_wb` (map frame).
    pub t_wb: Se3,
    /// Features, descriptors, 3-D points (keyframe camera frame) and direct index.
    pub features: KeyframeFeatures,
    /// Bag-of-words vector.
    pub bow: BowVector,
}

/// A saved map (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopMap {
    /// Number of words of the vocabulary the BoW vectors were made with.
    pub vocabulary_words: usize,
    /// The BRIEF pattern the descriptors were made with.
    pub brief_pattern: BriefPattern,
    /// Keyframes, in order of addition.
    pub keyframes: Vec<MapKeyframe>,
    /// Loop edges between them.
    pub loops: Vec<LoopEdge>,
}

impl LoopMap {
    /// The file bytes (see the module docs).
    pub fn to_bytes(&self) -> Result<Vec<u8>, LoopClosureError> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&MAP_FORMAT_VERSION.to_le_bytes());
        let body = postcard::to_allocvec(self).map_err(|e| LoopClosureError::Map {
            path: String::new(),
            message: e.to_string(),
        })?;
        out.extend_from_slice(&body);
        Ok(out)
    }

    /// A map from file bytes; checks the header and the map's consistency. Errors carry an
    /// empty path (see [`Self::load`]).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, LoopClosureError> {
        let bad = |m: String| LoopClosureError::Map {
            path: String::new(),
            message: m,
        };
        if bytes.len() < 8 || &bytes[..4] != MAGIC {
            return Err(bad("not a loop-closure map (bad header)".into()));
        }
        let version = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
        if version != MAP_FORMAT_VERSION {
            return Err(bad(format!(
                "map format version {version}, this build reads {MAP_FORMAT_VERSION}"
            )));
        }
        let map: Self = postcard::from_bytes(&bytes[8..]).map_err(|e| bad(e.to_string()))?;
        map.validate().map_err(bad)?;
        Ok(map)
    }

    fn validate(&self) -> Result<(), String> {
        let n = self.keyframes.len();
        for (k, kf) in self.keyframes.iter().enumerate() {
            let f = &kf.features;
            if f.descriptors.len() != f.keypoints.len() || f.points_c.len() != f.keypoints.len() {
                return Err(format!(
                    "keyframe {k}: {} keypoints, {} descriptors, {} points",
                    f.keypoints.len(),
                    f.descriptors.len(),
                    f.points_c.len()
                ));
            }
            if f.direct_index
                .0
                .iter()
                .any(|(_, idx)| idx.iter().any(|&i| i as usize >= f.keypoints.len()))
            {
                return Err(format!("keyframe {k}: direct index out of range"));
            }
            if !kf.t_wb.is_finite() || !kf.time.is_finite() {
                return Err(format!("keyframe {k}: pose or time not finite"));
            }
        }
        if let Some(e) = self
            .loops
            .iter()
            .find(|e| e.i >= n || e.j >= n || e.i == e.j || !e.t_ij.is_finite())
        {
            return Err(format!("loop {} -> {} with {n} keyframes", e.i, e.j));
        }
        Ok(())
    }

    /// Writes the map file.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), LoopClosureError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let bytes = self.to_bytes().map_err(|e| e.with_path(&name))?;
        std::fs::write(path, bytes).map_err(|e| LoopClosureError::Io {
            path: name,
            message: e.to_string(),
        })
    }

    /// Reads a map file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, LoopClosureError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| LoopClosureError::Io {
            path: name.clone(),
            message: e.to_string(),
        })?;
        Self::from_bytes(&bytes).map_err(|e| e.with_path(&name))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::loop_closure::{Descriptor, FeatureVector};
    use nalgebra::{UnitQuaternion, Vector3};

    fn map() -> LoopMap {
        let kf = |k: usize| MapKeyframe {
            time: k as f64,
            segment: 0,
            t_wb: Se3::new(
                UnitQuaternion::from_euler_angles(0.0, 0.0, k as f64 * 0.1),
                Vector3::new(k as f64, 0.0, 1.0),
            ),
            features: KeyframeFeatures {
                keypoints: vec![[1.0, 2.0], [3.0, 4.0]],
                descriptors: vec![Descriptor([k as u64, 1, 2, 3]), Descriptor([0; 4])],
                points_c: vec![Some([0.1, 0.2, 2.0]), None],
                direct_index: FeatureVector(vec![(7, vec![0, 1])]),
            },
            bow: BowVector(vec![(3, 0.5), (9, 0.5)]),
        };
        LoopMap {
            vocabulary_words: 100,
            brief_pattern: BriefPattern::generated(0),
            keyframes: (0..3).map(kf).collect(),
            loops: vec![LoopEdge {
                i: 0,
                j: 2,
                t_ij: Se3::identity(),
            }],
        }
    }

    #[test]
    fn a_map_round_trips_and_bad_files_name_themselves() {
        let m = map();
        let dir = std::env::temp_dir().join(format!("vins-map-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("map.vlmp");
        m.save(&path).unwrap();
        assert_eq!(LoopMap::load(&path).unwrap(), m);
        // Wrong version, truncated, inconsistent, missing: errors with the file name.
        let mut bytes = m.to_bytes().unwrap();
        bytes[4] = 99;
        std::fs::write(&path, &bytes).unwrap();
        let e = LoopMap::load(&path).unwrap_err().to_string();
        assert!(e.contains("map.vlmp") && e.contains("version 99"), "{e}");
        let bytes = m.to_bytes().unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        assert!(LoopMap::load(&path).is_err());
        let mut bad = m.clone();
        bad.loops[0].j = 5;
        std::fs::write(&path, bad.to_bytes().unwrap()).unwrap();
        let e = LoopMap::load(&path).unwrap_err().to_string();
        assert!(e.contains("loop 0 -> 5"), "{e}");
        let e = LoopMap::load(dir.join("missing.vlmp"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.vlmp"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
