"""The benchmarks' C drivers and the horizons they are handed.

Two small libraries, built with plant_fmu's build step (cached like the core,
in ``<cache>/bench``) and loaded with ctypes:

* ``_fmu_calls.c``: a plant FMU's four calls of a step made from C through the
  addresses :meth:`cosim.plants.FMUPlant.step_calls` gives (:func:`fmu_calls`);
* ``_solves.c``: the controller core's ``fptc_solve``, called through its
  address in :func:`fpt_controller.core.library`, timed per horizon in C
  (:func:`solve_times`), and the floor of the fpt iteration's powers
  (:func:`powers`).

:func:`chained_horizons` gives the inputs: the horizons of a run whose plans
start from the previous plan's points (``horizon.start = "chained"``, the
default), each with the warm start the run gives it.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

_P, _D = ctypes.c_void_p, ctypes.c_double
_I32, _I64, _U32 = ctypes.c_int32, ctypes.c_int64, ctypes.c_uint32


def _out_dir() -> Path:
    from plant_fmu.build import default_cache_dir

    return default_cache_dir() / "bench"


@lru_cache(maxsize=None)
def fmu_calls_library() -> ctypes.CDLL:
    """``_fmu_calls.c`` built and loaded."""
    from plant_fmu.build import build_library

    from cosim.core import CSRC_DIR

    lib = ctypes.CDLL(str(build_library("bench_fmu_calls", [HERE / "_fmu_calls.c"], _out_dir(),
                                        include_dirs=[CSRC_DIR])))
    lib.bench_fmu_calls.restype = ctypes.c_int
    lib.bench_fmu_calls.argtypes = [ctypes.c_int, _P, _P, _P, _P, _U32, _U32, ctypes.c_int, _P,
                                    _I32, _I64, _D, _D, _D, _P]
    return lib


@lru_cache(maxsize=None)
def solves_library() -> ctypes.CDLL:
    """``_solves.c`` built against the core's headers and loaded."""
    from fpt_controller.core import CSRC_DIR, LAYOUT
    from plant_fmu.build import build_library

    path = build_library("bench_solves", [HERE / "_solves.c"], _out_dir(),
                         headers={LAYOUT.header_name: LAYOUT.header()}, include_dirs=[CSRC_DIR])
    lib = ctypes.CDLL(str(path))
    lib.bench_solves.restype = None
    lib.bench_solves.argtypes = [_P, _P, _P, _I32, _I64] + [_P] * 12
    lib.bench_powers.restype = _D
    lib.bench_powers.argtypes = [_P, _I32, _D, _I32, _P]
    return lib


def fmu_calls(plant, n_steps: int, dt: float = 1e-3, u: float = 1.0) -> tuple[float, float]:
    """``(wall, cpu)`` seconds per step of ``n_steps`` steps of the four FMI calls
    (set u, get a, doStep, get x and v) made from C on ``plant``, a Co-Simulation
    :class:`~cosim.plants.FMUPlant` in step mode, from its current time."""
    c = plant.step_calls()
    if c is None:
        raise ValueError("the plant gives no step calls (Model Exchange, typed or traced)")
    vrs = (ctypes.c_uint32 * len(c.out_vrs))(*c.out_vrs)
    per = (ctypes.c_double * 2)()
    bad = fmu_calls_library().bench_fmu_calls(
        int(c.fmi3), c.component, c.set_real, c.get_real, c.do_step, c.u_vr,
        c.a_vr if c.a_vr is not None else 0, int(c.has_a), ctypes.addressof(vrs),
        len(c.out_vrs), int(n_steps), float(plant.step_state()[3]), float(dt), float(u),
        ctypes.addressof(per))
    if bad:
        raise RuntimeError(f"the FMU's calls failed {bad} time(s) when made from C")
    return per[0], per[1]


def chained_horizons(problem, solver, positions, R: int, n: int, x1: float = 0.0,
                     x2: float = 0.0, warm_shift: int = 0, results: list | None = None
                     ) -> list[tuple]:
    """``(x1, x2, xn, X0)`` of the first ``n`` horizons of a chained run re-planning
    every ``R`` steps on the nominal ``positions`` (at least ``(n - 1) R + G``), the
    first from ``x1, x2`` and the initial guess, each later one from the previous
    plan's points R and R + 1 and its warm start; solved through ``solver.solve``
    (the HorizonResults appended to ``results`` where given)."""
    from fpt_controller import initial_guess, warm_start

    G = problem.G
    out, prev = [], None
    for h in range(n):
        X0 = initial_guess(problem, x1, x2) if prev is None else \
            warm_start(problem, prev, x1, x2, warm_shift)
        xn = np.ascontiguousarray(positions[h * R:h * R + G], dtype=float)
        out.append((x1, x2, xn, X0.copy()))
        prev = solver.solve(problem, x1, x2, xn, X0)
        if results is not None:
            results.append(prev)
        if not prev.success:
            raise RuntimeError(f"horizon {h} of the chain: {prev.status} ({prev.message})")
        x1, x2 = float(prev.x[R]), float(prev.x[R + 1])
    return out


def solve_times(solver, problem, horizons) -> dict[str, np.ndarray]:
    """Each horizon of ``horizons`` (:func:`chained_horizons`) solved once by the core's
    ``fptc_solve`` with ``solver``'s options, timed in C: per horizon ``wall`` and
    ``cpu`` (s), ``iterations`` and ``status`` (the core's codes)."""
    from fpt_controller import core

    lib, G, n = core.library(), problem.G, len(horizons)
    x1 = np.array([h[0] for h in horizons], dtype=float)
    x2 = np.array([h[1] for h in horizons], dtype=float)
    xn = np.ascontiguousarray(np.concatenate([h[2] for h in horizons]), dtype=float)
    X0 = np.ascontiguousarray(np.concatenate([h[3] for h in horizons]), dtype=float)
    X = np.empty(3 * (G - 2))
    work = np.empty(lib.fptc_work_size(G))
    hist = np.empty(solver.history_length)
    res = np.empty(G - 2)
    out = {"wall": np.empty(n), "cpu": np.empty(n), "iterations": np.empty(n, dtype=np.int32),
           "status": np.empty(n, dtype=np.int32)}
    problem_s, solver_s = core.problem_struct(problem), solver.core_solver()
    if solver_s is None:
        raise ValueError(f"the core does not run this solver: {solver.core_refusal()}")
    solves_library().bench_solves(
        ctypes.cast(lib.fptc_solve, ctypes.c_void_p).value, ctypes.addressof(problem_s),
        ctypes.addressof(solver_s), G, n,
        *(core.address(a) for a in (x1, x2, xn, X0, X, work, hist, res, out["wall"], out["cpu"],
                                    out["iterations"], out["status"])))
    return out


def powers(e: np.ndarray, alpha: float, iterations: int) -> tuple[float, float]:
    """``(wall, cpu)`` seconds of ``iterations`` passes of ``|e_j|^(alpha - 2)`` over
    ``e`` (the fpt iteration's tracking-term powers alone)."""
    e = np.ascontiguousarray(e, dtype=float)
    cpu = ctypes.c_double()
    wall = solves_library().bench_powers(e.ctypes.data, e.size, float(alpha), int(iterations),
                                         ctypes.addressof(cpu))
    return wall, cpu.value
