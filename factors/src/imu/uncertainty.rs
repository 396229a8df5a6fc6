//! Covariance and bias Jacobians of the preintegrated error state, propagated block by block.
//!
//! The error state is `x = [δα, δφ, δβ, δb_a, δb_g]` (3-vectors) with the rotation error taken
//! on the left while propagating, `γ_true = Exp(δφ) γ` (`δφ = γ δθ` for the right error `δθ` of
//! the public covariance, converted once at the end). One midpoint step then has the transition
//! (all blocks 3×3; `u` is the velocity increment, `R₁` the rotation after the step)
//!
//! ```text
//! φ' = φ + B b_g + n_φ                    B = −R₁ J_r(ωΔt) Δt
//! u  = [w]× φ + V_a b_a + V_g b_g + n_u   w = −ā Δt,  V_· = Δt ∂ā/∂·
//! β' = β + u,   α' = α + Δt β + ½Δt u,   b' = b + n_b
//! ```
//!
//! which is the identity plus a few 3×3 blocks, one of them skew-symmetric (the right error
//! would add a rotation `Exp(ωΔt)ᵀ` on the diagonal and a full `V_θ`). Instead of the dense `F P Fᵀ + G Q Gᵀ` with a
//! 15×15 `F` and a 15×18 `G` (about 10⁴ multiply-adds), the update below forms the
//! cross-covariances of `θ'` and `u` with the old state and assembles the new blocks from them
//! (about 30 products of 3×3 matrices). It uses two invariants of isotropic bias noise:
//! `cov(b_a) = s_a I`, `cov(b_g) = s_g I` and `cov(b_a, b_g) = 0` at every step, so only the
//! motion blocks, their cross-covariances with the biases and two scalars are stored.

use nalgebra::{Matrix3, SMatrix, Vector3};

/// 15×15 matrices of the error state `[δα, δθ, δβ, δb_a, δb_g]`.
pub type Matrix15 = SMatrix<f64, 15, 15>;

/// Offset of the position block `α` in the 15-dimensional error state and residual.
pub const O_P: usize = 0;
/// Offset of the rotation block `γ` (a rotation vector, right perturbation).
pub const O_R: usize = 3;
/// Offset of the velocity block `β`.
pub const O_V: usize = 6;
/// Offset of the accelerometer-bias block.
pub const O_BA: usize = 9;
/// Offset of the gyroscope-bias block.
pub const O_BG: usize = 12;

/// `Σ aₖ bₖᵀ` for a sum known to be symmetric: the upper triangle, mirrored.
#[inline(always)]
pub(crate) fn sym_sum_abt<const N: usize>(
    terms: [(&Matrix3<f64>, &Matrix3<f64>); N],
) -> Matrix3<f64> {
    let mut m = Matrix3::zeros();
    for i in 0..3 {
        for j in i..3 {
            let mut v = 0.0;
            for (a, b) in &terms {
                v += a[(i, 0)] * b[(j, 0)] + a[(i, 1)] * b[(j, 1)] + a[(i, 2)] * b[(j, 2)];
            }
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
    m
}

/// `[w]× X`, column by column (18 products instead of 27).
#[inline(always)]
pub(crate) fn hat_mul(w: &Vector3<f64>, x: &Matrix3<f64>) -> Matrix3<f64> {
    let mut m = Matrix3::zeros();
    for c in 0..3 {
        let (a, b, d) = (x[(0, c)], x[(1, c)], x[(2, c)]);
        m[(0, c)] = w.y * d - w.z * b;
        m[(1, c)] = w.z * a - w.x * d;
        m[(2, c)] = w.x * b - w.y * a;
    }
    m
}

/// `X [w]×ᵀ = −X [w]×`, row by row.
#[inline(always)]
fn mul_hat_t(x: &Matrix3<f64>, w: &Vector3<f64>) -> Matrix3<f64> {
    hat_mul(w, &x.transpose()).transpose()
}

/// The 3×3 blocks of one step's transition and noise (see the module documentation).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepTransition {
    pub dt: f64,
    /// `B = −R₁ J_r(ωΔt) Δt`.
    pub b: Matrix3<f64>,
    /// `w` of `V_φ = [w]×`, and `V_a`, `V_g`.
    pub u_phi: Vector3<f64>,
    pub u_ba: Matrix3<f64>,
    pub u_bg: Matrix3<f64>,
    /// Noise covariances `cov(n_φ)`, `cov(n_φ, n_u)`, `cov(n_u)`.
    pub q_tt: Matrix3<f64>,
    pub q_tu: Matrix3<f64>,
    pub q_uu: Matrix3<f64>,
    /// Bias random-walk variances of the step, `σ_ba² Δt` and `σ_bg² Δt`.
    pub var_ba: f64,
    pub var_bg: f64,
}

/// The covariance of `x` (upper blocks, left rotation error) and the bias Jacobians
/// `∂[α, φ, β]/∂[b_a, b_g]`, with respect to body-frame biases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Uncertainty {
    // cov(p, p), cov(p, θ), cov(p, v), cov(θ, θ), cov(θ, v), cov(v, v)
    pp: Matrix3<f64>,
    pt: Matrix3<f64>,
    pv: Matrix3<f64>,
    tt: Matrix3<f64>,
    tv: Matrix3<f64>,
    vv: Matrix3<f64>,
    // cov(·, b_a) and cov(·, b_g) of p, θ, v
    pa: Matrix3<f64>,
    ta: Matrix3<f64>,
    va: Matrix3<f64>,
    pg: Matrix3<f64>,
    tg: Matrix3<f64>,
    vg: Matrix3<f64>,
    s_a: f64,
    s_g: f64,
    /// Bias Jacobians (`∂θ/∂b_a = 0`).
    pub j_pa: Matrix3<f64>,
    pub j_pg: Matrix3<f64>,
    pub j_tg: Matrix3<f64>,
    pub j_va: Matrix3<f64>,
    pub j_vg: Matrix3<f64>,
}

impl Default for Uncertainty {
    fn default() -> Self {
        let z = Matrix3::zeros();
        Self {
            pp: z,
            pt: z,
            pv: z,
            tt: z,
            tv: z,
            vv: z,
            pa: z,
            ta: z,
            va: z,
            pg: z,
            tg: z,
            vg: z,
            s_a: 0.0,
            s_g: 0.0,
            j_pa: z,
            j_pg: z,
            j_tg: z,
            j_va: z,
            j_vg: z,
        }
    }
}

impl Uncertainty {
    /// One step `P ← F P Fᵀ + G Q Gᵀ`, `J ← F J`, in blocks.
    #[inline]
    pub fn propagate(&mut self, f: &StepTransition) {
        let (b, w, va, vg) = (&f.b, &f.u_phi, &f.u_ba, &f.u_bg);
        let dt = f.dt;
        let half_dt = 0.5 * dt;
        let (pt_t, pa_t, pg_t) = (
            self.pt.transpose(),
            self.pa.transpose(),
            self.pg.transpose(),
        );
        let (ta_t, tg_t, va_t, vg_t) = (
            self.ta.transpose(),
            self.tg.transpose(),
            self.va.transpose(),
            self.vg.transpose(),
        );
        // cov(φ'ₗ, y) with φ'ₗ = φ + B b_g, for y = p, φ, v, b_a, b_g.
        let ct_p = pt_t + b * pg_t;
        let ct_t = self.tt + b * tg_t;
        let ct_v = self.tv + b * vg_t;
        let ct_a = self.ta;
        let ct_g = self.tg + b * self.s_g;
        // cov(uₗ, y) with uₗ = [w]× φ + V_a b_a + V_g b_g.
        let cu_p = hat_mul(w, &pt_t) + va * pa_t + vg * pg_t;
        let cu_t = hat_mul(w, &self.tt) + va * ta_t + vg * tg_t;
        let cu_v = hat_mul(w, &self.tv) + va * va_t + vg * vg_t;
        let cu_a = hat_mul(w, &self.ta) + va * self.s_a;
        let cu_g = hat_mul(w, &self.tg) + vg * self.s_g;
        // Second moments of φ' and u (with their noise).
        let c_tt = ct_t + ct_g * b.transpose() + f.q_tt;
        let c_tu = mul_hat_t(&ct_t, w) + ct_a * va.transpose() + ct_g * vg.transpose() + f.q_tu;
        let c_uu = mul_hat_t(&cu_t, w) + cu_a * va.transpose() + cu_g * vg.transpose() + f.q_uu;
        // w = p + Δt v, so that α' = w + ½Δt u, β' = v + u.
        let cu_w = cu_p + cu_v * dt;
        let ct_w = ct_p + ct_v * dt;
        let pv_t = self.pv.transpose();
        let ww = self.pp + (self.pv + pv_t) * dt + self.vv * (dt * dt);
        let wv = self.pv + self.vv * dt;
        let cu_v_t = cu_v.transpose();
        let cu_w_t = cu_w.transpose();

        self.pp = ww + (cu_w + cu_w_t) * half_dt + c_uu * (half_dt * half_dt);
        self.pt = ct_w.transpose() + c_tu.transpose() * half_dt;
        self.pv = wv + cu_w_t + (cu_v + c_uu) * half_dt;
        self.tt = c_tt;
        self.tv = ct_v + c_tu;
        self.vv += cu_v + cu_v_t + c_uu;

        self.pa += self.va * dt + cu_a * half_dt;
        self.ta = ct_a;
        self.va += cu_a;
        self.pg += self.vg * dt + cu_g * half_dt;
        self.tg = ct_g;
        self.vg += cu_g;
        self.s_a += f.var_ba;
        self.s_g += f.var_bg;

        // J ← F J with J(0) = I on the bias rows (∂φ/∂b_a = 0).
        let j_ug = hat_mul(w, &self.j_tg) + vg;
        self.j_tg += b;
        self.j_pa += self.j_va * dt + va * half_dt;
        self.j_va += va;
        self.j_pg += self.j_vg * dt + j_ug * half_dt;
        self.j_vg += j_ug;
    }

    /// `∂θ/∂b_g` of the right rotation error `δθ = Rᵀ δφ` at the end rotation `r`.
    pub fn right_gamma_gyro(&self, r: &Matrix3<f64>) -> Matrix3<f64> {
        r.transpose() * self.j_tg
    }

    /// The 15×15 covariance of the right error `[δα, δθ, δβ, δb_a, δb_g]` at the end rotation
    /// `r` (`δθ = rᵀ δφ`), with the bias cross-blocks mapped by `sensor_bias_block`.
    pub fn covariance(
        &self,
        r: &Matrix3<f64>,
        sensor_bias_block: impl Fn(Matrix3<f64>) -> Matrix3<f64>,
    ) -> Matrix15 {
        let r_t = r.transpose();
        let mut p = Matrix15::zeros();
        let mut put = |r: usize, c: usize, m: Matrix3<f64>| {
            p.fixed_view_mut::<3, 3>(r, c).copy_from(&m);
            if r != c {
                p.fixed_view_mut::<3, 3>(c, r).copy_from(&m.transpose());
            }
        };
        put(O_P, O_P, self.pp);
        put(O_P, O_R, self.pt * r);
        put(O_P, O_V, self.pv);
        put(O_R, O_R, r_t * self.tt * r);
        put(O_R, O_V, r_t * self.tv);
        put(O_V, O_V, self.vv);
        put(O_P, O_BA, sensor_bias_block(self.pa));
        put(O_R, O_BA, sensor_bias_block(r_t * self.ta));
        put(O_V, O_BA, sensor_bias_block(self.va));
        put(O_P, O_BG, sensor_bias_block(self.pg));
        put(O_R, O_BG, sensor_bias_block(r_t * self.tg));
        put(O_V, O_BG, sensor_bias_block(self.vg));
        put(O_BA, O_BA, Matrix3::identity() * self.s_a);
        put(O_BG, O_BG, Matrix3::identity() * self.s_g);
        // The stored blocks are exact covariances; symmetrise the diagonal blocks' rounding.
        0.5 * (p + p.transpose())
    }
}
