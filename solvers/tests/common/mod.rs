//! Problems shared by the integration tests.

use factorgraph::{AutoDiffCostFunction, CostFunctor, ParameterBlockId, Problem, Scalar};

/// Powell's function: r = [x1 + 10 x2, √5 (x3 − x4), (x2 − 2 x3)², √10 (x1 − x4)²] over four
/// 1-D blocks (one residual block).
pub struct Powell;

impl CostFunctor for Powell {
    const NUM_RESIDUALS: usize = 4;
    const PARAMETER_SIZES: &'static [usize] = &[1, 1, 1, 1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (x1, x2, x3, x4) = (p[0][0], p[1][0], p[2][0], p[3][0]);
        r[0] = x1 + x2 * 10.0;
        r[1] = (x3 - x4) * 5f64.sqrt();
        r[2] = (x2 - x3 * 2.0).powi(2);
        r[3] = (x1 - x4).powi(2) * 10f64.sqrt();
        true
    }
}

/// Powell's problem from Ceres' start (3, −1, 0, 1); returns it with its four blocks.
pub fn powell_problem() -> (Problem, Vec<ParameterBlockId>) {
    let mut problem = Problem::new();
    let ids: Vec<_> = [3.0, -1.0, 0.0, 1.0]
        .iter()
        .map(|v| problem.add_parameter_block(&[*v]))
        .collect();
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 4>::new(Powell), None, &ids)
        .unwrap_or_else(|e| panic!("{e}"));
    (problem, ids)
}
