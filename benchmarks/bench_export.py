"""The exported controller: its C FPT solver against the numba kernel, and the
controller FMU's step against the compiled master loop's controller time.

``python benchmarks/bench_export.py [--repeats N]``

* **solvers**: one horizon of the paper's scenario (G = 10, 100 iterations,
  the first plan of a run; the newton solver with A_x = 1 mm, alpha_x = 2 on
  the horizon at 1 s, started 1 mm off the nominal),
  solved ``--solves`` times in a loop inside C
  (``fpt_controller.c`` through a benchmark-only C loop, no ctypes call per
  solve) and inside numba (an njit loop calling ``fpt_solve_kernel``); the two
  alternate, medians of ``--repeats``.
* **FMU step**: the controller FMU (FMI 2.0) driven with the positions and
  velocities of a 5 s paper run (set x, v; get u; set a; doStep) through FMPy
  and through the same four calls as bare ctypes functions of the FMU's
  library, against ``controller_time`` of the same run's compiled loop;
  medians over the re-planning steps (every 8th) and over the others.
"""

from __future__ import annotations

import argparse
import ctypes
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def _horizon(solver_name="fpt", at=0, overrides=()):
    """``(X0, x1, x2, xn, cfg, opt)`` of the horizon at step ``at`` of the paper's
    nominal: started 1 mm off the nominal (at 0 the run's first plan, from rest)."""
    from cosim.master import make_controller, make_nominal
    from cosim.scenario import load_scenario
    from fpt_controller import SOLVERS, initial_guess
    from fpt_controller.solvers import _kernels
    from fpt_controller.solvers.base import _kernel_config

    s = load_scenario(None, [f"horizon.solver={solver_name}", *overrides])
    _m, problem, _t = make_controller(s)
    solver = SOLVERS[solver_name](s.solver_options())
    nominal = make_nominal(s, at + s.horizon.G).positions
    xn = np.ascontiguousarray(nominal[at:])
    x1, x2 = (0.0, 0.0) if at == 0 else (float(xn[0]) + 1e-3, float(xn[1]) + 1e-3)
    X0 = initial_guess(problem, x1, x2)
    return X0, x1, x2, xn, _kernel_config(problem), solver.kernel_options(_kernels)


def measure_newton(solves: int = 2000, repeats: int = 9) -> dict[str, float]:
    """As :func:`measure_solver` for the newton solver (its default options)."""
    import numba

    from fpt_controller.problem import BANDWIDTH
    from fpt_controller.solvers import _kernels

    # the paper's weights leave the newton solve nothing to do (converged at its start):
    # a tracking term that matters, A_x = 1 mm, alpha_x = 2
    X0, x1, x2, xn, cfg, (opt, regs) = _horizon("newton", 1000,
                                                ("horizon.a_x=1e-3", "horizon.alpha_x=2.0"))
    regs = np.ascontiguousarray(regs, dtype=float)
    n = X0.size
    lib = _bench_library()
    D = ctypes.POINTER(ctypes.c_double)
    lib.fptc_bench_newton.restype = ctypes.c_double
    lib.fptc_bench_newton.argtypes = [D, D, ctypes.c_int, ctypes.c_double, ctypes.c_double, D, D,
                                      D, D, ctypes.c_int, D, D, D, ctypes.c_char_p, D,
                                      ctypes.c_int]
    X, vec, co = np.zeros(n), np.zeros(8 * n), np.zeros(10 * n // 3)
    band, flags, res = np.zeros(n * (3 * BANDWIDTH + 1)), ctypes.create_string_buffer(n), \
        np.zeros(n // 3)
    p = lambda a: a.ctypes.data_as(D)  # noqa: E731

    @numba.njit(cache=False)
    def numba_loop(X0, X, x1, x2, xn, cfg, opt, regs, vec, co, band, kflags, hist, xhist, res,
                   repeats):
        for _ in range(repeats):
            X[:] = X0
            _kernels.newton_solve_kernel(X, x1, x2, xn, cfg, opt, regs, vec, co, band, kflags,
                                         hist, xhist, False, res)

    vec2, co2, band2, kflags = _kernels.newton_workspace(n, BANDWIDTH)
    hist, xhist = np.zeros(int(opt[_kernels.NT_MAX_ITER]) + 1), np.empty((1, 1))
    numba_loop(X0, X, x1, x2, xn, cfg, opt, regs, vec2, co2, band2, kflags, hist, xhist, res, 1)
    samples = {"c": [], "numba": []}
    for _ in range(repeats):
        samples["c"].append(lib.fptc_bench_newton(p(X0), p(X), n, x1, x2, p(xn), p(cfg),
                                                  p(opt), p(regs), regs.size, p(vec), p(co),
                                                  p(band), flags, p(res), solves))
        t = time.perf_counter()
        numba_loop(X0, X, x1, x2, xn, cfg, opt, regs, vec2, co2, band2, kflags, hist, xhist, res,
                   solves)
        samples["numba"].append((time.perf_counter() - t) / solves)
    return {k: statistics.median(v) for k, v in samples.items()}


def _bench_library():
    import plant_fmu
    from cosim.export.controller import CSRC_DIR

    return ctypes.CDLL(str(plant_fmu.build_library(
        "fptc_bench", [CSRC_DIR / "fpt_controller.c", HERE / "_fptc_repeat.c"],
        Path(tempfile.gettempdir()) / "fpt-cosim-bench")))


def measure_solver(solves: int = 2000, repeats: int = 9) -> dict[str, float]:
    """Seconds per horizon solve: ``{"c": ..., "numba": ...}`` (medians)."""
    import numba

    from fpt_controller.solvers import _kernels

    X0, x1, x2, xn, cfg, opt = _horizon()
    n = X0.size
    lib = _bench_library()
    D = ctypes.POINTER(ctypes.c_double)
    lib.fptc_bench_solve.restype = ctypes.c_double
    lib.fptc_bench_solve.argtypes = [D, D, ctypes.c_int, ctypes.c_double, ctypes.c_double, D, D,
                                     D, D, D, D, ctypes.c_int]
    X, vec, co, res = np.zeros(n), np.zeros(2 * n), np.zeros(10 * n // 3), np.zeros(n // 3)
    p = lambda a: a.ctypes.data_as(D)  # noqa: E731

    @numba.njit(cache=False)
    def numba_loop(X0, X, xn, cfg, opt, vec, co, hist, xhist, res, repeats):
        for _ in range(repeats):
            X[:] = X0
            _kernels.fpt_solve_kernel(X, 0.0, 0.0, xn, cfg, opt, vec, co, hist, xhist, False, res)

    vec2, co2 = _kernels.fpt_workspace(n)
    hist, xhist = np.zeros(int(opt[_kernels.FPT_ITERATIONS]) + 1), np.empty((1, 1))
    numba_loop(X0, X, xn, cfg, opt, vec2, co2, hist, xhist, res, 1)       # compile
    samples = {"c": [], "numba": []}
    for _ in range(repeats):
        samples["c"].append(lib.fptc_bench_solve(p(X0), p(X), n, 0.0, 0.0, p(xn), p(cfg), p(opt),
                                                 p(vec), p(co), p(res), solves))
        t = time.perf_counter()
        numba_loop(X0, X, xn, cfg, opt, vec2, co2, hist, xhist, res, solves)
        samples["numba"].append((time.perf_counter() - t) / solves)
    return {k: statistics.median(v) for k, v in samples.items()}


def measure_fmu_step(steps: int = 5000) -> dict[str, float]:
    """Seconds per step, medians over the re-planning steps (``*_replan``, every
    8th) and over the others: the controller FMU through FMPy and through bare
    FMI calls, and the compiled loop's ``controller_time`` on the same run."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from cosim.export.controller import export_controller
    from cosim.master import run
    from cosim.scenario import load_scenario

    s = load_scenario(None, [f"timing.t_end={steps * 1e-3}", "output.progress=off",
                             "output.plots=false", "master.loop=compiled"])
    ref = run(s)
    R = s.horizon.replan_every
    x, v, a = ref.steps["x"], ref.steps["xd"], ref.steps["xdd"]
    out = {}

    def split(name, times):
        times = np.asarray(times)
        replan = np.zeros(times.size, dtype=bool)
        replan[::R] = True
        out[name + "_replan"] = float(np.median(times[replan]))
        out[name] = float(np.median(times[~replan]))

    split("compiled", ref.steps["controller_time"])
    with tempfile.TemporaryDirectory() as tmp:
        path = str(export_controller(s, Path(tmp) / "c.fmu", 2))
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
        fmu.instantiate()
        vr = {v.name: v.valueReference for v in md.modelVariables}
        xv, uv, av = [vr["x"], vr["v"]], [vr["u"]], [vr["a"]]
        raw = _raw_calls(fmu)
        comp = fmu.component
        xv_c, uv_c, av_c = ((ctypes.c_uint * len(r))(*r) for r in (xv, uv, av))
        b2, b1 = (ctypes.c_double * 2)(), (ctypes.c_double * 1)()
        clock = time.perf_counter
        for path_name in ("fmpy", "raw"):
            fmu.reset()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            times = np.zeros(steps)
            for k in range(steps):
                t = clock()
                if path_name == "fmpy":
                    fmu.setReal(xv, [x[k], v[k]])
                    fmu.getReal(uv)
                    fmu.setReal(av, [a[k]])
                    fmu.doStep(k * 1e-3, 1e-3)
                else:
                    b2[0], b2[1] = x[k], v[k]
                    raw.set(comp, xv_c, 2, b2)
                    raw.get(comp, uv_c, 1, b1)
                    b1[0] = a[k]
                    raw.set(comp, av_c, 1, b1)
                    raw.step(comp, k * 1e-3, 1e-3, 1)
                times[k] = clock() - t
            split(path_name, times)
        fmu.terminate()
        fmu.freeInstance()
    return out


def _raw_calls(fmu):
    """fmi2SetReal, fmi2GetReal, fmi2DoStep of the FMU's library as bare ctypes functions."""
    from types import SimpleNamespace

    P, U, D = ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_double)
    calls = SimpleNamespace()
    for attr, name, args in (("set", "fmi2SetReal", [P, U, ctypes.c_size_t, D]),
                             ("get", "fmi2GetReal", [P, U, ctypes.c_size_t, D]),
                             ("step", "fmi2DoStep", [P, ctypes.c_double, ctypes.c_double,
                                                     ctypes.c_int])):
        f = fmu.dll[name]
        f.argtypes, f.restype = args, ctypes.c_int
        setattr(calls, attr, f)
    return calls


def rows(quick: bool = False) -> list:
    from _table import Row

    solver = measure_solver(500 if quick else 2000, 5 if quick else 9)
    newton = measure_newton(200 if quick else 1000, 5 if quick else 9)
    step = measure_fmu_step(1000 if quick else 5000)
    return [
        Row("C FPT solve, G = 10, 100 iterations", solver["c"] * 1e6, "us", target=1.5,
            baseline=solver["numba"] * 1e6, baseline_name="numba fpt_solve_kernel"),
        Row("C newton solve, G = 10", newton["c"] * 1e6, "us", target=1.5,
            baseline=newton["numba"] * 1e6, baseline_name="numba newton_solve_kernel"),
        Row("controller FMU re-planning step, bare FMI calls", step["raw_replan"] * 1e6, "us",
            baseline=step["compiled_replan"] * 1e6,
            baseline_name="compiled loop's controller_time",
            note=f"other steps {step['raw'] * 1e6:.2f} us (compiled "
            f"{step['compiled'] * 1e6:.2f}); through FMPy {step['fmpy_replan'] * 1e6:.1f} / "
            f"{step['fmpy'] * 1e6:.1f} us"),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--solves", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=5000)
    args = parser.parse_args(argv)
    solver = measure_solver(args.solves, args.repeats)
    print(f"FPT solve, G = 10, 100 iterations (median of {args.repeats} x {args.solves}):")
    print(f"  C      {solver['c'] * 1e6:8.2f} us")
    print(f"  numba  {solver['numba'] * 1e6:8.2f} us   C / numba = "
          f"{solver['c'] / solver['numba']:.3f}")
    newton = measure_newton(args.solves // 2, args.repeats)
    print(f"newton solve, G = 10, A_x = 1 mm, alpha_x = 2, the horizon at 1 s, 1 mm off "
          f"(median of {args.repeats} x "
          f"{args.solves // 2}):")
    print(f"  C      {newton['c'] * 1e6:8.2f} us")
    print(f"  numba  {newton['numba'] * 1e6:8.2f} us   C / numba = "
          f"{newton['c'] / newton['numba']:.3f}")
    step = measure_fmu_step(args.steps)
    print(f"per step over a {args.steps * 1e-3:g} s paper run (medians: re-planning steps, "
          "other steps):")
    for name, label in (("fmpy", "controller FMU through FMPy"),
                        ("raw", "controller FMU, bare FMI calls"),
                        ("compiled", "compiled loop's controller_time")):
        print(f"  {label:<34} {step[name + '_replan'] * 1e6:8.2f} us  {step[name] * 1e6:8.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
