"""Start-up of a command, and the figures (not a test; prints figures against targets).

Each figure is the median wall time of a fresh process over ``--repeats``,
interleaved with its baseline, the floor every command pays:
``python -c "import numpy, scipy.linalg, fmpy"`` (the libraries a run cannot
do without), measured in the same loop:

* ``fpt-cosim run --t-end 0.5 --no-plots`` (the paper run)    target <= 2x the floor
* ``fpt-cosim run --t-end 0.5`` (with its six figures)         target <= 4x the floor
* the six figures alone, in this process, drawn in two processes against
  drawing them in one (information);
* kernels a run compiles after ``fpt-cosim warmup`` (target 0).

    python benchmarks/bench_startup.py [--repeats 7] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _table import Row, format_table  # noqa: E402

FLOOR = "import numpy, scipy.linalg, fmpy"

#: Run in a new process: a command, then the kernels it loaded and compiled, as JSON.
_COUNTS = """
import json, sys
from cosim.cli import main
rc = main(sys.argv[1:])
from cosim.cli.warmup import compile_counts
print(json.dumps([rc, *compile_counts()]))
"""


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))


def _wall(argv: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=_env(), check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def measure(repeats: int, out: Path) -> dict[str, list[float]]:
    """Wall times (s) of the floor and of the two runs, interleaved."""
    py = sys.executable
    cases = {
        "floor": [py, "-c", FLOOR],
        "run": [py, "-m", "cosim", "run", "--t-end", "0.5", "--no-plots", "--quiet",
                "--out", str(out / "a")],
        "run+figures": [py, "-m", "cosim", "run", "--t-end", "0.5", "--quiet",
                        "--out", str(out / "b")],
    }
    for argv in cases.values():  # first: FMU build, page cache, numba's cache files
        _wall(argv)
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(repeats):
        for name, argv in cases.items():
            times[name].append(_wall(argv))
    return times


def figures(folder: Path, repeats: int) -> tuple[float, float]:
    """Median seconds of the six figures of the run in ``folder``: in one process, in two."""
    from cosim.plots import plot_run
    from cosim.results import load_run

    data = load_run(folder)
    plot_run(data, folder / "warm", jobs=1)   # imports matplotlib, fills its font caches
    one, two = [], []
    for _ in range(repeats):
        for jobs, into in ((1, one), (2, two)):
            t = time.perf_counter()
            plot_run(data, folder / f"j{jobs}", jobs=jobs)
            into.append(time.perf_counter() - t)
    return statistics.median(one), statistics.median(two)


def compiled_after_warmup(out: Path) -> tuple[int, int]:
    subprocess.run([sys.executable, "-m", "cosim", "warmup", "--quiet"], cwd=ROOT, env=_env(),
                   check=True)
    r = subprocess.run([sys.executable, "-c", _COUNTS, "run", "--t-end", "0.5", "--no-plots",
                        "--quiet", "--out", str(out / "c")], cwd=ROOT, env=_env(), check=True,
                       capture_output=True, text=True)
    _rc, loaded, compiled = json.loads(r.stdout.strip().splitlines()[-1])
    return loaded, compiled


def rows(quick: bool = False, repeats: int | None = None) -> list[Row]:
    repeats = repeats or (3 if quick else 7)
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        out = Path(tmp)
        loaded, compiled = compiled_after_warmup(out)
        times = measure(repeats, out)
        one, two = figures(out / "a", repeats)
    floor = statistics.median(times["floor"])
    run = statistics.median(times["run"])
    both = statistics.median(times["run+figures"])
    name = f"python -c '{FLOOR}'"
    return [
        Row("floor: " + name, floor, "s", note=f"median of {repeats}"),
        Row("paper run 0.5 s, --no-plots (new process)", run, "s", target=2.0, baseline=floor,
            baseline_name="floor", note=f"median of {repeats}, interleaved with the floor"),
        Row("paper run 0.5 s with its figures (new process)", both, "s", target=4.0,
            baseline=floor, baseline_name="floor", note=f"median of {repeats}"),
        Row("six figures, two processes", two, "s", baseline=one,
            baseline_name="one process", note="in this process, matplotlib imported"),
        Row("kernels compiled by a run after warmup", compiled, "signatures", target=0,
            on="value", note=f"{loaded} loaded from numba's cache"),
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="3 repeats")
    args = ap.parse_args(argv)
    print(f"{os.cpu_count()} cores; load average before: "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    table = rows(args.quick, None if args.quick else args.repeats)
    for r in table:
        r.group = "startup"
    print(format_table(table))
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
