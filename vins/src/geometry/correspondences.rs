//! The data shapes of the geometry solvers: one slice of correspondences per problem, so that
//! the two sides of a correspondence cannot differ in length, and the same slice feeds a
//! direct solver and its RANSAC estimator.
//!
//! | shape | content | used by |
//! |---|---|---|
//! | [`BearingPair`] `(x1, x2)` | bearings of one point in cameras 1 and 2 | essential matrix (8- and 5-point), relative-pose refinement |
//! | [`PointPair`] `(p1, p2)` | 2-D image points of one point in images 1 and 2 | fundamental matrix (pixels), homography, model selection |
//! | [`PointObservation`] `(X_w, f)` | a world point and its bearing in the camera | PnP (P3P, EPnP, DLS, planar), pose refinement |

use nalgebra::{Vector2, Vector3};

/// One two-view correspondence `(x1, x2)`: the bearings (or normalised homogeneous image
/// coordinates) of one point in camera 1 and camera 2 — the data shape of the two-view
/// solvers and of their RANSAC estimator alike.
pub type BearingPair = (Vector3<f64>, Vector3<f64>);

/// One 2-D–2-D correspondence `(p1, p2)` of image points of the same point in image 1 and
/// image 2. Both sides are in the same units, fixed by the consumer: **pixels** for the
/// fundamental matrix ([`fundamental_8point`](super::fundamental_8point),
/// [`FundamentalEstimator`](super::FundamentalEstimator)); pixels or normalised image
/// coordinates `K⁻¹(u, v, 1)` (dehomogenised) for the homography and for model selection,
/// whose transfer errors are then in the same units.
pub type PointPair = (Vector2<f64>, Vector2<f64>);

/// One 2-D–3-D correspondence `(X_w, f)`: a world point `X_w` and its observation `f` in the
/// camera frame — a unit bearing or the normalised homogeneous coordinates `K⁻¹(u, v, 1)`
/// (only the direction matters; `f_z > 0` for the projective solvers) — the data shape of
/// the PnP solvers, of [`PnPEstimator`](super::PnPEstimator) and of
/// [`refine_pose`](super::refine_pose) alike.
pub type PointObservation = (Vector3<f64>, Vector3<f64>);

/// The two sides of a correspondence slice, as two parallel vectors of equal length.
pub(crate) fn split<A: Copy, B: Copy>(correspondences: &[(A, B)]) -> (Vec<A>, Vec<B>) {
    correspondences.iter().copied().unzip()
}

/// Pairs two parallel slices into a correspondence slice (tests build their scenes side by
/// side).
#[cfg(test)]
pub(crate) fn zip<A: Copy, B: Copy>(a: &[A], b: &[B]) -> Vec<(A, B)> {
    a.iter().copied().zip(b.iter().copied()).collect()
}
