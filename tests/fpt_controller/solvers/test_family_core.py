"""The compiled core on members of the model family against the numpy reference
(HorizonProblem on the same model): gradient, Hessian (products, band, eigenvalues),
floor, residuals and costs on random horizons, and both solvers end to end."""

import numpy as np
import pytest

from conftest import family_members
from fpt_controller import (
    AffineModel, FPTOptions, HorizonProblem, NewtonOptions, initial_guess, preset, solve_horizon,
)
from fpt_controller import core
from fpt_controller.problem import BANDWIDTH
from fpt_controller.solvers import FPTSolver, ProjectedOptions
from fpt_controller.solvers.base import _use_core

MEMBERS = {**family_members(), "vanderpol_eq9": preset("approx")}
RNG = np.random.default_rng(21)


def random_horizon(problem):
    """Unknowns and inputs of a horizon with moderate velocities (|v| of a few m/s)."""
    m, dt = problem.m, problem.dt
    x1 = float(RNG.normal(0.0, 0.5))
    v = RNG.normal(0.0, 2.0) + np.cumsum(RNG.normal(0.0, 0.2, m + 1))
    xs = x1 + dt * np.concatenate(([0.0], np.cumsum(v)))
    xs[2:] += RNG.normal(0.0, 1e-5, m)                  # off the dynamics a little
    X = problem.pack(xs[2:], RNG.normal(0.0, 50.0, m), RNG.normal(0.0, 2.0, m))
    return X, x1, float(xs[1]), xs + RNG.normal(0.0, 0.1, problem.G)


def dense_from_band(Bm, kl):
    n = Bm.shape[0]
    H = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - kl), min(n, i + kl + 1)):
            H[i, j] = Bm[i, j - i + kl]
    return H


def close(got, want, rtol=1e-9):
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * max(np.max(np.abs(want)), 1e-300))


@pytest.mark.parametrize("G", [3, 4, 10, 23])
@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_core_pieces_agree_with_the_reference(name, G):
    problem = HorizonProblem(MEMBERS[name], G=G, terminal_weight=0.5)
    n = problem.n_unknowns
    for _ in range(3):
        X, x1, x2, x_nom = random_horizon(problem)
        ref = problem.gradient(X, x1, x2, x_nom)
        H = problem.hessian(X, x1, x2, x_nom)
        for y in (RNG.normal(size=n), np.eye(n)[RNG.integers(n)]):
            got = core.pieces(problem, X, x1, x2, x_nom, y)
            assert got["norm"] == pytest.approx(np.linalg.norm(ref), rel=1e-12)
            close(got["g"], ref)
            close(got["g_fpt"], ref)                     # fpt's whole powers
            close(got["hy"], H @ y)
        perm = problem.band_permutation()
        Hp = np.zeros((n, n))
        Hp[np.ix_(perm, perm)] = H
        close(dense_from_band(got["band"], BANDWIDTH), Hp)
        assert got["floor"] == pytest.approx(problem.gradient_floor(X, x1, x2, x_nom), rel=1e-9)
        close(got["residuals"], problem.residuals(X, x1, x2))
        np.testing.assert_allclose((got["tracking"], got["control"]),
                                   problem.cost_terms(X, x_nom), rtol=1e-12)
        psi = got["tracking"] + got["control"] + got["lambda_c"]
        assert psi == pytest.approx(problem.psi(X, x1, x2, x_nom), rel=1e-9, abs=1e-12)


def test_the_family_uses_every_hessian_entry():
    """The members between them make every u-cross and xd-xd entry of the Hessian nonzero
    (caa .. cbu of HorizonProblem.hessian_entries), so the test above covers them."""
    problem = HorizonProblem(MEMBERS["coupled"], G=6)
    X, x1, x2, x_nom = random_horizon(problem)
    co = core.pieces(problem, X, x1, x2, x_nom, np.zeros(problem.n_unknowns))["co"]
    assert np.all(co[4:, 2:] != 0.0)                    # caa, cab, cu, cbb, cau, cbu
    x, xd, u = 0.3, 1.2, 40.0
    model = problem.model
    assert all(getattr(model, p)(x, xd, u) != 0.0 for p in ("f_xdxd", "f_xu", "f_xdu"))


@pytest.mark.parametrize("name", sorted(MEMBERS))
@pytest.mark.parametrize("solver, options", [
    ("fpt", FPTOptions(a_opt=-3e-4, iterations=30)),
    ("fpt", FPTOptions(a_opt=-1e-3, iterations=5, preconditioner="identity")),
    ("newton", NewtonOptions()),
    ("projected", ProjectedOptions(tol=1e-12)),
])
def test_compiled_solves_agree_with_the_reference(name, solver, options, nominal):
    problem = HorizonProblem(MEMBERS[name], G=10)
    x_nom = nominal.window(40, 10) * 0.3 + 0.4          # ||grad Psi|| about 13 at the start
    X0 = initial_guess(problem, 0.01, 0.012)
    X0[8:16], X0[16:] = np.linspace(-50.0, 50.0, 8), np.linspace(1.0, -1.0, 8)
    fast = solve_horizon(problem, 0.01, 0.012, x_nom, X0=X0, solver=solver, options=options,
                         eigenvalues=True)
    ref = solve_horizon(problem, 0.01, 0.012, x_nom, X0=X0, solver=solver, options=options,
                        eigenvalues=True, backend="numpy")
    assert (fast.backend, ref.backend) == ("c", "numpy")
    assert fast.status == ref.status and fast.iterations == ref.iterations, (fast.message, ref.message)
    assert fast.status != "diverged"
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)
    close(fast.lambda_, ref.lambda_)
    np.testing.assert_allclose(fast.grad_norm[0], ref.grad_norm[0], rtol=1e-12)
    np.testing.assert_allclose(fast.residuals, ref.residuals, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.eig_max, ref.eig_max, rtol=1e-8)
    if solver == "fpt":
        close(fast.X, ref.X)
        close(fast.grad_norm, ref.grad_norm)
    elif solver == "newton":
        assert fast.status == "converged" and fast.grad_norm[-1] < 1e-9
    else:
        assert fast.status == "converged"
        close(fast.u, ref.u)


@pytest.mark.parametrize("name", sorted(set(MEMBERS) - {"vanderpol", "vanderpol_eq9"}))
def test_a_member_other_than_van_der_pol_is_really_compiled(name, nominal):
    problem = HorizonProblem(MEMBERS[name])
    x_nom = nominal.window(0, 10)
    for solver in ("fpt", "newton", "projected"):
        assert solve_horizon(problem, 0.0, 0.0, x_nom, solver=solver).backend == "c"
        assert solve_horizon(problem, 0.0, 0.0, x_nom, solver=solver, backend="c").backend == "c"


def test_which_models_take_the_compiled_path():
    class Tweaked(AffineModel):                 # a subclass may redefine the model: reference path
        pass

    tweaked = Tweaked({"x": -1.0}, {"1": 1.0})
    solver = FPTSolver()
    for model, compiled in ((preset("approx"), True), (MEMBERS["coupled"], True), (tweaked, False)):
        assert _use_core(HorizonProblem(model), "auto", solver) is compiled
        assert not _use_core(HorizonProblem(model), "numpy", solver)
    with pytest.raises(ValueError, match="needs an AffineModel or VanDerPol model, got Tweaked"):
        _use_core(HorizonProblem(tweaked), "c", solver)


def test_van_der_pol_runs_the_core_as_its_affine_member():
    vdp = preset("approx")
    a, b = (core.problem_struct(HorizonProblem(m)) for m in (vdp, vdp.as_affine()))
    assert bytes(a) == bytes(b)
    assert a.model.g[0] == vdp.e / vdp.m and not any(a.model.g[1:])
    assert core.is_eq9(vdp)


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_the_evaluation_of_eq9s_shape_gives_the_values_of_the_general_one(name):
    """A member of eq. (9)'s shape runs a shorter evaluation of f: the same sums without
    their zero terms, so bit for bit the values of the general polynomial."""
    problem = HorizonProblem(MEMBERS[name], G=12, terminal_weight=0.5)
    model = problem.model
    terms = set((model.as_affine() if hasattr(model, "as_affine") else model).f_terms)
    g_terms = set((model.as_affine() if hasattr(model, "as_affine") else model).g_terms)
    in_shape = terms <= {"1", "x", "v", "x^3", "x^2*v"} and g_terms <= {"1"}
    assert core.is_eq9(model) == in_shape
    if not in_shape:
        return
    for _ in range(3):
        X, x1, x2, x_nom = random_horizon(problem)
        y = RNG.normal(size=problem.n_unknowns)
        short, general = (core.pieces(problem, X, x1, x2, x_nom, y, eq9=e) for e in (True, False))
        for key in ("g_fpt", "g", "co", "hy", "band", "residuals"):
            np.testing.assert_array_equal(short[key], general[key], err_msg=key)


def test_the_shape_of_eq9_takes_its_path_for_members_outside_van_der_pol():
    inside = AffineModel({"1": 0.3, "x": -2.0, "x^3": -0.1}, {"1": 0.5})
    outside = AffineModel({"x": -2.0, "x*v": 0.1}, {"1": 0.5})
    assert core.is_eq9(inside) and not core.is_eq9(outside)
