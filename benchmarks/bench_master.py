"""Benchmark of the co-simulation master (not a test; prints figures against targets).

    python benchmarks/bench_master.py [--t-end 10] [--fmi 2] [--fmu PATH] [--repeats 3]

Each configuration runs ``--repeats`` times and the fastest run is reported
(the machine may be shared; all repeats' real-time factors are printed too).
The two loops of the master (``master.loop`` "python" and "compiled") run
alternately, so that both see the same load.

For the paper scenario over ``--t-end`` simulated seconds against the plant FMU
(G = 10; FPT with 100 iterations per horizon, and Newton):

1. whole-run wall time and real-time factor of both loops: FPT re-planning
   every 8 steps (targets: Python loop >= 50x real time, compiled loop >= 150x)
   and every step (>= 10x, >= 30x), Newton every 8 steps (compiled >= 100x);
2. the master's per-step overhead excluding the controller: loop wall time minus
   the controller's own measured compute time, per step;
3. the same FMU stepped in a bare FMPy loop in this process (FMU2Slave /
   FMU3Slave's setReal/getReal/doStep, the same four calls per step the master
   makes), FMUPlant alone, and the raw ctypes cost of those four calls with
   preallocated arrays; the ratio Python-loop overhead / bare loop (target <= 1.5);
4. the floor of a compiled loop on this machine: the four FMI calls made from
   compiled code (the FMU alone, per step) plus the solver's kernel alone per
   horizon (over the horizons of the run, their inputs prepared beforehand) divided
   by the re-planning interval; and how close the compiled loop gets to it.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.master import run  # noqa: E402
from cosim.plants import FMUPlant  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402

#: (label, scenario overrides, re-planning interval, target of the Python loop, of the compiled loop)
CONFIGS = (
    ("fpt, re-plan every 8", ["horizon.replan_every=8"], 8, 50.0, 150.0),
    ("fpt, re-plan every step", ["horizon.replan_every=1"], 1, 10.0, 30.0),
    ("newton, re-plan every 8", ["horizon.solver=newton", "horizon.replan_every=8"], 8, None, 100.0),
)


def bare_fmpy_loop(fmu_path: Path, n_steps: int, dt: float = 1e-3) -> float:
    """Seconds per step of set u / get a / doStep / get x, v through FMPy's API."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = tempfile.mkdtemp()
    try:
        extract(str(fmu_path), d)
        fmi3 = md.fmiVersion.startswith("3")
        cls = FMU3Slave if fmi3 else FMU2Slave
        token = md.instantiationToken if fmi3 else md.guid
        fmu = cls(guid=token, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="bare")
        fmu.instantiate()
        if fmi3:
            fmu.enterInitializationMode(startTime=0.0)
            set_, get = fmu.setFloat64, fmu.getFloat64
        else:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            set_, get = fmu.setReal, fmu.getReal
        fmu.exitInitializationMode()
        u, a, xv = [vr["u"]], [vr["a"]], [vr["x"], vr["v"]]
        t0 = time.perf_counter()
        for k in range(n_steps):
            set_(u, [1.0])
            get(a)
            fmu.doStep(k * dt, dt)
            get(xv)
        per = (time.perf_counter() - t0) / n_steps
        fmu.terminate()
        fmu.freeInstance()
        return per
    finally:
        shutil.rmtree(d, ignore_errors=True)


def raw_ctypes_loop(fmu_path: Path, n_steps: int, dt: float = 1e-3) -> float:
    """Seconds per step of the same four FMI calls as bare ctypes calls (FMI 2 only):
    the floor any Python master can reach."""
    from ctypes import c_double, c_uint

    p = FMUPlant(fmu_path)
    if p.fmi3:
        p.close()
        return float("nan")
    p.reset(0.0)
    fn, comp = p._fmu._functions, p._comp
    set_real, get_real, do_step = fn["fmi2SetReal"], fn["fmi2GetReal"], fn["fmi2DoStep"]
    vr = {v.name: v.valueReference for v in p.md.modelVariables}
    u_vr, a_vr, xv_vr = (c_uint * 1)(vr["u"]), (c_uint * 1)(vr["a"]), (c_uint * 2)(vr["x"], vr["v"])
    u, a, xv = (c_double * 1)(1.0), (c_double * 1)(), (c_double * 2)()
    t0 = time.perf_counter()
    for k in range(n_steps):
        set_real(comp, u_vr, 1, u)
        get_real(comp, a_vr, 1, a)
        do_step(comp, k * dt, dt, 1)
        get_real(comp, xv_vr, 2, xv)
    per = (time.perf_counter() - t0) / n_steps
    p.close()
    return per


def plant_loop(fmu_path: Path, n_steps: int, dt: float = 1e-3) -> float:
    """Seconds per step of FMUPlant alone (set_input, step, outputs)."""
    p = FMUPlant(fmu_path)
    p.reset(0.0)
    set_input, step, outputs = p.set_input, p.step, p.outputs
    t0 = time.perf_counter()
    for k in range(n_steps):
        set_input(1.0)
        step(k * dt, dt)
        outputs()
    per = (time.perf_counter() - t0) / n_steps
    p.close()
    return per


def compiled_fmu_loop(fmu_path: Path, n_steps: int, dt: float = 1e-3) -> float:
    """Seconds per step of the same four FMI calls made from compiled code, through
    the function pointers the compiled loop uses: the FMU alone."""
    import numba
    import numpy as np

    from cosim.compiled_loop import _function_pointers

    @numba.njit
    def loop(set2, get2, step2, set3, get3, step3, fmi3, comp, vrs, bufs, flags, n, dt):
        vr = np.int64(vrs.ctypes.data)
        b = np.int64(bufs.ctypes.data)
        f = np.int64(flags.ctypes.data)
        bad = 0
        for k in range(n):
            bufs[0] = 1.0
            if fmi3:
                bad += set3(comp, vr, 1, b, 1) + get3(comp, vr + 4, 1, b + 8, 1)
                bad += step3(comp, k * dt, dt, True, f, f + 1, f + 2, b + 32)
                bad += get3(comp, vr + 8, 2, b + 16, 2)
            else:
                bad += set2(comp, vr, 1, b) + get2(comp, vr + 4, 1, b + 8)
                bad += step2(comp, k * dt, dt, 1) + get2(comp, vr + 8, 2, b + 16)
        return bad

    p = FMUPlant(fmu_path)
    p.reset(0.0)
    c = p.step_calls()
    args = (*_function_pointers(c), c.fmi3, c.component,
            np.array([c.u_vr, c.a_vr, *c.out_vrs], dtype=np.uint32), np.zeros(5),
            np.zeros(3, dtype=np.bool_))
    loop(*args, 0, dt)          # compile (no step)
    t0 = time.perf_counter()
    bad = loop(*args, n_steps, dt)
    per = (time.perf_counter() - t0) / n_steps
    p.close()
    return per if bad == 0 else float("nan")


def solver_alone(base: list[str], overrides: list[str], repeats: int) -> float:
    """Median seconds per horizon of the solver's kernel alone (and the plan's
    residuals and Psi), called through the compiled loop's adapter on the horizons of the run (inputs from the Python loop's
    own chain of horizons, prepared before the clock)."""
    import numpy as np

    from cosim.compiled_loop import _solve, kernel_arguments
    from cosim.master import make_nominal
    from cosim.scenario import resolve_model
    from fpt_controller import SOLVERS, HorizonProblem, initial_guess, warm_start

    s = load_scenario(None, base + overrides)
    h = s.horizon
    problem = HorizonProblem(resolve_model(s.models.approx, "approx"), G=h.G, dt=s.timing.dt,
                             a_x=h.a_x, alpha_x=h.alpha_x, a_u=h.a_u, alpha_u=h.alpha_u,
                             b_u=h.b_u, terminal_weight=h.terminal_weight)
    solver = SOLVERS[h.solver](s.solver_options())
    nominal = make_nominal(s, s.n_steps + h.G).positions
    R, G = h.replan_every, h.G
    inputs, prev, x1, x2 = [], None, 0.0, 0.0
    for k in range(0, min(s.n_steps, 400 * R), R):        # up to 400 horizons
        X0 = initial_guess(problem, x1, x2) if prev is None else warm_start(problem, prev, x1, x2)
        inputs.append((x1, x2, np.ascontiguousarray(nominal[k:k + G]), X0))
        prev = solver.solve(problem, x1, x2, nominal[k:k + G], X0)
        x1, x2 = float(prev.x[R]), float(prev.x[R + 1])
    args = kernel_arguments(solver, problem, X0.size)
    hist, xhist = np.empty(solver.history_length), np.empty((1, 1))
    res = np.empty(problem.m)
    X = np.empty(X0.size)
    best = []
    for _ in range(repeats):
        times = []
        for x1, x2, xn, X0 in inputs:
            X[:] = X0
            t0 = time.perf_counter()
            _solve(args[0], X, x1, x2, xn, args[3], *args[1:3], *args[4:], hist, xhist, res)
            times.append(time.perf_counter() - t0)
        best.append(float(np.median(times)))
    return min(best)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--fmi", type=int, default=2, choices=(2, 3))
    ap.add_argument("--fmu", help="plant FMU (default: build the van der Pol FMU)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs per configuration; the fastest is reported (default 3)")
    args = ap.parse_args()
    if args.fmu:
        fmu = Path(args.fmu)
    else:
        import plant_fmu

        fmu = Path(plant_fmu.build(args.fmi))
    bench(fmu, args.t_end, args.repeats)
    return 0


def rows(quick: bool = False) -> list:
    """The figures of ``python -m benchmarks``: each configuration's real-time factor in
    the compiled loop against the Python loop (same process, alternating), and the floor."""
    import plant_fmu
    from _table import Row

    out = []
    for r in bench(Path(plant_fmu.build(2)), 2.0 if quick else 10.0, 2 if quick else 3):
        out.append(Row(f"{r['label']}: compiled loop", r["compiled"], "x real time",
                       target=r["target"], goal=">=", baseline=r["python"],
                       baseline_name="Python loop", on="value"))
        out.append(Row(f"{r['label']}: floor (FMU alone + solver kernel / R)", r["floor"],
                       "x real time", note=f"compiled loop at {r['of_floor']:.2f} x the floor's "
                       "time per step"))
    return out


def bench(fmu: Path, t_end: float, repeats: int) -> list[dict]:
    """Print the whole benchmark; return per configuration the real-time factors of both
    loops, the compiled loop's target and the floor."""
    print(f"FMU {fmu} ; {t_end:g} s simulated at dt = 1 ms")
    base = ["plant.fmu=" + str(fmu), f"timing.t_end={t_end}", "output.progress=off"]

    # warm-up (JIT compilation of the controller's kernels and of the compiled loop)
    for loop in ("python", "compiled"):
        run(load_scenario(None, base + ["timing.t_end=0.05", f"master.loop={loop}"]))
        run(load_scenario(None, base + ["timing.t_end=0.05", f"master.loop={loop}",
                                        "horizon.solver=newton"]))

    rows = []
    for label, overrides, R, target_py, target_c in CONFIGS:
        runs = {"python": [], "compiled": []}
        for _ in range(repeats):
            for loop in runs:                      # alternately: the same load for both
                runs[loop].append(run(load_scenario(None, base + overrides
                                                    + [f"master.loop={loop}"])))
        print(f"\n{label}:")
        best = {}
        for loop, target in (("python", target_py), ("compiled", target_c)):
            rs = sorted(runs[loop], key=lambda r: r.summary["wall_time"])
            r = best[loop] = rs[0]  # the least disturbed of the repeats
            m = r.summary
            n = m["n_steps"]
            overhead = (m["wall_time"] - float(r.steps["controller_time"].sum())) / n
            rtfs = ", ".join(f"{x.summary['real_time_factor']:.1f}x" for x in rs)
            verdict = "" if target is None else \
                f" (target >= {target:g}x: {'met' if m['real_time_factor'] >= target else 'MISSED'})"
            print(f"  {loop:8s} loop: status {r.status}, wall {m['wall_time']:.3f} s, real-time "
                  f"factor {m['real_time_factor']:.1f}x{verdict}; all repeats: {rtfs}")
            print(f"    controller per step: median {1e6 * m['controller_time_median']:.2f} us, "
                  f"p99 {1e6 * m['controller_time_p99']:.1f} us, max "
                  f"{1e6 * m['controller_time_max']:.1f} us; deadline misses "
                  f"{m['deadline_misses']} of {n}; solve median {1e6 * m['solve_time_median']:.1f} "
                  f"us; overhead excluding the controller {1e6 * overhead:.2f} us/step")
            if loop == "python":
                python_overhead = overhead
        ratio = best["compiled"].summary["real_time_factor"] / \
            best["python"].summary["real_time_factor"]
        print(f"  compiled / python real-time factor: {ratio:.1f}x")
        rows.append((label, python_overhead, R, overrides, best, target_c))

    n = int(round(t_end / 1e-3))
    bare = min(bare_fmpy_loop(fmu, n) for _ in range(repeats))
    plant = min(plant_loop(fmu, n) for _ in range(repeats))
    raw = min(raw_ctypes_loop(fmu, n) for _ in range(repeats))
    fmu_alone = min(compiled_fmu_loop(fmu, n) for _ in range(repeats))

    print(f"\nbare FMPy loop (setReal, getReal, doStep, getReal): {1e6 * bare:.2f} us/step")
    print(f"FMUPlant alone (same four calls, preallocated, bound ctypes): {1e6 * plant:.2f} us/step")
    print(f"raw ctypes, the four calls only (FMI 2): {1e6 * raw:.2f} us/step")
    print(f"the four calls from compiled code (the FMU alone): {1e6 * fmu_alone:.2f} us/step")
    for label, overhead, *_ in rows:
        ratio = overhead / bare
        print(f"Python-loop overhead / bare FMPy loop, {label}: {ratio:.2f} "
              f"(target <= 1.5: {'met' if ratio <= 1.5 else 'MISSED'})")
    print("\nfloor of a compiled loop (FMU alone + solver kernel alone / R) and the compiled loop:")
    results = []
    for label, _, R, overrides, best, target in rows:
        r = best["compiled"]
        solve = solver_alone(base, overrides, repeats)
        floor = fmu_alone + solve / R
        per = r.summary["wall_time"] / r.summary["n_steps"]
        print(f"  {label}: solver alone {1e6 * solve:.1f} us/horizon, floor {1e6 * floor:.2f} "
              f"us/step = {1e-3 / floor:.0f}x real time; compiled loop {1e6 * per:.2f} us/step = "
              f"{r.summary['real_time_factor']:.0f}x, {per / floor:.2f} x the floor")
        results.append({"label": label, "python": best["python"].summary["real_time_factor"],
                        "compiled": r.summary["real_time_factor"], "target": target,
                        "floor": 1e-3 / floor, "of_floor": per / floor})
    return results


if __name__ == "__main__":
    sys.exit(main())
