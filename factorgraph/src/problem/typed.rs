//! Typed access to parameter blocks through [`BlockValue`], next to the slice API.

use crate::value::BlockValue;
use crate::{ParameterBlockId, Problem, ProblemError};

impl Problem {
    /// Adds a block holding `value` in its [`BlockValue`] layout, on the type's natural manifold
    /// (e.g. an [`Se3`](crate::lie::Se3) becomes `[p, q_xyzw]` on
    /// [`Se3Manifold::decoupled`](crate::manifold::Se3Manifold::decoupled)).
    ///
    /// Fails with [`ProblemError::InvalidValue`] if the value does not survive its own round
    /// trip (a non-finite entry or a zero quaternion); nothing is added then.
    pub fn add_value<V: BlockValue>(
        &mut self,
        value: &V,
    ) -> Result<ParameterBlockId, ProblemError> {
        let storage = value.to_storage();
        let values = storage.as_ref();
        let id = self.add_parameter_block(values);
        if let Err(source) = V::read(values) {
            self.remove_parameter_block(id)?;
            return Err(ProblemError::InvalidValue { block: id, source });
        }
        if let Some(manifold) = V::manifold() {
            self.set_manifold_arc(id, Some(manifold))?;
        }
        Ok(id)
    }

    /// Reads block `id` as a `V` (with the type's normalisation: a pose's quaternion is returned
    /// normalised). Fails if the block does not exist or its values are not a valid `V`
    /// (wrong size, non-finite, zero quaternion).
    pub fn value<V: BlockValue>(&self, id: ParameterBlockId) -> Result<V, ProblemError> {
        V::read(self.parameter_values(id)?)
            .map_err(|source| ProblemError::InvalidValue { block: id, source })
    }

    /// Overwrites block `id` with `value` in its [`BlockValue`] layout (the block keeps its
    /// manifold). Fails if the block does not exist or has a different size.
    pub fn set_value<V: BlockValue>(
        &mut self,
        id: ParameterBlockId,
        value: &V,
    ) -> Result<(), ProblemError> {
        let storage = value.to_storage();
        self.set_parameter_values(id, storage.as_ref())
    }
}

#[cfg(test)]
mod tests {
    use crate::lie::{exp_so3, Se2, Se3};
    use crate::value::{SpeedBias, ValueError};
    use crate::{Problem, ProblemError};
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn problem_typed_values_round_trip() {
        let mut problem = Problem::new();
        let t = Se3::new(
            exp_so3(&Vector3::new(0.2, 0.1, -0.4)),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let pose = problem.add_value(&t).unwrap();
        assert_eq!(problem.parameter_block_size(pose).unwrap(), 7);
        assert_eq!(problem.parameter_block_tangent_size(pose).unwrap(), 6);
        let back: Se3 = problem.value(pose).unwrap();
        assert!(back.rotation_angle_to(&t) < 1e-15 && back.translation == t.translation);

        let sb = problem.add_value(&SpeedBias::default()).unwrap();
        assert_eq!(problem.parameter_block_tangent_size(sb).unwrap(), 9);
        let q = problem.add_value(&UnitQuaternion::identity()).unwrap();
        assert_eq!(problem.parameter_values(q).unwrap(), &[0.0, 0.0, 0.0, 1.0]);
        let p2 = problem.add_value(&Se2::new(1.0, 2.0, 0.5)).unwrap();
        let v = problem.add_value(&Vector3::new(1.0, 2.0, 3.0)).unwrap();
        assert!(problem.manifold(v).unwrap().is_none());

        let moved = Se2::new(-1.0, 0.0, 3.0);
        problem.set_value(p2, &moved).unwrap();
        assert_eq!(problem.value::<Se2>(p2).unwrap(), moved);
        assert!(problem.manifold(p2).unwrap().is_some());

        // Reading with the wrong type, writing the wrong size, invalid values.
        assert!(matches!(
            problem.value::<Se3>(v),
            Err(ProblemError::InvalidValue {
                source: ValueError::WrongSize {
                    expected: 7,
                    actual: 3
                },
                ..
            })
        ));
        assert!(problem.set_value(v, &t).is_err());
        let bad = Se3::new(t.rotation, Vector3::new(f64::NAN, 0.0, 0.0));
        let n = problem.num_parameter_blocks();
        assert!(matches!(
            problem.add_value(&bad),
            Err(ProblemError::InvalidValue { .. })
        ));
        assert_eq!(problem.num_parameter_blocks(), n);
        problem.parameter_values_mut(pose).unwrap()[3..].fill(0.0);
        assert!(matches!(
            problem.value::<Se3>(pose),
            Err(ProblemError::InvalidValue {
                source: ValueError::ZeroQuaternion { index: 3 },
                ..
            })
        ));
    }
}
