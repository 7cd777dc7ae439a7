"""Benchmark of the co-simulation master (not a test; prints figures against targets).

    python benchmarks/bench_master.py [--t-end 10] [--fmi 2] [--fmu PATH] [--repeats 3]

Each configuration runs ``--repeats`` times and the fastest run is reported
(the machine may be shared; all repeats' real-time factors are printed too).

For the paper scenario over ``--t-end`` simulated seconds against the plant FMU
(FPT, G = 10, 100 iterations per horizon):

1. whole-run wall time and real-time factor, re-planning every 8 steps (target
   >= 50x real time) and every step (target >= 10x);
2. the master's per-step overhead excluding the controller: loop wall time minus
   the controller's own measured compute time, per step;
3. the same FMU stepped in a bare FMPy loop in this process (FMU2Slave /
   FMU3Slave's setReal/getReal/doStep, the same four calls per step the master
   makes), FMUPlant alone, and the raw ctypes cost of those four calls with
   preallocated arrays; the ratio master overhead / bare loop (target <= 1.5).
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
from cosim.plant import FMUPlant  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402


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
    print(f"FMU {fmu} ; {args.t_end:g} s simulated at dt = 1 ms")
    base = ["plant.fmu=" + str(fmu), f"timing.t_end={args.t_end}", "output.progress=off"]

    # warm-up (JIT compilation of the controller's kernels, library loading)
    run(load_scenario(None, base + ["timing.t_end=0.05"]))

    rows = []
    for R, target in ((8, 50.0), (1, 10.0)):
        runs = [run(load_scenario(None, base + [f"horizon.replan_every={R}"]))
                for _ in range(args.repeats)]
        runs.sort(key=lambda r: r.summary["wall_time"])
        r = runs[0]  # the least disturbed of the repeats
        m = r.summary
        n = m["n_steps"]
        overhead = (m["wall_time"] - float(r.steps["controller_time"].sum())) / n
        rows.append((R, r, overhead))
        rtfs = sorted(x.summary["real_time_factor"] for x in runs)
        print(f"\nre-plan every {R} step(s): status {r.status}")
        print(f"  wall time {m['wall_time']:.3f} s, real-time factor {m['real_time_factor']:.1f}x "
              f"(target >= {target:g}x: {'met' if m['real_time_factor'] >= target else 'MISSED'}); "
              f"all {args.repeats} repeats: {', '.join(f'{x:.1f}x' for x in rtfs)}")
        print(f"  controller time per step: median {1e6 * m['controller_time_median']:.1f} us, "
              f"p99 {1e6 * m['controller_time_p99']:.1f} us, max "
              f"{1e6 * m['controller_time_max']:.1f} us; deadline misses {m['deadline_misses']}"
              f" of {n}; solve median {1e6 * m['solve_time_median']:.1f} us")
        print(f"  master overhead excluding the controller: {1e6 * overhead:.2f} us/step")

    n = int(round(args.t_end / 1e-3))
    bare = min(bare_fmpy_loop(fmu, n) for _ in range(args.repeats))
    plant = min(plant_loop(fmu, n) for _ in range(args.repeats))
    raw = min(raw_ctypes_loop(fmu, n) for _ in range(args.repeats))

    print(f"\nbare FMPy loop (setReal, getReal, doStep, getReal): {1e6 * bare:.2f} us/step")
    print(f"FMUPlant alone (same four calls, preallocated, bound ctypes): {1e6 * plant:.2f} us/step")
    print(f"raw ctypes, the four calls only (FMI 2): {1e6 * raw:.2f} us/step")
    for R, _, overhead in rows:
        ratio = overhead / bare
        print(f"master overhead / bare FMPy loop, re-plan every {R}: {ratio:.2f} "
              f"(target <= 1.5: {'met' if ratio <= 1.5 else 'MISSED'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
