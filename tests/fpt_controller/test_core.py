"""The controller's compiled core (fpt_controller.core, the C of fpt_controller/csrc):
its solvers against the numpy reference on random horizons of every family member,
bounded and not; one controller step against the master's Python loop; the layout
table both sides are made from; the build cached by its sources."""

import ctypes
import math
import zlib

import numpy as np
import pytest

from conftest import RK4Plant, family_members
from fpt_controller import FPTOptions, HorizonProblem, NewtonOptions, core, preset, solve_horizon
from fpt_controller.solvers import ProjectedOptions

MEMBERS = {**family_members(), "vanderpol_eq9": preset("approx")}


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


def _agree(c, ref, what):
    """Both solves end the same way, their iterates within 1e-9: the positions in m, the
    forces and multipliers relative to the largest of their kind (the multipliers reach
    1e4 where the forces act through dt^2 g alone); ||grad Psi|| and Psi, differences of
    large terms, to 1e-7 and 1e-8 of their terms' size."""
    assert (c.status, c.iterations) == (ref.status, ref.iterations), (what, c.message, ref.message)
    assert c.backend == "c" and ref.backend == "numpy"
    if ref.status == "diverged":
        return
    m = ref.u.size
    for part in (slice(0, m), slice(m, 2 * m), slice(2 * m, 3 * m)):
        scale = max(1.0, float(np.max(np.abs(ref.X[part]))))
        assert np.max(np.abs(c.X[part] - ref.X[part])) <= 1e-9 * scale, what
    np.testing.assert_allclose(c.grad_norm, ref.grad_norm, rtol=1e-7, atol=1e-9 * ref.grad_norm[0])
    np.testing.assert_allclose(c.residuals, ref.residuals, rtol=0, atol=1e-9)
    size = abs(ref.cost_tracking) + abs(ref.cost_control) + abs(ref.psi - ref.cost_tracking
                                                                - ref.cost_control)
    assert abs(c.psi - ref.psi) <= 1e-8 * max(size, 1e-300), what


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_the_fpt_solver_agrees_with_the_reference(name):
    rng = np.random.default_rng(zlib.crc32(b"fpt-" + name.encode()))
    for trial in range(10):
        problem = _random_problem(rng, MEMBERS[name], (-50.0, 80.0) if trial % 3 == 1 else None)
        options = FPTOptions(a_opt=float(rng.choice([-1e-3, -1e-5])),
                             iterations=int(rng.choice([0, 1, 20, 60])),
                             tol=None if trial % 2 else 1e-9,
                             preconditioner="jacobian_t" if trial % 4 else "identity")
        x1, x2, xn, X0 = _random_horizon(rng, problem.G)
        c, ref = (solve_horizon(problem, x1, x2, xn, X0=X0, options=options, backend=b)
                  for b in ("c", "numpy"))
        _agree(c, ref, (name, trial))


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_the_newton_solver_agrees_with_the_reference(name):
    """Bounded and not, from random starts; the statuses reached are those of the reference."""
    rng = np.random.default_rng(zlib.crc32(b"newton-" + name.encode()))
    statuses = set()
    for trial in range(10):
        problem = _random_problem(rng, MEMBERS[name], (-20.0, 30.0) if trial % 3 == 1 else None)
        options = NewtonOptions(max_iter=int(rng.choice([1, 5, 50])), tol=1e-7,
                                polish=trial % 4 < 2)
        x1, x2, xn, X0 = _random_horizon(rng, problem.G)
        c, ref = (solve_horizon(problem, x1, x2, xn, X0=X0, solver="newton", options=options,
                                backend=b) for b in ("c", "numpy"))
        _agree(c, ref, (name, trial))
        statuses.add(c.status)
    assert statuses & {"converged", "max_iter"}


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_the_projected_solver_agrees_with_the_reference(name):
    """Bounded and not, from random starts, with and without extrapolation: the same
    statuses, iterations and iterates; the statuses reached are those of the reference."""
    rng = np.random.default_rng(zlib.crc32(b"projected-" + name.encode()))
    statuses = set()
    for trial in range(10):
        problem = _random_problem(rng, MEMBERS[name], (-20.0, 30.0) if trial % 3 == 1 else None)
        options = ProjectedOptions(max_iter=int(rng.choice([1, 5, 50])),
                                   tol=float(rng.choice([1e-7, 1e-10])),
                                   extrapolate=trial % 4 < 2)
        x1, x2, xn, X0 = _random_horizon(rng, problem.G)
        c, ref = (solve_horizon(problem, x1, x2, xn, X0=X0, solver="projected", options=options,
                                backend=b) for b in ("c", "numpy"))
        _agree(c, ref, (name, trial))
        assert c.message.split("(")[0] == ref.message.split("(")[0]
        statuses.add(c.status)
    assert statuses & {"converged", "max_iter"}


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
    "projected-affine-limits-measured": ("horizon.solver=projected", AFFINE, "limits.u_min=-15",
                                         "limits.u_max=15", "limits.du_max=200",
                                         "horizon.start=measured"),
}


@pytest.mark.parametrize("case", sorted(TICKS))
def test_a_step_of_the_core_is_the_python_loops(case):
    """fptc_tick step by step against the master's Python loop (initial_guess /
    warm_start, the solver, the plan's differences, AdaptiveTracker.step) on the same
    measured states: the same force, plan and deformed signal at every step, bit for bit."""
    from cosim.master import make_controller, make_nominal
    from cosim.scenario import load_scenario
    from fpt_controller import SOLVERS, initial_guess, warm_start

    s = load_scenario(None, ["timing.t_end=0.25", *TICKS[case]])
    approx, problem, tracker = make_controller(s)
    solver = SOLVERS[s.horizon.solver](s.solver_options())
    h, dt, G, R = s.horizon, s.timing.dt, s.horizon.G, s.horizon.replan_every
    xnom = make_nominal(s, s.n_steps + G).positions
    ctl = core.CompiledController(problem, solver, tracker, R=R, chained=h.start == "chained",
                                  warm_shift=h.warm_shift, dt=dt, t0=s.timing.t0)
    tick = ctl.out
    plant = RK4Plant(preset("exact"))
    plan, xdd_prev, saturated = None, None, 0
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
        assert ctl.tick(k, x, xd, np.ascontiguousarray(xnom[k:k + G])) == 0
        assert (tick.replanned, tick.saturated) == (j == 0, tracker.saturated), k
        if j == 0:
            assert tick.solve.iterations == plan.iterations
            np.testing.assert_array_equal(ctl.part("X"), plan.X)
            np.testing.assert_array_equal(ctl.part("residuals"), plan.residuals)
        assert (tick.u, tick.x_opt, tick.xd_opt, tick.xdd_opt, tick.xdd_des, tick.r) == (
            u, x_opt, xd_opt, xdd_opt, tracker.xdd_des, tracker.r), k
        saturated += tick.saturated
        xdd_prev = plant.acceleration(u)
        ctl.commit(xdd_prev)
        plant.step(u, dt)
    assert (saturated > 0) == ("limits" in case)          # the limits' path ran


def test_the_generator_is_the_python_integration():
    """The paper's nominal: the core's RK4 of eq. (9) gives fpt_controller.models.rk4's
    positions bit for bit."""
    from fpt_controller.models import rk4

    gen = preset("generator")
    fast = core.vdp_positions(301, 0.01, -0.2, 300.0, 1e-4, 10, gen.params)
    x, v, slow = 0.01, -0.2, [0.01]
    for _ in range(300):
        x, v = rk4(gen.f, x, v, 300.0, 1e-4, 10)
        slow.append(x)
    np.testing.assert_array_equal(fast, slow)


def test_the_structs_are_the_tables():
    """Every struct of the layout table has the size in C (the library's
    fptc_layout_size) that ctypes gives it, and a table that does not match the library
    is refused when it is loaded."""
    from plant_fmu.layout import Layout, LayoutError

    lib = core.library()
    core.LAYOUT.check_sizes(lib)
    for name in core.LAYOUT.struct_names:
        assert ctypes.sizeof(core.LAYOUT.struct(name)) > 0
    import tomllib

    data = tomllib.loads(core.LAYOUT.path.read_text())
    data["structs"]["FptcFamily"]["fields"].append({"name": "extra", "type": "double"})
    with pytest.raises(LayoutError, match="FptcFamily is .* bytes in C"):
        Layout(core.LAYOUT.path, data).check_sizes(lib)


def test_the_header_and_the_python_names_come_from_the_table():
    header = core.LAYOUT.header()
    for i, status in enumerate(core.STATUS_NAMES):
        assert f"FPTC_STATUS_{status.upper()} = {i}," in header
    assert core.STATUSES == ("converged", "max_iter", "diverged", "singular")
    assert core.reported_status(core.code("status", "floor")) == "converged"
    for name in core.LAYOUT.struct_names:
        assert f"}} {name};" in header


def test_the_library_is_built_again_when_its_sources_or_table_change(tmp_path):
    """The build is cached by a hash of the sources, the headers beside them and the
    generated header: a changed comment in a source or a changed table gives another
    library."""
    import shutil

    from plant_fmu.build import build_library

    src = tmp_path / "csrc"
    shutil.copytree(core.CSRC_DIR, src)
    sources = [src / p.name for p in core.SOURCES]
    header = {core.LAYOUT.header_name: core.LAYOUT.header()}
    a = build_library("fptc", sources, tmp_path / "out", headers=header)
    assert build_library("fptc", sources, tmp_path / "out", headers=header) == a
    (src / "controller.c").write_text((src / "controller.c").read_text() + "\n/* changed */\n")
    b = build_library("fptc", sources, tmp_path / "out", headers=header)
    c = build_library("fptc", sources, tmp_path / "out",
                      headers={core.LAYOUT.header_name: header[core.LAYOUT.header_name] + " "})
    assert len({a, b, c}) == 3 and all(p.is_file() for p in (a, b, c))
