//! Generic RANSAC (Fischler & Bolles 1981) with adaptive iteration count, deterministic
//! seeding and a final refit on the inliers.
//!
//! # Algorithm
//!
//! With `n` data, sample size `s`, inlier threshold `τ` and confidence `p`:
//!
//! 1. iteration `k = 1, 2, …`: draw `s` distinct data uniformly (ChaCha8 seeded with
//!    [`RansacOptions::seed`]), fit all candidate models ([`RansacModel::fit`]) and count
//!    the inliers `residual ≤ τ` of each. A candidate replaces the best model when it has
//!    more inliers (ties: smaller sum of inlier residuals).
//! 2. Each time the best inlier count grows, the inlier ratio `w = inliers / n` and the
//!    required number of iterations are updated:
//!    `N(w) = ⌈log(1 − p) / log(1 − wˢ)⌉` (clamped to `[1, max_iterations]`), see
//!    [`required_iterations`].
//! 3. The loop stops after iteration `k` as soon as `k ≥ max(N(w_best), min_iterations)` or
//!    `k = max_iterations`. Hence the reported count is exactly
//!    `max(N(w_final), last_improvement, min_iterations)` clamped to `max_iterations`, where
//!    `last_improvement` is the iteration that found the final best hypothesis.
//! 4. Refit ([`RansacModel::refit`], optional): the model is re-estimated from all inliers
//!    and kept if it has at least as many inliers; repeated while the inlier set grows
//!    (at most 5 rounds).
//! 5. [`RansacModel::finalize`] completes the model from its inliers (same predictions).
//!
//! # Threshold units
//!
//! There is no default threshold: a number that is right for one estimator is wrong by a
//! factor `f` (≈ 460 for EuRoC) for another. [`RansacOptions::threshold`] is an
//! [`InlierThreshold`]: either in pixels with the focal length
//! ([`RansacOptions::pixels`]`(px, focal)`, converted to `τ = px / focal` for estimators whose
//! residuals live on the normalised image plane, used as is for pixel-space estimators,
//! according to [`RansacModel::residual_units`]), or explicitly in the residual's own units
//! ([`InlierThreshold::Residual`]). Left [`InlierThreshold::Unset`], [`ransac`] returns
//! [`GeometryError::InvalidInput`].

use super::error::{GeometryError, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Units of the residual of a [`RansacModel`], which decide how an
/// [`InlierThreshold::Pixels`] threshold is converted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ResidualUnits {
    /// Normalised image plane (`K⁻¹ (u, v, 1)`, so `1 px ≈ 1/f`): bearing-based estimators
    /// (essential matrix, PnP).
    NormalizedImagePlane,
    /// Pixels: estimators on raw pixel coordinates (fundamental matrix).
    Pixels,
    /// Not declared (the trait's default): only [`InlierThreshold::Residual`] is accepted.
    Unspecified,
}

/// The RANSAC inlier threshold together with its units (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub enum InlierThreshold {
    /// No threshold (the default): [`ransac`] refuses to run, since no single number suits
    /// every estimator and camera.
    #[default]
    Unset,
    /// A threshold `τ ≥ 0` in the units of [`RansacModel::residual`] itself.
    Residual(f64),
    /// `px ≥ 0` pixels on an image of focal length `focal > 0` (px): `τ = px / focal` for
    /// [`ResidualUnits::NormalizedImagePlane`], `τ = px` for [`ResidualUnits::Pixels`].
    Pixels {
        /// Threshold in pixels.
        px: f64,
        /// Focal length in pixels (for a non-square pixel, e.g. the mean of `fx` and `fy`).
        focal: f64,
    },
}

impl InlierThreshold {
    /// The threshold in the residual's units for an estimator with residuals in `units`.
    ///
    /// Errors ([`GeometryError::InvalidInput`]): [`InlierThreshold::Unset`], a negative or
    /// non-finite value, a focal length that is not finite and `> 0`, or pixels for an
    /// estimator of [`ResidualUnits::Unspecified`] units.
    pub fn resolve(&self, units: ResidualUnits) -> Result<f64> {
        let tau = match *self {
            InlierThreshold::Unset => {
                return Err(GeometryError::InvalidInput(
                    "RANSAC threshold not set: use RansacOptions::pixels(px, focal) or InlierThreshold::Residual(τ)",
                ))
            }
            InlierThreshold::Residual(tau) => tau,
            InlierThreshold::Pixels { px, focal } => {
                if !(focal.is_finite() && focal > 0.0) {
                    return Err(GeometryError::InvalidInput(
                        "focal length of a pixel threshold must be finite and > 0",
                    ));
                }
                match units {
                    ResidualUnits::NormalizedImagePlane => px / focal,
                    ResidualUnits::Pixels => px,
                    ResidualUnits::Unspecified => {
                        return Err(GeometryError::InvalidInput(
                            "this estimator does not declare its residual units: give the threshold as InlierThreshold::Residual(τ)",
                        ))
                    }
                }
            }
        };
        if !(tau.is_finite() && tau >= 0.0) {
            return Err(GeometryError::InvalidInput(
                "RANSAC threshold must be finite and >= 0",
            ));
        }
        Ok(tau)
    }
}

/// A model that RANSAC can estimate from minimal samples.
pub trait RansacModel {
    /// The estimated model (e.g. an essential matrix or a pose).
    type Model: Clone;
    /// One datum (e.g. a correspondence).
    type Datum: Clone;

    /// Minimal number of data needed by [`RansacModel::fit`] (`s`).
    fn sample_size(&self) -> usize;

    /// Fits models to a sample of exactly [`RansacModel::sample_size`] data; minimal solvers
    /// may return several candidates (or none for a degenerate sample).
    fn fit(&self, sample: &[Self::Datum]) -> Vec<Self::Model>;

    /// Non-negative residual of one datum under a model (compared with the threshold).
    fn residual(&self, model: &Self::Model, datum: &Self::Datum) -> f64;

    /// Units of [`RansacModel::residual`], used to convert an [`InlierThreshold::Pixels`]
    /// threshold. The default, [`ResidualUnits::Unspecified`], accepts only
    /// [`InlierThreshold::Residual`].
    fn residual_units(&self) -> ResidualUnits {
        ResidualUnits::Unspecified
    }

    /// Optional non-minimal re-estimation from all inliers, starting from `model`.
    /// The default keeps the model (`None`).
    fn refit(&self, _inliers: &[Self::Datum], _model: &Self::Model) -> Option<Self::Model> {
        None
    }

    /// Completes the returned model from its final inliers, without changing what it
    /// predicts (e.g. the pose of an essential matrix that no refit replaced). Called once,
    /// after the refit; the default returns the model unchanged.
    fn finalize(&self, _inliers: &[Self::Datum], model: Self::Model) -> Self::Model {
        model
    }
}

/// Options of [`ransac`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RansacOptions {
    /// Inlier threshold on [`RansacModel::residual`] (inclusive), with its units. The default
    /// is [`InlierThreshold::Unset`]: it must be given (see [`RansacOptions::pixels`]).
    pub threshold: InlierThreshold,
    /// Probability `p` of drawing at least one all-inlier sample (default 0.99).
    pub confidence: f64,
    /// Hard cap on the number of iterations (default 10 000).
    pub max_iterations: usize,
    /// Minimum number of iterations (default 0).
    pub min_iterations: usize,
    /// Seed of the ChaCha8 generator (default 0): equal seeds give equal results.
    pub seed: u64,
    /// Re-estimate the model from its inliers at the end (default `true`).
    pub refit: bool,
}

impl Default for RansacOptions {
    fn default() -> Self {
        Self {
            threshold: InlierThreshold::Unset,
            confidence: 0.99,
            max_iterations: 10_000,
            min_iterations: 0,
            seed: 0,
            refit: true,
        }
    }
}

impl RansacOptions {
    /// Default options with a threshold of `px` pixels on an image of focal length `focal`
    /// (px): `px / focal` on the normalised image plane (e.g. 1 px at `f = 460` is `0.0022`).
    pub fn pixels(px: f64, focal: f64) -> Self {
        Self {
            threshold: InlierThreshold::Pixels { px, focal },
            ..Self::default()
        }
    }

    /// Default options with a threshold `tau` in the residual's own units.
    pub fn residual(tau: f64) -> Self {
        Self {
            threshold: InlierThreshold::Residual(tau),
            ..Self::default()
        }
    }
}

/// Result of [`ransac`].
#[derive(Debug, Clone, PartialEq)]
pub struct RansacResult<M> {
    /// Best model (after the optional refit).
    pub model: M,
    /// Inlier flag per datum for `model`.
    pub inliers: Vec<bool>,
    /// Number of inliers of `model`.
    pub num_inliers: usize,
    /// Number of sampling iterations performed.
    pub iterations: usize,
    /// Iteration at which the best sampled hypothesis was found.
    pub last_improvement: usize,
    /// Inlier ratio `w` of the best sampled hypothesis (before the refit), the value used
    /// in the last update of the iteration bound.
    pub sample_inlier_ratio: f64,
    /// `N(w)` for `w = sample_inlier_ratio` (see [`required_iterations`]).
    pub required_iterations: usize,
    /// The threshold that was applied, in the residual's units
    /// ([`InlierThreshold::resolve`]).
    pub threshold: f64,
}

/// Adaptive iteration bound `N = ⌈log(1 − p) / log(1 − wˢ)⌉`, clamped to
/// `[1, max_iterations]` (`w ≤ 0` or `wˢ` below machine precision give `max_iterations`,
/// `w ≥ 1` gives 1).
pub fn required_iterations(
    confidence: f64,
    inlier_ratio: f64,
    sample_size: usize,
    max_iterations: usize,
) -> usize {
    let max_it = max_iterations.max(1);
    if inlier_ratio.is_nan() || inlier_ratio <= 0.0 {
        return max_it;
    }
    if inlier_ratio >= 1.0 || confidence <= 0.0 {
        return 1;
    }
    let p = confidence.min(1.0 - 1e-16);
    let ws = inlier_ratio.powi(sample_size as i32);
    let denom = (-ws).ln_1p();
    if denom.is_nan() || denom >= 0.0 {
        return max_it;
    }
    let n = ((1.0 - p).ln() / denom).ceil();
    if !n.is_finite() || n >= max_it as f64 {
        max_it
    } else {
        (n as usize).max(1)
    }
}

/// Inlier flags, count and inlier residual sum of a model.
fn score<E: RansacModel>(
    est: &E,
    model: &E::Model,
    data: &[E::Datum],
    threshold: f64,
) -> (Vec<bool>, usize, f64) {
    let mut flags = Vec::with_capacity(data.len());
    let mut count = 0;
    let mut sum = 0.0;
    for d in data {
        let r = est.residual(model, d);
        let inl = r <= threshold;
        if inl {
            count += 1;
            sum += r;
        }
        flags.push(inl);
    }
    (flags, count, sum)
}

/// Runs RANSAC (see the module docs).
///
/// Errors: fewer data than the sample size ([`GeometryError::NotEnoughData`]), an unset or
/// invalid threshold ([`InlierThreshold::resolve`]), an invalid confidence / sample size
/// ([`GeometryError::InvalidInput`]), and
/// [`GeometryError::NoSolution`] if no sample produced any model.
pub fn ransac<E: RansacModel>(
    estimator: &E,
    data: &[E::Datum],
    options: &RansacOptions,
) -> Result<RansacResult<E::Model>> {
    let s = estimator.sample_size();
    let n = data.len();
    if s == 0 {
        return Err(GeometryError::InvalidInput("sample size must be positive"));
    }
    if n < s {
        return Err(GeometryError::NotEnoughData { needed: s, got: n });
    }
    let threshold = options.threshold.resolve(estimator.residual_units())?;
    if !(options.confidence > 0.0 && options.confidence < 1.0) {
        return Err(GeometryError::InvalidInput("confidence must be in (0, 1)"));
    }
    let max_it = options.max_iterations.max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut best: Option<(E::Model, Vec<bool>, usize, f64)> = None;
    let mut required = max_it;
    let mut last_improvement = 0;
    let mut iterations = 0;
    let mut sample: Vec<E::Datum> = Vec::with_capacity(s);
    while iterations < max_it && iterations < required.max(options.min_iterations) {
        iterations += 1;
        sample.clear();
        for i in rand::seq::index::sample(&mut rng, n, s).iter() {
            sample.push(data[i].clone());
        }
        for model in estimator.fit(&sample) {
            let (flags, count, sum) = score(estimator, &model, data, threshold);
            let better = match &best {
                None => true,
                Some((_, _, c, rs)) => count > *c || (count == *c && sum < *rs),
            };
            if better {
                let grew = best.as_ref().is_none_or(|b| count > b.2);
                best = Some((model, flags, count, sum));
                last_improvement = iterations;
                if grew {
                    required =
                        required_iterations(options.confidence, count as f64 / n as f64, s, max_it);
                }
            }
        }
    }
    let (mut model, mut flags, mut count, best_sum) = best.ok_or(GeometryError::NoSolution)?;
    let _ = best_sum;
    let sample_inlier_ratio = count as f64 / n as f64;
    if options.refit {
        for _ in 0..5 {
            if count < s {
                break;
            }
            let inl: Vec<E::Datum> = data
                .iter()
                .zip(&flags)
                .filter(|(_, f)| **f)
                .map(|(d, _)| d.clone())
                .collect();
            let Some(refined) = estimator.refit(&inl, &model) else {
                break;
            };
            let (rflags, rcount, _) = score(estimator, &refined, data, threshold);
            if rcount < count {
                break;
            }
            let unchanged = rflags == flags;
            model = refined;
            flags = rflags;
            count = rcount;
            if unchanged {
                break;
            }
        }
    }
    let inl: Vec<E::Datum> = data
        .iter()
        .zip(&flags)
        .filter(|(_, f)| **f)
        .map(|(d, _)| d.clone())
        .collect();
    let model = estimator.finalize(&inl, model);
    Ok(RansacResult {
        model,
        inliers: flags,
        num_inliers: count,
        iterations,
        last_improvement,
        sample_inlier_ratio,
        required_iterations: required_iterations(
            options.confidence,
            sample_inlier_ratio,
            s,
            max_it,
        ),
        threshold,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::essential::{recover_pose, CheiralityOptions};
    use super::super::five_point::EssentialEstimator;
    use super::super::fundamental::tests::{k, pixel};
    use super::super::fundamental::{sampson_distance_fundamental, FundamentalEstimator};
    use super::super::p3p::PnPEstimator;
    use super::super::test_util::{
        gauss, observe, random_camera, random_rotation, rng, scene_points,
    };
    use super::*;
    use factorgraph::lie::{rotation_angle, Se3};
    use nalgebra::{Vector2, Vector3};
    use rand::Rng;
    use rand_chacha::ChaCha8Rng;

    /// 2-D line `a x + b y + c = 0` (`a² + b² = 1`) for testing the generic machinery.
    struct LineEstimator;
    impl RansacModel for LineEstimator {
        type Model = (f64, f64, f64);
        type Datum = Vector2<f64>;
        fn sample_size(&self) -> usize {
            2
        }
        fn fit(&self, s: &[Vector2<f64>]) -> Vec<(f64, f64, f64)> {
            let d = s[1] - s[0];
            if d.norm() == 0.0 {
                return vec![];
            }
            let nrm = Vector2::new(-d.y, d.x).normalize();
            vec![(nrm.x, nrm.y, -nrm.dot(&s[0]))]
        }
        fn residual(&self, m: &(f64, f64, f64), p: &Vector2<f64>) -> f64 {
            (m.0 * p.x + m.1 * p.y + m.2).abs()
        }
    }

    /// Checks the documented iteration-count rule.
    fn check_iterations<M>(res: &RansacResult<M>, opts: &RansacOptions, s: usize) {
        println!(
            "MEASURE ransac iterations {} last_improvement {} w {} inliers {}",
            res.iterations, res.last_improvement, res.sample_inlier_ratio, res.num_inliers
        );
        let n_w = required_iterations(
            opts.confidence,
            res.sample_inlier_ratio,
            s,
            opts.max_iterations,
        );
        assert_eq!(res.required_iterations, n_w);
        assert_eq!(
            res.iterations,
            n_w.max(res.last_improvement).min(opts.max_iterations),
            "{} {n_w} {}",
            res.iterations,
            res.last_improvement
        );
        assert!(
            res.iterations * 5 < opts.max_iterations,
            "{}",
            res.iterations
        );
    }

    fn recall_and_false(res_inliers: &[bool], truth: &[bool]) -> (f64, usize) {
        let true_total = truth.iter().filter(|t| **t).count();
        let found = res_inliers
            .iter()
            .zip(truth)
            .filter(|(a, b)| **a && **b)
            .count();
        let false_pos = res_inliers
            .iter()
            .zip(truth)
            .filter(|(a, b)| **a && !**b)
            .count();
        (found as f64 / true_total as f64, false_pos)
    }

    #[test]
    fn thresholds_carry_their_units() {
        use super::super::essential::tests::two_view;
        let px = InlierThreshold::Pixels {
            px: 2.0,
            focal: 460.0,
        };
        assert_eq!(
            px.resolve(ResidualUnits::NormalizedImagePlane).unwrap(),
            2.0 / 460.0
        );
        assert_eq!(px.resolve(ResidualUnits::Pixels).unwrap(), 2.0);
        assert!(matches!(
            px.resolve(ResidualUnits::Unspecified),
            Err(GeometryError::InvalidInput(_))
        ));
        assert_eq!(
            InlierThreshold::Residual(0.5)
                .resolve(ResidualUnits::Unspecified)
                .unwrap(),
            0.5
        );
        for bad in [
            InlierThreshold::Unset,
            InlierThreshold::Residual(-1.0),
            InlierThreshold::Residual(f64::NAN),
            InlierThreshold::Pixels {
                px: 1.0,
                focal: 0.0,
            },
        ] {
            assert!(matches!(
                bad.resolve(ResidualUnits::Pixels),
                Err(GeometryError::InvalidInput(_))
            ));
        }
        // No silent default: RansacOptions::default() does not run.
        let mut r = rng(105);
        let (_, x1, x2) = two_view(&mut r, 20, 0.0, 1.0);
        let data: Vec<_> = x1.into_iter().zip(x2).collect();
        assert!(matches!(
            ransac(&EssentialEstimator, &data, &RansacOptions::default()),
            Err(GeometryError::InvalidInput(_))
        ));
        let res = ransac(
            &EssentialEstimator,
            &data,
            &RansacOptions::pixels(1.0, 460.0),
        )
        .unwrap();
        assert_eq!(res.threshold, 1.0 / 460.0);
        assert_eq!(res.num_inliers, 20);
        // Options round-trip through serde with their units.
        let json = serde_json::to_string(&RansacOptions::pixels(1.5, 458.0)).unwrap();
        let back: RansacOptions = serde_json::from_str(&json).unwrap();
        assert_eq!(back, RansacOptions::pixels(1.5, 458.0));
    }

    #[test]
    fn required_iterations_formula() {
        // w = 0.5, s = 5, p = 0.99: log(0.01)/log(1 − 1/32) = 145.07 → 146
        assert_eq!(required_iterations(0.99, 0.5, 5, 10_000), 146);
        assert_eq!(required_iterations(0.99, 0.5, 2, 10_000), 17); // 16.008 → 17
        assert_eq!(required_iterations(0.99, 1.0, 5, 10_000), 1);
        assert_eq!(required_iterations(0.99, 0.0, 5, 10_000), 10_000);
        assert_eq!(required_iterations(0.99, 0.01, 8, 500), 500);
    }

    #[test]
    fn ransac_line_with_half_outliers() {
        let mut r = rng(101);
        let mut data = Vec::new();
        let mut truth = Vec::new();
        for i in 0..200 {
            if i % 2 == 0 {
                let x: f64 = r.random_range(-10.0..10.0);
                data.push(Vector2::new(x, 0.5 * x + 1.0 + 0.01 * gauss(&mut r)));
                truth.push(true);
            } else {
                data.push(Vector2::new(
                    r.random_range(-10.0..10.0),
                    r.random_range(-10.0..10.0),
                ));
                truth.push(false);
            }
        }
        let opts = RansacOptions {
            threshold: InlierThreshold::Residual(0.05),
            seed: 7,
            ..Default::default()
        };
        let res = ransac(&LineEstimator, &data, &opts).unwrap();
        let (recall, false_pos) = recall_and_false(&res.inliers, &truth);
        println!("MEASURE line recall {recall} false {false_pos}");
        assert!(recall >= 0.95 && false_pos <= 3, "{recall} {false_pos}");
        let slope = -res.model.0 / res.model.1;
        assert!((slope - 0.5).abs() < 0.01, "{slope}");
        check_iterations(&res, &opts, 2);
        // Deterministic for a fixed seed.
        assert_eq!(ransac(&LineEstimator, &data, &opts).unwrap(), res);
        assert!(matches!(
            ransac(&LineEstimator, &data[..1], &opts),
            Err(GeometryError::NotEnoughData { .. })
        ));
    }

    #[test]
    fn ransac_essential_five_point_half_outliers() {
        let mut r = rng(102);
        let rot = random_rotation(&mut r, 0.3);
        let t21 = Se3::from_matrix_parts(rot, -(rot * Vector3::new(0.8, -0.3, 0.2)));
        let pts = scene_points(&mut r, 100);
        let sigma = 0.001; // 0.5 px at f = 500
        let mut data = Vec::new();
        let mut truth = Vec::new();
        for p in &pts {
            data.push((
                observe(&mut r, &Se3::identity(), p, sigma),
                observe(&mut r, &t21, p, sigma),
            ));
            truth.push(true);
            let q = scene_points(&mut r, 2);
            data.push((
                observe(&mut r, &Se3::identity(), &q[0], 0.0),
                observe(&mut r, &t21, &q[1], 0.0),
            ));
            truth.push(false);
        }
        let opts = RansacOptions {
            threshold: InlierThreshold::Pixels {
                px: 2.0,
                focal: 500.0,
            },
            seed: 1,
            ..Default::default()
        };
        let res = ransac(&EssentialEstimator, &data, &opts).unwrap();
        let (recall, false_pos) = recall_and_false(&res.inliers, &truth);
        println!("MEASURE E recall {recall} false {false_pos}");
        assert!(recall >= 0.95 && false_pos <= 5, "{recall} {false_pos}");
        check_iterations(&res, &opts, 5);
        let inliers: Vec<_> = data
            .iter()
            .zip(&res.inliers)
            .filter(|(_, f)| **f)
            .map(|(d, _)| *d)
            .collect();
        let rel = recover_pose(
            &res.model.essential,
            &inliers,
            &CheiralityOptions::default(),
        )
        .unwrap();
        // The refit pose is returned with the model and is the one recover_pose selects.
        let pose = res.model.pose.unwrap();
        assert!(pose.rotation_angle_to(&rel.pose) < 1e-12);
        assert!((pose.translation - rel.pose.translation).norm() < 1e-12);
        let rot_err =
            rotation_angle(&(rel.pose.rotation_matrix().transpose() * t21.rotation_matrix()));
        let t_err = (rel.pose.translation - t21.translation.normalize()).norm();
        println!("MEASURE E ransac rot {rot_err} t {t_err}");
        assert!(rot_err < 0.01 && t_err < 0.05, "{rot_err} {t_err}");
    }

    #[test]
    fn ransac_fundamental_eight_point_half_outliers() {
        let mut r = rng(103);
        let rot = random_rotation(&mut r, 0.3);
        let t21 = Se3::from_matrix_parts(rot, -(rot * Vector3::new(-0.7, 0.4, 0.3)));
        let kk = k();
        let mut data = Vec::new();
        let mut truth = Vec::new();
        for p in scene_points(&mut r, 150) {
            let noise = |r: &mut ChaCha8Rng| Vector2::new(0.5 * gauss(r), 0.5 * gauss(r));
            data.push((
                pixel(&kk, &Se3::identity(), &p) + noise(&mut r),
                pixel(&kk, &t21, &p) + noise(&mut r),
            ));
            truth.push(true);
            let u = Vector2::new(r.random_range(0.0..640.0), r.random_range(0.0..480.0));
            let v = Vector2::new(r.random_range(0.0..640.0), r.random_range(0.0..480.0));
            data.push((u, v));
            truth.push(false);
        }
        let opts = RansacOptions {
            threshold: InlierThreshold::Pixels {
                px: 2.0,
                focal: 460.0,
            },
            seed: 3,
            max_iterations: 20_000,
            ..Default::default()
        };
        let res = ransac(&FundamentalEstimator, &data, &opts).unwrap();
        let (recall, false_pos) = recall_and_false(&res.inliers, &truth);
        println!("MEASURE F recall {recall} false {false_pos}");
        assert!(recall >= 0.95 && false_pos <= 6, "{recall} {false_pos}");
        check_iterations(&res, &opts, 8);
        // Noise-free test correspondences have sub-pixel epipolar error under the estimate.
        for p in scene_points(&mut r, 20) {
            let d = sampson_distance_fundamental(
                &res.model,
                &pixel(&kk, &Se3::identity(), &p),
                &pixel(&kk, &t21, &p),
            );
            assert!(d < 1.0, "{d}");
        }
    }

    #[test]
    fn ransac_pnp_p3p_half_outliers() {
        let mut r = rng(104);
        let cam = random_camera(&mut r);
        let mut data = Vec::new();
        let mut truth = Vec::new();
        for p in scene_points(&mut r, 100) {
            data.push((p, observe(&mut r, &cam, &p, 0.001)));
            truth.push(true);
            let wrong = scene_points(&mut r, 1)[0];
            data.push((p, observe(&mut r, &cam, &wrong, 0.0)));
            truth.push(false);
        }
        let opts = RansacOptions {
            seed: 9,
            ..RansacOptions::pixels(2.0, 500.0)
        };
        let res = ransac(&PnPEstimator::default(), &data, &opts).unwrap();
        let (recall, false_pos) = recall_and_false(&res.inliers, &truth);
        println!("MEASURE PnP recall {recall} false {false_pos}");
        assert!(recall >= 0.95 && false_pos <= 5, "{recall} {false_pos}");
        check_iterations(&res, &opts, 3);
        let rot_err =
            rotation_angle(&(res.model.rotation_matrix().transpose() * cam.rotation_matrix()));
        let t_err = (res.model.translation - cam.translation).norm();
        println!("MEASURE PnP ransac rot {rot_err} t {t_err}");
        assert!(rot_err < 2e-3 && t_err < 0.02, "{rot_err} {t_err}");
    }
}
