//! Probabilistic ICP: rigid registration of a point cloud to a Gaussian-mixture model by
//! expectation–maximisation (EM), with σ annealing, an outlier component and a robust
//! (generalised-Gaussian) kernel.
//!
//! # Model
//!
//! Every model point `m_j` is a ball with scale `σ_j = σ s_j` (`s_j` a per-point factor, `σ`
//! the annealed global scale) and mixture weight `α_j` (`Σ α_j = 1`); a uniform component of
//! weight `w` over the model's bounding box (volume `V`) absorbs outliers. The source points
//! `x_i` are mapped by `T = T_model_source`, `y_i = R x_i + t`, and
//!
//! ```text
//! p(y) = (1 − w) Σ_j α_j c_β σ_j⁻³ exp(−½ (|y − m_j| / σ_j)^β) + w / V,
//! c_β  = β / (4π 2^{3/β} Γ(3/β))          (c_2 = (2π)^{-3/2}, the Gaussian),
//! ```
//!
//! with `β = 2` the Gaussian ball and `β ∈ (0, 2)` the robust variant (heavier tails, the
//! kernel `exp(−|x − m|^β / 2σ^β)`). The registration maximises `Σ_i log p(R x_i + t)`.
//!
//! # EM
//!
//! * **E-step** (soft correspondences): `γ_ij = (1 − w) α_j N_j(y_i) / p(y_i)` (log-sum-exp).
//! * **M-step** (weighted Kabsch): the expected complete-data cost
//!   `½ Σ_ij γ_ij (d_ij / σ_j)^β` is majorised at the current distances by
//!   `Σ_ij ω_ij d_ij²` with `ω_ij = γ_ij (β/2) d_ij^{β−2} / (2σ_j^β)` (for `β = 2`:
//!   `γ_ij / 2σ_j²`, plain EM); with `W_i = Σ_j ω_ij` and `m̄_i = Σ_j ω_ij m_j / W_i` this is
//!   `Σ_i W_i |R x_i + t − m̄_i|² + const`, solved exactly by weighted Kabsch.
//! * **Annealing**: `σ ← max(ρ σ, σ_min)` after every iteration, from a large `σ₀` (the RMS
//!   spread of the model by default) — a wide basin first, precision at the end.
//!
//! As `σ → 0` with `w = 0` each `γ_ij` becomes the indicator of the nearest model point, and
//! the M-step the Kabsch step of point-to-point ICP
//! ([`icp_point_to_point`](super::icp_point_to_point)): ICP is the σ → 0 limit of this EM.
//!
//! Cost: `O(N M)` per iteration (every pair is weighed); meant for clouds of up to a few
//! thousand points.

use super::error::{GeometryError, Result};
use super::kabsch::weighted_umeyama;
use factorgraph::lie::Se3;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Options of [`probabilistic_icp`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProbabilisticIcpOptions {
    /// Maximum number of EM iterations (default 200).
    pub max_iterations: usize,
    /// Initial global scale `σ₀` (units of the points); `None` (default): the RMS distance of
    /// the model points to their centroid.
    pub initial_sigma: Option<f64>,
    /// Final global scale `σ_min`; `None` (default): `1e-3 σ₀`.
    pub min_sigma: Option<f64>,
    /// Annealing factor `ρ ∈ (0, 1]` applied to `σ` after every iteration (default 0.9).
    pub annealing_rate: f64,
    /// Weight `w ∈ [0, 1)` of the uniform outlier component (default 0.1).
    pub outlier_weight: f64,
    /// Kernel exponent `β ∈ (0, 2]`: 2 (default) Gaussian balls, below 2 the robust kernel.
    pub beta: f64,
    /// Converged when `σ = σ_min` and the step `|δθ| + |δt| / σ₀` is below this (default 1e-10).
    pub tolerance: f64,
}

impl Default for ProbabilisticIcpOptions {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            initial_sigma: None,
            min_sigma: None,
            annealing_rate: 0.9,
            outlier_weight: 0.1,
            beta: 2.0,
            tolerance: 1e-10,
        }
    }
}

impl ProbabilisticIcpOptions {
    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<()> {
        let positive = |x: Option<f64>| x.is_none_or(|v| v.is_finite() && v > 0.0);
        if !(positive(self.initial_sigma) && positive(self.min_sigma)) {
            return Err(GeometryError::InvalidInput("sigmas must be finite and > 0"));
        }
        if !(self.annealing_rate > 0.0 && self.annealing_rate <= 1.0) {
            return Err(GeometryError::InvalidInput(
                "annealing rate must be in (0, 1]",
            ));
        }
        if !(self.outlier_weight >= 0.0 && self.outlier_weight < 1.0) {
            return Err(GeometryError::InvalidInput(
                "outlier weight must be in [0, 1)",
            ));
        }
        if !(self.beta > 0.0 && self.beta <= 2.0) {
            return Err(GeometryError::InvalidInput("beta must be in (0, 2]"));
        }
        if self.max_iterations == 0 || !(self.tolerance >= 0.0) {
            return Err(GeometryError::InvalidInput(
                "max_iterations must be > 0 and tolerance ≥ 0",
            ));
        }
        Ok(())
    }
}

/// The Gaussian-mixture model: means `m_j`, per-point scale factors `s_j > 0` and mixture
/// weights `α_j` (normalised to sum 1).
#[derive(Debug, Clone, PartialEq)]
pub struct MixtureModel {
    means: Vec<Vector3<f64>>,
    scales: Vec<f64>,
    log_weights: Vec<f64>,
}

impl MixtureModel {
    /// Equal scales and weights.
    pub fn isotropic(means: &[Vector3<f64>]) -> Result<Self> {
        Self::new(means, &vec![1.0; means.len()], &vec![1.0; means.len()])
    }

    /// Per-point scale factors `s_j > 0` and weights `α_j > 0` (normalised here). Errors:
    /// fewer than 3 points, mismatched lengths, non-finite or non-positive values.
    pub fn new(means: &[Vector3<f64>], scales: &[f64], weights: &[f64]) -> Result<Self> {
        if means.len() < 3 {
            return Err(GeometryError::NotEnoughData {
                needed: 3,
                got: means.len(),
            });
        }
        for other in [scales.len(), weights.len()] {
            if other != means.len() {
                return Err(GeometryError::LengthMismatch {
                    left: means.len(),
                    right: other,
                });
            }
        }
        if !means.iter().all(|m| m.iter().all(|x| x.is_finite()))
            || !scales
                .iter()
                .chain(weights)
                .all(|v| v.is_finite() && *v > 0.0)
        {
            return Err(GeometryError::InvalidInput(
                "model points must be finite, scales and weights > 0",
            ));
        }
        let total: f64 = weights.iter().sum();
        Ok(Self {
            means: means.to_vec(),
            scales: scales.to_vec(),
            log_weights: weights.iter().map(|w| (w / total).ln()).collect(),
        })
    }

    /// The means `m_j`.
    pub fn means(&self) -> &[Vector3<f64>] {
        &self.means
    }

    /// RMS distance of the means to their centroid.
    fn spread(&self) -> f64 {
        let n = self.means.len() as f64;
        let c = self.means.iter().sum::<Vector3<f64>>() / n;
        (self
            .means
            .iter()
            .map(|m| (m - c).norm_squared())
            .sum::<f64>()
            / n)
            .sqrt()
    }

    /// Volume of the axis-aligned bounding box (floored at `spread³ · 1e-6`).
    fn volume(&self) -> f64 {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for m in &self.means {
            lo = lo.inf(m);
            hi = hi.sup(m);
        }
        let e = hi - lo;
        (e.x * e.y * e.z).max(1e-6 * self.spread().powi(3))
    }
}

/// Result of [`probabilistic_icp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbabilisticIcpResult {
    /// `T_model_source`: `model ≈ R source + t`.
    pub transform: Se3,
    /// Number of EM iterations.
    pub iterations: usize,
    /// Final global scale `σ`.
    pub sigma: f64,
    /// Mean log-likelihood `(1/N) Σ_i log p(R x_i + t)` at the final σ.
    pub mean_log_likelihood: f64,
    /// `true` when the tolerance was met at `σ_min` before `max_iterations`.
    pub converged: bool,
}

/// `ln Γ(x)` for `x > 0` (Lanczos, g = 7, 9 terms; relative error ~1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 − x) = π / sin(πx).
        return (PI / (PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// `ln c_β` of the 3-D generalised Gaussian `c_β σ⁻³ exp(−½ (r/σ)^β)`.
fn ln_normalizer(beta: f64) -> f64 {
    beta.ln() - (4.0 * PI).ln() - (3.0 / beta) * 2f64.ln() - ln_gamma(3.0 / beta)
}

/// Registers `source` to the mixture `model` by EM from `initial` (`T_model_source`), see the
/// module docs. Errors: fewer than 3 source points, non-finite input, invalid options, a
/// degenerate weighted Kabsch step (all weight on collinear points).
pub fn probabilistic_icp(
    source: &[Vector3<f64>],
    model: &MixtureModel,
    initial: &Se3,
    options: &ProbabilisticIcpOptions,
) -> Result<ProbabilisticIcpResult> {
    options.validate()?;
    if source.len() < 3 {
        return Err(GeometryError::NotEnoughData {
            needed: 3,
            got: source.len(),
        });
    }
    if !source.iter().all(|p| p.iter().all(|x| x.is_finite()))
        || !initial.translation.iter().all(|x| x.is_finite())
    {
        return Err(GeometryError::InvalidInput(
            "non-finite source point or initial pose",
        ));
    }
    let sigma0 = options
        .initial_sigma
        .unwrap_or_else(|| model.spread())
        .max(f64::MIN_POSITIVE);
    let sigma_min = options.min_sigma.unwrap_or(1e-3 * sigma0).min(sigma0);
    let beta = options.beta;
    let ln_c = ln_normalizer(beta);
    let w = options.outlier_weight;
    let ln_outlier = if w > 0.0 {
        w.ln() - model.volume().ln()
    } else {
        f64::NEG_INFINITY
    };
    let ln_inlier = (1.0 - w).ln();

    let mut transform = *initial;
    let mut sigma = sigma0;
    let mut targets = vec![Vector3::zeros(); source.len()];
    let mut weights = vec![0.0; source.len()];
    let mut log_terms = vec![0.0; model.means.len()];
    let mut mean_ll = f64::NEG_INFINITY;
    let (mut iterations, mut converged) = (0, false);
    while iterations < options.max_iterations {
        iterations += 1;
        // E-step and the majorised M-step weights.
        let mut ll = 0.0;
        for (i, x) in source.iter().enumerate() {
            let y = transform.act(x);
            let mut max_term = ln_outlier;
            for (j, m) in model.means.iter().enumerate() {
                let sj = sigma * model.scales[j];
                let d = (y - m).norm();
                let term = ln_inlier + model.log_weights[j] + ln_c
                    - 3.0 * sj.ln()
                    - 0.5 * (d / sj).powf(beta);
                log_terms[j] = term;
                max_term = max_term.max(term);
            }
            let mut total = (ln_outlier - max_term).exp();
            for t in &log_terms {
                total += (t - max_term).exp();
            }
            let ln_p = max_term + total.ln();
            ll += ln_p;
            let (mut wsum, mut msum) = (0.0, Vector3::zeros());
            for (j, m) in model.means.iter().enumerate() {
                let gamma = (log_terms[j] - ln_p).exp();
                if gamma < 1e-300 {
                    continue;
                }
                let sj = sigma * model.scales[j];
                let omega = if beta == 2.0 {
                    gamma / (2.0 * sj * sj)
                } else {
                    let d = (y - m).norm().max(1e-9 * sj);
                    gamma * 0.25 * beta * d.powf(beta - 2.0) / sj.powf(beta)
                };
                wsum += omega;
                msum += omega * m;
            }
            weights[i] = wsum;
            targets[i] = if wsum > 0.0 { msum / wsum } else { y };
        }
        mean_ll = ll / source.len() as f64;
        // M-step: weighted Kabsch (weights rescaled: only their ratios matter).
        let wmax = weights.iter().fold(0.0_f64, |a, &b| a.max(b));
        if !(wmax > 0.0 && wmax.is_finite()) {
            return Err(GeometryError::Numerical(
                "all correspondence weights vanished",
            ));
        }
        weights.iter_mut().for_each(|v| *v /= wmax);
        let fit = weighted_umeyama(source, &targets, &weights, false)?;
        let q = fit.rotation;
        let step = q.angle_to(&transform.rotation)
            + (fit.translation - transform.translation).norm() / sigma0;
        transform = Se3::new(q, fit.translation);
        let at_floor = sigma <= sigma_min;
        sigma = (sigma * options.annealing_rate).max(sigma_min);
        if at_floor && step <= options.tolerance {
            converged = true;
            break;
        }
    }
    Ok(ProbabilisticIcpResult {
        transform,
        iterations,
        sigma,
        mean_log_likelihood: mean_ll,
        converged,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
pub(crate) mod tests {
    use super::super::icp::{icp_point_to_point, IcpOptions};
    use super::super::test_util::{gauss3, rng};
    use super::*;
    use factorgraph::lie::exp_so3;
    use factorgraph::lie::Se3;
    use rand::Rng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn ln_gamma_matches_known_values() {
        assert!((ln_gamma(1.0)).abs() < 1e-13);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
        assert!((ln_gamma(0.5) - PI.sqrt().ln()).abs() < 1e-12);
        assert!((ln_gamma(0.25) - 3.625_609_908_221_908_f64.ln()).abs() < 1e-12);
        // β = 2 is the Gaussian: c_2 = (2π)^{-3/2}.
        assert!((ln_normalizer(2.0) + 1.5 * (2.0 * PI).ln()).abs() < 1e-12);
    }

    /// One registration trial: a model cloud, the source a noisy subset of it seen from the
    /// transform `T_model_source` (rotation `angle_deg` about a random axis, translation 0.2),
    /// with a fraction of the source points replaced by uniform outliers.
    pub(crate) struct Trial {
        pub model: Vec<Vector3<f64>>,
        pub source: Vec<Vector3<f64>>,
        pub truth: Se3,
    }

    pub(crate) fn trial(r: &mut ChaCha8Rng, angle_deg: f64, outlier_fraction: f64) -> Trial {
        let model: Vec<Vector3<f64>> = (0..150)
            .map(|_| {
                // An anisotropic, curved sheet: orientation well defined.
                let u: f64 = r.random_range(-1.0..1.0);
                let v: f64 = r.random_range(-0.6..0.6);
                Vector3::new(
                    u,
                    v,
                    0.3 * (2.0 * u).sin() * v + r.random_range(-0.05..0.05),
                )
            })
            .collect();
        let axis = gauss3(r, 1.0).normalize();
        let truth = Se3::new(
            exp_so3(&(axis * angle_deg.to_radians())),
            gauss3(r, 1.0).normalize() * 0.2,
        );
        let inv = truth.inverse();
        let n_src = 100;
        let n_out = (outlier_fraction * n_src as f64).round() as usize;
        let source = (0..n_src)
            .map(|k| {
                if k < n_out {
                    inv.act(&Vector3::new(
                        r.random_range(-1.5..1.5),
                        r.random_range(-1.0..1.0),
                        r.random_range(-0.8..0.8),
                    ))
                } else {
                    inv.act(&model[k]) + gauss3(r, 0.005)
                }
            })
            .collect();
        Trial {
            model,
            source,
            truth,
        }
    }

    pub(crate) fn success(estimate: &Se3, truth: &Se3) -> bool {
        estimate.rotation.angle_to(&truth.rotation).to_degrees() < 2.0
            && (estimate.translation - truth.translation).norm() < 0.05
    }

    pub(crate) fn run_both(t: &Trial) -> (bool, bool) {
        let model = MixtureModel::isotropic(&t.model).unwrap();
        let opts = ProbabilisticIcpOptions {
            outlier_weight: 0.3,
            ..Default::default()
        };
        let p = probabilistic_icp(&t.source, &model, &Se3::identity(), &opts)
            .map(|r| success(&r.transform, &t.truth))
            .unwrap_or(false);
        let i = icp_point_to_point(
            &t.source,
            &t.model,
            &Se3::identity(),
            &IcpOptions::default(),
        )
        .map(|r| success(&r.transform, &t.truth))
        .unwrap_or(false);
        (p, i)
    }

    #[test]
    fn exact_on_clean_data_and_robust_variant() {
        let mut r = rng(21);
        let t = trial(&mut r, 20.0, 0.0);
        // Noise-free copy of the model: exact registration.
        let inv = t.truth.inverse();
        let src: Vec<_> = t.model.iter().map(|m| inv.act(m)).collect();
        let model = MixtureModel::isotropic(&t.model).unwrap();
        for beta in [2.0, 1.0] {
            let opts = ProbabilisticIcpOptions {
                outlier_weight: 0.0,
                min_sigma: Some(1e-6),
                max_iterations: 400,
                beta,
                ..Default::default()
            };
            let res = probabilistic_icp(&src, &model, &Se3::identity(), &opts).unwrap();
            let err = res.transform.rotation.angle_to(&t.truth.rotation)
                + (res.transform.translation - t.truth.translation).norm();
            assert!(err < 1e-9, "beta {beta}: {err}");
        }
        assert!(
            probabilistic_icp(&src[..2], &model, &Se3::identity(), &Default::default()).is_err()
        );
        let bad = ProbabilisticIcpOptions {
            beta: 3.0,
            ..Default::default()
        };
        assert!(probabilistic_icp(&src, &model, &Se3::identity(), &bad).is_err());
        assert!(MixtureModel::new(&t.model, &[1.0], &[1.0]).is_err());
    }

    #[test]
    fn converges_where_point_to_point_icp_fails() {
        let mut r = rng(22);
        let (mut prob, mut icp) = (0, 0);
        let trials = 6;
        for _ in 0..trials {
            let t = trial(&mut r, 60.0, 0.3);
            let (p, i) = run_both(&t);
            prob += usize::from(p);
            icp += usize::from(i);
        }
        assert!(prob >= trials - 1, "probabilistic ICP {prob}/{trials}");
        assert!(prob > icp, "probabilistic {prob} vs point-to-point {icp}");
    }

    /// Success-rate table (run with `--ignored --nocapture`).
    #[test]
    #[ignore = "prints the success-rate table; ~1 min in release"]
    fn success_rate_table() {
        let mut r = rng(23);
        let trials = 20;
        println!("| initial rotation | outliers | probabilistic ICP | point-to-point ICP |");
        println!("|---|---|---|---|");
        for angle in [0.0, 15.0, 30.0, 45.0, 60.0] {
            for outliers in [0.0, 0.1, 0.25, 0.5] {
                let (mut prob, mut icp) = (0, 0);
                for _ in 0..trials {
                    let t = trial(&mut r, angle, outliers);
                    let (p, i) = run_both(&t);
                    prob += usize::from(p);
                    icp += usize::from(i);
                }
                println!(
                    "| {angle:.0}° | {:.0} % | {prob}/{trials} | {icp}/{trials} |",
                    100.0 * outliers
                );
            }
        }
    }
}
