//! Preprocessing (Ceres' `TrustRegionPreprocessor`): the program a solve works on.

use factorgraph::program::{Program, ProgramOptions};
use factorgraph::Problem;

use crate::{ordering, Options, SolveError};

/// The program of `problem` for `options`, and the number of column blocks a Schur solver
/// eliminates (`0` for the other solvers).
///
/// ```
/// use factorgraph::Problem;
/// let mut problem = Problem::new();
/// let options = solvers::Options::default();
/// let (program, num_eliminated) = solvers::internals::build_program(&problem, &options).unwrap();
/// assert_eq!((program.num_tangent(), num_eliminated), (0, 0));
/// ```
///
/// Schur solvers get the eliminated blocks first and the rows grouped by them (from
/// [`Options::linear_solver_ordering`] or an automatic independent set); the other solvers the
/// blocks in slot order, or the first-to-last concatenation of the user's ordering groups when
/// one is given.
pub fn build_program(problem: &Problem, options: &Options) -> Result<(Program, usize), SolveError> {
    if options.linear_solver.is_schur() {
        let (order, num_e) =
            ordering::schur_ordering(problem, options.linear_solver_ordering.as_deref())?;
        let program = Program::new(
            problem,
            &ProgramOptions {
                parameter_order: Some(order),
                sort_residuals_by_first_column: true,
                ..Default::default()
            },
        )?;
        Ok((program, num_e))
    } else {
        let parameter_order = options
            .linear_solver_ordering
            .as_ref()
            .map(|groups| groups.iter().flatten().copied().collect());
        let program = Program::new(
            problem,
            &ProgramOptions {
                parameter_order,
                ..Default::default()
            },
        )?;
        Ok((program, 0))
    }
}

/// The number of column blocks of each ordering group in `program` (empty without an ordering).
pub(crate) fn group_sizes(program: &Program, options: &Options) -> Vec<usize> {
    let Some(groups) = &options.linear_solver_ordering else {
        return Vec::new();
    };
    let columns: std::collections::HashSet<_> = program.blocks().iter().map(|b| b.id()).collect();
    groups
        .iter()
        .map(|g| g.iter().filter(|id| columns.contains(id)).count())
        .collect()
}
