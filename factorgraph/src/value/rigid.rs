//! Rotations and rigid transforms as block values: [`UnitQuaternion`] `[q_xyzw]`, [`Se3`]
//! `[p, q_xyzw]`, [`Se2`] `[x, y, θ]`.

use std::sync::Arc;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::{check, BlockValue, ValueError};
use crate::lie::{Se2, Se3};
use crate::manifold::{QuaternionManifold, Se2Manifold, Se3Manifold};
use crate::Manifold;

/// Reads `[q_x, q_y, q_z, q_w]` (already checked finite) and normalises it; `index` is the
/// position of `q_x` in the block, for the error.
fn read_quaternion(q: &[f64], index: usize) -> Result<UnitQuaternion<f64>, ValueError> {
    let q = Quaternion::new(q[3], q[0], q[1], q[2]);
    let n = q.norm();
    if n > 0.0 && n.is_finite() {
        Ok(UnitQuaternion::new_unchecked(q / n))
    } else {
        Err(ValueError::ZeroQuaternion { index })
    }
}

/// `[q_x, q_y, q_z, q_w]` of `q/|q|`.
fn quaternion_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.into_inner().normalize().coords;
    [c.x, c.y, c.z, c.w]
}

/// A rotation stored `[q_x, q_y, q_z, q_w]` on [`QuaternionManifold::vins`] (right, body-frame
/// perturbation).
impl BlockValue for UnitQuaternion<f64> {
    const SIZE: usize = 4;
    type Storage = [f64; 4];

    fn read(x: &[f64]) -> Result<Self, ValueError> {
        check(4, x)?;
        read_quaternion(x, 0)
    }

    fn to_storage(&self) -> [f64; 4] {
        quaternion_xyzw(self)
    }

    fn manifold() -> Option<Arc<dyn Manifold>> {
        Some(Arc::new(QuaternionManifold::vins()))
    }
}

/// A pose `T_wb` stored `[p_x, p_y, p_z, q_x, q_y, q_z, q_w]` (translation `p_wb`, then the
/// rotation `q_wb` in `[x, y, z, w]` order) on [`Se3Manifold::decoupled`].
impl BlockValue for Se3 {
    const SIZE: usize = 7;
    type Storage = [f64; 7];

    fn read(x: &[f64]) -> Result<Self, ValueError> {
        check(7, x)?;
        let rotation = read_quaternion(&x[3..7], 3)?;
        Ok(Se3::new(rotation, Vector3::new(x[0], x[1], x[2])))
    }

    fn to_storage(&self) -> [f64; 7] {
        let t = &self.translation;
        let [qx, qy, qz, qw] = quaternion_xyzw(&self.rotation);
        [t.x, t.y, t.z, qx, qy, qz, qw]
    }

    fn manifold() -> Option<Arc<dyn Manifold>> {
        Some(Arc::new(Se3Manifold::decoupled()))
    }
}

/// A planar pose stored `[x, y, θ]` (θ wrapped to `(−π, π]` on read) on [`Se2Manifold::decoupled`].
impl BlockValue for Se2 {
    const SIZE: usize = 3;
    type Storage = [f64; 3];

    fn read(x: &[f64]) -> Result<Self, ValueError> {
        check(3, x)?;
        Ok(Se2::new(x[0], x[1], x[2]))
    }

    fn to_storage(&self) -> [f64; 3] {
        [self.translation.x, self.translation.y, self.angle]
    }

    fn manifold() -> Option<Arc<dyn Manifold>> {
        Some(Arc::new(Se2Manifold::decoupled()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lie::exp_so3;

    #[test]
    fn value_se3_round_trip_and_rules() {
        let t = Se3::new(
            exp_so3(&Vector3::new(0.3, -1.0, 2.0)),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let s = t.to_storage();
        let c = t.rotation.coords;
        assert_eq!(s, [1.0, 2.0, 3.0, c.x, c.y, c.z, c.w]);
        let back = Se3::read(&s).unwrap();
        assert!(back.rotation_angle_to(&t) < 1e-15 && back.translation == t.translation);
        // Normalised on read; q and a scaled q are the same pose.
        let mut scaled = s;
        for v in &mut scaled[3..] {
            *v *= -3.0;
        }
        let back = Se3::read(&scaled).unwrap();
        assert!(back.rotation_angle_to(&t) < 1e-15);
        assert!((back.rotation.norm() - 1.0).abs() < 1e-15);
        assert_eq!(
            Se3::read(&s[..6]),
            Err(ValueError::WrongSize {
                expected: 7,
                actual: 6
            })
        );
        let mut bad = s;
        bad[4] = f64::NAN;
        assert_eq!(Se3::read(&bad), Err(ValueError::NonFinite { index: 4 }));
        assert_eq!(
            Se3::read(&[0.0; 7]),
            Err(ValueError::ZeroQuaternion { index: 3 })
        );
        let mut out = [0.0; 7];
        t.write(&mut out).unwrap();
        assert_eq!(out, s);
        assert!(t.write(&mut [0.0; 8]).is_err());
        assert_eq!(Se3::manifold().map(|m| m.ambient_size()), Some(7));
    }

    #[test]
    fn value_quaternion_and_se2() {
        let q = exp_so3(&Vector3::new(0.1, 0.2, -0.3));
        let s = q.to_storage();
        assert_eq!(s, [q.i, q.j, q.k, q.w]);
        assert!(crate::lie::angle_between(&UnitQuaternion::read(&s).unwrap(), &q) < 1e-15);
        assert_eq!(
            UnitQuaternion::read(&[0.0; 4]),
            Err(ValueError::ZeroQuaternion { index: 0 })
        );
        assert_eq!(
            UnitQuaternion::<f64>::manifold().map(|m| m.tangent_size()),
            Some(3)
        );
        let p = Se2::read(&[1.0, 2.0, 3.0 * std::f64::consts::PI]).unwrap();
        assert!((p.angle - std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(Se2::new(1.0, 2.0, 0.5).to_storage(), [1.0, 2.0, 0.5]);
        assert_eq!(Se2::manifold().map(|m| m.tangent_size()), Some(3));
    }
}
