//! The 4-DOF relative-pose edge of VINS-Mono's global pose graph.

use factorgraph::lie::{rotation_from_rpy, wrap_angle};
use factorgraph::loss::HuberLoss;
use factorgraph::{CostFunction, Jacobians, LossFunction};
use nalgebra::{Matrix3, Vector3};

use super::PoseGraphError;

/// Whether a 4-DOF edge is sequential odometry or a loop closure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FourDofKind {
    /// Sequential edge (VINS' `FourDOFError`): no robust loss.
    Odometry,
    /// Loop closure (VINS' `FourDOFWeightError`): used with a Huber loss so that wrong loop
    /// closures are down-weighted.
    LoopClosure,
}

/// VINS-Mono's 4-DOF pose-graph edge between poses `i` and `j`, each one block
/// `[x, y, z, ψ]` (position in the world, yaw in radians; Euclidean), with the roll `φ_i`
/// and pitch `θ_i` of pose `i` fixed from odometry (gravity makes them observable):
///
/// ```text
/// r = W · [ R(φ_i, θ_i, ψ_i)ᵀ (p_j − p_i) − p̃_ij ;  wrap(ψ_j − ψ_i − ψ̃_ij) ],  W = diag(w)
/// ```
///
/// Analytic Jacobians (`R(φ,θ,ψ)ᵀ = (Ry Rx)ᵀ Rz(ψ)ᵀ`, only `Rz` depends on the parameters).
#[derive(Clone, Debug)]
pub struct FourDofEdge {
    p_meas: Vector3<f64>,
    yaw_meas: f64,
    /// `(Ry(θ_i) Rx(φ_i))ᵀ`.
    tilt_t: Matrix3<f64>,
    weights: [f64; 4],
    kind: FourDofKind,
}

impl FourDofEdge {
    /// An odometry edge: relative position `p_ij` (in frame `i`), relative yaw, the roll and
    /// pitch of pose `i`, and per-residual weights `[w_x, w_y, w_z, w_ψ]` (square roots of the
    /// information; VINS uses 1 throughout).
    pub fn odometry(
        p_ij: [f64; 3],
        yaw_ij: f64,
        roll_i: f64,
        pitch_i: f64,
        weights: [f64; 4],
    ) -> Result<Self, PoseGraphError> {
        Self::new(
            p_ij,
            yaw_ij,
            roll_i,
            pitch_i,
            weights,
            FourDofKind::Odometry,
        )
    }

    /// A loop-closure edge (add it with [`FourDofEdge::loss`]). VINS weights loop closures
    /// with `[1, 1, 1, 1/10]`·`weight`.
    pub fn loop_closure(
        p_ij: [f64; 3],
        yaw_ij: f64,
        roll_i: f64,
        pitch_i: f64,
        weights: [f64; 4],
    ) -> Result<Self, PoseGraphError> {
        Self::new(
            p_ij,
            yaw_ij,
            roll_i,
            pitch_i,
            weights,
            FourDofKind::LoopClosure,
        )
    }

    fn new(
        p_ij: [f64; 3],
        yaw_ij: f64,
        roll_i: f64,
        pitch_i: f64,
        weights: [f64; 4],
        kind: FourDofKind,
    ) -> Result<Self, PoseGraphError> {
        if !p_ij
            .iter()
            .chain(&[yaw_ij, roll_i, pitch_i])
            .chain(&weights)
            .all(|v| v.is_finite())
        {
            return Err(PoseGraphError::InvalidMeasurement);
        }
        Ok(Self {
            p_meas: Vector3::from(p_ij),
            yaw_meas: yaw_ij,
            tilt_t: rotation_from_rpy(roll_i, pitch_i, 0.0).transpose(),
            weights,
            kind,
        })
    }

    /// The edge's kind.
    pub fn kind(&self) -> FourDofKind {
        self.kind
    }

    /// The loss to add this edge with: Huber with scale `huber_scale` for loop closures,
    /// `None` for odometry.
    pub fn loss(&self, huber_scale: f64) -> Option<Box<dyn LossFunction>> {
        match self.kind {
            FourDofKind::Odometry => None,
            FourDofKind::LoopClosure => {
                HuberLoss::try_new(huber_scale).map(|l| Box::new(l) as Box<dyn LossFunction>)
            }
        }
    }
}

impl CostFunction for FourDofEdge {
    fn num_residuals(&self) -> usize {
        4
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[4, 4]
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let (a, b) = (parameters[0], parameters[1]);
        let d = Vector3::new(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
        let (s, c) = a[3].sin_cos();
        let rz_t = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
        let m = self.tilt_t * rz_t;
        let et = m * d - self.p_meas;
        let w = &self.weights;
        residuals[0] = w[0] * et.x;
        residuals[1] = w[1] * et.y;
        residuals[2] = w[2] * et.z;
        residuals[3] = w[3] * wrap_angle(b[3] - a[3] - self.yaw_meas);
        if !residuals[..4].iter().all(|v| v.is_finite()) {
            return false;
        }
        let Some(jacobians) = jacobians else {
            return true;
        };
        let drz_t = Matrix3::new(-s, c, 0.0, -c, -s, 0.0, 0.0, 0.0, 0.0);
        let dyaw = self.tilt_t * drz_t * d;
        if let Some(ja) = jacobians[0].as_deref_mut() {
            for r in 0..3 {
                for k in 0..3 {
                    ja[r * 4 + k] = -w[r] * m[(r, k)];
                }
                ja[r * 4 + 3] = w[r] * dyaw[r];
            }
            ja[12..16].copy_from_slice(&[0.0, 0.0, 0.0, -w[3]]);
        }
        if let Some(jb) = jacobians[1].as_deref_mut() {
            for r in 0..3 {
                for k in 0..3 {
                    jb[r * 4 + k] = w[r] * m[(r, k)];
                }
                jb[r * 4 + 3] = 0.0;
            }
            jb[12..16].copy_from_slice(&[0.0, 0.0, 0.0, w[3]]);
        }
        true
    }
}
