//! Covariance and bias Jacobians of the preintegrated error state, propagated block by block.
//!
//! The error state is `x = [δα, δθ, δβ, δb_a, δb_g]` (3-vectors). One midpoint step has the
//! transition (all blocks 3×3; `u` is the velocity increment)
//!
//! ```text
//! θ' = A θ + B b_g + n_θ                  A = Exp(ωΔt)ᵀ,  B = −J_r(ωΔt) Δt
//! u  = V_θ θ + V_a b_a + V_g b_g + n_u    V_· = Δt ∂ā/∂·
//! β' = β + u,   α' = α + Δt β + ½Δt u,   b' = b + n_b
//! ```
//!
//! which is the identity plus a few 3×3 blocks. Instead of the dense `F P Fᵀ + G Q Gᵀ` with a
//! 15×15 `F` and a 15×18 `G` (about 10⁴ multiply-adds), the update below forms the
//! cross-covariances of `θ'` and `u` with the old state and assembles the new blocks from them
//! (about 30 products of 3×3 matrices). It uses two invariants of isotropic bias noise:
//! `cov(b_a) = s_a I`, `cov(b_g) = s_g I` and `cov(b_a, b_g) = 0` at every step, so only the
//! motion blocks, their cross-covariances with the biases and two scalars are stored.

use nalgebra::{Matrix3, SMatrix};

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

/// The 3×3 blocks of one step's transition and noise (see the module documentation).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepTransition {
    pub dt: f64,
    /// `A = Exp(ωΔt)ᵀ`.
    pub a: Matrix3<f64>,
    /// `B = −J_r(ωΔt) Δt`.
    pub b: Matrix3<f64>,
    /// `V_θ`, `V_a`, `V_g`.
    pub u_theta: Matrix3<f64>,
    pub u_ba: Matrix3<f64>,
    pub u_bg: Matrix3<f64>,
    /// Noise covariances `cov(n_θ)`, `cov(n_θ, n_u)`, `cov(n_u)`.
    pub q_tt: Matrix3<f64>,
    pub q_tu: Matrix3<f64>,
    pub q_uu: Matrix3<f64>,
    /// Bias random-walk variances of the step, `σ_ba² Δt` and `σ_bg² Δt`.
    pub var_ba: f64,
    pub var_bg: f64,
}

/// The covariance of `x` (upper blocks) and the bias Jacobians `∂[α, θ, β]/∂[b_a, b_g]`, with
/// respect to body-frame biases.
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
        let (a, b, vt, va, vg) = (&f.a, &f.b, &f.u_theta, &f.u_ba, &f.u_bg);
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
        // cov(θ'ₗ, y) with θ'ₗ = Aθ + B b_g, for y = p, θ, v, b_a, b_g.
        let ct_p = a * pt_t + b * pg_t;
        let ct_t = a * self.tt + b * tg_t;
        let ct_v = a * self.tv + b * vg_t;
        let ct_a = a * self.ta;
        let ct_g = a * self.tg + b * self.s_g;
        // cov(uₗ, y) with uₗ = V_θ θ + V_a b_a + V_g b_g.
        let cu_p = vt * pt_t + va * pa_t + vg * pg_t;
        let cu_t = vt * self.tt + va * ta_t + vg * tg_t;
        let cu_v = vt * self.tv + va * va_t + vg * vg_t;
        let cu_a = vt * self.ta + va * self.s_a;
        let cu_g = vt * self.tg + vg * self.s_g;
        // Second moments of θ' and u (with their noise).
        let c_tt = ct_t * a.transpose() + ct_g * b.transpose() + f.q_tt;
        let c_tu = ct_t * vt.transpose() + ct_a * va.transpose() + ct_g * vg.transpose() + f.q_tu;
        let c_uu = cu_t * vt.transpose() + cu_a * va.transpose() + cu_g * vg.transpose() + f.q_uu;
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

        // J ← F J with J(0) = I on the bias rows.
        let j_ug = vt * self.j_tg + vg;
        self.j_tg = a * self.j_tg + b;
        self.j_pa += self.j_va * dt + va * half_dt;
        self.j_va += va;
        self.j_pg += self.j_vg * dt + j_ug * half_dt;
        self.j_vg += j_ug;
    }

    /// The 15×15 covariance, with the bias cross-blocks mapped by `to_sensor_bias`.
    pub fn covariance(&self, to_sensor_bias: impl Fn(Matrix3<f64>) -> Matrix3<f64>) -> Matrix15 {
        let mut p = Matrix15::zeros();
        let mut put = |r: usize, c: usize, m: Matrix3<f64>| {
            p.fixed_view_mut::<3, 3>(r, c).copy_from(&m);
            if r != c {
                p.fixed_view_mut::<3, 3>(c, r).copy_from(&m.transpose());
            }
        };
        put(O_P, O_P, self.pp);
        put(O_P, O_R, self.pt);
        put(O_P, O_V, self.pv);
        put(O_R, O_R, self.tt);
        put(O_R, O_V, self.tv);
        put(O_V, O_V, self.vv);
        put(O_P, O_BA, to_sensor_bias(self.pa));
        put(O_R, O_BA, to_sensor_bias(self.ta));
        put(O_V, O_BA, to_sensor_bias(self.va));
        put(O_P, O_BG, to_sensor_bias(self.pg));
        put(O_R, O_BG, to_sensor_bias(self.tg));
        put(O_V, O_BG, to_sensor_bias(self.vg));
        put(O_BA, O_BA, Matrix3::identity() * self.s_a);
        put(O_BG, O_BG, Matrix3::identity() * self.s_g);
        // The stored blocks are exact covariances; symmetrise the diagonal blocks' rounding.
        0.5 * (p + p.transpose())
    }
}
