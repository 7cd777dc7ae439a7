"""The projected solver (fpt_controller.solvers.projected): projected Newton on the controls
with the dynamics eliminated.

Checked against scipy's trust-constr on the same bounded NLP on random horizons of the
model family, bounds active and not; its pieces on the horizon problem against their
definitions; its independence of the units of x and u; its statuses; and the runs that
stalled the bounded newton solver (an inertia in small units), end to end.
"""

import dataclasses
import math
import zlib

import numpy as np
import pytest
from scipy.optimize import Bounds, NonlinearConstraint, minimize

from conftest import family_members
from cosim.master import run
from cosim.scenario import scenario_from_dict
from fpt_controller import (
    SOLVERS, AffineModel, HorizonProblem, initial_guess, preset, shape_trajectory, solve_horizon,
)
from fpt_controller.solvers import ProjectedOptions

#: xdd = -0.5 v + 500 u: a rotating inertia in rad and N m, its costs in units of mrad.
INERTIA = AffineModel({"v": -0.5}, {"1": 500.0}, name="inertia")
MEMBERS = {**family_members(), "inertia": INERTIA}
BACKENDS = ["numpy", "c"]


# ------------------------------------------------------------------ random horizons
def _random_horizon(rng, model, active: bool):
    """``(problem, x1, x2, x_nom)``: a horizon of ``model`` whose nominal, weights and units
    are drawn at random, with finite bounds on u that the optimum touches (``active``) or
    lies well inside; drawn again where the free plan needs no force at all."""
    while True:
        G = int(rng.choice([8, 12, 20, 30]))
        amp = float(10.0 ** rng.uniform(-3.0, 0.0))                   # the nominal's size (m)
        t = np.arange(G) * 1e-3
        x1 = amp * float(rng.uniform(-0.5, 0.5))
        x2 = x1 + 1e-3 * amp * float(rng.uniform(-20.0, 20.0))
        x_nom = x1 + amp * (np.sin(2.0 * np.pi * t / float(rng.uniform(0.01, 0.05)))
                            + rng.normal(0.0, 0.05, G))
        problem = HorizonProblem(model, G=G, a_x=amp * float(rng.choice([0.05, 0.3, 1.0])),
                                 alpha_x=float(rng.choice([6.1, 4.0, 2.0])),
                                 alpha_u=float(rng.choice([8.0, 4.0, 2.0])),
                                 b_u=float(rng.choice([1.0, 100.0])), a_u=1.0)
        # A_u of the size of the forces the plan needs, then the box from the free optimum
        for scale in (float(rng.choice([0.3, 1.0, 3.0])), None):
            free = solve_horizon(problem, x1, x2, x_nom, solver="projected",
                                 options={"tol": 1e-12, "max_iter": 500})
            peak = float(np.max(np.abs(free.u)))
            if scale is not None and peak > 0.0:
                problem = dataclasses.replace(problem, a_u=peak * scale)
        if peak > 0.0:
            break
    half = peak * (0.6 if active else 2.0)
    lo, hi = ((-half, half), (-math.inf, half), (-half, math.inf))[int(rng.integers(3))]
    if active and not (np.any(free.u > hi) or np.any(free.u < lo)):
        lo, hi = -half, half
    return dataclasses.replace(problem, u_min=lo, u_max=hi), x1, x2, x_nom


def _scaled_nlp(problem, x1, x2, x_nom, J0):
    """The bounded NLP min J(x, u) s.t. c = 0, u in the box, in z = (x / A_x, u / A_u)
    with the cost over J0: its functions, Hessians and bounds for scipy."""
    m, ax, au = problem.m, problem.a_x, problem.a_u
    scale = np.r_[np.full(m, ax), np.full(m, au)]

    def unpack(z, lam=None):
        return problem.pack(ax * z[:m], au * z[m:], np.zeros(m) if lam is None else lam)

    def primal(H):
        return H[:2 * m, :2 * m] * np.outer(scale, scale)

    nlp = {
        "fun": lambda z: sum(problem.cost_terms(unpack(z), x_nom)) / J0,
        "jac": lambda z: scale * problem.gradient(unpack(z), x1, x2, x_nom)[:2 * m] / J0,
        "hess": lambda z: primal(problem.hessian(unpack(z), x1, x2, x_nom)) / J0,
    }

    def cons_jac(z):
        return problem.hessian(unpack(z), x1, x2, x_nom)[2 * m:, :2 * m] * scale / ax

    def cons_hess(z, v):
        with_lam = problem.hessian(unpack(z, v / ax), x1, x2, x_nom)
        return primal(with_lam) - primal(problem.hessian(unpack(z), x1, x2, x_nom))

    constraint = NonlinearConstraint(lambda z: problem.residuals(unpack(z), x1, x2) / ax, 0.0,
                                     0.0, jac=cons_jac, hess=cons_hess)
    lb = np.r_[np.full(m, -np.inf), np.full(m, problem.u_min / au)]
    ub = np.r_[np.full(m, np.inf), np.full(m, problem.u_max / au)]
    return nlp, constraint, Bounds(lb, ub), unpack


def _independent(problem, x1, x2, x_nom, start):
    """``(X, cost)`` of scipy's trust-constr (exact Hessians) on the bounded NLP from the
    unknowns ``start``, and its largest dynamics residual."""
    m = problem.m
    J0 = max(sum(problem.cost_terms(start, x_nom)), 1e-300)
    nlp, constraint, bounds, unpack = _scaled_nlp(problem, x1, x2, x_nom, J0)
    z0 = np.r_[start[:m] / problem.a_x, start[m:2 * m] / problem.a_u]
    z0[m:] = np.clip(z0[m:], bounds.lb[m:], bounds.ub[m:])
    res = minimize(nlp["fun"], z0, jac=nlp["jac"], hess=nlp["hess"], method="trust-constr",
                   bounds=bounds, constraints=[constraint],
                   options={"gtol": 1e-10, "xtol": 1e-14, "maxiter": 2000})
    X = unpack(res.x)
    return X, sum(problem.cost_terms(X, x_nom)), float(np.max(np.abs(problem.residuals(X, x1, x2))))


def test_projected_agrees_with_an_independent_solver():
    """50 random bounded horizons of the family, bounds active (about half) and not: the
    projected plan costs no more than trust-constr's from the same cold start, to 1e-6
    relative, and trust-constr started from the projected plan finds none cheaper by more
    than 1e-6 relative (so the plan is the bounded optimum, not merely no worse)."""
    rng = np.random.default_rng(zlib.crc32(b"projected-vs-trust-constr"))
    names = sorted(MEMBERS)
    touched = 0
    for trial in range(50):
        problem, x1, x2, x_nom = _random_horizon(rng, MEMBERS[names[trial % len(names)]],
                                                 active=trial % 2 == 0)
        r = solve_horizon(problem, x1, x2, x_nom, solver="projected")
        assert r.status == "converged", (trial, r.message)
        assert np.all((r.u >= problem.u_min) & (r.u <= problem.u_max))
        assert r.residual_max <= 1e-12 * max(1.0, float(np.max(np.abs(r.x))))
        cost = r.cost_tracking + r.cost_control
        _X, cold, res_cold = _independent(problem, x1, x2, x_nom, initial_guess(problem, x1, x2))
        _X, warm, res_warm = _independent(problem, x1, x2, x_nom, r.X)
        assert max(res_cold, res_warm) <= 1e-9 * max(problem.a_x, float(np.max(np.abs(r.x))))
        assert cost <= cold * (1.0 + 1e-6), (trial, cost, cold)
        assert warm >= cost * (1.0 - 1e-6), (trial, cost, warm)
        touched += bool(np.any((r.u == problem.u_min) | (r.u == problem.u_max)))
    assert 20 <= touched <= 30          # bounds active in about half of the horizons


# ------------------------------------------------------------------ the pieces
def test_the_multipliers_zero_the_position_rows():
    rng = np.random.default_rng(1)
    for name, model in sorted(MEMBERS.items()):
        p = HorizonProblem(model, G=14, a_x=0.05, a_u=3.0, terminal_weight=2.0)
        xn = np.cumsum(rng.uniform(-2e-3, 2e-3, 14))
        X = initial_guess(p, 0.0, 1e-3)
        X[p.m:2 * p.m] = rng.uniform(-5.0, 5.0, p.m)
        X[:p.m] = p.propagate(0.0, 1e-3, X[p.m:2 * p.m])
        X[2 * p.m:] = p.multipliers(X, 0.0, 1e-3, xn)
        g = p.gradient(X, 0.0, 1e-3, xn)
        size = p.gradient_floor(X, 0.0, 1e-3, xn) / np.finfo(float).eps
        assert np.max(np.abs(g[:p.m])) <= 1e-12 * size, name
        assert np.max(np.abs(g[2 * p.m:])) <= 1e-15, name


def test_the_linearised_positions_are_the_derivative_of_the_propagation():
    for name, model in sorted(MEMBERS.items()):
        p = HorizonProblem(model, G=12)
        u = np.linspace(-3.0, 4.0, p.m)
        X = p.pack(p.propagate(0.01, 0.012, u), u, np.zeros(p.m))
        du = np.sin(np.arange(p.m))
        h = 1e-4
        fd = (p.propagate(0.01, 0.012, u + h * du) - p.propagate(0.01, 0.012, u - h * du)) / (2 * h)
        np.testing.assert_allclose(p.linearised_positions(X, 0.01, 0.012, du), fd, rtol=1e-6,
                                   atol=1e-12, err_msg=name)


def test_held_controls_and_the_projected_gradient():
    p = HorizonProblem(preset("approx"), G=6, u_min=-1.0, u_max=2.0)
    X = p.pack(np.zeros(4), [-1.0, -1.0, 2.0, 0.5], np.zeros(4))
    g = np.r_[np.ones(4), [3.0, -3.0, -4.0, 5.0], np.ones(4)]
    # on u_min and pushed down, on u_min and pushed up, on u_max and pushed up, inside
    np.testing.assert_array_equal(p.held_controls(X, g), [True, False, True, False])
    r = p.projected_gradient(X, 0.0, 0.0, np.zeros(6), g)
    np.testing.assert_array_equal(r, np.r_[np.ones(4), [0.0, -3.0, 0.0, 5.0], np.ones(4)])
    free = HorizonProblem(preset("approx"), G=6)
    assert not free.held_controls(X, g).any()
    np.testing.assert_array_equal(free.projected_gradient(X, 0.0, 0.0, np.zeros(6), g), g)


# ------------------------------------------------------------------ what it promises
def _inertia_horizon(a_x=0.00143, bound=math.inf, G=100, units=(1.0, 1.0)):
    """The horizon that stalled the bounded newton: the inertia at rest, a sine of 0.0713
    rad and 2 s (unsmoothed, so it starts moving); ``units`` = (length, force) unit in
    rad and N m, the problem restated in them."""
    sx, su = units
    model = AffineModel({"v": -0.5}, {"1": 500.0 * su / sx}, name="inertia")
    p = HorizonProblem(model, G=G, a_x=a_x / sx, a_u=0.01 / su, u_min=-bound / su,
                       u_max=bound / su)
    x_nom = shape_trajectory("sine", G, 1e-3, amplitude=0.0713 / sx, period=2.0, smoothing=0.0)
    return p, x_nom


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("a_x, bound", [(0.00143, math.inf), (0.00143, 0.1), (0.00143, 0.01),
                                        (0.0357, math.inf), (0.0357, 0.01)])
def test_the_inertia_horizon_converges_with_and_without_limits(backend, a_x, bound):
    """Where the bounded newton ran 2000 iterations (a_x = 0.00143, finite bounds) or
    hundreds: converged, the plan within the bounds, in fewer than 100 KKT solves; an
    inactive bound (0.1 N m) gives the free plan's cost."""
    p, x_nom = _inertia_horizon(a_x, bound)
    r = solve_horizon(p, 0.0, 0.0, x_nom, solver="projected", backend=backend)
    assert r.status == "converged" and r.iterations < 100, r.message
    assert np.all(np.abs(r.u) <= bound)
    free = solve_horizon(_inertia_horizon(a_x)[0], 0.0, 0.0, x_nom, solver="projected",
                         backend=backend)
    cost, free_cost = r.cost_tracking + r.cost_control, free.cost_tracking + free.cost_control
    if np.max(np.abs(free.u)) < bound:
        assert abs(cost - free_cost) <= 1e-9 * free_cost
    else:
        assert cost > free_cost * (1.0 + 1e-3) and np.any(np.abs(r.u) == bound)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("bound", [math.inf, 0.01])
def test_the_units_of_x_and_u_do_not_change_the_solve(backend, bound):
    """The same horizon in other units of x and u. In units that are powers of two (whose
    arithmetic scales exactly) the solve is the same bit for bit; in mrad and mN m, krad
    and kN m, mrad and hN m it takes the same iterations to the same cost (1e-10 relative)
    and the same plan in its first 20 points (1e-12 A_x). Where the cost is flat, toward
    the end of the horizon, round-off moves the last points by up to 1e-5 A_x."""
    p, x_nom = _inertia_horizon(bound=bound)
    ref = solve_horizon(p, 0.0, 0.0, x_nom, solver="projected", backend=backend)
    cost = ref.cost_tracking + ref.cost_control
    for sx, su in ((2.0 ** -10, 2.0 ** -10), (0.5, 4.0), (1e-3, 1e-3), (1e3, 1e3), (1e-3, 1e2)):
        q, xq = _inertia_horizon(bound=bound, units=(sx, su))
        r = solve_horizon(q, 0.0, 0.0, xq, solver="projected", backend=backend)
        assert (r.status, r.iterations) == (ref.status, ref.iterations), (sx, su)
        if math.log2(sx).is_integer() and math.log2(su).is_integer():
            np.testing.assert_array_equal(r.x * sx, ref.x)
            np.testing.assert_array_equal(r.u * su, ref.u)
            continue
        assert abs(r.cost_tracking + r.cost_control - cost) <= 1e-10 * cost
        assert np.max(np.abs(r.x[:20] * sx - ref.x[:20])) <= 1e-12 * p.a_x
        assert np.max(np.abs(r.x * sx - ref.x)) <= 1e-5 * p.a_x


def test_a_bound_below_what_the_plan_needs_holds_every_control():
    """A bound 25 times below the force the free plan needs: a bang-bang plan, every
    control held. From a cold start the switch between the bounds moves by about one
    grid point per iteration, so this takes more than the default budget."""
    p, x_nom = _inertia_horizon(bound=1e-4)
    r = solve_horizon(p, 0.0, 0.0, x_nom, solver="projected", options={"max_iter": 400})
    assert r.status == "converged" and np.all(np.abs(r.u) == 1e-4)
    assert p.held_controls(r.X, p.gradient(r.X, 0.0, 0.0, x_nom)).all()


def test_statuses_and_the_history():
    p, x_nom = _inertia_horizon()
    r = solve_horizon(p, 0.0, 0.0, x_nom, solver="projected", options={"max_iter": 3},
                      eigenvalues=True)
    assert (r.status, r.iterations) == ("max_iter", 3) and r.grad_norm.shape == (4,)
    assert r.eig_min.shape == r.eig_max.shape == (4,)
    assert r.cost_tracking + r.cost_control < sum(p.cost_terms(initial_guess(p, 0.0, 0.0), x_nom))
    # a nominal the plan follows with no force: converged before a step
    rest = solve_horizon(p, 0.0, 0.0, np.zeros(p.G), solver="projected")
    assert (rest.status, rest.iterations) == ("converged", 0)
    # the start's u is clipped to the box and the plan obeys the dynamics from the start
    q = dataclasses.replace(p, u_min=-0.001, u_max=0.001)
    X0 = initial_guess(p, 0.0, 0.0)
    X0[p.m:2 * p.m] = 5.0
    r = solve_horizon(q, 0.0, 0.0, x_nom, X0=X0, solver="projected", options={"max_iter": 0})
    assert np.all(r.u == 0.001) and r.residual_max < 1e-15
    with np.errstate(all="ignore"):
        bad = solve_horizon(p, 0.0, 0.0, x_nom, X0=np.full(p.n_unknowns, 1e200),
                            solver="projected", backend="numpy")
    assert bad.status == "diverged" and not bad.success


def test_the_solver_respects_the_limits_and_is_registered():
    assert SOLVERS["projected"].respects_limits
    assert SOLVERS["projected"]().core_solver() is not None


@pytest.mark.parametrize("kwargs, name", [
    ({"tol": -1.0}, "tol"), ({"tol": math.nan}, "tol"), ({"max_iter": -1}, "max_iter"),
    ({"max_iter": 2.5}, "max_iter"), ({"max_doublings": -1}, "max_doublings"),
    ({"extrapolate": "yes"}, "extrapolate"), ({"accept": 0.3}, "accept"),
    ({"accept": 0.0}, "accept"), ({"shift": 0.0}, "shift")])
def test_bad_options_name_the_option(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ProjectedOptions(**kwargs)


# ------------------------------------------------------------------ the runs, end to end
def _inertia_run(limit: float, t_end: float):
    """The scenario of an identified inertia: the plant and the model xdd = -0.5 v + 500 u,
    G = 100, a_x = 0.00143 rad, a_u = 0.01 N m, a sine of 0.0713 rad and 2 s, re-planned
    from the measured state, the force limited to +-limit."""
    inertia = {"f": {"v": -0.5}, "g": {"1": 500.0}, "name": "inertia"}
    return scenario_from_dict({
        "plant": {"kind": "model"}, "models": {"plant": inertia, "approx": inertia},
        "nominal": {"shape": "sine", "amplitude": 0.0713, "period": 2.0},
        "horizon": {"solver": "projected", "G": 100, "a_x": 0.00143, "a_u": 0.01,
                    "start": "measured"},
        "limits": {"u_min": -limit, "u_max": limit}, "timing": {"t_end": t_end},
        "output": {"plots": False, "progress": "off"}})


@pytest.mark.parametrize("limit", [0.002, 0.005, 0.1, math.inf])
def test_the_inertia_runs_converge_with_limits_active_or_not(limit):
    """The runs whose bounded newton horizons ended at max_iter: every horizon converged
    (at least 99 % required), the force within the limits, and with a limit the plan does
    not need (0.005, 0.1 N m: the free run's peak force is 0.0026) the free run's tracking."""
    r = run(_inertia_run(limit, 2.0))
    assert r.ok, r.message
    status = r.horizons["status"]
    assert np.mean(status == "converged") >= 0.99, np.unique(status, return_counts=True)
    assert np.max(np.abs(r.steps["u"])) <= limit
    err = float(np.sqrt(np.mean((r.steps["x"] - r.steps["x_nom"]) ** 2)))
    if limit >= 0.005:
        free = run(_inertia_run(math.inf, 2.0))
        free_err = float(np.sqrt(np.mean((free.steps["x"] - free.steps["x_nom"]) ** 2)))
        assert err <= free_err * (1.0 + 1e-6)
    else:                                       # the limit acts: the plans run on the bound
        assert r.summary["peak_planned_u"] == limit


def test_a_stiff_spring_converges_where_newton_does_not():
    """A stiff, lightly damped spring (16 Hz, damping ratio 0.05; m, N) tracking a 1 cm
    sine, limits acting: every horizon of the projected run converges; the newton run of
    the same scenario without limits leaves some at max_iter."""
    spring = {"f": {"x": -1e4, "v": -10.0}, "g": {"1": 1.0}, "name": "spring"}

    def scenario(solver, limit):
        return scenario_from_dict({
            "plant": {"kind": "model"}, "models": {"plant": spring, "approx": spring},
            "nominal": {"shape": "sine", "amplitude": 0.01, "period": 0.5},
            "horizon": {"solver": solver, "G": 100, "a_x": 0.0005, "a_u": 100.0,
                        "start": "measured"},
            "limits": {"u_min": -limit, "u_max": limit}, "timing": {"t_end": 1.0},
            "output": {"plots": False, "progress": "off"}})

    r = run(scenario("projected", 60.0))
    assert r.ok and np.all(r.horizons["status"] == "converged")
    assert r.summary["peak_planned_u"] == 60.0              # the limit acts
    free = run(scenario("newton", math.inf))
    assert np.any(free.horizons["status"] == "max_iter")
