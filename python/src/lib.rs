//! Python bindings of the framework (PyO3), imported as `factorgraph`.
//!
//! Build and install into a virtual environment with `pip install ./python` (maturin), or run
//! `python/run_tests.sh`. The crate is an extension module (`pyo3/extension-module`, abi3): it
//! does not link libpython, so it builds, lints and documents with the rest of the workspace on
//! a machine without Python development files; it has no Rust tests (pytest covers it).
//!
//! Layout: `convert` (arrays, options through serde, errors), `problem` (Problem, ids,
//! manifolds, losses), `cost` (built-in factors, Python residuals, IMU preintegration),
//! `solve` (solve, options, summary, covariance, marginalisation), `io` (BAL, g2o),
//! `geometry` (two-view, PnP, triangulation, alignment, trajectory evaluation), `vio` (the
//! estimator on a EuRoC folder and streaming, the simulator).
#![warn(missing_docs)]

mod convert;
mod cost;
mod geometry;
mod io;
mod loss;
mod manifold;
mod problem;
mod solve;
mod vio;

use pyo3::prelude::*;

pyo3::create_exception!(
    factorgraph,
    FactorGraphError,
    pyo3::exceptions::PyValueError,
    "An error of the Rust library; the message is the Rust error's."
);

#[pymodule]
#[pyo3(name = "factorgraph")]
fn factorgraph_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("FactorGraphError", py.get_type::<FactorGraphError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<problem::PyBlockId>()?;
    m.add_class::<problem::PyResidualId>()?;
    m.add_class::<manifold::PyManifold>()?;
    m.add_class::<loss::PyLoss>()?;
    m.add_class::<problem::PyProblem>()?;
    m.add_class::<cost::PyCostFunction>()?;
    m.add_class::<cost::PyImuPreintegration>()?;
    m.add_class::<solve::PyOptions>()?;
    m.add_class::<solve::PySummary>()?;
    m.add_class::<solve::PyCovariance>()?;
    m.add_class::<solve::PyMarginalPrior>()?;
    m.add_class::<io::PyBalProblem>()?;
    m.add_class::<io::PyPoseGraph>()?;
    m.add_class::<io::PyPoseGraphProblem>()?;
    m.add_function(wrap_pyfunction!(cost::python_cost_function, m)?)?;
    m.add_function(wrap_pyfunction!(cost::snavely_reprojection, m)?)?;
    m.add_function(wrap_pyfunction!(cost::relative_pose3_edge, m)?)?;
    m.add_function(wrap_pyfunction!(cost::relative_pose2_edge, m)?)?;
    m.add_function(wrap_pyfunction!(cost::pose_prior3, m)?)?;
    m.add_function(wrap_pyfunction!(cost::pose_prior2, m)?)?;
    m.add_function(wrap_pyfunction!(cost::euclidean_prior, m)?)?;
    m.add_function(wrap_pyfunction!(cost::four_dof_edge, m)?)?;
    m.add_function(wrap_pyfunction!(cost::unit_sphere_factor, m)?)?;
    m.add_function(wrap_pyfunction!(cost::unit_sphere_td_factor, m)?)?;
    m.add_function(wrap_pyfunction!(cost::pinhole_factor, m)?)?;
    m.add_function(wrap_pyfunction!(cost::pinhole_landmark_factor, m)?)?;
    m.add_function(wrap_pyfunction!(cost::imu_factor, m)?)?;
    m.add_function(wrap_pyfunction!(solve::solve, m)?)?;
    m.add_function(wrap_pyfunction!(solve::covariance, m)?)?;
    m.add_function(wrap_pyfunction!(solve::marginalize, m)?)?;
    m.add_function(wrap_pyfunction!(solve::marginalize_in_place, m)?)?;
    m.add_function(wrap_pyfunction!(io::read_bal, m)?)?;
    m.add_function(wrap_pyfunction!(io::read_g2o, m)?)?;
    m.add_function(wrap_pyfunction!(io::parse_g2o, m)?)?;
    geometry::register(m)?;
    vio::register(m)?;
    Ok(())
}
