"""Microseconds per communication step of the plant FMU in this process
(``FMUPlant``) and in a child process (``IsolatedPlant``, ``plant.isolate``).

One step = ``set_input``, ``step`` 1 ms, ``outputs`` -- what the master calls.
The two plants run the built-in van der Pol FMU, alternately, ``--steps`` steps
per repeat (reset outside the timing); the medians over ``--repeats`` and their
ratio are printed. Usage::

    python benchmarks/bench_isolate.py [--steps 5000] [--repeats 9] [--fmi 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import plant_fmu  # noqa: E402
from cosim.plants.isolated import IsolatedPlant  # noqa: E402
from cosim.plants import FMUPlant  # noqa: E402

DT = 1e-3


def loop(plant, n: int) -> float:
    plant.reset(0.0)
    set_input, step, outputs = plant.set_input, plant.step, plant.outputs
    start = time.perf_counter()
    for k in range(n):
        set_input(300.0)
        step(k * DT, DT)
        outputs()
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--fmi", type=int, default=2, choices=(2, 3))
    args = ap.parse_args()
    path = plant_fmu.build(args.fmi)
    times: dict[str, list[float]] = {"in-process": [], "isolated": []}
    with FMUPlant(path) as direct, IsolatedPlant(path) as isolated:
        loop(direct, 200), loop(isolated, 200)  # warm up
        for _ in range(args.repeats):
            times["in-process"].append(loop(direct, args.steps))
            times["isolated"].append(loop(isolated, args.steps))
    us = {k: 1e6 * statistics.median(v) / args.steps for k, v in times.items()}
    print(f"FMI {args.fmi}, {args.steps} steps x {args.repeats} repeats, median us per step:")
    for k, v in us.items():
        print(f"  {k:<11} {v:8.2f} us")
    print(f"  isolated costs {us['isolated'] - us['in-process']:.2f} us more per step "
          f"({us['isolated'] / us['in-process']:.1f}x)")


if __name__ == "__main__":
    main()
