"""The controller's C implementation (fpt_controller/csrc, the controller FMU's)
against the numba kernels and the compiled loop's tick, on random horizons and
runs: the same results to 1e-12 (bit for bit where the operations are the same)."""

import math
import re
import zlib

import numpy as np
import pytest

from conftest import family_members
from cosim import compiled_loop as fastloop
from cosim.export.controller import CSRC_DIR, Tick, c_library
from fpt_controller import FPTOptions, HorizonProblem, preset
from fpt_controller.solvers import FPTSolver, _kernels
from fpt_controller.solvers.base import _kernel_config

MEMBERS = {**family_members(), "vanderpol_eq9": preset("approx")}


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return c_library(tmp_path_factory.mktemp("fptc"))


def _p(a, ctype="double"):
    import ctypes

    return a.ctypes.data_as(ctypes.POINTER(getattr(ctypes, f"c_{ctype}")))


def test_the_layouts_are_the_python_sides():
    """The index macros of fpt_controller.h are the kernels' and the compiled loop's."""
    text = (CSRC_DIR / "fpt_controller.h").read_text()
    macros = {m[1]: int(m[2]) for m in re.finditer(r"#define FPTC_(\w+) (\d+)\n", text)}
    for name in ("EPS", "TRIG", "TANH", "GVAR", "GTRANS", "SHAPE9", "F0"):
        assert macros[name] == getattr(_kernels, name), name
    assert macros["BLOCK"] == _kernels.BLOCK
    for name in ("A", "SLOPE", "OFFSET", "XI", "ITERATIONS", "TOL", "PRECONDITIONER",
                 "DIVERGENCE"):
        assert macros[name] == getattr(_kernels, "FPT_" + name), name
    for name, value in macros.items():
        if name.startswith(("I_", "F_")) and hasattr(fastloop, name):
            assert value == getattr(fastloop, name), name
    assert sum(name.startswith("F_") and hasattr(fastloop, name) for name in macros) == 19


def _solve_both(lib, problem, options, x1, x2, xn, X0):
    solver = FPTSolver(options)
    cfg = _kernel_config(problem)
    opt = solver.kernel_options(_kernels)
    n = X0.size
    Xp = X0.copy()
    vec, co = _kernels.fpt_workspace(n)
    hist = np.zeros(options.iterations + 1)
    res = np.zeros(n // 3)
    py = _kernels.fpt_solve_kernel(Xp, x1, x2, xn, cfg, opt, vec, co, hist, np.empty((1, 1)),
                                   False, res)
    Xc = X0.copy()
    vc, cc, hc, rc = np.zeros(2 * n), np.zeros(10 * n // 3), np.zeros(options.iterations + 1), \
        np.zeros(n // 3)
    import ctypes

    status = ctypes.c_int()
    out = [ctypes.c_double() for _ in range(5)]
    k = lib.fptc_solve(_p(Xc), n, x1, x2, _p(xn), _p(cfg), _p(opt), _p(vc), _p(cc), _p(hc),
                       _p(rc), ctypes.byref(status), *(ctypes.byref(o) for o in out))
    c = (k, status.value, *(o.value for o in out))
    return py, (Xp, hist, res), c, (Xc, hc, rc)


def _random_problem(rng, model, bounds) -> HorizonProblem:
    """A horizon problem of ``model`` with random G and weights, ``bounds`` (u_min,
    u_max) or none."""
    lo, hi = bounds if bounds else (-math.inf, math.inf)
    return HorizonProblem(model, G=int(rng.choice([4, 7, 10, 16])), dt=1e-3,
                          a_x=float(rng.choice([1e-3, 1e-2])),
                          alpha_x=float(rng.choice([2.0, 4.0, 3.5])), a_u=300.0,
                          alpha_u=float(rng.choice([8.0, 2.0, 5.5])), b_u=1.0,
                          terminal_weight=float(rng.choice([0.0, 10.0])), u_min=lo, u_max=hi)


def _random_horizon(rng, G: int) -> tuple:
    """``(x1, x2, x_nom, X0)``: a random start, nominal window and first iterate."""
    x1 = float(rng.uniform(-0.5, 0.5))
    x2 = x1 + float(rng.uniform(-1e-3, 1e-3))
    xn = x1 + np.cumsum(rng.uniform(-2e-3, 2e-3, G))
    X0 = np.concatenate([xn[2:] + rng.normal(0, 1e-4, G - 2),
                         rng.uniform(-40.0, 40.0, G - 2), rng.normal(0, 1.0, G - 2)])
    return x1, x2, xn, X0


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_fpt_solve_equals_the_kernel(lib, name):
    model = MEMBERS[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    worst = 0.0
    for trial in range(12):
        problem = _random_problem(rng, model, (-50.0, 80.0) if trial % 3 == 1 else None)
        options = FPTOptions(a_opt=float(rng.choice([-1e-2, -1e-3, -1e-5])),
                             iterations=int(rng.choice([0, 1, 20, 100])),
                             tol=None if trial % 2 else 1e-9,
                             preconditioner="jacobian_t" if trial % 4 else "identity")
        x1, x2, xn, X0 = _random_horizon(rng, problem.G)
        py, (Xp, hp, rp), c, (Xc, hc, rc) = _solve_both(lib, problem, options, x1, x2, xn, X0)
        assert c[:2] == py[:2]                                # iterations, status
        np.testing.assert_allclose(Xc, Xp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(hc[:py[0] + 1], hp[:py[0] + 1], rtol=1e-12, atol=0)
        np.testing.assert_allclose(c[2:], py[2:], rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(rc, rp, rtol=0, atol=1e-12)
        worst = max(worst, float(np.max(np.abs(Xc - Xp))))
    print(f"{name}: max |X_c - X_numba| = {worst:.3g}")


def _newton_both(lib, problem, options, x1, x2, xn, X0):
    import ctypes

    from fpt_controller.problem import BANDWIDTH
    from fpt_controller.solvers import NewtonSolver

    solver = NewtonSolver(options)
    cfg = _kernel_config(problem)
    opt, regs = solver.kernel_options(_kernels)
    n = X0.size
    Xp = X0.copy()
    vec, co, band, flags = _kernels.newton_workspace(n, BANDWIDTH)
    hist = np.zeros(options.max_iter + 1)
    res = np.zeros(n // 3)
    py = _kernels.newton_solve_kernel(Xp, x1, x2, xn, cfg, opt, regs, vec, co, band, flags, hist,
                                      np.empty((1, 1)), False, res)
    Xc = X0.copy()
    vc, cc, bc = np.zeros(8 * n), np.zeros(10 * n // 3), np.zeros(n * (3 * BANDWIDTH + 1))
    fc = ctypes.create_string_buffer(2 * n // 3)
    hc, rc = np.zeros(options.max_iter + 1), np.zeros(n // 3)
    status = ctypes.c_int()
    out = [ctypes.c_double() for _ in range(5)]
    regs = np.ascontiguousarray(regs, dtype=float)
    k = lib.fptc_newton(_p(Xc), n, x1, x2, _p(xn), _p(cfg), _p(opt), _p(regs), regs.size,
                        _p(vc), _p(cc), _p(bc), BANDWIDTH, fc, _p(hc), _p(rc),
                        ctypes.byref(status), *(ctypes.byref(o) for o in out))
    return py, (Xp, hist, res), (k, status.value, *(o.value for o in out)), (Xc, hc, rc)


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_newton_solve_equals_the_kernel(lib, name):
    from fpt_controller import NewtonOptions

    model = MEMBERS[name]
    rng = np.random.default_rng(zlib.crc32(b"newton-" + name.encode()))
    worst, codes = 0.0, set()
    for trial in range(16):
        problem = _random_problem(rng, model, (-20.0, 30.0) if trial % 3 == 1 else None)
        options = NewtonOptions(max_iter=int(rng.choice([1, 5, 50])), tol=[1e-10, 1e-30][trial % 2],
                                polish=trial % 4 < 2, roundoff_floor=trial % 5 != 4)
        x1, x2, xn, X0 = _random_horizon(rng, problem.G)
        py, (Xp, hp, rp), c, (Xc, hc, rc) = _newton_both(lib, problem, options, x1, x2, xn, X0)
        assert c[:2] == py[:2]                                # iterations, status
        np.testing.assert_allclose(Xc, Xp, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(hc[:py[0] + 1], hp[:py[0] + 1], rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(c[2:], py[2:], rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(rc, rp, rtol=0, atol=1e-12)
        worst = max(worst, float(np.max(np.abs(Xc - Xp))))
        codes.add(py[1])
    print(f"{name}: max |X_c - X_numba| = {worst:.3g}, statuses {sorted(codes)}")


AFFINE = ('models.approx={f = {x = -266.6666666666667, v = 0.08, "x^2*v" = -1.3333333333333333, '
          '"x^3" = -0.6666666666666666, "tanh(v/eps)" = -0.5}, g = {"1" = 1.3333333333333333, '
          'x = 0.01}, x_range = [-3.0, 3.0]}')
LIMITS = ("limits.u_min=-150", "limits.u_max=250", "limits.du_max=30000")
TICKS = {
    "paper": (),
    "not-adaptive": ("tracker.adaptive=false",),
    "tanh-limits": LIMITS + ("tracker.deformation=tanh",),
    "affine-limits-adaptive": (AFFINE,) + LIMITS,
    "affine-measured-shift": (AFFINE, "horizon.start=measured", "horizon.replan_every=3",
                              "horizon.warm_shift=2", "tracker.t_on=0.02"),
    "newton-limits": ("horizon.solver=newton", "limits.u_min=-15", "limits.u_max=15",
                      "limits.du_max=200"),
    "newton-affine-not-adaptive-measured": ("horizon.solver=newton", AFFINE,
                                            "tracker.adaptive=false", "horizon.start=measured"),
}


@pytest.mark.parametrize("case", sorted(TICKS))
def test_the_tick_equals_the_python_loop(lib, case):
    """fptc_tick step by step against the master's Python loop (initial_guess /
    warm_start, the solver, the plan's differences, AdaptiveTracker.step) on the same
    measured states: the same force, plan and deformed signal at every step."""
    import ctypes

    from conftest import RK4Plant
    from cosim.compiled_loop import controller_arrays, kernel_arguments
    from cosim.master import make_controller, make_nominal
    from cosim.scenario import load_scenario
    from fpt_controller import SOLVERS, initial_guess, warm_start

    s = load_scenario(None, ["timing.t_end=0.25", *TICKS[case]])
    approx, problem, tracker = make_controller(s)
    solver = SOLVERS[s.horizon.solver](s.solver_options())
    h, dt, G, R = s.horizon, s.timing.dt, s.horizon.G, s.horizon.replan_every
    xnom = make_nominal(s, s.n_steps + G).positions
    kind, opt, regs, cfg, *_w = kernel_arguments(solver, problem, 3 * (G - 2))
    regs = np.ascontiguousarray(regs, dtype=float)
    ip, fp, mp = controller_arrays(s, problem, tracker, kind)
    mp = np.concatenate([mp, np.zeros(27 - mp.size)])
    state = np.zeros(lib.fptc_state_size(G))
    work = np.zeros(lib.fptc_work_size(G))
    lib.fptc_reset(_p(state), G)
    tick = Tick()
    plant = RK4Plant(preset("exact"))
    plan, xdd_prev, worst, saturated = None, None, 0.0, 0
    for k in range(s.n_steps):
        t = s.timing.t0 + k * dt
        x, xd = plant.x, plant.v
        j = k % R
        if j == 0:
            if plan is None:
                x1, x2 = x, x + dt * xd
                X0 = initial_guess(problem, x1, x2)
            else:
                x1, x2 = ((float(plan.x[R]), float(plan.x[R + 1])) if h.start == "chained"
                          else (x, x + dt * xd))
                X0 = warm_start(problem, plan, x1, x2, h.warm_shift)
            plan = solver.solve(problem, x1, x2, xnom[k:k + G], X0)
            assert plan.success
            px = plan.x.tolist()
        x_opt = px[j]
        xd_opt = (px[j + 1] - px[j]) * (1.0 / dt)
        xdd_opt = (px[j + 2] - 2.0 * px[j + 1] + px[j]) * (1.0 / (dt * dt))
        u = tracker.step(t, x, xd, x_opt, xd_opt, xdd_opt, xdd_prev)
        window = np.ascontiguousarray(xnom[k:k + G])
        code = lib.fptc_tick(_p(ip, "int64"), _p(fp), _p(mp), _p(cfg), _p(opt), _p(regs),
                             regs.size, _p(window), k, x, xd, _p(state), _p(work),
                             ctypes.byref(tick))
        assert code == 0
        assert (tick.replanned, tick.saturated) == (j == 0, tracker.saturated), k
        if j == 0:
            assert tick.iterations == plan.iterations
        for got, want in ((tick.u, u), (tick.x_opt, x_opt), (tick.xd_opt, xd_opt),
                          (tick.xdd_opt, xdd_opt), (tick.xdd_des, tracker.xdd_des),
                          (tick.r, tracker.r)):
            assert got == pytest.approx(want, rel=1e-12, abs=1e-12), k
            worst = max(worst, abs(got - want))
        saturated += tick.saturated
        xdd_prev = plant.acceleration(u)
        lib.fptc_commit(_p(state), xdd_prev)
        plant.step(u, dt)
    assert (saturated > 0) == ("limits" in case)          # the limits' path ran
    print(f"{case}: max |difference| = {worst:.3g}, {saturated} steps saturated")
