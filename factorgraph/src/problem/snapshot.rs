//! Saving and restoring a problem's parameter values.

use super::Problem;
use crate::ProblemError;

/// A copy of every parameter block's values, taken by [`Problem::snapshot`] and written back by
/// [`Problem::restore`] (e.g. to try a solve and roll it back).
///
/// A snapshot is tied to the problem's block layout: adding or removing a parameter block
/// makes it stale, and restoring it then fails with [`ProblemError::StaleSnapshot`].
///
/// ```
/// use factorgraph::Problem;
/// let mut problem = Problem::new();
/// let x = problem.add_parameter_block(&[1.0, 2.0]);
/// let saved = problem.snapshot();
/// problem.set_parameter_values(x, &[5.0, 6.0]).unwrap();
/// problem.restore(&saved).unwrap();
/// assert_eq!(problem.parameter_values(x).unwrap(), &[1.0, 2.0]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct StateSnapshot {
    values: Vec<f64>,
    layout_version: u64,
}

impl StateSnapshot {
    /// All saved values, block after block in the problem's storage order (for comparing two
    /// snapshots; read single blocks through the problem).
    pub fn values(&self) -> &[f64] {
        &self.values
    }
}

impl Problem {
    /// Saves every parameter block's current values.
    pub fn snapshot(&self) -> StateSnapshot {
        StateSnapshot {
            values: self.values.clone(),
            layout_version: self.layout_version,
        }
    }

    /// Writes a snapshot's values back.
    pub fn restore(&mut self, snapshot: &StateSnapshot) -> Result<(), ProblemError> {
        if snapshot.layout_version != self.layout_version
            || snapshot.values.len() != self.values.len()
        {
            return Err(ProblemError::StaleSnapshot);
        }
        self.values.copy_from_slice(&snapshot.values);
        Ok(())
    }
}
