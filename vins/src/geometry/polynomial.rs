//! Real roots of low-degree polynomials (closed forms with Newton polishing).

/// Real roots of `a x² + b x + c = 0` (numerically stable form
/// `q = −(b + sign(b)√Δ)/2`, `x₁ = q/a`, `x₂ = c/q`). A double root is returned twice.
/// Degenerates gracefully to the linear case when `a = 0`.
pub fn solve_quadratic(a: f64, b: f64, c: f64) -> Vec<f64> {
    if a == 0.0 {
        if b == 0.0 {
            return Vec::new();
        }
        return vec![-c / b];
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 || !disc.is_finite() {
        return Vec::new();
    }
    let sq = disc.sqrt();
    let q = -0.5 * (b + if b >= 0.0 { sq } else { -sq });
    if q == 0.0 {
        // b = 0 and c = 0: double root at zero.
        return vec![0.0, 0.0];
    }
    vec![q / a, c / q]
}

/// Real roots of `a x³ + b x² + c x + d = 0` (Cardano / trigonometric form, each root
/// polished by two Newton steps). Falls back to [`solve_quadratic`] when `a = 0`.
pub fn solve_cubic(a: f64, b: f64, c: f64, d: f64) -> Vec<f64> {
    if a == 0.0 {
        return solve_quadratic(b, c, d);
    }
    let (b, c, d) = (b / a, c / a, d / a);
    // x = t − b/3  ⇒  t³ + p t + q = 0
    let p = c - b * b / 3.0;
    let q = 2.0 * b * b * b / 27.0 - b * c / 3.0 + d;
    let shift = -b / 3.0;
    let disc = 0.25 * q * q + p * p * p / 27.0;
    let mut roots = if disc > 0.0 {
        let sq = disc.sqrt();
        let u = (-0.5 * q + sq).cbrt();
        let v = (-0.5 * q - sq).cbrt();
        vec![u + v + shift]
    } else if p == 0.0 {
        vec![shift]
    } else {
        let m = 2.0 * (-p / 3.0).sqrt();
        let arg = (3.0 * q / (p * m)).clamp(-1.0, 1.0);
        let theta = arg.acos() / 3.0;
        (0..3)
            .map(|k| m * (theta - 2.0 * std::f64::consts::PI * k as f64 / 3.0).cos() + shift)
            .collect()
    };
    for r in roots.iter_mut() {
        for _ in 0..2 {
            let f = ((*r + b) * *r + c) * *r + d;
            let df = (3.0 * *r + 2.0 * b) * *r + c;
            if df != 0.0 {
                let next = *r - f / df;
                if next.is_finite() {
                    *r = next;
                }
            }
        }
    }
    roots
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn cubic_and_quadratic_roots() {
        // (x − 1)(x + 2)(x − 3) = x³ − 2x² − 5x + 6
        let mut r = solve_cubic(1.0, -2.0, -5.0, 6.0);
        r.sort_by(f64::total_cmp);
        assert_eq!(r.len(), 3);
        for (x, e) in r.iter().zip([-2.0, 1.0, 3.0]) {
            assert!((x - e).abs() < 1e-13);
        }
        // x³ + x + 1 has one real root ≈ −0.6823278038280193
        let r = solve_cubic(2.0, 0.0, 2.0, 2.0);
        assert_eq!(r.len(), 1);
        assert!((r[0] + 0.682_327_803_828_019_3).abs() < 1e-14);
        let mut q = solve_quadratic(1.0, -1e8, 1.0);
        q.sort_by(f64::total_cmp);
        assert!((q[0] - 1e-8).abs() < 1e-22 && (q[1] - 1e8).abs() < 1e-6);
        assert!(solve_quadratic(1.0, 0.0, 1.0).is_empty());
    }
}
