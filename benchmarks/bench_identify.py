"""Wall time of ``fpt-cosim identify`` on the built-in van der Pol FMU (FMI 2).

One identify = the probe and 4 experiments over a 20 s excitation (22000 FMU
steps), the choice of terms, the validation free run, and writing the model and scenario (no
figure). The median over ``--repeats`` runs is printed with the target.
Usage::

    python benchmarks/bench_identify.py [--repeats 5] [--duration 20]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import plant_fmu  # noqa: E402
from cosim.identify import identify  # noqa: E402

TARGET = 2.0


def measure(repeats: int, duration: float) -> list[float]:
    with tempfile.TemporaryDirectory() as tmp:
        fmu = plant_fmu.build(2, tmp)
        times = []
        for i in range(repeats):
            t = time.perf_counter()
            identify(fmu, {"u": "u", "x": "x", "v": "v", "a": "a"}, out=Path(tmp) / f"i{i}.toml",
                     u_range=(-400.0, 400.0), duration=duration, plot=False)
            times.append(time.perf_counter() - t)
    return times


def rows(quick: bool = False) -> list:
    from _table import Row

    repeats = 2 if quick else 5
    times = measure(repeats, 20.0)
    return [Row("identify, built-in FMU, 20 s excitation", statistics.median(times), "s",
                target=TARGET, on="value", note=f"median of {repeats}")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    times = measure(args.repeats, args.duration)
    med = statistics.median(times)
    print(f"identify, built-in FMU, {args.duration:g} s excitation: median {med:.3f} s over "
          f"{args.repeats} runs (min {min(times):.3f} s); target <= {TARGET:g} s: "
          f"{'met' if med <= TARGET else 'NOT met'}")


if __name__ == "__main__":
    main()
