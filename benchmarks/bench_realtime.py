"""Benchmark of the master's real-time pacing (not a test; prints figures against targets).

    python benchmarks/bench_realtime.py [--t-end 5] [--factor 1] [--repeats 2] [--fmi 2]

The paper scenario against the built-in plant FMU, paced with ``master.realtime
= FACTOR``: the wall time of the step loop against the schedule's
``t_end / FACTOR`` (target: within 1 %), and the lateness of the steps' starts
(median, p99, max) and the steps that started after their slot. Each repeat
runs the pacing as the master does (sleep, then poll the clock for the last
``Pacer.SPIN`` = 100 us) and with sleep alone (``Pacer.SPIN = 0``), alternately
in this process, so both see the same load; the load average is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.master import Pacer, run  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402


def paced_run(t_end: float, factor: float, fmi: int, spin: float) -> dict:
    """The summary of one paced run with ``Pacer.SPIN = spin``."""
    saved = Pacer.SPIN
    Pacer.SPIN = spin
    try:
        s = load_scenario(None, [f"timing.t_end={t_end}", f"master.realtime={factor}",
                                 f"plant.fmi_version={fmi}", "output.progress=off"])
        r = run(s)
    finally:
        Pacer.SPIN = saved
    if not r.ok:
        raise SystemExit(f"the run failed: {r.message}")
    return r.summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=5.0)
    ap.add_argument("--factor", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--fmi", type=int, default=2)
    a = ap.parse_args()
    paced_run(0.01, a.factor, a.fmi, Pacer.SPIN)  # builds or loads the FMU and the core
    schedule = a.t_end / a.factor
    print(f"paper scenario, {a.t_end:g} s simulated at {a.factor:g}x real time: schedule "
          f"{schedule:.3f} s; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'pacing':<22}{'wall s':>9}{'error':>9}{'median us':>11}{'p99 us':>10}"
          f"{'max us':>10}{'missed':>8}")
    for rep in range(a.repeats):
        for label, spin in ((f"sleep + poll {1e6 * Pacer.SPIN:g} us", Pacer.SPIN),
                            ("sleep alone", 0.0)):
            m = paced_run(a.t_end, a.factor, a.fmi, spin)
            err = (m["wall_time"] - schedule) / schedule
            print(f"{label:<22}{m['wall_time']:9.4f}{100 * err:8.3f}%"
                  f"{1e6 * m['lateness_median']:11.1f}{1e6 * m['lateness_p99']:10.1f}"
                  f"{1e6 * m['lateness_max']:10.1f}{m['realtime_misses']:8d}")
    print("target: wall time within 1 % of the schedule")


if __name__ == "__main__":
    main()
