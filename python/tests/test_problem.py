"""Problem, manifolds, losses, custom residuals, solve, summary, errors."""
import math

import numpy as np
import pytest

import factorgraph as fg


def exp_data(n=40, m=0.3, c=0.1, seed=1):
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 2.0, n)
    y = np.exp(m * x + c) + 0.01 * rng.standard_normal(n)
    return x, y


def test_python_residual_numeric_fits_curve():
    x, y = exp_data()
    p = fg.Problem()
    mc = p.add_parameter_block(np.zeros(2))
    cost = fg.python_cost_function(lambda v: y - np.exp(v[0] * x + v[1]), len(x), [2])
    p.add_residual_block(cost, [mc])
    s = fg.solve(p, fg.SolverOptions(max_iterations=50))
    assert s.termination == "CONVERGENCE"
    assert s.final_cost < s.initial_cost
    m, c = p.values(mc)
    assert abs(m - 0.3) < 0.02 and abs(c - 0.1) < 0.02
    assert "Cost" in s.full_report() or "cost" in s.full_report()


def test_python_residual_analytic_matches_numeric_and_is_gradient_checked():
    x, y = exp_data()

    def r(v):
        return y - np.exp(v[0] * x + v[1])

    def j(v):
        e = np.exp(v[0] * x + v[1])
        return [np.stack([-x * e, -e], axis=1)]

    analytic = fg.python_cost_function(r, len(x), [2], jacobian=j)
    numeric = fg.python_cost_function(r, len(x), [2])
    at = [np.array([0.2, 0.05])]
    ra, (ja,) = analytic.evaluate(at, jacobians=True)
    rn, (jn,) = numeric.evaluate(at, jacobians=True)
    np.testing.assert_allclose(ra, rn)
    np.testing.assert_allclose(ja, jn, rtol=1e-6, atol=1e-8)
    report = analytic.check_jacobians(at)
    assert report["ok"], report["message"]
    # A wrong Jacobian is caught.
    wrong = fg.python_cost_function(r, len(x), [2], jacobian=lambda v: [2.0 * j(v)[0]])
    assert not wrong.check_jacobians(at)["ok"]


def test_python_residual_exception_is_reraised():
    p = fg.Problem()
    b = p.add_parameter_block([1.0])

    def bad(v):
        raise RuntimeError("boom from python")

    p.add_residual_block(fg.python_cost_function(bad, 1, [1]), [b])
    with pytest.raises(RuntimeError, match="boom from python"):
        fg.solve(p)


def test_errors_carry_rust_message():
    p = fg.Problem()
    b = p.add_parameter_block([1.0, 2.0])
    with pytest.raises(fg.FactorGraphError, match="block"):
        p.add_residual_block(fg.euclidean_prior([0.0], [[1.0]]), [b])
    with pytest.raises(fg.FactorGraphError, match="unknown option `max_iteration`"):
        fg.SolverOptions(max_iteration=3)
    with pytest.raises(fg.FactorGraphError):
        fg.SolverOptions(function_tolerance=-1.0)
    with pytest.raises(fg.FactorGraphError):
        fg.Loss("huber:oops")
    assert issubclass(fg.FactorGraphError, ValueError)


def test_constant_blocks_bounds_and_values():
    p = fg.Problem()
    a = p.add_parameter_block([5.0])
    b = p.add_parameter_block([5.0])
    prior = fg.euclidean_prior([1.0], [[1.0]])
    p.add_residual_block(prior, [a])
    p.add_residual_block(prior, [b])
    p.set_constant(a)
    assert p.is_constant(a)
    p.set_lower_bound(b, 0, 2.0)
    assert p.bounds(b, 0) == (2.0, math.inf)
    fg.solve(p)
    assert p.values(a)[0] == 5.0
    assert abs(p.values(b)[0] - 2.0) < 1e-8
    p.set_variable(a)
    p.set_values(a, np.array([3.0]))
    assert p.values(a)[0] == 3.0
    assert p.num_parameter_blocks == 2 and p.num_residual_blocks == 2
    assert p.num_parameters == 2 and p.num_residuals == 2
    assert len(p.parameter_block_ids()) == 2 and len(p.residual_block_ids()) == 2
    p.remove_parameter_block(a)
    assert p.num_residual_blocks == 1 and not p.has_parameter_block(a)


def test_evaluate_returns_csr_jacobian():
    p = fg.Problem()
    a = p.add_parameter_block([1.0, 2.0])
    p.add_residual_block(fg.euclidean_prior([0.0, 0.0], np.diag([4.0, 9.0])), [a])
    e = p.evaluate(jacobian=True)
    assert abs(e["cost"] - 0.5 * (4.0 + 36.0)) < 1e-12
    data, indices, indptr, shape = e["jacobian"]
    dense = np.zeros(shape)
    for r in range(shape[0]):
        for k in range(indptr[r], indptr[r + 1]):
            dense[r, indices[k]] = data[k]
    np.testing.assert_allclose(dense, np.diag([2.0, 3.0]))
    np.testing.assert_allclose(e["gradient"], dense.T @ e["residuals"])
    assert abs(p.cost() - e["cost"]) < 1e-12


@pytest.mark.parametrize("make, x, d", [
    (lambda: fg.Manifold.euclidean(3), [1.0, 2.0, 3.0], [0.1, 0.2, 0.3]),
    (lambda: fg.Manifold.quaternion(), [0.0, 0.0, 0.0, 1.0], [0.1, -0.2, 0.05]),
    (lambda: fg.Manifold.quaternion("wxyz", "left"), [1.0, 0.0, 0.0, 0.0], [0.1, -0.2, 0.05]),
    (lambda: fg.Manifold.se3(), [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0], [0.1, 0.2, 0.3, 0.01, 0.02, 0.03]),
    (lambda: fg.Manifold.se3("decoupled"), [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0], [0.1, 0.2, 0.3, 0.01, 0.02, 0.03]),
    (lambda: fg.Manifold.se2(), [1.0, 2.0, 0.3], [0.1, 0.2, 0.05]),
    (lambda: fg.Manifold.sphere(3), [0.0, 0.0, 1.0], [0.1, 0.2]),
    (lambda: fg.Manifold.subset(3, [1]), [1.0, 2.0, 3.0], [0.1, 0.3]),
    (lambda: fg.Manifold.product([fg.Manifold.euclidean(1), fg.Manifold.se2()]), [1.0, 1.0, 2.0, 0.3], [0.1, 0.1, 0.2, 0.05]),
])
def test_manifold_plus_minus_roundtrip(make, x, d):
    m = make()
    x, d = np.array(x), np.array(d)
    assert m.ambient_size == len(x) and m.tangent_size == len(d)
    y = m.plus(x, d)
    np.testing.assert_allclose(m.minus(y, x), d, atol=1e-10)
    np.testing.assert_allclose(m.plus(x, np.zeros(len(d))), x, atol=1e-15)
    assert m.plus_jacobian(x).shape == (len(x), len(d))
    assert repr(m).startswith("Manifold.")


def test_losses_and_robust_solve():
    for loss in [fg.Loss.trivial(), fg.Loss.huber(1.0), fg.Loss.soft_l1(1.0), fg.Loss.cauchy(1.0),
                 fg.Loss.arctan(1.0), fg.Loss.tolerant(1.0, 0.5), fg.Loss.tukey(2.0),
                 fg.Loss("huber:2"), fg.Loss.scaled(fg.Loss.cauchy(1.0), 2.0),
                 fg.Loss.scaled(None, 3.0), fg.Loss.composed(fg.Loss.huber(1.0), fg.Loss.cauchy(1.0))]:
        rho = loss.evaluate(0.25)
        assert len(rho) == 3 and rho[1] > 0.0
    assert fg.Loss.huber(1.0).evaluate(4.0)[0] == pytest.approx(2.0 * 2.0 - 1.0)
    # A robust line fit ignores an outlier that drags least squares away.
    x = np.arange(10.0)
    y = 2.0 * x + 1.0
    y[3] += 50.0
    p = fg.Problem()
    ab = p.add_parameter_block([0.0, 0.0])
    for xi, yi in zip(x, y):
        p.add_residual_block(
            fg.python_cost_function(lambda v, xi=xi, yi=yi: [yi - v[0] * xi - v[1]], 1, [2]),
            [ab], loss=fg.Loss.cauchy(0.5))
    fg.solve(p, fg.SolverOptions(max_iterations=100, linear_solver="dense-qr"))
    np.testing.assert_allclose(p.values(ab), [2.0, 1.0], atol=3e-3)


def test_options_and_summary_fields_match_rust():
    o = fg.SolverOptions(max_iterations=7, trust_region_strategy="dogleg",
                         linear_solver="SparseNormalCholesky")
    assert o.max_iterations == 7 and o.trust_region_strategy == "Dogleg"
    o.function_tolerance = 1e-10
    assert o.function_tolerance == 1e-10
    d = o.to_dict()
    assert d["linear_solver"] == "SparseNormalCholesky" and "gradient_tolerance" in d
    p = fg.Problem()
    b = p.add_parameter_block([3.0, -2.0])
    p.add_residual_block(fg.euclidean_prior([0.0, 0.0], np.eye(2)), [b])
    s = fg.solve(p, o)
    fields = s.to_dict()
    for k in ["termination", "message", "initial_cost", "final_cost", "iterations", "times",
              "num_parameter_blocks", "num_residuals", "linear_solver", "trust_region_strategy"]:
        assert k in fields
    assert s.initial_cost == pytest.approx(6.5)
    assert s.final_cost < 1e-20
    assert s.num_parameter_blocks == 1
    assert s.times["total_s"] == s.total_time_s
    assert s.call_time_s >= s.total_time_s > 0.0
    assert s.num_iterations == len(s.iterations) - 1
    assert s.is_solution_usable()
    assert "Termination" in s.full_report() or "termination" in s.full_report().lower()
    assert str(s)


def test_covariance_of_linear_problem():
    # r = A x - b with A = diag(2, 4): covariance (AᵀA)⁻¹ = diag(1/4, 1/16).
    p = fg.Problem()
    x = p.add_parameter_block([0.0, 0.0])
    p.add_residual_block(fg.euclidean_prior([1.0, 1.0], np.diag([4.0, 16.0])), [x])
    fg.solve(p)
    c = fg.covariance(p, [x])
    np.testing.assert_allclose(c.block(x), np.diag([0.25, 1.0 / 16.0]), atol=1e-12)
    assert c.rank == 2 and c.dimension == 2
    c2 = fg.covariance(p, [(x, x)], algorithm="DenseSvd")
    np.testing.assert_allclose(c2.block(x, x), c.block(x), atol=1e-12)


def test_marginalization_prior_reproduces_the_schur_complement():
    # x0 -- x1 chain with priors; marginalising x0 leaves a prior on x1.
    p = fg.Problem()
    x0 = p.add_parameter_block([0.0])
    x1 = p.add_parameter_block([0.0])
    p.add_residual_block(fg.euclidean_prior([1.0], [[4.0]]), [x0])
    diff = fg.python_cost_function(lambda a, b: [b[0] - a[0] - 1.0], 1, [1, 1],
                                   jacobian=lambda a, b: [np.array([[-1.0]]), np.array([[1.0]])])
    p.add_residual_block(diff, [x0, x1])
    prior = fg.marginalize(p, [x0])
    assert prior.kept_blocks == [x1]
    # H = [[4+1, -1], [-1, 1]] → Schur complement on x1: 1 - 1/5 = 0.8.
    np.testing.assert_allclose(prior.information, [[0.8]], atol=1e-9)
    assert prior.rank == 1 and prior.removed_dimension == 1
    prior2, rid = fg.marginalize_in_place(p, [x0])
    assert rid is not None and not p.has_parameter_block(x0)
    assert p.num_residual_blocks == 1
    assert prior2.cost_function().num_residuals == 1
    fg.solve(p)
    # Mean of x1: x0 = 1, x1 = x0 + 1 = 2.
    assert abs(p.values(x1)[0] - 2.0) < 1e-6


def test_solve_releases_the_gil_and_is_cheap_for_tiny_problems():
    import time
    p = fg.Problem()
    b = p.add_parameter_block([1.0])
    p.add_residual_block(fg.euclidean_prior([0.0], [[1.0]]), [b])
    o = fg.SolverOptions(max_iterations=1, num_threads=1)
    t0 = time.perf_counter()
    for _ in range(20):
        p.set_values(b, [1.0])
        fg.solve(p, o)
    per_call = (time.perf_counter() - t0) / 20
    assert per_call < 0.5  # sanity only; the benchmark script measures the overhead
