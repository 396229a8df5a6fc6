//! Projection Jacobians by forward-mode differentiation of [`ProjectionModel::project_generic`].

use super::{CameraError, Projection, ProjectionModel};
use factorgraph::Jet;
use nalgebra::{DMatrix, Matrix2x3, Vector2, Vector3};

/// Evaluates `π(p; θ)` with jets of size `M = 3 + n`: the derivative slots `0..3` are the point,
/// `3..3+n` the intrinsics.
pub(crate) fn project_with_jets<C: ProjectionModel, const M: usize>(
    camera: &C,
    p_c: &Vector3<f64>,
) -> Result<Projection, CameraError> {
    let theta = camera.intrinsics();
    let n = theta.len();
    let outside = CameraError::OutsideDomain {
        model: camera.model_name(),
    };
    if M != 3 + n || n != C::NUM_INTRINSICS {
        return Err(CameraError::InvalidIntrinsics {
            model: camera.model_name(),
            message: format!("jet size {M} does not match 3 + {n} intrinsics"),
        });
    }
    if !(p_c.x.is_finite() && p_c.y.is_finite() && p_c.z.is_finite()) {
        return Err(outside);
    }
    let p = [
        Jet::<M>::variable(p_c.x, 0),
        Jet::<M>::variable(p_c.y, 1),
        Jet::<M>::variable(p_c.z, 2),
    ];
    let k: Vec<Jet<M>> = theta
        .iter()
        .enumerate()
        .map(|(j, &v)| Jet::variable(v, 3 + j))
        .collect();
    let [u, v] = C::project_generic(&k, &p).ok_or(outside.clone())?;
    if !(u.a.is_finite() && v.a.is_finite()) {
        return Err(outside);
    }
    let mut d_point = Matrix2x3::zeros();
    let mut d_intrinsics = DMatrix::zeros(2, n);
    for (row, jet) in [u, v].iter().enumerate() {
        for c in 0..3 {
            d_point[(row, c)] = jet.v[c];
        }
        for j in 0..n {
            d_intrinsics[(row, j)] = jet.v[3 + j];
        }
    }
    Ok(Projection {
        uv: Vector2::new(u.a, v.a),
        d_point,
        d_intrinsics,
    })
}

/// Evaluates `π(p; θ)` in `f64`.
pub(crate) fn project_f64<C: ProjectionModel>(
    camera: &C,
    p_c: &Vector3<f64>,
) -> Result<Vector2<f64>, CameraError> {
    let outside = CameraError::OutsideDomain {
        model: camera.model_name(),
    };
    if !(p_c.x.is_finite() && p_c.y.is_finite() && p_c.z.is_finite()) {
        return Err(outside);
    }
    let [u, v] =
        C::project_generic(camera.intrinsics(), &[p_c.x, p_c.y, p_c.z]).ok_or(outside.clone())?;
    if !(u.is_finite() && v.is_finite()) {
        return Err(outside);
    }
    Ok(Vector2::new(u, v))
}
