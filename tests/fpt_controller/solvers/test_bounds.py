"""Control bounds u_min <= u_j <= u_max in the horizon problem and the newton solver.

The bounded newton is a semismooth Newton method on the natural residual
(fpt_controller.solvers.newton); here it is checked against scipy's SLSQP on
the same bounded NLP, the compiled core against the numpy reference, and the
unbounded path against a solve without bounds.
"""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from cosim.master import format_summary, run
from cosim.scenario import load_scenario
from fpt_controller import (
    SOLVERS, HorizonProblem, NewtonOptions, initial_guess, preset, solve_horizon, warm_start,
)

APPROX = preset("approx")
BACKENDS = ["numpy", "c"]


def _case(nominal, G, bound, offset):
    """A horizon whose unbounded plan needs more than ``bound`` N."""
    return (HorizonProblem(APPROX, G=G, u_min=-bound, u_max=bound),
            nominal.window(40, G) + offset)


def test_bounds_are_validated_and_the_starts_lie_in_the_box():
    for lo, hi in ((5.0, 5.0), (3.0, -3.0), (math.inf, math.inf), (math.nan, 1.0)):
        with pytest.raises(ValueError):
            HorizonProblem(APPROX, u_min=lo, u_max=hi)
    p = HorizonProblem(APPROX, u_min=1.0, u_max=4.0)
    assert p.bounded and not HorizonProblem(APPROX).bounded
    X0 = initial_guess(p, 0.1, 0.12)
    np.testing.assert_array_equal(p.unpack(X0)[1], 1.0)
    assert np.max(np.abs(p.residuals(X0, 0.1, 0.12))) < 1e-15
    r = solve_horizon(HorizonProblem(APPROX), 0.0, 0.0, np.linspace(0, 0.5, 10), solver="newton")
    assert np.max(np.abs(r.u)) > 4.0
    Xw = warm_start(p, r, 0.0, 0.0, shift=1)
    assert np.all((p.unpack(Xw)[1] >= 1.0) & (p.unpack(Xw)[1] <= 4.0))
    assert np.max(np.abs(p.residuals(Xw, 0.0, 0.0))) < 1e-15


def test_natural_residual_is_the_gradient_inside_the_box():
    p = HorizonProblem(APPROX, u_min=-5.0, u_max=5.0)
    X = initial_guess(p, 0.0, 0.0)
    x_nom = np.full(10, 0.01)
    g = p.gradient(X, 0.0, 0.0, x_nom)
    r, active = p.natural_residual(X, 0.0, 0.0, x_nom)
    inside = ~active
    assert inside.any()
    np.testing.assert_array_equal(r[p.m:2 * p.m][inside], g[p.m:2 * p.m][inside])
    np.testing.assert_array_equal(np.delete(r, np.s_[p.m:2 * p.m]), np.delete(g, np.s_[p.m:2 * p.m]))
    u = X[p.m:2 * p.m]
    np.testing.assert_allclose(r[p.m:2 * p.m], u - np.clip(u - g[p.m:2 * p.m], -5.0, 5.0),
                               rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(g))))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("G, bound, offset", [(10, 5.0, 0.1), (20, 5.0, 0.3), (200, 20.0, 0.0)])
def test_bounded_newton_plans_within_the_bounds(backend, G, bound, offset, nominal):
    problem, x_nom = _case(nominal, G, bound, offset)
    free = solve_horizon(HorizonProblem(APPROX, G=G), 0.0, 0.0, x_nom, solver="newton",
                         backend=backend)
    assert np.max(np.abs(free.u)) > bound + 1.0          # the bound matters
    r = solve_horizon(problem, 0.0, 0.0, x_nom, solver="newton", backend=backend)
    assert r.status == "converged", r.message
    assert np.all(r.u >= -bound) and np.all(r.u <= bound)
    assert np.any(np.abs(r.u) == bound)
    rn = np.linalg.norm(problem.natural_residual(r.X, 0.0, 0.0, x_nom)[0])
    floor = problem.gradient_floor(r.X, 0.0, 0.0, x_nom)
    assert rn <= max(1e-9, floor)
    np.testing.assert_allclose(r.grad_norm[-1], rn, rtol=0, atol=max(1e-12, floor))
    assert r.residual_max < 1e-12


def _slsqp_bounded(problem, x1, x2, x_nom):
    """min tracking + control s.t. c = 0 and u_min <= u <= u_max (u scaled by A_u)."""
    m, au = problem.m, problem.a_u

    def unpack(z):
        return problem.pack(z[:m], au * z[m:], np.zeros(m))

    def cost(z):
        return sum(problem.cost_terms(unpack(z), x_nom))

    def cost_grad(z):
        g = problem.gradient(unpack(z), x1, x2, x_nom)
        return np.r_[g[:m], au * g[m:2 * m]]

    def cons(z):
        return problem.residuals(unpack(z), x1, x2)

    def cons_jac(z):
        J = problem.hessian(unpack(z), x1, x2, x_nom)[2 * m:, :2 * m].copy()
        J[:, m:] *= au
        return J

    X0 = initial_guess(problem, x1, x2)
    z0 = np.r_[X0[:m], X0[m:2 * m] / au]
    bounds = [(None, None)] * m + [(problem.u_min / au, problem.u_max / au)] * m
    res = minimize(cost, z0, jac=cost_grad, method="SLSQP", bounds=bounds,
                   constraints=[{"type": "eq", "fun": cons, "jac": cons_jac}],
                   options={"ftol": 1e-15, "maxiter": 500})
    return res, unpack(res.x)


@pytest.mark.parametrize("G, bound, offset", [(10, 5.0, 0.1), (16, 15.0, 0.2), (20, 20.0, 0.3),
                                              (20, 25.0, 0.3)])
def test_bounded_newton_agrees_with_scipy_slsqp(G, bound, offset, nominal):
    """Some controls held at the bound, the others free (all held for 5 N).

    Compared by what both solvers promise, the cost and feasibility, not by the
    controls' last digits: the control cost is flat near 10-25 N (its curvature
    B_u a (a-1) / A_u^2 (u/A_u)^6 is ~1e-6 at 10 N), so controls that differ by
    a few 1e-6 N cost the same to 1e-16, and how close SLSQP's controls come
    depends on its version (4.8e-6 N with scipy 1.17, 2e-6 N with 1.11).
    """
    problem, x_nom = _case(nominal, G, bound, offset)
    res, X = _slsqp_bounded(problem, 0.0, 0.0, x_nom)
    assert res.success, res.message
    r = solve_horizon(problem, 0.0, 0.0, x_nom, solver="newton", options=NewtonOptions(tol=1e-12))
    assert r.status == "converged"
    for u, residuals in ((r.u, r.residuals), (problem.unpack(X)[1], problem.residuals(X, 0.0, 0.0))):
        assert np.all((u >= problem.u_min) & (u <= problem.u_max))
        assert np.max(np.abs(residuals)) < 1e-12
    cost = r.cost_tracking + r.cost_control
    reference = sum(problem.cost_terms(X, x_nom))
    assert cost <= reference * (1.0 + 1e-12)             # newton's plan is never the dearer
    assert abs(cost - reference) <= 1e-12 * reference     # and both reach the same optimum
    np.testing.assert_allclose(r.x, problem.positions(X, 0.0, 0.0), rtol=0, atol=1e-9)


@pytest.mark.parametrize("G, bound, offset", [(10, 5.0, 0.1), (20, 5.0, 0.3), (200, 20.0, 0.0),
                                              (200, 50.0, 0.0)])
def test_the_bounded_core_agrees_with_the_reference(G, bound, offset, nominal):
    problem, x_nom = _case(nominal, G, bound, offset)
    a = solve_horizon(problem, 0.0, 0.0, x_nom, solver="newton", backend="numpy")
    b = solve_horizon(problem, 0.0, 0.0, x_nom, solver="newton", backend="c")
    assert a.status == b.status == "converged"
    assert a.iterations == b.iterations
    scale = np.maximum(1.0, np.abs(a.X))
    assert np.max(np.abs(a.X - b.X) / scale) < 1e-9
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_infinite_bounds_are_bit_identical_to_no_bounds(backend, nominal):
    x_nom = nominal.window(40, 20) + 0.3
    a = solve_horizon(HorizonProblem(APPROX, G=20), 0.0, 0.0, x_nom, solver="newton",
                      backend=backend)
    b = solve_horizon(HorizonProblem(APPROX, G=20, u_min=-math.inf, u_max=math.inf), 0.0, 0.0,
                      x_nom, solver="newton", backend=backend)
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.grad_norm, b.grad_norm)
    # bounds far outside the plan: the bounded path gives the same plan
    c = solve_horizon(HorizonProblem(APPROX, G=20, u_min=-1e6, u_max=1e6), 0.0, 0.0, x_nom,
                      solver="newton", backend=backend)
    np.testing.assert_allclose(c.X, a.X, rtol=1e-9, atol=1e-9)


def test_fpt_does_not_respect_the_limits_and_newton_does():
    assert SOLVERS["newton"].respects_limits and not SOLVERS["fpt"].respects_limits


def test_cosim_newton_run_plans_within_the_limits(tmp_path):
    s = load_scenario(None, ["timing.t_end=0.1", "output.progress=off", "plant.kind=model",
                             "horizon.solver=newton", "limits.u_max=8"])
    r = run(s, out_dir=tmp_path)
    assert r.status == "ok", r.message
    u_plan = np.load(tmp_path / "horizons_detail.npz")["u"]
    assert np.nanmax(u_plan) <= 8.0 + 1e-9
    assert r.summary["peak_planned_u"] <= 8.0 + 1e-9
    free = run(load_scenario(None, ["timing.t_end=0.1", "output.progress=off", "plant.kind=model",
                                    "horizon.solver=newton"]))
    assert free.summary["peak_planned_u"] > 8.0                 # the limit matters
    text = format_summary(r)
    assert "force limits" in text and "plans do not know the limits" not in text
