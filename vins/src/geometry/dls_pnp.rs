//! Globally optimal PnP in the direct-least-squares (DLS) formulation (Hesch & Roumeliotis,
//! "A Direct Least-Squares (DLS) Method for PnP", ICCV 2011): every critical point of the
//! object-space cost, for any `n ≥ 3`, without RANSAC or an initial guess.
//!
//! # Formulation
//!
//! The camera pose is `T_cw = (C, t)`, `X_c = C X_w + t`; the observations are unit bearings
//! `b_i` (normalised image coordinates are normalised first). Each point lies on its ray,
//! `λ_i b_i = C p_i + t`, and the cost is the object-space error
//!
//! ```text
//! J(C, t, λ) = Σ_i |λ_i b_i − (C p_i + t)|².
//! ```
//!
//! * **Depths** are linear: `λ_i = b_iᵀ (C p_i + t)`, leaving `Σ_i |P_i (C p_i + t)|²` with
//!   `P_i = I − b_i b_iᵀ`.
//! * **Translation** is linear too: with `C p_i = A_i c` (`c = vec C`, `A_i = p_iᵀ ⊗ I₃`),
//!   `H = Σ P_i`, `G = Σ P_i A_i`: `t = −H⁻¹ G c` (the paper's `−Cᵀ p = V W d` form, here in
//!   the camera frame), and `J(C) = cᵀ M c` with
//!   `M = Σ_i A_iᵀ P_i A_i − Gᵀ H⁻¹ G` (9×9, built in `O(n)`).
//! * **Rotation**: Cayley–Gibbs–Rodrigues parameters `s`, `C = C̄(s) / (1 + sᵀs)`,
//!   `C̄(s) = (1 − sᵀs) I + 2 [s]ₓ + 2 s sᵀ` (rotation by `2 atan|s|` about `s`). As in the
//!   paper the scale `1 + sᵀs` is absorbed into the depths and the translation, which leaves
//!   the **quartic** `J̄(s) = c̄(s)ᵀ M c̄(s)` (`c̄ = vec C̄`, quadratic in `s`): it equals
//!   `(1 + sᵀs)² J(C(s))`, vanishes at the same place for noise-free data, and has its critical
//!   points next to those of `J`.
//! * **All critical points**: `∇J̄(s) = 0` is three cubics; their (≤ 27) solutions come from a
//!   Macaulay resultant matrix built symbolically once, filled linearly by the data, and the
//!   eigen-decomposition of the 27×27 Schur complement / multiplication matrix (crate-private
//!   `macaulay` module).
//! * **Selection**: every real critical point is polished by Newton's method on the exact
//!   `J(C)` over SO(3) (`C ← Exp(δ) C`), candidates with points behind the camera are
//!   dropped, and the lowest `J` is the global minimum; the other local minima are returned
//!   too ([`DlsSolution::minima`]).
//! * **The CGR singularity** at 180° (`|s| → ∞`): the problem is solved in a rotated world
//!   frame, `C = C′ Q`, `M′ = (Q ⊗ I) M (Qᵀ ⊗ I)` ([`DlsOptions::frames`]). By default
//!   ([`DlsFrames::Adaptive`]) `Q` is the linear estimate of `C` when it is well defined (the
//!   null vector of `M`, exact for noise-free data and `n ≥ 6`), so the solution sits near `s = 0` where the quartic is
//!   least distorted, with a second solve around the best solution if it lies beyond 120°;
//!   otherwise, and with [`DlsFrames::FourFixed`], it solves in the frames rotated by 180°
//!   about x, y and z as the DLS paper does: since `tr(C) + Σ_k tr(C Q_kᵀ) = 0`, one of the four sees the solution within
//!   120° (`|s| ≤ √3`).
//!
//! [`dls_pnp_refined`] then minimises the reprojection error from every returned minimum on
//! the project's solver ([`refine_pose`]) and keeps the best: the global
//! minimum of the reprojection cost (the object-space and reprojection optima differ slightly
//! under noise).
//!
//! Degenerate inputs: fewer than 3 points, all bearings parallel (`H` singular), and the
//! classical PnP ambiguities (n = 3: up to four exact solutions, all returned as minima).

use super::correspondences::{split, PointObservation};
use super::error::{GeometryError, Result};
use super::linalg::nearest_rotation;
use super::macaulay::{
    gradient_of_quartic, monomial_index, monomials, CubicSystemTemplate, NUM_QUARTIC,
};
use super::pose_refinement::{refine_pose, RefineOptions};
use factorgraph::lie::{exp_so3, hat, Se3};
use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

type Matrix9 = SMatrix<f64, 9, 9>;
type Vector9 = SVector<f64, 9>;

/// The world frames [`dls_pnp`] solves in (the CGR parameters are singular at 180°).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DlsFrames {
    /// When the linear estimate of `C` is well defined (the null vector of `M` projected onto
    /// SO(3); `n ≥ 6` points in general position): one frame pre-rotated by it, so that the
    /// solution sits near `s = 0`, solved a second time around the best solution if that lies
    /// more than 120° from the frame (one or two solves). Otherwise as
    /// [`FourFixed`](Self::FourFixed).
    Adaptive,
    /// The four frames rotated by 0° and by 180° about x, y, z: one of them sees any rotation
    /// within 120°. Four solves.
    FourFixed,
}

/// Options of [`dls_pnp`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DlsOptions {
    /// Frames to solve in (default [`DlsFrames::Adaptive`]).
    pub frames: DlsFrames,
    /// Newton iterations of the polish on SO(3) per candidate (default 8).
    pub polish_iterations: usize,
}

impl Default for DlsOptions {
    fn default() -> Self {
        Self {
            frames: DlsFrames::Adaptive,
            polish_iterations: 8,
        }
    }
}

/// One local minimum of the object-space cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DlsMinimum {
    /// `T_cw`.
    pub pose: Se3,
    /// `J(C) = Σ_i |P_i (C p_i + t)|²` (units of the points, squared).
    pub cost: f64,
}

/// Result of [`dls_pnp`].
#[derive(Debug, Clone, PartialEq)]
pub struct DlsSolution {
    /// The global minimum `T_cw`.
    pub pose: Se3,
    /// Its object-space cost.
    pub cost: f64,
    /// Every distinct local minimum with all points in front of the camera, best first (the
    /// global minimum included).
    pub minima: Vec<DlsMinimum>,
}

/// Result of [`dls_pnp_refined`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DlsRefinement {
    /// `T_cw` at the lowest reprojection error.
    pub pose: Se3,
    /// RMS reprojection error (normalised image units).
    pub rms: f64,
    /// Number of minima that were refined.
    pub refined: usize,
}

/// The data of the reduced problem: `M` and the map `c ↦ t` (`t = T c − C p̄` after
/// centring the world points at `p̄`).
struct ReducedCost {
    m: Matrix9,
    t_of_c: SMatrix<f64, 3, 9>,
    centroid: Vector3<f64>,
}

fn vec9(c: &Matrix3<f64>) -> Vector9 {
    Vector9::from_column_slice(c.as_slice())
}

impl ReducedCost {
    fn new(points_w: &[Vector3<f64>], bearings: &[Vector3<f64>]) -> Result<Self> {
        let n = points_w.len() as f64;
        let centroid = points_w.iter().sum::<Vector3<f64>>() / n;
        let mut h = Matrix3::zeros();
        let mut g = SMatrix::<f64, 3, 9>::zeros();
        // Σ p_ij p_ik P_i for j ≤ k.
        let mut blocks = [Matrix3::zeros(); 6];
        for (p, b) in points_w.iter().zip(bearings) {
            let q = p - centroid;
            let proj = Matrix3::identity() - b * b.transpose();
            h += proj;
            let mut idx = 0;
            for j in 0..3 {
                let pj = proj * q[j];
                let mut gj = g.fixed_view_mut::<3, 3>(0, 3 * j);
                gj += pj;
                for k in j..3 {
                    blocks[idx] += pj * q[k];
                    idx += 1;
                }
            }
        }
        let h_inv = h
            .try_inverse()
            .filter(|hi| hi.iter().all(|v| v.is_finite()))
            .ok_or(GeometryError::Degenerate("all bearings parallel"))?;
        let mut m = Matrix9::zeros();
        let mut idx = 0;
        for j in 0..3 {
            for k in j..3 {
                m.fixed_view_mut::<3, 3>(3 * j, 3 * k)
                    .copy_from(&blocks[idx]);
                if j != k {
                    m.fixed_view_mut::<3, 3>(3 * k, 3 * j)
                        .copy_from(&blocks[idx].transpose());
                }
                idx += 1;
            }
        }
        let t_of_c = -(h_inv * g);
        m -= g.transpose() * h_inv * g;
        // Symmetrise against rounding.
        let m = 0.5 * (m + m.transpose());
        Ok(Self {
            m,
            t_of_c,
            centroid,
        })
    }

    /// The rotation nearest to the null vector of `M` (the unconstrained minimiser of `cᵀ M c`
    /// at `|c| = √3`, sign chosen for `det > 0`), if that null vector is well defined: the
    /// smallest eigenvalue of `M` below `1e-2` times the second smallest (a one-dimensional
    /// near-null space, n ≥ 6 points in general position).
    fn linear_estimate(&self) -> Option<Matrix3<f64>> {
        let eig = self.m.symmetric_eigen();
        let mut order: Vec<usize> = (0..9).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let (l1, l2) = (
            eig.eigenvalues[order[0]].max(0.0),
            eig.eigenvalues[order[1]],
        );
        if !(l2 > 0.0 && l1 < 1e-2 * l2) {
            return None;
        }
        let v = eig.eigenvectors.column(order[0]);
        let mut c = Matrix3::from_column_slice(v.as_slice());
        if c.determinant() < 0.0 {
            c = -c;
        }
        nearest_rotation(&c).ok()
    }

    fn cost(&self, c: &Matrix3<f64>) -> f64 {
        let v = vec9(c);
        (v.transpose() * self.m * v)[(0, 0)].max(0.0)
    }

    fn translation(&self, c: &Matrix3<f64>) -> Vector3<f64> {
        self.t_of_c * vec9(c) - c * self.centroid
    }

    /// Gradient and Hessian of `δ ↦ J(Exp(δ) C)` at `δ = 0`:
    /// `g_k = 2 cᵀ M vec(E_k C)`, `H_kl = 2 vec(E_k C)ᵀ M vec(E_l C) + cᵀ M vec((E_k E_l + E_l E_k) C)`
    /// with `E_k = [e_k]ₓ`.
    fn derivatives(&self, c: &Matrix3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
        let e = [hat(&Vector3::x()), hat(&Vector3::y()), hat(&Vector3::z())];
        let mv = self.m * vec9(c);
        let d: [Vector9; 3] = [vec9(&(e[0] * c)), vec9(&(e[1] * c)), vec9(&(e[2] * c))];
        let md: [Vector9; 3] = [self.m * d[0], self.m * d[1], self.m * d[2]];
        let mut g = Vector3::zeros();
        let mut hess = Matrix3::zeros();
        for k in 0..3 {
            g[k] = 2.0 * mv.dot(&d[k]);
            for l in k..3 {
                let second = vec9(&((e[k] * e[l] + e[l] * e[k]) * c));
                let v_kl = 2.0 * d[k].dot(&md[l]) + mv.dot(&second);
                hess[(k, l)] = v_kl;
                hess[(l, k)] = v_kl;
            }
        }
        (g, hess)
    }

    /// `true` when the Hessian of `J` on SO(3) at `C` is positive semi-definite up to rounding
    /// (a minimum, not a saddle or a maximum).
    fn is_minimum_candidate(&self, c: &Matrix3<f64>) -> bool {
        let (_, hess) = self.derivatives(c);
        let scale = hess.norm().max(self.m.norm() * 1e-12).max(1e-300);
        (hess + Matrix3::identity() * (1e-6 * scale))
            .cholesky()
            .is_some()
    }

    /// Newton's method on `J(Exp(δ) C)` (exact gradient and Hessian, Levenberg damping when
    /// the Hessian is not positive definite or the step does not decrease `J`).
    fn polish(&self, mut c: Matrix3<f64>, iterations: usize) -> Matrix3<f64> {
        let mut cost = self.cost(&c);
        for _ in 0..iterations {
            let (g, hess) = self.derivatives(&c);
            let floor = 1e-6 * hess.norm().max(1e-300);
            let mut mu = 0.0;
            let mut accepted = false;
            for _ in 0..8 {
                let damped = hess + Matrix3::identity() * mu;
                let Some(chol) = damped.cholesky() else {
                    mu = if mu == 0.0 { floor } else { mu * 10.0 };
                    continue;
                };
                let step = -chol.solve(&g);
                let next = exp_so3(&step).to_rotation_matrix().into_inner() * c;
                let next_cost = self.cost(&next);
                if next_cost <= cost {
                    let small = step.norm() < 1e-13;
                    c = next;
                    cost = next_cost;
                    accepted = !small;
                    break;
                }
                mu = if mu == 0.0 { floor } else { mu * 10.0 };
            }
            if !accepted {
                break;
            }
        }
        c
    }
}

/// `vec C̄(s)` as a linear map of the quadratic monomials `(1, s₁, s₂, s₃, s₁², s₁s₂, s₁s₃,
/// s₂², s₂s₃, s₃²)` (column-major `vec`).
fn cayley_basis() -> SMatrix<f64, 9, 10> {
    let mut phi = SMatrix::<f64, 9, 10>::zeros();
    // Entry (i, j) of C̄ is row i + 3j.
    let mut set = |i: usize, j: usize, terms: &[(usize, f64)]| {
        for &(mono, coeff) in terms {
            phi[(i + 3 * j, mono)] = coeff;
        }
    };
    let (one, s1, s2, s3, s11, s12, s13, s22, s23, s33) = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9);
    set(0, 0, &[(one, 1.0), (s11, 1.0), (s22, -1.0), (s33, -1.0)]);
    set(1, 1, &[(one, 1.0), (s11, -1.0), (s22, 1.0), (s33, -1.0)]);
    set(2, 2, &[(one, 1.0), (s11, -1.0), (s22, -1.0), (s33, 1.0)]);
    set(0, 1, &[(s12, 2.0), (s3, -2.0)]);
    set(1, 0, &[(s12, 2.0), (s3, 2.0)]);
    set(0, 2, &[(s13, 2.0), (s2, 2.0)]);
    set(2, 0, &[(s13, 2.0), (s2, -2.0)]);
    set(1, 2, &[(s23, 2.0), (s1, -2.0)]);
    set(2, 1, &[(s23, 2.0), (s1, 2.0)]);
    phi
}

/// `C(s) = C̄(s) / (1 + sᵀs)`.
fn cayley_rotation(s: &Vector3<f64>) -> Matrix3<f64> {
    let n2 = s.norm_squared();
    ((1.0 - n2) * Matrix3::identity() + 2.0 * hat(s) + 2.0 * s * s.transpose()) / (1.0 + n2)
}

/// Coefficients of the quartic `J̄(s) = c̄(s)ᵀ M c̄(s)`.
fn quartic(m: &Matrix9) -> [f64; NUM_QUARTIC] {
    let phi = cayley_basis();
    let k = phi.transpose() * m * phi;
    let mono = monomials();
    let mut q = [0.0; NUM_QUARTIC];
    for a in 0..10 {
        for b in 0..10 {
            let (ea, eb) = (mono[a], mono[b]);
            let idx = monomial_index([ea[0] + eb[0], ea[1] + eb[1], ea[2] + eb[2]]);
            q[idx] += k[(a, b)];
        }
    }
    q
}

/// `Q ⊗ I₃`, so that `vec(C′ Q) = (Qᵀ ⊗ I) vec C′` and `M′ = (Q ⊗ I) M (Qᵀ ⊗ I)`.
fn kron_identity(q: &Matrix3<f64>) -> Matrix9 {
    let mut k = Matrix9::zeros();
    for i in 0..3 {
        for j in 0..3 {
            for d in 0..3 {
                k[(3 * i + d, 3 * j + d)] = q[(i, j)];
            }
        }
    }
    k
}

fn check_input(
    points_w: &[Vector3<f64>],
    observations: &[Vector3<f64>],
) -> Result<Vec<Vector3<f64>>> {
    if points_w.len() < 3 {
        return Err(GeometryError::NotEnoughData {
            needed: 3,
            got: points_w.len(),
        });
    }
    let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    if !points_w.iter().chain(observations).all(finite) {
        return Err(GeometryError::InvalidInput(
            "non-finite point or observation",
        ));
    }
    observations
        .iter()
        .map(|f| {
            let n = f.norm();
            if n > 0.0 {
                Ok(f / n)
            } else {
                Err(GeometryError::InvalidInput("zero bearing"))
            }
        })
        .collect()
}

/// Distinct minimum candidates (saddles and maxima of `J` on SO(3) dropped), polished on
/// SO(3), with every point in front of the camera.
fn select_minima(
    reduced: &ReducedCost,
    points_w: &[Vector3<f64>],
    bearings: &[Vector3<f64>],
    candidates: &mut [(Matrix3<f64>, f64)],
    options: &DlsOptions,
) -> Vec<DlsMinimum> {
    candidates.sort_by(|a, b| a.1.total_cmp(&b.1));
    // The same critical point is found in several frames: keep one copy; saddles and maxima
    // are not minima.
    let mut distinct: Vec<Matrix3<f64>> = Vec::with_capacity(candidates.len());
    for &(c, _) in candidates.iter() {
        if distinct.iter().any(|d| (d - c).norm() < 1e-6) || !reduced.is_minimum_candidate(&c) {
            continue;
        }
        distinct.push(c);
    }
    let mut minima: Vec<DlsMinimum> = Vec::new();
    for c in distinct {
        let c = reduced.polish(c, options.polish_iterations);
        let cost = reduced.cost(&c);
        let t = reduced.translation(&c);
        let in_front = points_w
            .iter()
            .zip(bearings)
            .all(|(p, b)| b.dot(&(c * p + t)) > 0.0);
        if !in_front {
            continue;
        }
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(c));
        if minima.iter().any(|m| m.pose.rotation.angle_to(&q) < 1e-7) {
            continue;
        }
        minima.push(DlsMinimum {
            pose: Se3::new(q, t),
            cost,
        });
    }
    minima
}

/// Globally optimal PnP (DLS, see the module docs): `T_cw` minimising the object-space error
/// over all rotations, from `n ≥ 3` correspondences [`PointObservation`] `(X_w, f)` of world
/// points and their observations (unit bearings or normalised image coordinates `(x, y, 1)`).
/// Errors: fewer than 3 points, non-finite or zero observations, all bearings parallel
/// ([`GeometryError::Degenerate`]), no critical point with the points in front of the camera
/// ([`GeometryError::NoSolution`]), a failed eigen-decomposition.
pub fn dls_pnp(correspondences: &[PointObservation], options: &DlsOptions) -> Result<DlsSolution> {
    let (points_w, observations) = split(correspondences);
    let (points_w, observations) = (points_w.as_slice(), observations.as_slice());
    let bearings = check_input(points_w, observations)?;
    let reduced = ReducedCost::new(points_w, &bearings)?;
    let template = CubicSystemTemplate::get()?;
    let mut candidates: Vec<(Matrix3<f64>, f64)> = Vec::new();
    let mut last_error = None;
    let mut solve_in =
        |q: &Matrix3<f64>, candidates: &mut Vec<(Matrix3<f64>, f64)>| -> Result<()> {
            let k = kron_identity(q);
            let m_frame = k * reduced.m * k.transpose();
            let scale = m_frame.amax();
            if !(scale > 0.0) {
                // M = 0: every rotation is exact (the world points coincide).
                return Err(GeometryError::Degenerate("coincident world points"));
            }
            let g = gradient_of_quartic(&quartic(&(m_frame / scale)));
            match template.solve(&g) {
                Ok(roots) => {
                    for s in roots {
                        let c = cayley_rotation(&s) * q;
                        candidates.push((c, reduced.cost(&c)));
                    }
                }
                Err(e) => last_error = Some(e),
            }
            Ok(())
        };
    let linear = match options.frames {
        DlsFrames::Adaptive if points_w.len() >= 6 => reduced.linear_estimate(),
        _ => None,
    };
    let mut minima = Vec::new();
    if let Some(q0) = linear {
        solve_in(&q0, &mut candidates)?;
        let best = candidates
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|b| b.0);
        if let Some(best) = best {
            // Beyond 120° from the frame (|s| > √3): solve again around that solution.
            let angle = Rotation3::from_matrix_unchecked(best * q0.transpose()).angle();
            if angle > 120f64.to_radians() {
                solve_in(&best, &mut candidates)?;
            }
        }
        minima = select_minima(&reduced, points_w, &bearings, &mut candidates, options);
    }
    if minima.is_empty() {
        // No linear estimate, or nothing in front of the camera around it: the four frames.
        for d in [
            [1.0, 1.0, 1.0],
            [1.0, -1.0, -1.0],
            [-1.0, 1.0, -1.0],
            [-1.0, -1.0, 1.0],
        ] {
            solve_in(&Matrix3::from_diagonal(&Vector3::from(d)), &mut candidates)?;
        }
        if candidates.is_empty() {
            return Err(last_error.unwrap_or(GeometryError::NoSolution));
        }
        minima = select_minima(&reduced, points_w, &bearings, &mut candidates, options);
    }
    minima.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    let best = *minima.first().ok_or(GeometryError::NoSolution)?;
    Ok(DlsSolution {
        pose: best.pose,
        cost: best.cost,
        minima,
    })
}

/// [`dls_pnp`], then the reprojection error minimised from each of its minima (at most
/// `max_minima`, best first) with [`refine_pose`] on the project's
/// solver; returns the lowest. Errors: those of [`dls_pnp`], and
/// [`GeometryError::NoSolution`] if no refinement succeeds.
pub fn dls_pnp_refined(
    correspondences: &[PointObservation],
    options: &DlsOptions,
    refine: &RefineOptions,
    max_minima: usize,
) -> Result<DlsRefinement> {
    let solution = dls_pnp(correspondences, options)?;
    let mut best: Option<DlsRefinement> = None;
    let mut refined = 0;
    for m in solution.minima.iter().take(max_minima.max(1)) {
        let Ok(r) = refine_pose(correspondences, &m.pose, refine) else {
            continue;
        };
        refined += 1;
        if best.is_none_or(|b| r.rms < b.rms) {
            best = Some(DlsRefinement {
                pose: r.pose,
                rms: r.rms,
                refined: 0,
            });
        }
    }
    best.map(|b| DlsRefinement { refined, ..b })
        .ok_or(GeometryError::NoSolution)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
pub(crate) mod tests {
    use super::super::correspondences::zip;
    use super::super::macaulay::evaluate;
    use super::super::test_util::{
        gauss3, observe, random_camera, random_rotation, rng, scene_points,
    };
    use super::*;

    pub(crate) fn pose_error(a: &Se3, b: &Se3) -> f64 {
        a.rotation.angle_to(&b.rotation) + (a.translation - b.translation).norm()
    }

    #[test]
    fn quartic_equals_scaled_cost() {
        let mut r = rng(31);
        let cam = random_camera(&mut r);
        let pw = scene_points(&mut r, 10);
        let obs: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, 0.002)).collect();
        let b = check_input(&pw, &obs).unwrap();
        let red = ReducedCost::new(&pw, &b).unwrap();
        let q = quartic(&red.m);
        for _ in 0..10 {
            let s = gauss3(&mut r, 1.0);
            let c = cayley_rotation(&s);
            assert!((c.transpose() * c - Matrix3::identity()).norm() < 1e-12);
            assert!((c.determinant() - 1.0).abs() < 1e-12);
            let j = red.cost(&c) * (1.0 + s.norm_squared()).powi(2);
            assert!(
                (evaluate(&q, &s) - j).abs() < 1e-9 * (1.0 + j),
                "{} {j}",
                evaluate(&q, &s)
            );
        }
        // The object-space cost matches its definition with optimal depths and translation.
        let c = cam.rotation_matrix();
        let t = red.translation(&c);
        assert!((t - cam.translation).norm() < 0.05);
        let direct: f64 = pw
            .iter()
            .zip(&b)
            .map(|(p, bi)| {
                let x = c * p + t;
                (x - bi * bi.dot(&x)).norm_squared()
            })
            .sum();
        assert!((direct - red.cost(&c)).abs() < 1e-12 * (1.0 + direct));
    }

    #[test]
    fn exact_on_noise_free_scenes_including_near_180_degrees() {
        let mut r = rng(32);
        for n in [3usize, 4, 5, 6, 10, 50, 100] {
            for trial in 0..10 {
                let mut cam = random_camera(&mut r);
                let pw = scene_points(&mut r, n);
                if trial % 3 == 0 {
                    // Rotate world and camera so that R_cw is near 180°.
                    let flip = random_rotation(&mut r, 0.05)
                        * Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI)
                            .into_inner();
                    let pw2: Vec<_> = pw.iter().map(|p| flip * p).collect();
                    cam = Se3::from_matrix_parts(
                        cam.rotation_matrix() * flip.transpose(),
                        cam.translation,
                    );
                    let obs: Vec<_> = pw2.iter().map(|p| observe(&mut r, &cam, p, 0.0)).collect();
                    let sol = dls_pnp(&zip(&pw2, &obs), &DlsOptions::default()).unwrap();
                    let best = sol
                        .minima
                        .iter()
                        .map(|m| pose_error(&m.pose, &cam))
                        .fold(f64::INFINITY, f64::min);
                    assert!(best < 1e-9, "n {n} flipped: {best}");
                    continue;
                }
                let obs: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, 0.0)).collect();
                let sol = dls_pnp(&zip(&pw, &obs), &DlsOptions::default()).unwrap();
                let best = sol
                    .minima
                    .iter()
                    .map(|m| pose_error(&m.pose, &cam))
                    .fold(f64::INFINITY, f64::min);
                assert!(best < 1e-9, "n {n}: {best}");
                if n >= 6 {
                    assert!(pose_error(&sol.pose, &cam) < 1e-9);
                }
            }
        }
    }

    #[test]
    fn error_grows_with_noise_and_degenerate_input_is_reported() {
        let mut r = rng(33);
        let mut last = 0.0;
        for sigma_px in [0.5, 2.0, 8.0] {
            let sigma = sigma_px / 500.0;
            let mut total = 0.0;
            for _ in 0..20 {
                let cam = random_camera(&mut r);
                let pw = scene_points(&mut r, 30);
                let obs: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, sigma)).collect();
                let sol = dls_pnp(&zip(&pw, &obs), &DlsOptions::default()).unwrap();
                total += pose_error(&sol.pose, &cam);
            }
            assert!(total > last, "{sigma_px}: {total} vs {last}");
            last = total;
        }
        let pw = scene_points(&mut r, 5);
        let same = vec![Vector3::new(0.0, 0.0, 1.0); 5];
        assert!(matches!(
            dls_pnp(&zip(&pw, &same), &DlsOptions::default()),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            dls_pnp(&zip(&pw[..2], &same[..2]), &DlsOptions::default()),
            Err(GeometryError::NotEnoughData { .. })
        ));
        let mut bad = same.clone();
        bad[0].x = f64::NAN;
        assert!(dls_pnp(&zip(&pw, &bad), &DlsOptions::default()).is_err());
    }

    /// The DLS minimum is the global minimum of the object-space cost: no local Newton descent
    /// from 100 random rotations finds a lower one (n = 3…100, 0–2 px noise).
    #[test]
    fn global_minimum_against_random_local_descents() {
        let mut r = rng(34);
        for n in [3usize, 4, 5, 7, 10, 30, 100] {
            for sigma_px in [0.0, 0.5, 1.0, 2.0] {
                for _ in 0..3 {
                    let cam = random_camera(&mut r);
                    let pw = scene_points(&mut r, n);
                    let obs: Vec<_> = pw
                        .iter()
                        .map(|p| observe(&mut r, &cam, p, sigma_px / 500.0))
                        .collect();
                    let sol = dls_pnp(&zip(&pw, &obs), &DlsOptions::default())
                        .unwrap_or_else(|e| panic!("n {n} σ {sigma_px}: {e}"));
                    let b = check_input(&pw, &obs).unwrap();
                    let red = ReducedCost::new(&pw, &b).unwrap();
                    let mut best_local = f64::INFINITY;
                    for _ in 0..100 {
                        let start = random_rotation(&mut r, std::f64::consts::PI);
                        let c = red.polish(start, 60);
                        let t = red.translation(&c);
                        let in_front = pw.iter().zip(&b).all(|(p, bi)| bi.dot(&(c * p + t)) > 0.0);
                        if in_front {
                            best_local = best_local.min(red.cost(&c));
                        }
                    }
                    let scale = pw.iter().map(|p| p.norm_squared()).sum::<f64>();
                    assert!(
                        sol.cost <= best_local + 1e-12 * scale,
                        "n {n} σ {sigma_px}: DLS {} vs local {best_local}",
                        sol.cost
                    );
                }
            }
        }
    }
}
