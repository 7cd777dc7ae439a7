"""Every compiled kernel loaded from numba's on-disk cache, or compiled into it, ahead of a run.

The kernels of :mod:`._kernels` are compiled on their first call (``cache=True``:
once per install and argument types, then loaded from ``__pycache__``, or
``NUMBA_CACHE_DIR``). :func:`warm_up` makes those first calls on small
horizons, for each solver with and without eigenvalues and control bounds and
for a nominal that is a read-only array (as a run's) or a writable one (as a
caller's of :func:`~fpt_controller.solve_horizon`) -- every argument type the
package itself passes -- so a later run in any process compiles nothing.
:func:`compile_counts` tells how many kernel signatures a process loaded from
the cache and how many it compiled.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

__all__ = ["PARTS", "warm_up", "compile_counts", "WarmUp"]

#: What :func:`warm_up` can prepare: the kernels behind each solver.
PARTS = ("fpt", "newton")


@dataclass(frozen=True)
class WarmUp:
    """Outcome of :func:`warm_up`: kernel signatures loaded from the cache and
    compiled (and saved to it) in this call, and its wall time."""

    loaded: int
    compiled: int
    seconds: float


def kernel_dispatchers(*modules) -> list:
    """The compiled kernels of the package: the solvers' (:mod:`._kernels`) and the
    nominal's (:mod:`fpt_controller._generator_kernel`), and those of ``modules``
    (other modules with numba functions); importing numba."""
    from numba.core.dispatcher import Dispatcher

    from .. import _generator_kernel
    from . import _kernels

    return [obj for module in (_kernels, _generator_kernel, *modules)
            for obj in vars(module).values() if isinstance(obj, Dispatcher)]


def compile_counts(*modules) -> tuple[int, int]:
    """``(loaded, compiled)``: kernel signatures this process has loaded from the
    on-disk cache and compiled, over all kernels of :func:`kernel_dispatchers`
    (a kernel compiled as part of another counts too)."""
    loaded = compiled = 0
    for d in kernel_dispatchers(*modules):
        stats = d.stats
        loaded += sum(stats.cache_hits.values())
        compiled += sum(stats.cache_misses.values())
    return loaded, compiled


def warm_up(parts=PARTS) -> WarmUp:
    """Load or compile the kernels of the solvers ``parts`` (names of :data:`PARTS`)
    and of the generated nominal."""
    from ..models import preset
    from ..problem import HorizonProblem, initial_guess, warm_start
    from . import FPTOptions, NewtonOptions, solve_horizon

    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise ValueError(f"unknown warm-up part(s) {', '.join(unknown)}; choose from "
                         f"{', '.join(PARTS)}")
    before = compile_counts()
    t0 = time.perf_counter()
    model = preset("approx")
    problems = (HorizonProblem(model, G=10),
                HorizonProblem(model, G=10, u_min=-1e3, u_max=1e3))
    writable = np.linspace(0.0, 0.01, 10)
    readonly = writable.copy()
    readonly.flags.writeable = False
    options = {"fpt": FPTOptions(iterations=3), "newton": NewtonOptions(max_iter=3)}
    for name in parts:
        for problem in problems:
            for x_nom in (readonly, writable):
                for eigenvalues in (False, True):
                    X0 = initial_guess(problem, 0.0, 0.0)
                    r = solve_horizon(problem, 0.0, 0.0, x_nom, X0=X0, solver=name,
                                      options=options[name], eigenvalues=eigenvalues,
                                      backend="numba")
                    warm_start(problem, r, float(r.x[2]), float(r.x[3]), 2)
    from .. import trajectory

    # the nominal of every run: the paper's generator, compiled from _COMPILED_FROM steps on
    trajectory.generator_trajectory(preset("generator"), n_steps=trajectory._COMPILED_FROM)
    after = compile_counts()
    return WarmUp(after[0] - before[0], after[1] - before[1], time.perf_counter() - t0)


def warm_up_parallel(parts=PARTS, jobs: int = 2) -> WarmUp:
    """:func:`warm_up` of each of ``parts`` not yet cached in its own process
    (``jobs`` at a time), then once more here: what the processes saved is loaded, and
    anything they did not save (two processes writing one kernel's cache index
    at once keep one of the two entries) is compiled."""
    t0 = time.perf_counter()
    parts = list(parts)
    cold = [p for p in parts if not cached(p)]  # a cached part loads faster than a process starts
    if jobs > 1 and len(cold) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(min(jobs, len(parts)),
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            done = list(pool.map(warm_up, [(p,) for p in cold]))
        here = warm_up(parts)
        return WarmUp(here.loaded, sum(d.compiled for d in done) + here.compiled,
                      time.perf_counter() - t0)
    return warm_up(parts)


def cached(part: str) -> bool:
    """Whether numba's on-disk cache holds an entry of the main kernel of the
    solver ``part``, up to date with its source (False when it cannot tell)."""
    from . import _kernels

    name = {"fpt": "fpt_solve_kernel", "newton": "newton_solve_kernel"}[part]
    try:
        cache = getattr(_kernels, name)._cache
        return bool(cache._cache_file._load_index())
    except Exception:  # numba's cache internals: an unknown layout means "not known"
        return False
