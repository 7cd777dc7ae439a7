"""The controller's C implementation (fpt_controller/csrc, the controller FMU's)
against the numba kernels and the compiled loop's tick, on random horizons and
runs: the same results to 1e-12 (bit for bit where the operations are the same)."""

import math
import re
import zlib

import numpy as np
import pytest

from conftest import family_members
from cosim import fastloop
from cosim.export.controller import CSRC_DIR, Tick, c_library
from fpt_controller import AdaptiveTracker, FPTOptions, HorizonProblem, preset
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


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_fpt_solve_equals_the_kernel(lib, name):
    model = MEMBERS[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    worst = 0.0
    for trial in range(12):
        G = int(rng.choice([4, 7, 10, 16]))
        bounded = trial % 3 == 1
        problem = HorizonProblem(model, G=G, dt=1e-3, a_x=float(rng.choice([1e-3, 1e-2])),
                                 alpha_x=float(rng.choice([2.0, 4.0, 3.5])), a_u=300.0,
                                 alpha_u=float(rng.choice([8.0, 2.0, 5.5])), b_u=1.0,
                                 terminal_weight=float(rng.choice([0.0, 10.0])),
                                 u_min=-50.0 if bounded else -math.inf,
                                 u_max=80.0 if bounded else math.inf)
        options = FPTOptions(a_opt=float(rng.choice([-1e-2, -1e-3, -1e-5])),
                             iterations=int(rng.choice([0, 1, 20, 100])),
                             tol=None if trial % 2 else 1e-9,
                             preconditioner="jacobian_t" if trial % 4 else "identity")
        x1 = float(rng.uniform(-0.5, 0.5))
        x2 = x1 + float(rng.uniform(-1e-3, 1e-3))
        xn = x1 + np.cumsum(rng.uniform(-2e-3, 2e-3, G))
        X0 = np.concatenate([xn[2:] + rng.normal(0, 1e-4, G - 2),
                             rng.uniform(-40.0, 40.0, G - 2), rng.normal(0, 1.0, G - 2)])
        py, (Xp, hp, rp), c, (Xc, hc, rc) = _solve_both(lib, problem, options, x1, x2, xn, X0)
        assert c[:2] == py[:2]                                # iterations, status
        np.testing.assert_allclose(Xc, Xp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(hc[:py[0] + 1], hp[:py[0] + 1], rtol=1e-12, atol=0)
        np.testing.assert_allclose(c[2:], py[2:], rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(rc, rp, rtol=0, atol=1e-12)
        worst = max(worst, float(np.max(np.abs(Xc - Xp))))
    print(f"{name}: max |X_c - X_numba| = {worst:.3g}")
