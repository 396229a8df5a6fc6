//! The Snavely camera of the BAL datasets and its reprojection residual, with analytic
//! Jacobians ([`SnavelyReprojection`]) and as an autodiff functor
//! ([`SnavelyReprojectionAutoDiff`]).

use factorgraph::lie::angle_axis_rotate_point;
use factorgraph::{AutoDiffCostFunction, CostFunction, CostFunctor, Jacobians, Scalar};

/// Parameters of a Snavely camera: angle-axis rotation (3), translation (3), focal length,
/// radial distortion `k1`, `k2`.
pub const CAMERA_SIZE: usize = 9;
/// Parameters of a point: world coordinates.
pub const POINT_SIZE: usize = 3;
/// Residuals of one observation (pixel x, y).
pub const RESIDUAL_SIZE: usize = 2;

/// Parameter block sizes of the reprojection residual: camera, point.
const PARAMETER_SIZES: [usize; 2] = [CAMERA_SIZE, POINT_SIZE];

/// A camera-frame depth with `|P.z|` at or below this cannot be projected: the residual reports
/// "cannot evaluate here".
pub const MIN_ABS_DEPTH: f64 = 1e-12;

/// Below this `θ²` the Rodrigues coefficients use their Taylor series (truncation error below
/// `θ⁶/720 < 2·10⁻¹⁹`; above it the closed forms lose at most ~`10⁻¹⁰` relative to cancellation).
const SERIES_THETA_SQ: f64 = 1e-5;

/// Coefficients of Rodrigues' formula and of the left Jacobian of SO(3) for `ω`, `θ = ‖ω‖`:
/// `R = c·I + a·[ω]× + b·ωωᵀ` and `J_l = I + b·[ω]× + e·[ω]ײ` with `c = cos θ`,
/// `a = sin θ/θ`, `b = (1 − cos θ)/θ²`, `e = (θ − sin θ)/θ³`.
#[derive(Debug, Clone, Copy)]
struct RodriguesCoefficients {
    c: f64,
    a: f64,
    b: f64,
    e: f64,
}

impl RodriguesCoefficients {
    #[inline(always)]
    fn new(w: &[f64; 3]) -> Self {
        let t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
        if t2 > SERIES_THETA_SQ {
            let theta = t2.sqrt();
            let (s, c) = theta.sin_cos();
            let a = s / theta;
            Self {
                c,
                a,
                b: (1.0 - c) / t2,
                e: (1.0 - a) / t2,
            }
        } else {
            let t4 = t2 * t2;
            Self {
                c: 1.0 - t2 / 2.0 + t4 / 24.0,
                a: 1.0 - t2 / 6.0 + t4 / 120.0,
                b: 0.5 - t2 / 24.0 + t4 / 720.0,
                e: 1.0 / 6.0 - t2 / 120.0 + t4 / 5040.0,
            }
        }
    }
}

/// The rotation matrix `R(ω)` (row-major) of the angle-axis vector `ω` (Rodrigues' formula,
/// with series near `ω = 0`).
pub fn angle_axis_to_matrix(w: &[f64; 3]) -> [[f64; 3]; 3] {
    rotation_matrix(w, &RodriguesCoefficients::new(w))
}

#[inline(always)]
fn rotation_matrix(w: &[f64; 3], k: &RodriguesCoefficients) -> [[f64; 3]; 3] {
    let (c, a, b) = (k.c, k.a, k.b);
    [
        [
            c + b * w[0] * w[0],
            -a * w[2] + b * w[0] * w[1],
            a * w[1] + b * w[0] * w[2],
        ],
        [
            a * w[2] + b * w[1] * w[0],
            c + b * w[1] * w[1],
            -a * w[0] + b * w[1] * w[2],
        ],
        [
            -a * w[1] + b * w[2] * w[0],
            a * w[0] + b * w[2] * w[1],
            c + b * w[2] * w[2],
        ],
    ]
}

/// Whether a camera-frame depth can be projected: `|z| >` [`MIN_ABS_DEPTH`] (false for NaN).
#[inline(always)]
fn is_projectable(z: f64) -> bool {
    z.abs() > MIN_ABS_DEPTH
}

#[inline(always)]
fn mat_vec(m: &[[f64; 3]; 3], x: &[f64; 3]) -> [f64; 3] {
    [
        m[0][0] * x[0] + m[0][1] * x[1] + m[0][2] * x[2],
        m[1][0] * x[0] + m[1][1] * x[1] + m[1][2] * x[2],
        m[2][0] * x[0] + m[2][1] * x[1] + m[2][2] * x[2],
    ]
}

/// Projects the world point `x` with the Snavely camera `camera` to pixel coordinates:
/// `P = R(ω)·X + t`, `p = −P.xy / P.z`, `u = f·(1 + k1‖p‖² + k2‖p‖⁴)·p`.
///
/// Returns `None` when `|P.z| ≤` [`MIN_ABS_DEPTH`] or the result is not finite.
///
/// ```
/// use factors::bal::project;
/// // Identity rotation, the point 2 m in front of the camera (BAL cameras look along −z).
/// let camera = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 500.0, 0.0, 0.0];
/// let uv = project(&camera, &[0.2, -0.1, -2.0]).unwrap();
/// assert!((uv[0] - 50.0).abs() < 1e-12 && (uv[1] + 25.0).abs() < 1e-12);
/// ```
pub fn project(camera: &[f64; CAMERA_SIZE], x: &[f64; POINT_SIZE]) -> Option<[f64; 2]> {
    let w = [camera[0], camera[1], camera[2]];
    let r = angle_axis_to_matrix(&w);
    let y = mat_vec(&r, x);
    let p = [y[0] + camera[3], y[1] + camera[4], y[2] + camera[5]];
    if !is_projectable(p[2]) {
        return None;
    }
    let (px, py) = (-p[0] / p[2], -p[1] / p[2]);
    let r2 = px * px + py * py;
    let d = 1.0 + r2 * (camera[7] + camera[8] * r2);
    let uv = [camera[6] * d * px, camera[6] * d * py];
    (uv[0].is_finite() && uv[1].is_finite()).then_some(uv)
}

/// The BAL reprojection residual with analytic Jacobians: for camera `c = [ω, t, f, k1, k2]` and
/// point `X`,
///
/// ```text
/// P = R(ω)·X + t,   p = −P.xy / P.z,   d = 1 + k1‖p‖² + k2‖p‖⁴,   r = f·d·p − observed.
/// ```
///
/// Parameter blocks `[9, 3]` (camera, point), 2 residuals, Jacobians in ambient coordinates.
/// With `A = ∂(f·d·p)/∂P = f·(d·I + 2(k1 + 2k2‖p‖²)·p pᵀ) · (−1/P.z)·[I₂ | p]`:
///
/// - `∂r/∂ω = −A·[R X]× · J_l(ω)`, where `J_l(ω) = I + (1 − cos θ)/θ²·[ω]× + (θ − sin θ)/θ³·[ω]ײ`
///   is the left Jacobian of SO(3) (`R(ω + δ) ≈ Exp(J_l δ)·R(ω)`); series near `θ = 0`;
/// - `∂r/∂t = A`, `∂r/∂X = A·R(ω)`;
/// - `∂r/∂f = d·p`, `∂r/∂k1 = f‖p‖²·p`, `∂r/∂k2 = f‖p‖⁴·p`.
///
/// Evaluation allocates nothing. It returns `false` (cannot evaluate) when `|P.z| ≤`
/// [`MIN_ABS_DEPTH`] or a value is not finite.
///
/// ```
/// use factorgraph::CostFunction;
/// use factors::bal::SnavelyReprojection;
/// let cost = SnavelyReprojection::new([50.0, -25.0]);
/// let camera = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 500.0, 0.0, 0.0];
/// let mut r = [0.0; 2];
/// assert!(cost.evaluate(&[&camera, &[0.2, -0.1, -2.0]], &mut r, None));
/// assert!(r[0].abs() < 1e-12 && r[1].abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnavelyReprojection {
    /// The observed pixel coordinates.
    pub observed: [f64; 2],
}

impl SnavelyReprojection {
    /// The residual of one observation at pixel `observed`.
    pub fn new(observed: [f64; 2]) -> Self {
        Self { observed }
    }
}

/// Copies the first `N` values of `s`, or `None` if it is shorter.
#[inline(always)]
fn array<const N: usize>(s: &[f64]) -> Option<[f64; N]> {
    s.get(..N).and_then(|s| s.try_into().ok())
}

impl CostFunction for SnavelyReprojection {
    fn num_residuals(&self) -> usize {
        RESIDUAL_SIZE
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &PARAMETER_SIZES
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let (Some(cam), Some(x)) = (
            parameters.first().and_then(|c| array::<CAMERA_SIZE>(c)),
            parameters.get(1).and_then(|p| array::<POINT_SIZE>(p)),
        ) else {
            return false;
        };
        if residuals.len() < RESIDUAL_SIZE {
            return false;
        }
        let w = [cam[0], cam[1], cam[2]];
        let (f, k1, k2) = (cam[6], cam[7], cam[8]);
        let coefficients = RodriguesCoefficients::new(&w);
        let rot = rotation_matrix(&w, &coefficients);
        let y = mat_vec(&rot, &x); // R X
        let pc = [y[0] + cam[3], y[1] + cam[4], y[2] + cam[5]];
        if !is_projectable(pc[2]) {
            return false;
        }
        let inv_z = 1.0 / pc[2];
        let p = [-pc[0] * inv_z, -pc[1] * inv_z];
        let r2 = p[0] * p[0] + p[1] * p[1];
        let d = 1.0 + r2 * (k1 + k2 * r2);
        let fd = f * d;
        residuals[0] = fd * p[0] - self.observed[0];
        residuals[1] = fd * p[1] - self.observed[1];
        if !(residuals[0].is_finite() && residuals[1].is_finite()) {
            return false;
        }

        let Some(jacobians) = jacobians else {
            return true;
        };
        let (jac_camera, jac_point) = match jacobians {
            [c, p, ..] => (c.as_deref_mut(), p.as_deref_mut()),
            [c] => (c.as_deref_mut(), None),
            [] => (None, None),
        };
        if jac_camera.is_none() && jac_point.is_none() {
            return true;
        }

        // D = ∂(f·d·p)/∂p = f·(d·I + s·p pᵀ), s = 2(k1 + 2 k2 r2).
        let s = 2.0 * (k1 + 2.0 * k2 * r2);
        let d00 = f * (d + s * p[0] * p[0]);
        let d01 = f * s * p[0] * p[1];
        let d11 = f * (d + s * p[1] * p[1]);
        // ∂p/∂P = −1/z · [[1, 0, p0], [0, 1, p1]];  A = D · ∂p/∂P (2 × 3).
        let a = [
            [
                -inv_z * d00,
                -inv_z * d01,
                -inv_z * (d00 * p[0] + d01 * p[1]),
            ],
            [
                -inv_z * d01,
                -inv_z * d11,
                -inv_z * (d01 * p[0] + d11 * p[1]),
            ],
        ];

        if let Some(jc) = jac_camera {
            if jc.len() < RESIDUAL_SIZE * CAMERA_SIZE {
                return false;
            }
            // B = −A·[y]× (2 × 3); row i of A·[y]× is (a_i × y)ᵀ, so row i of B is y × a_i.
            let mut b = [[0.0; 3]; 2];
            for (bi, ai) in b.iter_mut().zip(&a) {
                *bi = [
                    y[1] * ai[2] - y[2] * ai[1],
                    y[2] * ai[0] - y[0] * ai[2],
                    y[0] * ai[1] - y[1] * ai[0],
                ];
            }
            // J_l = I + b·[ω]× + e·[ω]ײ.
            let (cb, ce) = (coefficients.b, coefficients.e);
            let wx = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]];
            let mut jl = [[0.0; 3]; 3];
            let ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
            for i in 0..3 {
                for j in 0..3 {
                    // [ω]ײ = ω ωᵀ − θ² I.
                    let wx2 = w[i] * w[j] - if i == j { ww } else { 0.0 };
                    jl[i][j] = if i == j { 1.0 } else { 0.0 } + cb * wx[i][j] + ce * wx2;
                }
            }
            for i in 0..2 {
                let row = &mut jc[i * CAMERA_SIZE..(i + 1) * CAMERA_SIZE];
                for j in 0..3 {
                    row[j] = b[i][0] * jl[0][j] + b[i][1] * jl[1][j] + b[i][2] * jl[2][j];
                }
                row[3..6].copy_from_slice(&a[i]);
                row[6] = d * p[i];
                row[7] = f * r2 * p[i];
                row[8] = f * r2 * r2 * p[i];
            }
        }
        if let Some(jp) = jac_point {
            if jp.len() < RESIDUAL_SIZE * POINT_SIZE {
                return false;
            }
            for i in 0..2 {
                for j in 0..3 {
                    jp[i * 3 + j] = a[i][0] * rot[0][j] + a[i][1] * rot[1][j] + a[i][2] * rot[2][j];
                }
            }
        }
        true
    }
}

/// The same residual as [`SnavelyReprojection`], written once generically for automatic
/// differentiation (Ceres' `SnavelyReprojectionError`); wrap it with
/// [`SnavelyReprojectionAutoDiff::cost_function`].
///
/// ```
/// use factorgraph::CostFunction;
/// use factors::bal::SnavelyReprojectionAutoDiff;
/// let cost = SnavelyReprojectionAutoDiff::cost_function([50.0, -25.0]);
/// let camera = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 500.0, 0.0, 0.0];
/// let mut r = [0.0; 2];
/// assert!(cost.evaluate(&[&camera, &[0.2, -0.1, -2.0]], &mut r, None));
/// assert!(r[0].abs() < 1e-12 && r[1].abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnavelyReprojectionAutoDiff {
    /// The observed pixel coordinates.
    pub observed: [f64; 2],
}

/// The autodiff cost function of one observation: 12 jet variables (camera 9 + point 3).
pub type SnavelyReprojectionAutoDiffCost = AutoDiffCostFunction<SnavelyReprojectionAutoDiff, 12>;

impl SnavelyReprojectionAutoDiff {
    /// The functor of one observation at pixel `observed`.
    pub fn new(observed: [f64; 2]) -> Self {
        Self { observed }
    }

    /// The functor wrapped in an [`AutoDiffCostFunction`].
    pub fn cost_function(observed: [f64; 2]) -> SnavelyReprojectionAutoDiffCost {
        AutoDiffCostFunction::new(Self::new(observed))
    }
}

impl CostFunctor for SnavelyReprojectionAutoDiff {
    const NUM_RESIDUALS: usize = RESIDUAL_SIZE;
    const PARAMETER_SIZES: &'static [usize] = &PARAMETER_SIZES;

    fn evaluate<T: Scalar>(&self, parameters: &[&[T]], residuals: &mut [T]) -> bool {
        let (cam, x) = (parameters[0], parameters[1]);
        let mut pc = [T::zero(); 3];
        angle_axis_rotate_point(&cam[..3], &x[..3], &mut pc);
        pc[0] += cam[3];
        pc[1] += cam[4];
        pc[2] += cam[5];
        if !is_projectable(pc[2].value()) {
            return false;
        }
        let px = -pc[0] / pc[2];
        let py = -pc[1] / pc[2];
        let r2 = px * px + py * py;
        let d = T::one() + r2 * (cam[7] + cam[8] * r2);
        residuals[0] = cam[6] * d * px - self.observed[0];
        residuals[1] = cam[6] * d * py - self.observed[1];
        residuals[0].value().is_finite() && residuals[1].value().is_finite()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use factorgraph::testing::check_cost_function_jacobians;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A camera looking at the origin-ish scene and a point in front of it.
    fn random_camera_point(rng: &mut ChaCha8Rng, angle_scale: f64) -> ([f64; 9], [f64; 3]) {
        let mut cam = [0.0; 9];
        for v in &mut cam[..3] {
            *v = rng.random_range(-1.0..1.0) * angle_scale;
        }
        for v in &mut cam[3..6] {
            *v = rng.random_range(-1.0..1.0);
        }
        cam[6] = rng.random_range(300.0..1000.0);
        cam[7] = rng.random_range(-0.2..0.2);
        cam[8] = rng.random_range(-0.05..0.05);
        // Choose the camera-frame point first (depth 2..10 in front, i.e. negative z), then map
        // it to the world: X = Rᵀ (P − t).
        let pc = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            -rng.random_range(2.0..10.0),
        ];
        let r = angle_axis_to_matrix(&[cam[0], cam[1], cam[2]]);
        let d = [pc[0] - cam[3], pc[1] - cam[4], pc[2] - cam[5]];
        let x = [
            r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
            r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
            r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
        ];
        (cam, x)
    }

    fn jacobians_of(
        cost: &dyn CostFunction,
        cam: &[f64; 9],
        x: &[f64; 3],
    ) -> ([f64; 2], [f64; 18], [f64; 6]) {
        let mut r = [0.0; 2];
        let mut jc = [f64::NAN; 18];
        let mut jp = [f64::NAN; 6];
        {
            let mut jac = [Some(&mut jc[..]), Some(&mut jp[..])];
            assert!(cost.evaluate(&[cam, x], &mut r, Some(&mut jac)));
        }
        (r, jc, jp)
    }

    fn assert_rel(a: &[f64], b: &[f64], tol: f64, what: &str) {
        let scale = a
            .iter()
            .chain(b)
            .fold(0.0f64, |m, v| m.max(v.abs()))
            .max(1e-300);
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= tol * scale.max(x.abs()),
                "{what}[{i}]: {x:e} vs {y:e}"
            );
        }
    }

    #[test]
    fn rotation_matrix_is_orthonormal_and_matches_lie_helper() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for scale in [1e-9, 1e-3, 0.5, 3.0] {
            let w = [
                rng.random_range(-1.0..1.0) * scale,
                rng.random_range(-1.0..1.0) * scale,
                rng.random_range(-1.0..1.0) * scale,
            ];
            let r = angle_axis_to_matrix(&w);
            for i in 0..3 {
                for j in 0..3 {
                    let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                    assert!((dot - if i == j { 1.0 } else { 0.0 }).abs() < 1e-14);
                }
            }
            let x = [0.3, -1.2, 2.0];
            let mut expected = [0.0; 3];
            angle_axis_rotate_point(&w, &x, &mut expected);
            assert_rel(&mat_vec(&r, &x), &expected, 1e-14, "R x");
        }
    }

    #[test]
    fn analytic_jacobians_pass_gradient_check() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for &angle_scale in &[2.0, 0.3, 1e-3, 1e-7, 0.0] {
            for _ in 0..20 {
                let (cam, x) = random_camera_point(&mut rng, angle_scale);
                let cost = SnavelyReprojection::new([rng.random_range(-300.0..300.0), 12.5]);
                let report = check_cost_function_jacobians(&cost, &[None, None], &[&cam, &x], 1e-6);
                assert!(report.ok, "angle scale {angle_scale}: {report}");
            }
        }
    }

    #[test]
    fn autodiff_jacobians_pass_gradient_check() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for &angle_scale in &[2.0, 1e-3, 1e-7, 0.0] {
            for _ in 0..10 {
                let (cam, x) = random_camera_point(&mut rng, angle_scale);
                let cost = SnavelyReprojectionAutoDiff::cost_function([3.0, -4.0]);
                let report = check_cost_function_jacobians(&cost, &[None, None], &[&cam, &x], 1e-6);
                assert!(report.ok, "angle scale {angle_scale}: {report}");
            }
        }
    }

    #[test]
    fn analytic_matches_autodiff_to_1e9() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for &angle_scale in &[3.0, 1.0, 0.1, 1e-2, 3e-3, 1e-4, 1e-8, 0.0] {
            for _ in 0..50 {
                let (cam, x) = random_camera_point(&mut rng, angle_scale);
                let observed = [
                    rng.random_range(-500.0..500.0),
                    rng.random_range(-500.0..500.0),
                ];
                let analytic = SnavelyReprojection::new(observed);
                let auto = SnavelyReprojectionAutoDiff::cost_function(observed);
                let (ra, jca, jpa) = jacobians_of(&analytic, &cam, &x);
                let (rb, jcb, jpb) = jacobians_of(&auto, &cam, &x);
                assert_rel(&ra, &rb, 1e-12, "residual");
                // Per-row relative comparison (rows have very different scales: f vs rotation).
                for i in 0..2 {
                    assert_rel(&jca[i * 9..i * 9 + 3], &jcb[i * 9..i * 9 + 3], 1e-9, "d/dω");
                    assert_rel(
                        &jca[i * 9 + 3..i * 9 + 6],
                        &jcb[i * 9 + 3..i * 9 + 6],
                        1e-9,
                        "d/dt",
                    );
                    for j in 6..9 {
                        assert_rel(&[jca[i * 9 + j]], &[jcb[i * 9 + j]], 1e-9, "d/d(f,k)");
                    }
                    assert_rel(&jpa[i * 3..i * 3 + 3], &jpb[i * 3..i * 3 + 3], 1e-9, "d/dX");
                }
            }
        }
    }

    #[test]
    fn partial_jacobian_requests_match_full() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let (cam, x) = random_camera_point(&mut rng, 0.7);
        let cost = SnavelyReprojection::new([1.0, 2.0]);
        let (r, jc, jp) = jacobians_of(&cost, &cam, &x);
        let mut r2 = [0.0; 2];
        let mut jp2 = [0.0; 6];
        {
            let mut jac = [None, Some(&mut jp2[..])];
            assert!(cost.evaluate(&[&cam, &x], &mut r2, Some(&mut jac)));
        }
        assert_eq!(r, r2);
        assert_eq!(jp, jp2);
        let mut jc2 = [0.0; 18];
        {
            let mut jac = [Some(&mut jc2[..]), None];
            assert!(cost.evaluate(&[&cam, &x], &mut r2, Some(&mut jac)));
        }
        assert_eq!(jc, jc2);
        let mut r3 = [0.0; 2];
        assert!(cost.evaluate(&[&cam, &x], &mut r3, None));
        assert_eq!(r, r3);
        let projected = project(&cam, &x).unwrap();
        assert_rel(
            &[projected[0] - 1.0, projected[1] - 2.0],
            &r,
            1e-13,
            "project",
        );
    }

    #[test]
    fn zero_depth_cannot_evaluate() {
        let cam = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 500.0, 0.0, 0.0];
        let x = [0.5, 0.5, -1.0]; // P.z = 0
        let mut r = [0.0; 2];
        assert!(!SnavelyReprojection::new([0.0, 0.0]).evaluate(&[&cam, &x], &mut r, None));
        assert!(
            !SnavelyReprojectionAutoDiff::cost_function([0.0, 0.0]).evaluate(
                &[&cam, &x],
                &mut r,
                None
            )
        );
        let mut jc = [0.0; 18];
        let mut jp = [0.0; 6];
        let mut jac = [Some(&mut jc[..]), Some(&mut jp[..])];
        assert!(
            !SnavelyReprojectionAutoDiff::cost_function([0.0, 0.0]).evaluate(
                &[&cam, &x],
                &mut r,
                Some(&mut jac)
            )
        );
        assert!(project(&cam, &x).is_none());
        // Wrong block sizes are rejected, not a panic.
        assert!(!SnavelyReprojection::new([0.0, 0.0]).evaluate(&[&cam[..5], &x], &mut r, None));
    }
}
