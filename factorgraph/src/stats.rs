//! χ² statistics for consistency tests of least-squares estimates: the distribution function
//! and quantiles of the χ² distribution with `k` degrees of freedom.
//!
//! A whitened residual or an estimation error `ε` with covariance `C` gives `εᵀ C⁻¹ ε ~ χ²ₖ`
//! (`k = dim ε`) when the model is right; [`chi2_quantile`] turns a probability into the
//! threshold such a test compares with (e.g. the two-sided 95 % band
//! `[χ²ₖ(0.025), χ²ₖ(0.975)]` of a NEES, or a 0.1 % gate on an IMU residual).
//!
//! ```
//! use factorgraph::stats::{chi2_cdf, chi2_quantile};
//! // Tables: χ²₆(0.95) = 12.592, χ²₁₅(0.5) = 14.339.
//! assert!((chi2_quantile(6, 0.95) - 12.592).abs() < 1e-3);
//! assert!((chi2_cdf(15, 14.339) - 0.5).abs() < 1e-4);
//! ```

/// `ln Γ(a)` for `a = k/2`, `k ≥ 1` (exact recursion from `Γ(1) = 1` or `Γ(1/2) = √π`).
fn ln_gamma_half(k: usize) -> f64 {
    let a = 0.5 * k as f64;
    let (mut g, mut value) = if k % 2 == 0 {
        (1.0, 0.0)
    } else {
        (0.5, 0.5 * std::f64::consts::PI.ln())
    };
    // Γ(g + 1) = g Γ(g).
    while g < a - 0.25 {
        value += g.ln();
        g += 1.0;
    }
    value
}

/// `P(k/2, x/2)`: the χ²ₖ distribution function `P(χ²ₖ ≤ x)` (the regularised lower
/// incomplete gamma function `P(a, z) = γ(a, z)/Γ(a)` with `a = k/2`, `z = x/2`; its series
/// `zᵃ e⁻ᶻ/Γ(a+1) Σₙ zⁿ / ((a+1)…(a+n))` for `z < a + 1`, else `1 − Q(a, z)` by the
/// continued fraction of the upper function, both in logarithms so that any `k` works).
/// Returns 0 for `x ≤ 0` or `k = 0`, and NaN for a NaN `x`.
pub fn chi2_cdf(k: usize, x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x <= 0.0 || k == 0 {
        return 0.0;
    }
    if x.is_infinite() {
        return 1.0;
    }
    let a = 0.5 * k as f64;
    let z = 0.5 * x;
    let log_prefactor = a * z.ln() - z - ln_gamma_half(k);
    if z < a + 1.0 {
        // Series: P = zᵃ e⁻ᶻ / Γ(a) · Σₙ zⁿ / (a (a+1) … (a+n)).
        let (mut term, mut sum, mut n) = (1.0 / a, 1.0 / a, 0.0);
        while term > 1e-17 * sum && n < 100_000.0 {
            n += 1.0;
            term *= z / (a + n);
            sum += term;
        }
        (log_prefactor + sum.ln()).exp().min(1.0)
    } else {
        // Continued fraction of Q(a, z) (modified Lentz).
        let tiny = 1e-300;
        let mut b = z + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..100_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (1.0 - (log_prefactor + h.ln()).exp()).max(0.0)
    }
}

/// The χ²ₖ quantile: the `x` with [`chi2_cdf`]`(k, x) = p`, by bisection to 1e-12 relative.
/// Returns 0 for `p ≤ 0` or `k = 0`, infinity for `p ≥ 1`, NaN for a NaN `p`.
pub fn chi2_quantile(k: usize, p: f64) -> f64 {
    if p.is_nan() {
        return f64::NAN;
    }
    if p <= 0.0 || k == 0 {
        return 0.0;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let kf = k as f64;
    let (mut lo, mut hi) = (0.0, (kf + 10.0 * (2.0 * kf).sqrt() + 10.0).max(1.0));
    while chi2_cdf(k, hi) < p {
        hi *= 2.0;
    }
    for _ in 0..300 {
        let mid = 0.5 * (lo + hi);
        if chi2_cdf(k, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_published_tables() {
        // NIST/SEMATECH e-Handbook table of the χ² distribution's critical values, and
        // Abramowitz & Stegun table 26.8 for the large degrees of freedom.
        for (k, p, table) in [
            (1, 0.95, 3.841),
            (2, 0.5, 1.386),
            (6, 0.025, 1.237),
            (6, 0.975, 14.449),
            (6, 0.999, 22.458),
            (9, 0.001, 1.152),
            (9, 0.5, 8.343),
            (15, 0.1, 8.547),
            (15, 0.5, 14.339),
            (15, 0.9, 22.307),
            (15, 0.999, 37.697),
            (100, 0.001, 61.918),
            (100, 0.999, 149.449),
        ] {
            let q = chi2_quantile(k, p);
            assert!((q - table).abs() < 2e-3, "χ²_{k}({p}) = {q}, table {table}");
        }
    }

    #[test]
    fn cdf_is_the_exponential_for_two_dof_and_works_for_many_dof() {
        // χ²₂ is the exponential distribution with mean 2: P = 1 − e^{−x/2}.
        for x in [0.01f64, 0.5, 1.0, 3.0, 10.0, 40.0] {
            let exact = 1.0 - (-0.5 * x).exp();
            assert!((chi2_cdf(2, x) - exact).abs() < 1e-13, "{x}");
        }
        // Thousands of degrees of freedom (a summed NEES): the median is close to k − 2/3 and
        // the function stays finite and monotone far in both tails.
        for k in [1000usize, 6000] {
            let median = chi2_quantile(k, 0.5);
            assert!(
                (median - (k as f64 - 2.0 / 3.0)).abs() < 0.05,
                "{k}: {median}"
            );
            let (lo, hi) = (chi2_cdf(k, 0.5 * k as f64), chi2_cdf(k, 2.0 * k as f64));
            assert!(lo.is_finite() && hi.is_finite() && lo < 1e-10 && hi > 1.0 - 1e-10);
        }
        assert_eq!(chi2_cdf(6, -1.0), 0.0);
        assert_eq!(chi2_cdf(0, 3.0), 0.0);
        assert!(chi2_cdf(6, f64::NAN).is_nan());
        assert_eq!(chi2_quantile(6, 1.0), f64::INFINITY);
        assert_eq!(chi2_quantile(6, 0.0), 0.0);
    }

    #[test]
    fn quantile_inverts_the_cdf() {
        for k in [1usize, 3, 6, 30, 180] {
            for p in [0.001, 0.025, 0.3, 0.5, 0.975, 0.999] {
                let q = chi2_quantile(k, p);
                assert!((chi2_cdf(k, q) - p).abs() < 1e-9, "k {k} p {p}");
            }
        }
    }
}
