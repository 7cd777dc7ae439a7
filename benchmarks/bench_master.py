"""Benchmark of the co-simulation master (not a test; prints figures against targets).

    python benchmarks/bench_master.py [--t-end 10] [--fmi 2] [--fmu PATH] [--repeats 5]

Each configuration runs ``--repeats`` times in each loop of the master
(``master.loop`` "python" and "compiled"), the two alternating so that both see
the same load; medians are reported, with the range of the repeats. The
machine may be shared, so each run's real-time factor is also given by the CPU
time of its loop (the thread's CPU time from the loop's start to its end; the
master marks both by pausing and resuming the garbage collector, which this
benchmark reads).

For the paper scenario over ``--t-end`` simulated seconds against the plant FMU
(G = 10; FPT with 100 iterations per horizon, and Newton):

1. the real-time factor of both loops: FPT re-planning every 8 steps (targets:
   Python loop >= 50x real time, compiled loop >= 150x) and every step (>= 10x,
   >= 30x), Newton every 8 steps (compiled >= 100x); next to the figures of the
   numba loops these replaced (:data:`BEFORE`);
2. the master's per-step overhead excluding the controller: loop wall time minus
   the controller's own measured time, per step;
3. the same FMU stepped in a bare FMPy loop in this process (FMU2Slave /
   FMU3Slave's setReal/getReal/doStep, the four calls per step the master
   makes), FMUPlant alone, the raw ctypes cost of those four calls with
   preallocated arrays, and the four calls made from C
   (``benchmarks/_fmu_calls.c``); the ratio Python-loop overhead / bare FMPy
   loop (target <= 1.5);
4. the floor of a compiled loop on this machine: the four FMI calls made from C
   (the FMU alone, per step) plus the solver alone per horizon (``fptc_solve``
   timed in C on the run's own horizons, ``benchmarks/_solves.c``; checked to be
   the run's by their Psi, bit for bit; each horizon's fastest of the repeats)
   divided by the re-planning interval, by wall and by CPU time; and how close
   the compiled loop comes to it. Each repeat runs both loops, the solver alone
   and the FMU's calls in turn.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import _native  # noqa: E402
from cosim.master import run  # noqa: E402
from cosim.plants import FMUPlant  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402

#: (label, scenario overrides, target of the Python loop, of the compiled loop)
CONFIGS = (
    ("fpt, re-plan every 8", ["horizon.replan_every=8"], 50.0, 150.0),
    ("fpt, re-plan every step", ["horizon.replan_every=1"], 10.0, 30.0),
    ("newton, re-plan every 8", ["horizon.solver=newton", "horizon.replan_every=8"], None, 100.0),
)

#: The real-time factors of the loops before the compiled core was C (numba), per
#: configuration: (Python loop, compiled loop), measured on the 2-core development
#: machine, quiet, 10 s simulated, at commit BEFORE_COMMIT.
BEFORE = {"fpt, re-plan every 8": ("37-41x", "145.9x"),
          "fpt, re-plan every step": ("6.5x", "21.6x"),
          "newton, re-plan every 8": ("41.7x", "355.1x")}
BEFORE_COMMIT = "f85246a"

#: The ratio Python-loop overhead / bare FMPy loop that passes.
OVERHEAD_TARGET = 1.5


@contextlib.contextmanager
def loop_cpu_clock():
    """Yield a dict that gets, for each run made inside, the thread CPU time of its
    loop (key "cpu", s; NaN if the master did not mark its loop). cosim.master
    pauses the garbage collector right before its loop's clock starts and resumes it
    right after the loop; a stand-in for its ``gc`` reads the CPU clock at both."""
    import cosim.master as master

    real = master.gc
    seen: dict = {"cpu": float("nan")}

    class Marks:
        def __getattr__(self, name):
            return getattr(real, name)

        def disable(self):
            seen["start"] = time.thread_time()
            real.disable()

        def enable(self):
            real.enable()
            if "start" in seen:
                seen["cpu"] = time.thread_time() - seen.pop("start")

    master.gc = Marks()
    try:
        yield seen
    finally:
        master.gc = real


def timed_run(overrides: list[str]) -> dict:
    """One run: its status, real-time factors (by the loop's wall and CPU time) and
    per-step overhead excluding the controller (s)."""
    with loop_cpu_clock() as clock:
        r = run(load_scenario(None, overrides))
    m = r.summary
    n = m["n_steps"]
    return {"status": r.status, "rtf": m["real_time_factor"],
            "rtf_cpu": n * r.scenario.timing.dt / clock["cpu"] if clock["cpu"] > 0 else
            float("nan"),
            "per_step": m["wall_time"] / n, "per_step_cpu": clock["cpu"] / n,
            "overhead": (m["wall_time"] - float(r.steps["controller_time"].sum())) / n,
            "controller_median": m["controller_time_median"],
            "controller_p99": m["controller_time_p99"], "misses": m["deadline_misses"],
            "n_steps": n, "psi": np.asarray(r.horizons["psi"], dtype=float)}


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


def compiled_fmu_loop(fmu_path: Path, n_steps: int, dt: float = 1e-3) -> tuple[float, float]:
    """``(wall, cpu)`` seconds per step of the same four FMI calls made from C, through
    the addresses the compiled loop uses (``FMUPlant.step_calls``): the FMU alone."""
    p = FMUPlant(fmu_path)
    try:
        p.reset(0.0)
        return _native.fmu_calls(p, n_steps, dt)
    finally:
        p.close()


class SolverAlone:
    """The solver alone on the horizons of a run: the run's chain of horizons (inputs
    prepared before any clock, through ``solver.solve``), then :meth:`time` solves each
    once with ``fptc_solve`` timed in C."""

    def __init__(self, overrides: list[str]) -> None:
        from cosim.master import make_controller, make_nominal
        from fpt_controller import SOLVERS

        s = load_scenario(None, overrides)
        h, dt = s.horizon, s.timing.dt
        _model, self.problem, _tracker = make_controller(s)
        self.solver = SOLVERS[h.solver](s.solver_options())
        positions = make_nominal(s, s.n_steps + h.G).positions
        self.n_steps, R = s.n_steps, h.replan_every
        results: list = []
        self.horizons = _native.chained_horizons(
            self.problem, self.solver, positions, R, -(-s.n_steps // R), s.plant.x0,
            s.plant.x0 + dt * s.plant.v0, h.warm_shift, results)
        self.psi = np.array([r.psi for r in results])

    def time(self) -> dict:
        """One pass: per horizon ``wall`` and ``cpu`` (s)."""
        return _native.solve_times(self.solver, self.problem, self.horizons)


def measure(fmu: Path, t_end: float, repeats: int, log=print) -> dict:
    """Every figure of the benchmark (see the module's docstring). Each repeat of a
    configuration runs the Python loop, the compiled loop, the solver alone and the
    FMU's calls from C in turn."""
    base = ["plant.fmu=" + str(fmu), f"timing.t_end={t_end}", "output.progress=off"]
    for loop in ("python", "compiled"):   # first: the core and the FMU built or loaded
        for solver in ("fpt", "newton"):
            run(load_scenario(None, base + ["timing.t_end=0.05", f"master.loop={loop}",
                                            f"horizon.solver={solver}"]))
    n = int(round(t_end / 1e-3))
    configs = []
    for label, overrides, target_py, target_c in CONFIGS:
        alone = SolverAlone(base + overrides)
        runs: dict[str, list[dict]] = {"python": [], "compiled": []}
        solves, fmu_c = [], []
        for _ in range(repeats):
            for loop in runs:
                runs[loop].append(timed_run(base + overrides + [f"master.loop={loop}"]))
            solves.append(alone.time())
            fmu_c.append(compiled_fmu_loop(fmu, n))
        configs.append({"label": label, "runs": runs, "solves": solves, "fmu_c": fmu_c,
                        "target": {"python": target_py, "compiled": target_c},
                        "same": bool(np.array_equal(alone.psi, runs["compiled"][0]["psi"]))})
        log(f"  {label}: done")
    return {"configs": configs, "t_end": t_end, "repeats": repeats,
            "bare": statistics.median(bare_fmpy_loop(fmu, n) for _ in range(repeats)),
            "plant": statistics.median(plant_loop(fmu, n) for _ in range(repeats)),
            "raw": statistics.median(raw_ctypes_loop(fmu, n) for _ in range(repeats)),
            "fmu_c": statistics.median(w for c in configs for w, _ in c["fmu_c"]),
            "fmu_c_cpu": statistics.median(u for c in configs for _, u in c["fmu_c"])}


def summarise(m: dict) -> list[dict]:
    """Per configuration: the medians of both loops; the floor, the FMU's calls from C
    per step (median of the repeats) + the solver alone summed over the run's horizons
    (each horizon's fastest of the repeats) / the steps, by wall and by CPU time; the
    compiled loop against it; the overhead ratio."""
    out = []
    for c in m["configs"]:
        loops = {}
        for loop, rs in c["runs"].items():
            loops[loop] = {key: statistics.median(r[key] for r in rs)
                           for key in ("rtf", "rtf_cpu", "per_step", "per_step_cpu", "overhead",
                                       "controller_median", "controller_p99", "misses")}
            loops[loop]["all"] = sorted(r["rtf"] for r in rs)
            loops[loop]["statuses"] = sorted({r["status"] for r in rs})
        n = c["runs"]["compiled"][0]["n_steps"]
        wall = np.min([s["wall"] for s in c["solves"]], axis=0)    # each horizon's fastest
        cpu = np.min([s["cpu"] for s in c["solves"]], axis=0)
        floor = statistics.median(w for w, _ in c["fmu_c"]) + wall.sum() / n
        floor_cpu = statistics.median(u for _, u in c["fmu_c"]) + cpu.sum() / n
        out.append({"label": c["label"], "target": c["target"], "loops": loops,
                    "solve_median": float(np.median(wall)), "horizons": wall.size,
                    "same": c["same"], "floor": floor, "floor_cpu": floor_cpu,
                    "floor_rtf": 1e-3 / floor, "floor_rtf_cpu": 1e-3 / floor_cpu,
                    "of_floor": loops["compiled"]["per_step"] / floor,
                    "of_floor_cpu": loops["compiled"]["per_step_cpu"] / floor_cpu,
                    "overhead_ratio": loops["python"]["overhead"] / m["bare"]})
    return out


def report(m: dict, log=print) -> list[dict]:
    """Print the whole benchmark; return :func:`summarise`'s figures."""
    table = summarise(m)
    log(f"{m['t_end']:g} s simulated at dt = 1 ms; medians of {m['repeats']} repeats per loop; "
        f"load average {os.getloadavg()[0]:.2f}")
    for c in table:
        log(f"\n{c['label']}:")
        for loop in ("python", "compiled"):
            x, target = c["loops"][loop], c["target"][loop]
            verdict = "" if target is None else \
                f" (target >= {target:g}x: {'met' if x['rtf'] >= target else 'MISSED'})"
            log(f"  {loop:8s} loop: real-time factor {x['rtf']:.1f}x{verdict}, by CPU time "
                f"{x['rtf_cpu']:.1f}x; repeats {', '.join(f'{v:.1f}x' for v in x['all'])}; "
                f"statuses {x['statuses']}; before ({BEFORE_COMMIT}, numba) "
                f"{BEFORE[c['label']][loop == 'compiled']}")
            log(f"    controller per step: median {1e6 * x['controller_median']:.2f} us, p99 "
                f"{1e6 * x['controller_p99']:.1f} us; deadline misses {x['misses']:.0f}; "
                f"overhead excluding the controller {1e6 * x['overhead']:.2f} us/step")
        ratio = c["loops"]["compiled"]["rtf"] / c["loops"]["python"]["rtf"]
        log(f"  compiled / python real-time factor: {ratio:.1f}x")
    log(f"\nbare FMPy loop (setReal, getReal, doStep, getReal): {1e6 * m['bare']:.2f} us/step")
    log(f"FMUPlant alone (same four calls, preallocated, bound ctypes): {1e6 * m['plant']:.2f} "
        "us/step")
    log(f"raw ctypes, the four calls only (FMI 2): {1e6 * m['raw']:.2f} us/step")
    log(f"the four calls from C (the FMU alone): {1e6 * m['fmu_c']:.2f} us/step (CPU "
        f"{1e6 * m['fmu_c_cpu']:.2f})")
    for c in table:
        log(f"Python-loop overhead / bare FMPy loop, {c['label']}: {c['overhead_ratio']:.2f} "
            f"(target <= {OVERHEAD_TARGET:g}: "
            f"{'met' if c['overhead_ratio'] <= OVERHEAD_TARGET else 'MISSED'})")
    log("\nfloor of a compiled loop (FMU alone + solver alone / R) and the compiled loop:")
    for c in table:
        same = "the run's own" if c["same"] else "NOT the run's (Psi differs)"
        log(f"  {c['label']}: solver alone median {1e6 * c['solve_median']:.1f} us/horizon over "
            f"{c['horizons']} horizons ({same}); floor {1e6 * c['floor']:.2f} us/step = "
            f"{c['floor_rtf']:.0f}x real time (by CPU time {c['floor_rtf_cpu']:.0f}x); compiled "
            f"loop {1e6 * c['loops']['compiled']['per_step']:.2f} us/step, {c['of_floor']:.2f} "
            f"x the floor (by CPU time {c['of_floor_cpu']:.2f} x)")
    return table


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--fmi", type=int, default=2, choices=(2, 3))
    ap.add_argument("--fmu", help="plant FMU (default: build the van der Pol FMU)")
    ap.add_argument("--repeats", type=int, default=5,
                    help="runs per configuration and loop; medians are reported (default 5)")
    args = ap.parse_args()
    if args.fmu:
        fmu = Path(args.fmu)
    else:
        import plant_fmu

        fmu = Path(plant_fmu.build(args.fmi))
    print(f"FMU {fmu}")
    report(measure(fmu, args.t_end, args.repeats))
    return 0


def rows(quick: bool = False) -> list:
    """The figures of ``python -m benchmarks``: each configuration's real-time factor in
    both loops (the compiled loop against the Python loop, same process, alternating),
    the Python loop's overhead against a bare FMPy loop, and the floor."""
    import plant_fmu
    from _table import Row

    m = measure(Path(plant_fmu.build(2)), 2.0 if quick else 10.0, 3 if quick else 5)
    out = []
    for c in report(m):
        py, comp = c["loops"]["python"], c["loops"]["compiled"]
        before_py, before_c = BEFORE[c["label"]]
        out.append(Row(f"{c['label']}: compiled loop", comp["rtf"], "x real time",
                       target=c["target"]["compiled"], goal=">=", baseline=py["rtf"],
                       baseline_name="Python loop", on="value", cpu=comp["rtf_cpu"],
                       before=f"{before_c} ({BEFORE_COMMIT}, 10 s)"))
        out.append(Row(f"{c['label']}: Python loop", py["rtf"], "x real time",
                       target=c["target"]["python"], goal=">=", on="value",
                       cpu=py["rtf_cpu"], before=f"{before_py} ({BEFORE_COMMIT}, 10 s)"))
        out.append(Row(f"{c['label']}: Python-loop overhead excl. controller",
                       py["overhead"] * 1e6, "us/step", target=OVERHEAD_TARGET,
                       baseline=m["bare"] * 1e6, baseline_name="bare FMPy loop"))
        out.append(Row(f"{c['label']}: floor (FMU from C + solver alone / R)", c["floor_rtf"],
                       "x real time", cpu=c["floor_rtf_cpu"]))
        out.append(Row(f"{c['label']}: compiled loop's time per step / the floor's",
                       c["of_floor"], "x", cpu=c["of_floor_cpu"]))
    out.append(Row("the FMU's four calls per step from C", m["fmu_c"] * 1e6, "us/step",
                   cpu=m["fmu_c_cpu"] * 1e6, baseline=m["bare"] * 1e6,
                   baseline_name="bare FMPy loop"))
    return out


if __name__ == "__main__":
    sys.exit(main())
