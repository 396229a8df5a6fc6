//! Relative-pose edges in SE(2) and SE(3) with full information matrices (g2o / GTSAM
//! convention: the error of `T_ab_meas⁻¹ · T_a⁻¹ · T_b`, expressed in the measurement's frame).

use factorgraph::lie::{hat, rotation_2d, wrap_angle, Se3};
use factorgraph::manifold::{Se2Retraction, Se3Retraction};
use factorgraph::value::BlockValue;
use factorgraph::{CostFunction, Jacobians};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::linalg::{mat_vec, put3, sqrt_information, whiten_into};
use super::PoseGraphError;

/// `pose` if every entry is finite, else [`PoseGraphError::InvalidMeasurement`] (the rule
/// `Se3::read` applies to stored values; a typed `Se3` already has a unit quaternion).
pub(crate) fn finite_se3(pose: &Se3) -> Result<Se3, PoseGraphError> {
    let q = pose.rotation.as_ref().coords;
    if pose
        .translation
        .iter()
        .chain(q.iter())
        .all(|v| v.is_finite())
    {
        Ok(*pose)
    } else {
        Err(PoseGraphError::InvalidMeasurement)
    }
}

/// A relative-pose measurement `T_ab` between two SE(3) poses stored
/// `[x, y, z, qx, qy, qz, qw]` (blocks on [`Se3Manifold`](factorgraph::manifold::Se3Manifold)).
///
/// Residual (6), translation first to match the `[x y z qx qy qz]` order of g2o's information
/// matrix, whitened by the upper-triangular square root `S` of the information `Λ = SᵀS`:
///
/// ```text
/// e = [ R̃ᵀ (R_aᵀ (p_b − p_a) − p̃) ;  2·vec(q̃⁻¹ ⊗ q_a⁻¹ ⊗ q_b) ],   r = S·e
/// ```
///
/// (the error quaternion is taken with `w ≥ 0`). The cost `½‖r‖² = ½ eᵀΛe` is g2o's χ²/2.
/// Jacobians are analytic, in the tangent space of the retraction given at construction
/// (it must be the retraction of the blocks' `Se3Manifold`):
///
/// - decoupled (`p + δp`, `q ⊗ Exp(δθ)`), with `d = p_b − p_a`, `q_e = (w, v)`:
///   `∂e/∂(δp_a, δθ_a) = [−R̃ᵀR_aᵀ, R̃ᵀ[R_aᵀd]× ; 0, −(wI − [v]×)R̃ᵀ]`,
///   `∂e/∂(δp_b, δθ_b) = [R̃ᵀR_aᵀ, 0 ; 0, wI + [v]×]`;
/// - group (`T·Exp(ξ)`): the translation columns are multiplied by `R_a` resp. `R_b`.
#[derive(Clone, Debug)]
pub struct RelativePose3Edge {
    p_meas: Vector3<f64>,
    r_meas_t: Matrix3<f64>,
    q_meas_inv: UnitQuaternion<f64>,
    sqrt_info: [[f64; 6]; 6],
    retraction: Se3Retraction,
}

impl RelativePose3Edge {
    /// An edge with measurement `T̃_ab` and the 6×6 row-major information matrix (order
    /// `x y z qx qy qz`, as g2o's), for blocks with the decoupled retraction. A measurement
    /// with a non-finite entry is [`PoseGraphError::InvalidMeasurement`].
    pub fn new(measurement: &Se3, information: &[f64]) -> Result<Self, PoseGraphError> {
        Self::with_retraction(measurement, information, Se3Retraction::Decoupled)
    }

    /// [`RelativePose3Edge::new`] for blocks with the given retraction.
    pub fn with_retraction(
        measurement: &Se3,
        information: &[f64],
        retraction: Se3Retraction,
    ) -> Result<Self, PoseGraphError> {
        let Se3 {
            translation: p_meas,
            rotation: q_meas,
        } = finite_se3(measurement)?;
        let sqrt_info = sqrt_information::<6>(information)
            .ok_or(PoseGraphError::InvalidInformation { expected: 36 })?;
        Ok(Self {
            p_meas,
            r_meas_t: q_meas.to_rotation_matrix().into_inner().transpose(),
            q_meas_inv: q_meas.inverse(),
            sqrt_info,
            retraction,
        })
    }

    /// The unwhitened error `e` (translation, then `2·vec(q_e)`).
    pub fn error(&self, a: &[f64], b: &[f64]) -> Option<[f64; 6]> {
        let mut r = [0.0; 6];
        let (e, _) = self.error_and_parts(a, b)?;
        r.copy_from_slice(&e);
        Some(r)
    }

    #[allow(clippy::type_complexity)]
    fn error_and_parts(
        &self,
        a: &[f64],
        b: &[f64],
    ) -> Option<(
        [f64; 6],
        (Matrix3<f64>, Matrix3<f64>, Vector3<f64>, f64, Vector3<f64>),
    )> {
        let Se3 {
            translation: pa,
            rotation: qa,
        } = Se3::read(a).ok()?;
        let Se3 {
            translation: pb,
            rotation: qb,
        } = Se3::read(b).ok()?;
        let ra = qa.to_rotation_matrix().into_inner();
        let ra_t_d = ra.transpose() * (pb - pa);
        let et = self.r_meas_t * (ra_t_d - self.p_meas);
        let qe = (self.q_meas_inv * qa.inverse() * qb).into_inner();
        let (w, v) = if qe.w < 0.0 {
            (-qe.w, -qe.imag())
        } else {
            (qe.w, qe.imag())
        };
        let e = [et.x, et.y, et.z, 2.0 * v.x, 2.0 * v.y, 2.0 * v.z];
        let rb = match self.retraction {
            Se3Retraction::Group => qb.to_rotation_matrix().into_inner(),
            Se3Retraction::Decoupled => Matrix3::identity(),
        };
        Some((e, (ra, rb, ra_t_d, w, v)))
    }
}

impl CostFunction for RelativePose3Edge {
    fn num_residuals(&self) -> usize {
        6
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[7, 7]
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&[6, 6])
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let Some((e, (ra, rb, ra_t_d, w, v))) = self.error_and_parts(parameters[0], parameters[1])
        else {
            return false;
        };
        residuals[..6].copy_from_slice(&mat_vec(&self.sqrt_info, &e));
        let Some(jacobians) = jacobians else {
            return true;
        };
        let rmt_rat = self.r_meas_t * ra.transpose();
        let sv = hat(&v);
        let wi = Matrix3::identity() * w;
        if let Some(ja) = jacobians[0].as_deref_mut() {
            let mut j = [[0.0; 6]; 6];
            let jt = match self.retraction {
                Se3Retraction::Decoupled => -rmt_rat,
                Se3Retraction::Group => -self.r_meas_t,
            };
            put3(&mut j, 0, 0, &jt);
            put3(&mut j, 0, 3, &(self.r_meas_t * hat(&ra_t_d)));
            put3(&mut j, 3, 3, &(-(wi - sv) * self.r_meas_t));
            whiten_into(&self.sqrt_info, &j, ja);
        }
        if let Some(jb) = jacobians[1].as_deref_mut() {
            let mut j = [[0.0; 6]; 6];
            put3(&mut j, 0, 0, &(rmt_rat * rb));
            put3(&mut j, 3, 3, &(wi + sv));
            whiten_into(&self.sqrt_info, &j, jb);
        }
        true
    }
}

/// A relative-pose measurement `T_ab = (p̃, θ̃)` between two SE(2) poses stored `[x, y, θ]`
/// (blocks on [`Se2Manifold`](factorgraph::manifold::Se2Manifold)).
///
/// ```text
/// e = [ R(θ̃)ᵀ (R(θ_a)ᵀ (p_b − p_a) − p̃) ;  wrap(θ_b − θ_a − θ̃) ],   r = S·e,  SᵀS = Λ (3×3)
/// ```
///
/// Analytic tangent-space Jacobians for the decoupled (`p + δp`, `θ + δθ`) or group
/// (`T·Exp(ξ)`, translation columns times `R(θ_a)` resp. `R(θ_b)`) retraction.
#[derive(Clone, Debug)]
pub struct RelativePose2Edge {
    p_meas: [f64; 2],
    theta_meas: f64,
    r_meas_t: [[f64; 2]; 2],
    sqrt_info: [[f64; 3]; 3],
    retraction: Se2Retraction,
}

impl RelativePose2Edge {
    /// An edge with measurement `[dx, dy, dθ]` and 3×3 row-major information (order `x y θ`),
    /// for blocks with the decoupled retraction.
    pub fn new(measurement: &[f64; 3], information: &[f64]) -> Result<Self, PoseGraphError> {
        Self::with_retraction(measurement, information, Se2Retraction::Decoupled)
    }

    /// [`RelativePose2Edge::new`] for blocks with the given retraction.
    pub fn with_retraction(
        measurement: &[f64; 3],
        information: &[f64],
        retraction: Se2Retraction,
    ) -> Result<Self, PoseGraphError> {
        if !measurement.iter().all(|v| v.is_finite()) {
            return Err(PoseGraphError::InvalidMeasurement);
        }
        let sqrt_info = sqrt_information::<3>(information)
            .ok_or(PoseGraphError::InvalidInformation { expected: 9 })?;
        let r = rotation_2d(measurement[2]);
        Ok(Self {
            p_meas: [measurement[0], measurement[1]],
            theta_meas: measurement[2],
            r_meas_t: [[r[(0, 0)], r[(1, 0)]], [r[(0, 1)], r[(1, 1)]]],
            sqrt_info,
            retraction,
        })
    }

    /// The unwhitened error `e`.
    pub fn error(&self, a: &[f64], b: &[f64]) -> [f64; 3] {
        let (sa, ca) = a[2].sin_cos();
        let dx = b[0] - a[0];
        let dy = b[1] - a[1];
        let lx = ca * dx + sa * dy - self.p_meas[0];
        let ly = -sa * dx + ca * dy - self.p_meas[1];
        let m = &self.r_meas_t;
        [
            m[0][0] * lx + m[0][1] * ly,
            m[1][0] * lx + m[1][1] * ly,
            wrap_angle(b[2] - a[2] - self.theta_meas),
        ]
    }
}

impl CostFunction for RelativePose2Edge {
    fn num_residuals(&self) -> usize {
        3
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[3, 3]
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&[3, 3])
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let (a, b) = (parameters[0], parameters[1]);
        let e = self.error(a, b);
        if !e.iter().all(|v| v.is_finite()) {
            return false;
        }
        residuals[..3].copy_from_slice(&mat_vec(&self.sqrt_info, &e));
        let Some(jacobians) = jacobians else {
            return true;
        };
        let (sa, ca) = a[2].sin_cos();
        let dx = b[0] - a[0];
        let dy = b[1] - a[1];
        let m = &self.r_meas_t;
        // M = R̃ᵀ R_aᵀ.
        let rat = [[ca, sa], [-sa, ca]];
        let mm: [[f64; 2]; 2] = std::array::from_fn(|r| {
            std::array::from_fn(|c| m[r][0] * rat[0][c] + m[r][1] * rat[1][c])
        });
        // ∂(R_aᵀ d)/∂θ_a = [−s c; −c −s]·d.
        let dl = [-sa * dx + ca * dy, -ca * dx - sa * dy];
        let dtheta = [
            m[0][0] * dl[0] + m[0][1] * dl[1],
            m[1][0] * dl[0] + m[1][1] * dl[1],
        ];
        let times_rot = |mm: &[[f64; 2]; 2], theta: f64| -> [[f64; 2]; 2] {
            match self.retraction {
                Se2Retraction::Decoupled => *mm,
                Se2Retraction::Group => {
                    let (s, c) = theta.sin_cos();
                    let r = [[c, -s], [s, c]];
                    std::array::from_fn(|i| {
                        std::array::from_fn(|k| mm[i][0] * r[0][k] + mm[i][1] * r[1][k])
                    })
                }
            }
        };
        if let Some(ja) = jacobians[0].as_deref_mut() {
            let t = times_rot(&mm, a[2]);
            let j = [
                [-t[0][0], -t[0][1], dtheta[0]],
                [-t[1][0], -t[1][1], dtheta[1]],
                [0.0, 0.0, -1.0],
            ];
            whiten_into(&self.sqrt_info, &j, ja);
        }
        if let Some(jb) = jacobians[1].as_deref_mut() {
            let t = times_rot(&mm, b[2]);
            let j = [
                [t[0][0], t[0][1], 0.0],
                [t[1][0], t[1][1], 0.0],
                [0.0, 0.0, 1.0],
            ];
            whiten_into(&self.sqrt_info, &j, jb);
        }
        true
    }
}
