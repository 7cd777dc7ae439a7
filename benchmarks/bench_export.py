"""The exported controller FMU: its step against the compiled master loop's
controller step, which is the same C (the core's fptc_tick).

``python benchmarks/bench_export.py [--steps N] [--repeats N]``

The controller FMU (FMI 2.0) is driven with the positions, velocities and
accelerations of a paper run made by the compiled loop (set x, v; get u; set
a; doStep), once through FMPy's API and once through the same four calls as
bare ctypes functions of the FMU's library, each step timed; against
``controller_time`` of that compiled run (the controller's step timed inside
C). Each step's fastest of ``--repeats`` (the three alternate), then medians
over the re-planning steps (every 8th) and over the others, and the means over
all steps. What the FMU adds on a re-planning step is the
crossing from Python into C and FMI's bookkeeping (target: the bare calls
within 1.5x of the compiled loop's re-planning step); on the other steps the
tracker's arithmetic is far below the cost of the calls.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def measure_fmu_step(steps: int = 5000, repeats: int = 3) -> dict[str, float]:
    """Seconds per step, medians over the re-planning steps (``*_replan``, every
    8th) and over the others, and means over all (``*_mean``): the controller FMU
    through FMPy and through bare FMI calls, and the compiled loop's
    ``controller_time`` on the same run; each step's fastest of ``repeats`` (the
    compiled run and the FMU's two paths alternate). ``u_differs``: the steps where
    a path's force is not the compiled run's, bit for bit."""
    from cosim.export.controller import export_controller
    from cosim.master import run
    from cosim.scenario import load_scenario

    s = load_scenario(None, [f"timing.t_end={steps * 1e-3}", "output.progress=off",
                             "output.plots=false", "master.loop=compiled"])
    R = s.horizon.replan_every
    best = {name: np.full(steps, np.inf) for name in ("compiled", "fmpy", "raw")}
    differs = 0
    with tempfile.TemporaryDirectory() as tmp:
        fmu = _ControllerFMU(export_controller(s, Path(tmp) / "c.fmu", 2), tmp)
        try:
            for _ in range(repeats):
                ref = run(s)
                best["compiled"] = np.minimum(best["compiled"], ref.steps["controller_time"])
                for path in ("fmpy", "raw"):
                    times, u = fmu.drive(path, ref.steps["x"], ref.steps["xd"], ref.steps["xdd"])
                    best[path] = np.minimum(best[path], times)
                    differs += int(np.sum(u != ref.steps["u"]))
        finally:
            fmu.close()
    replan = np.zeros(steps, dtype=bool)
    replan[::R] = True
    out: dict[str, float] = {"u_differs": differs}
    for name, times in best.items():
        out[name + "_replan"] = float(np.median(times[replan]))
        out[name] = float(np.median(times[~replan]))
        out[name + "_mean"] = float(np.mean(times))
    return out


class _ControllerFMU:
    """The controller FMU loaded by FMPy (FMI 2.0), driven step by step from recorded
    plant signals along one of two paths: FMPy's API, or bare FMI calls."""

    def __init__(self, path, tmp) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(path))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), Path(tmp) / "x"),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
        self.fmu.instantiate()
        vr = {v.name: v.valueReference for v in md.modelVariables}
        self.xv, self.uv, self.av = [vr["x"], vr["v"]], [vr["u"]], [vr["a"]]
        self.raw = _raw_calls(self.fmu)

    def drive(self, path: str, x, v, a) -> tuple[np.ndarray, np.ndarray]:
        """Per step: the seconds of set x, v; get u; set a; doStep, and the force u."""
        fmu, raw, comp = self.fmu, self.raw, self.fmu.component
        xv, uv, av = self.xv, self.uv, self.av
        xv_c, uv_c, av_c = ((ctypes.c_uint * len(r))(*r) for r in (xv, uv, av))
        b2, b1 = (ctypes.c_double * 2)(), (ctypes.c_double * 1)()
        fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        clock = time.perf_counter
        n = len(x)
        times, u = np.zeros(n), np.zeros(n)
        for k in range(n):
            t = clock()
            if path == "fmpy":
                fmu.setReal(xv, [x[k], v[k]])
                u[k] = fmu.getReal(uv)[0]
                fmu.setReal(av, [a[k]])
                fmu.doStep(k * 1e-3, 1e-3)
            else:
                b2[0], b2[1] = x[k], v[k]
                raw.set(comp, xv_c, 2, b2)
                raw.get(comp, uv_c, 1, b1)
                u[k] = b1[0]
                b1[0] = a[k]
                raw.set(comp, av_c, 1, b1)
                raw.step(comp, k * 1e-3, 1e-3, 1)
            times[k] = clock() - t
        return times, u

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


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


#: The ratio FMU re-planning step (bare calls) / compiled loop's that passes.
TARGET = 1.5


def rows(quick: bool = False) -> list:
    from _table import Row

    step = measure_fmu_step(1000 if quick else 5000, 2 if quick else 3)
    base, name = step["compiled_replan"] * 1e6, "compiled loop's controller_time"
    return [
        Row("controller FMU re-planning step, bare FMI calls", step["raw_replan"] * 1e6, "us",
            target=TARGET, baseline=base, baseline_name=name,
            note=f"{step['u_differs']} steps with a force other than the run's"),
        Row("controller FMU re-planning step, FMPy", step["fmpy_replan"] * 1e6, "us",
            baseline=base, baseline_name=name),
        Row("controller FMU other steps, bare FMI calls", step["raw"] * 1e6, "us",
            baseline=step["compiled"] * 1e6, baseline_name=name),
        Row("controller FMU other steps, FMPy", step["fmpy"] * 1e6, "us",
            baseline=step["compiled"] * 1e6, baseline_name=name),
        Row("controller FMU per step (mean), FMPy", step["fmpy_mean"] * 1e6, "us",
            baseline=step["compiled_mean"] * 1e6, baseline_name=name + " (mean)"),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3, help="each step's fastest is kept")
    args = parser.parse_args(argv)
    step = measure_fmu_step(args.steps, args.repeats)
    print(f"per step over a {args.steps * 1e-3:g} s paper run, each step's fastest of "
          f"{args.repeats} (medians: re-planning steps, other steps; mean of all); load average "
          f"{os.getloadavg()[0]:.2f}")
    for name, label in (("fmpy", "controller FMU through FMPy"),
                        ("raw", "controller FMU, bare FMI calls"),
                        ("compiled", "compiled loop's controller_time")):
        print(f"  {label:<34} {step[name + '_replan'] * 1e6:8.2f} us  {step[name] * 1e6:8.2f} us"
              f"  {step[name + '_mean'] * 1e6:8.2f} us")
    print(f"steps where the FMU's force is not the compiled run's (both paths): "
          f"{step['u_differs']}")
    ratio = step["raw_replan"] / step["compiled_replan"]
    print(f"re-planning step, bare FMI calls / compiled loop: {ratio:.2f} (target <= {TARGET:g}: "
          f"{'met' if ratio <= TARGET else 'MISSED'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
