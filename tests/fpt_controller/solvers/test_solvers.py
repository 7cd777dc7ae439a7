"""The fpt and newton solvers: the paper's step, convergence, statuses, fast path vs reference.

Numbers asserted here were measured on the paper's scenario (G = 10, dt = 1 ms,
Table 1, nominal from the generator under 300 N, horizons chained every 8
steps with u and lambda reused):

* A_opt = -1e-2: ||grad Psi|| falls on every horizon, by a median factor 0.79
  over 100 iterations (worst 0.997); never diverges.
* A_opt = -1e-5 from the same starts: the factor is >= 0.9991 and X moves by
  < 1e-4 (against a median 0.014 with -1e-2).
* Nominal shifted by 0.5 m: -1e-2 blows up in one iteration (126 -> 5e12);
  -1e-5 from the same start survives.
* max eigenvalue of J^T J about 18, min about 1e-27 (numerically zero).
"""

import numpy as np
import pytest
from scipy.optimize import minimize

from fpt_controller import (
    PAPER_PHI, SOLVERS, FPTOptions, HorizonProblem, LinearPhi, NewtonOptions, initial_guess, preset,
    solve_horizon, warm_start,
)

APPROX = preset("approx")
RNG = np.random.default_rng(3)
BACKENDS = ["numpy", "c"]


def random_point(problem):
    m = problem.m
    X = np.concatenate((RNG.normal(0.0, 0.3, m), RNG.normal(0.0, 50.0, m), RNG.normal(0.0, 2.0, m)))
    return X, float(RNG.normal(0, 0.2)), float(RNG.normal(0, 0.2)), RNG.normal(0.0, 0.4, problem.G)


# ------------------------------------------------------------------ the paper's step
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("G, a_opt, phi", [
    (10, -1e-2, LinearPhi(0.5, 0.3)),
    (10, -0.3, LinearPhi(0.5, 0.3)),
    (4, 0.05, LinearPhi(0.5, 0.3)),
    (25, -1e-3, LinearPhi(0.25, 0.45)),     # another linear phi with xi* = 0.6
])
def test_one_fpt_step_is_x_plus_slope_a_j_grad(backend, G, a_opt, phi):
    problem = HorizonProblem(APPROX, G=G)
    X, x1, x2, x_nom = random_point(problem)
    r = solve_horizon(problem, x1, x2, x_nom, X0=X, backend=backend,
                      options=FPTOptions(a_opt=a_opt, iterations=1, phi=phi, divergence_factor=1e300))
    assert r.backend == backend and r.iterations == 1
    J = problem.hessian(X, x1, x2, x_nom)
    g = problem.gradient(X, x1, x2, x_nom)
    expected = X + phi.slope * a_opt * (J @ g)      # = X + (A/2) J grad Psi for the paper's phi
    np.testing.assert_allclose(r.X, expected, rtol=1e-13, atol=1e-13 * np.abs(expected).max())


def test_identity_and_matrix_preconditioners():
    problem = HorizonProblem(APPROX)
    X, x1, x2, x_nom = random_point(problem)
    g = problem.gradient(X, x1, x2, x_nom)
    J = problem.hessian(X, x1, x2, x_nom)
    one = {"a_opt": -1e-3, "iterations": 1}
    for backend in BACKENDS:
        r = solve_horizon(problem, x1, x2, x_nom, X0=X, backend=backend,
                          options=FPTOptions(preconditioner="identity", **one))
        np.testing.assert_allclose(r.X, X - 0.5e-3 * g, rtol=1e-14, atol=1e-14)
    P = RNG.normal(size=(24, 24))
    r = solve_horizon(problem, x1, x2, x_nom, X0=X, options=FPTOptions(preconditioner=P, **one))
    np.testing.assert_allclose(r.X, X - 0.5e-3 * P @ g, rtol=1e-14, atol=1e-14)
    r = solve_horizon(problem, x1, x2, x_nom, X0=X, options=FPTOptions(preconditioner=lambda X_, J_: J_.T, **one))
    np.testing.assert_allclose(r.X, X - 0.5e-3 * J @ g, rtol=1e-13, atol=1e-13)
    assert r.backend == "numpy"


def test_nonlinear_phi_runs_eq_8a_literally():
    problem = HorizonProblem(APPROX)
    X, x1, x2, x_nom = random_point(problem)
    phi = np.tanh                      # attractive fixed point 0
    r = solve_horizon(problem, x1, x2, x_nom, X0=X, options=FPTOptions(
        a_opt=-1e-3, iterations=1, phi=phi, xi_star=0.0))
    h = problem.hessian(X, x1, x2, x_nom) @ problem.gradient(X, x1, x2, x_nom)
    n = np.linalg.norm(h)
    np.testing.assert_allclose(r.X, X + np.tanh(-1e-3 * n) * h / n, rtol=1e-14)


# ------------------------------------------------------------ fast path vs reference
@pytest.mark.parametrize("solver", ["fpt", "newton"])
def test_the_compiled_core_agrees_with_the_numpy_reference(solver, fpt_chain, problem):
    for h in fpt_chain[1::6]:
        fast = solve_horizon(problem, h.x1, h.x2, h.x_nom, X0=h.X0, solver=solver, eigenvalues=True)
        ref = solve_horizon(problem, h.x1, h.x2, h.x_nom, X0=h.X0, solver=solver, eigenvalues=True,
                            backend="numpy")
        assert (fast.backend, ref.backend) == ("c", "numpy")
        assert fast.status == ref.status and fast.iterations == ref.iterations
        np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-12)
        if solver == "fpt":
            np.testing.assert_allclose(fast.X, ref.X, rtol=0, atol=1e-12 * np.abs(ref.X).max())
            np.testing.assert_allclose(fast.grad_norm, ref.grad_norm, rtol=1e-9, atol=1e-15)
        else:
            # the controls are barely determined (they act through dt^2 e/m): round-off
            # differences of the gradient move them by ~1e-8 N while x and lambda agree
            np.testing.assert_allclose(fast.u, ref.u, rtol=0, atol=1e-6)
            np.testing.assert_allclose(fast.lambda_, ref.lambda_, rtol=1e-8, atol=1e-12)
            np.testing.assert_allclose(fast.grad_norm[:-1], ref.grad_norm[:-1], rtol=1e-6)
            assert fast.grad_norm[-1] < 1e-9 and ref.grad_norm[-1] < 1e-9
        np.testing.assert_allclose(fast.residuals, ref.residuals, rtol=0, atol=1e-15)
        np.testing.assert_allclose([fast.psi, fast.cost_tracking, fast.cost_control],
                                   [ref.psi, ref.cost_tracking, ref.cost_control], rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(fast.eig_max, ref.eig_max, rtol=1e-10)
        assert fast.eig_min.shape == (fast.iterations + 1,)


# --------------------------------------------------------------------- fpt behaviour
def test_fpt_with_a_opt_1e_2_reduces_the_gradient_on_every_horizon(fpt_chain):
    first = np.array([h.result.grad_norm[0] for h in fpt_chain])
    last = np.array([h.result.grad_norm[-1] for h in fpt_chain])
    assert all(h.result.status == "max_iter" and h.result.success for h in fpt_chain)
    assert np.all(last < first)
    assert np.median(last / first) < 0.9          # measured 0.79
    # all 100 iterations are kept; the tracking stays within A_x (paper, Fig. 3)
    assert all(h.result.grad_norm.shape == (101,) for h in fpt_chain)
    assert max(np.abs(h.result.x - h.x_nom).max() for h in fpt_chain) < 0.5


def test_fpt_with_a_opt_1e_5_barely_moves(fpt_chain, problem):
    for h in fpt_chain[1::4]:
        slow = solve_horizon(problem, h.x1, h.x2, h.x_nom, X0=h.X0, options=FPTOptions(a_opt=-1e-5))
        assert slow.status == "max_iter"
        assert slow.grad_norm[-1] / slow.grad_norm[0] > 0.998                        # measured >= 0.9991
        assert np.linalg.norm(slow.X - h.X0) < 1e-3                                 # measured < 7e-5
        assert np.linalg.norm(slow.X - h.X0) < 0.05 * np.linalg.norm(h.result.X - h.X0) + 1e-12


def test_far_start_with_large_a_opt_is_reported_diverged(fpt_chain, problem):
    h = fpt_chain[40]
    far = h.x_nom + 0.5
    for backend in BACKENDS:
        r = solve_horizon(problem, h.x1, h.x2, far, X0=h.X0, backend=backend, options=FPTOptions(a_opt=-1e-2))
        assert r.status == "diverged" and not r.success
        assert r.grad_norm[-1] > 100 * r.grad_norm[0]
        assert r.iterations < 100 and "grew" in r.message
        small = solve_horizon(problem, h.x1, h.x2, far, X0=h.X0, backend=backend, options=FPTOptions(a_opt=-1e-5))
        assert small.status == "max_iter" and small.grad_norm[-1] < small.grad_norm[0]


def test_jtj_has_a_numerically_zero_eigenvalue(fpt_chain, problem):
    """The controls act only through dt^2 e/m u: J^T J is numerically singular (Fig. 6)."""
    h = fpt_chain[30]
    r = solve_horizon(problem, h.x1, h.x2, h.x_nom, X0=h.X0, eigenvalues=True)
    assert r.eig_min.shape == r.eig_max.shape == (101,)
    assert np.all(r.eig_min < 1e-12 * r.eig_max)
    assert 1.0 < np.median(r.eig_max) < 1e3       # measured about 18


def test_early_stop_and_statuses(problem, fpt_chain):
    h = fpt_chain[20]
    r = solve_horizon(problem, h.x1, h.x2, h.x_nom, X0=h.X0,
                      options=FPTOptions(tol=0.99 * fpt_chain[20].result.grad_norm[0]))
    assert r.status == "converged" and r.iterations < 100
    r = solve_horizon(problem, h.x1, h.x2, h.x_nom, X0=np.full(24, 1e200))
    assert r.status == "diverged" and r.iterations == 0 and not r.success
    r = solve_horizon(problem, h.x1, h.x2, h.x_nom, X0=h.X0, solver="newton", options=NewtonOptions(max_iter=1))
    assert r.status == "max_iter" and r.iterations == 1


# ------------------------------------------------------------------------- newton
def test_newton_solves_the_paper_horizons(fpt_chain, newton_chain, problem):
    for h in fpt_chain + newton_chain:
        r = solve_horizon(problem, h.x1, h.x2, h.x_nom, X0=h.X0, solver="newton")
        assert r.status == "converged", r.message
        assert r.grad_norm[-1] < 1e-9
        assert r.residual_max < 1e-12
        np.testing.assert_array_equal(r.x[:2], [h.x1, h.x2])


def _slsqp(problem, h):
    """The same horizon as an NLP: min tracking + control s.t. c(x, u) = 0 (u scaled by A_u)."""
    m = problem.m

    def unpack(z):
        return problem.pack(z[:m], 100.0 * z[m:], np.zeros(m))

    def cost(z):
        return sum(problem.cost_terms(unpack(z), h.x_nom))

    def cost_grad(z):
        g = problem.gradient(unpack(z), h.x1, h.x2, h.x_nom)
        return np.r_[g[:m], 100.0 * g[m:2 * m]]

    def cons(z):
        return problem.residuals(unpack(z), h.x1, h.x2)

    def cons_jac(z):
        J = problem.hessian(unpack(z), h.x1, h.x2, h.x_nom)[2 * m:, :2 * m].copy()
        J[:, m:] *= 100.0
        return J

    z0 = np.r_[h.X0[:m], h.X0[m:2 * m] / 100.0]
    res = minimize(cost, z0, jac=cost_grad, method="SLSQP",
                   constraints=[{"type": "eq", "fun": cons, "jac": cons_jac}],
                   options={"ftol": 1e-14, "maxiter": 300})
    return res, unpack(res.x)


@pytest.mark.parametrize("index", [10, 20, 40, 59])
def test_newton_agrees_with_scipy_slsqp(newton_chain, problem, index):
    h = newton_chain[index]
    res, X = _slsqp(problem, h)
    assert res.success, res.message
    newton = h.result
    np.testing.assert_allclose(sum(problem.cost_terms(X, h.x_nom)),
                               newton.cost_tracking + newton.cost_control, rtol=1e-6)
    np.testing.assert_allclose(problem.positions(X, h.x1, h.x2), newton.x, rtol=0, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_newton_handles_an_exactly_singular_kkt_matrix(backend):
    """u = lambda = 0 and a single nonzero tracking error: the reduced Hessian has rank 1."""
    problem = HorizonProblem(APPROX)
    x1, x2 = 0.1, 0.1
    X0 = initial_guess(problem, x1, x2)
    x_nom = np.r_[x1, x2, X0[:8]]
    x_nom[6] += 0.3
    J = problem.hessian(X0, x1, x2, x_nom)
    assert np.linalg.matrix_rank(J) < 24
    r = solve_horizon(problem, x1, x2, x_nom, X0=X0, solver="newton", backend=backend)
    assert r.status == "converged" and r.grad_norm[-1] < 1e-9 and r.residual_max < 1e-12


@pytest.mark.parametrize("backend", BACKENDS)
def test_newton_long_horizon(backend, nominal):
    """G = 1000 works; multipliers grow to ~1e9, so the float64 floor may replace tol."""
    problem = HorizonProblem(APPROX, G=1000)
    x_nom = nominal.window(0, 1000)
    r = solve_horizon(problem, 0.0, 0.0, x_nom, solver="newton", backend=backend)
    assert r.status == "converged", r.message
    assert r.grad_norm[-1] <= max(1e-9, problem.gradient_floor(r.X, 0.0, 0.0, x_nom))
    assert r.residual_max < 1e-11
    assert r.x.shape == (1000,) and r.u.shape == r.lambda_.shape == (998,)


# ---------------------------------------------------------------------- warm start
def test_warm_start_shifts_and_satisfies_the_dynamics(fpt_chain, problem):
    prev = fpt_chain[10].result
    for shift, expect in [(0, prev.u), (3, np.r_[prev.u[3:], [prev.u[-1]] * 3]), (20, [prev.u[-1]] * 8)]:
        X = warm_start(problem, prev, 0.3, 0.31, shift)
        _, u, lam = problem.unpack(X)
        np.testing.assert_array_equal(u, expect)
        assert np.max(np.abs(problem.residuals(X, 0.3, 0.31))) < 1e-15
    longer = HorizonProblem(APPROX, G=14)
    X = warm_start(longer, prev, 0.0, 0.0, 0)
    assert X.shape == (36,)
    with pytest.raises(ValueError, match="shift"):
        warm_start(problem, prev, 0.0, 0.0, -1)


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize("cls, kwargs, name", [
    (FPTOptions, {"a_opt": float("nan")}, "a_opt"),
    (FPTOptions, {"iterations": -1}, "iterations"),
    (FPTOptions, {"tol": float("nan")}, "tol"),
    (FPTOptions, {"xi_star": 0.5, "phi": PAPER_PHI}, "xi_star"),
    (FPTOptions, {"xi_star": float("nan")}, "xi_star"),
    (FPTOptions, {"preconditioner": "bogus"}, "preconditioner"),
    (FPTOptions, {"divergence_factor": 1.0}, "divergence_factor"),
    (NewtonOptions, {"tol": float("nan")}, "tol"),
    (NewtonOptions, {"max_iter": -2}, "max_iter"),
    (NewtonOptions, {"armijo": 0.7}, "armijo"),
    (NewtonOptions, {"regularization": (float("nan"),)}, "regularization"),
])
def test_bad_options_raise_naming_the_parameter(cls, kwargs, name):
    with pytest.raises(ValueError, match=name):
        cls(**kwargs)


def test_phi_is_derived_from_xi_star(problem, nominal):
    assert FPTOptions().phi == PAPER_PHI and FPTOptions().phi.offset == 0.3
    opts = FPTOptions(xi_star=0.8)
    assert opts.phi == LinearPhi(0.5, 0.4) and opts.phi.fixed_point == 0.8 == opts.phi(0.8)
    assert FPTOptions(xi_star=0.8, phi=LinearPhi.through(0.8, 0.25)).phi.slope == 0.25
    x_nom = nominal.window(40, problem.G) + 0.1
    for backend in BACKENDS:
        r6 = solve_horizon(problem, 0.0, 0.0, x_nom, options=FPTOptions(), backend=backend)
        r8 = solve_horizon(problem, 0.0, 0.0, x_nom, options=opts, backend=backend)
        assert r8.status == "max_iter" and r8.iterations == 100
        # xi* is used (the iterates differ), but with slope 1/2 the step is
        # (A/2) h whatever xi* is, so they differ by round-off only
        assert not np.array_equal(r8.X, r6.X)
        np.testing.assert_allclose(r8.X, r6.X, rtol=1e-12, atol=1e-12)


def test_solve_horizon_argument_checks(problem):
    x_nom = np.zeros(10)
    assert set(SOLVERS) == {"fpt", "newton", "projected"}
    with pytest.raises(ValueError, match="solver"):
        solve_horizon(problem, 0.0, 0.0, x_nom, solver="lagrange")
    with pytest.raises(ValueError, match="options"):
        solve_horizon(problem, 0.0, 0.0, x_nom, solver="newton", options=FPTOptions())
    with pytest.raises(ValueError, match="X0"):
        solve_horizon(problem, 0.0, 0.0, x_nom, X0=np.zeros(5))
    with pytest.raises(ValueError, match="X0"):
        solve_horizon(problem, 0.0, 0.0, x_nom, X0=np.full(24, np.nan))
    with pytest.raises(ValueError, match="x_nom"):
        solve_horizon(problem, 0.0, 0.0, np.zeros(9))
    with pytest.raises(ValueError, match="x1"):
        solve_horizon(problem, float("nan"), 0.0, x_nom)
    with pytest.raises(ValueError, match="backend"):
        solve_horizon(problem, 0.0, 0.0, x_nom, backend="gpu")
    r = solve_horizon(problem, 0.0, 0.0, x_nom, options={"a_opt": -1e-3, "iterations": 3})
    assert r.iterations == 3 and r.solver == "fpt"


@pytest.mark.parametrize("G", [3, 4, 5, 200])
@pytest.mark.parametrize("solver", ["fpt", "newton"])
def test_the_core_agrees_with_the_reference_for_any_G(G, solver, nominal):
    problem = HorizonProblem(APPROX, G=G)
    x_nom = nominal.window(40, G) + 0.1
    fast = solve_horizon(problem, 0.01, 0.02, x_nom, solver=solver)
    ref = solve_horizon(problem, 0.01, 0.02, x_nom, solver=solver, backend="numpy")
    assert fast.backend == "c" and fast.status == ref.status and fast.iterations == ref.iterations
    np.testing.assert_allclose(fast.x, ref.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast.grad_norm[0], ref.grad_norm[0], rtol=1e-12)
    if G == 200 and solver == "fpt":       # a long horizon makes A_opt = -1e-2 unstable
        assert fast.status == "diverged"


# ------------------------------------------------- the core's work arrays
@pytest.mark.parametrize("solver, options", [
    ("fpt", FPTOptions(a_opt=-1e-3, iterations=40)),
    ("newton", NewtonOptions()),
])
def test_one_solver_object_reuses_its_work_arrays_over_horizons_of_any_G(solver, options, nominal):
    """A solver keeps one set of work arrays per problem shape: horizons of different G in
    turn, and repeated solves, give the results of a fresh solver and of the reference."""
    obj = SOLVERS[solver](options)
    problems = {G: HorizonProblem(APPROX, G=G) for G in (10, 25)}
    seen = {}
    for k, G in enumerate((10, 25, 10, 25, 10)):
        problem = problems[G]
        x_nom = nominal.window(8 * k, G) + 0.05
        r = obj.solve(problem, 0.01, 0.012, x_nom)
        fresh = SOLVERS[solver](options).solve(problem, 0.01, 0.012, x_nom)
        ref = SOLVERS[solver](options).solve(problem, 0.01, 0.012, x_nom, backend="numpy")
        assert r.backend == "c" and r.status == fresh.status == ref.status
        np.testing.assert_array_equal(r.X, fresh.X)
        np.testing.assert_array_equal(r.grad_norm, fresh.grad_norm)
        np.testing.assert_allclose(r.x, ref.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.grad_norm[0], ref.grad_norm[0], rtol=1e-9)
        if solver == "fpt":
            np.testing.assert_allclose(r.grad_norm, ref.grad_norm, rtol=1e-9)
        # the result owns its arrays: the next solve does not change them
        keep = (r.X.copy(), r.grad_norm.copy(), r.residuals.copy())
        space = obj._workspaces[G]
        assert space is seen.setdefault(G, space)                   # made once per length
        obj.solve(problem, 0.0, 0.0, x_nom)
        for a, b in zip((r.X, r.grad_norm, r.residuals), keep):
            np.testing.assert_array_equal(a, b)
    assert sorted(obj._workspaces) == sorted(problems)
