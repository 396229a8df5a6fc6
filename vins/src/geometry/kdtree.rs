//! A static 3-D k-d tree for exact nearest-neighbour queries (used by [`super::icp`]).
//!
//! The tree is stored implicitly: the points are permuted so that every sub-range
//! `[lo, hi)` has its splitting point at `mid = (lo + hi) / 2`, with all points of
//! `[lo, mid)` not greater and all of `(mid, hi)` not smaller along the split axis
//! (the axis of largest spread of that range). Build `O(n log n)` average, query
//! `O(log n)` average.

use super::error::{GeometryError, Result};
use super::pose::is_finite3;
use nalgebra::Vector3;

/// Static k-d tree over a set of 3-D points.
#[derive(Debug, Clone)]
pub struct KdTree3 {
    /// Points in tree order.
    points: Vec<Vector3<f64>>,
    /// `indices[k]` is the index in the caller's slice of `points[k]`.
    indices: Vec<usize>,
    /// Split axis (0, 1, 2) of the node stored at position `k`.
    axes: Vec<u8>,
}

impl KdTree3 {
    /// Builds the tree. Errors with [`GeometryError::InvalidInput`] on non-finite points.
    pub fn build(points: &[Vector3<f64>]) -> Result<Self> {
        if !points.iter().all(is_finite3) {
            return Err(GeometryError::InvalidInput("non-finite point in k-d tree"));
        }
        let mut items: Vec<(Vector3<f64>, usize)> = points
            .iter()
            .copied()
            .enumerate()
            .map(|(i, p)| (p, i))
            .collect();
        let mut axes = vec![0u8; points.len()];
        build_range(&mut items, 0, &mut axes);
        Ok(Self {
            points: items.iter().map(|(p, _)| *p).collect(),
            indices: items.iter().map(|(_, i)| *i).collect(),
            axes,
        })
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// `true` if the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Nearest neighbour of `query`: `(index into the slice given to build, squared
    /// distance)`, or `None` for an empty tree.
    pub fn nearest(&self, query: &Vector3<f64>) -> Option<(usize, f64)> {
        self.nearest_within(query, f64::INFINITY)
    }

    /// Nearest neighbour with distance `≤ max_distance`, or `None` if there is none.
    pub fn nearest_within(&self, query: &Vector3<f64>, max_distance: f64) -> Option<(usize, f64)> {
        if self.points.is_empty() || !is_finite3(query) {
            return None;
        }
        let mut best = (usize::MAX, max_distance * max_distance);
        self.search(0, self.points.len(), query, &mut best);
        if best.0 == usize::MAX {
            None
        } else {
            Some((self.indices[best.0], best.1))
        }
    }

    fn search(&self, lo: usize, hi: usize, q: &Vector3<f64>, best: &mut (usize, f64)) {
        if lo >= hi {
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let p = &self.points[mid];
        let d2 = (p - q).norm_squared();
        if d2 <= best.1 {
            *best = (mid, d2);
        }
        let axis = self.axes[mid] as usize;
        let diff = q[axis] - p[axis];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, q, best);
        if diff * diff <= best.1 {
            self.search(far.0, far.1, q, best);
        }
    }
}

fn build_range(items: &mut [(Vector3<f64>, usize)], offset: usize, axes: &mut [u8]) {
    if items.len() <= 1 {
        // Leaves keep the default axis 0 (an empty range owns no slot).
        return;
    }
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for (p, _) in items.iter() {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let axis = (hi - lo).imax();
    let mid = items.len() / 2;
    items.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    axes[offset + mid] = axis as u8;
    let (left, rest) = items.split_at_mut(mid);
    build_range(left, offset, axes);
    build_range(&mut rest[1..], offset + mid + 1, axes);
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::test_util::{rng, uniform3};
    use super::*;

    #[test]
    fn kdtree_matches_brute_force() {
        let mut r = rng(3);
        let pts: Vec<_> = (0..1000)
            .map(|_| {
                uniform3(
                    &mut r,
                    Vector3::new(-1.0, -2.0, 0.0),
                    Vector3::new(3.0, 2.0, 0.5),
                )
            })
            .collect();
        let tree = KdTree3::build(&pts).unwrap();
        assert_eq!(tree.len(), 1000);
        for _ in 0..500 {
            let q = uniform3(
                &mut r,
                Vector3::new(-2.0, -3.0, -1.0),
                Vector3::new(4.0, 3.0, 1.0),
            );
            let (bi, bd) = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p - q).norm_squared()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            let (ti, td) = tree.nearest(&q).unwrap();
            assert_eq!(ti, bi);
            assert_eq!(td, bd);
            // Radius-limited query agrees with the brute-force threshold test.
            let within = tree.nearest_within(&q, 0.05);
            assert_eq!(within.is_some(), bd <= 0.05 * 0.05);
        }
        assert!(KdTree3::build(&[])
            .unwrap()
            .nearest(&Vector3::zeros())
            .is_none());
        assert!(KdTree3::build(&[Vector3::new(f64::NAN, 0.0, 0.0)]).is_err());
    }
}
