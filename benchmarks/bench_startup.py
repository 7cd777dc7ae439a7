"""Start-up of a command, and the figures (not a test; prints figures against targets).

Each figure of a warm start is the median over ``--repeats`` (at least 5)
fresh processes, alternating with its baseline, the floor every command pays:
``python -c "import numpy, scipy.linalg, fmpy"`` (the libraries a run cannot
do without), measured in the same loop; wall time, and the processes' CPU time
(user + system) beside it:

* ``fpt-cosim run --t-end 0.5 --no-plots`` (the paper run)    target <= 1.3x the floor
* ``fpt-cosim run --t-end 0.5`` (with its six figures)         target <= 4x the floor
* the six figures alone, in this process, drawn in two processes against
  drawing them in one (information);
* the libraries and FMUs a run builds after ``fpt-cosim warmup`` (target 0);
* a first run with an empty build cache (``FPT_COSIM_CACHE`` a new folder):
  the run builds the controller's core, the loop's core and the plant FMU, then
  runs 0.5 s (target <= 20 s on this machine's cores; one process per
  ``--first`` repeat, each with its own new folder).

    python benchmarks/bench_startup.py [--repeats 7] [--first 3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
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
#: Whole-process runs per warm figure, at least.
MIN_REPEATS = 5
#: Targets: a warm run, a warm run with its figures (x the floor); a first run (s).
TARGET_RUN, TARGET_FIGURES, TARGET_FIRST = 1.3, 4.0, 20.0

#: Run in a new process: a command, then the libraries and FMUs it built, as JSON.
_BUILT = """
import json, sys
from cosim.cli import main
rc = main(sys.argv[1:])
from plant_fmu.build import COMPILED
print(json.dumps([rc, COMPILED]))
"""


def _env(**extra) -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]),
        **extra)


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(argv: list[str], env: dict | None = None) -> tuple[float, float]:
    """Wall and CPU seconds of one process (and what it waited for)."""
    c, t = _children_cpu(), time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=env or _env(), check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t, _children_cpu() - c


def _run_argv(out: Path, figures: bool) -> list[str]:
    return [sys.executable, "-m", "cosim", "run", "--t-end", "0.5", "--quiet", "--out", str(out),
            *([] if figures else ["--no-plots"])]


def measure(repeats: int, out: Path) -> dict[str, dict[str, list[float]]]:
    """Wall and CPU times (s) of the floor and of the two runs, alternating."""
    cases = {"floor": [sys.executable, "-c", FLOOR],
             "run": _run_argv(out / "a", False),
             "run+figures": _run_argv(out / "b", True)}
    for argv in cases.values():  # first: page cache, fonts; the builds are cached already
        _timed(argv)
    times = {k: {"wall": [], "cpu": []} for k in cases}
    for _ in range(repeats):
        for name, argv in cases.items():
            wall, cpu = _timed(argv)
            times[name]["wall"].append(wall)
            times[name]["cpu"].append(cpu)
    return times


def first_run(out: Path, repeats: int) -> dict:
    """A run with an empty build cache, ``repeats`` times (each a new cache folder):
    wall and CPU times (s) and what each built into its cache."""
    wall, cpu, built = [], [], []
    for i in range(repeats):
        cache = out / f"cache-{i}"
        cache.mkdir()
        w, c = _timed(_run_argv(out / f"first-{i}", False), _env(FPT_COSIM_CACHE=str(cache)))
        wall.append(w)
        cpu.append(c)
        built.append(sorted(p.name.split("-")[0] for p in cache.iterdir() if p.is_file()))
    return {"wall": wall, "cpu": cpu, "built": built}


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


def built_after_warmup(out: Path) -> list[str]:
    """The libraries and FMUs a run builds right after ``fpt-cosim warmup``."""
    subprocess.run([sys.executable, "-m", "cosim", "warmup", "--quiet"], cwd=ROOT, env=_env(),
                   check=True)
    r = subprocess.run([sys.executable, "-c", _BUILT, "run", "--t-end", "0.5", "--no-plots",
                        "--quiet", "--out", str(out / "c")], cwd=ROOT, env=_env(), check=True,
                       capture_output=True, text=True)
    _rc, built = json.loads(r.stdout.strip().splitlines()[-1])
    return built


def rows(quick: bool = False, repeats: int | None = None, first: int | None = None) -> list[Row]:
    repeats = max(MIN_REPEATS, repeats or (MIN_REPEATS if quick else 7))
    first = first or (1 if quick else 3)
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        out = Path(tmp)
        built = built_after_warmup(out)
        times = measure(repeats, out)
        one, two = figures(out / "a", repeats)
        cold = first_run(out, first)
    med = {k: {c: statistics.median(v[c]) for c in ("wall", "cpu")} for k, v in times.items()}
    floor = med["floor"]
    cores = os.cpu_count()
    what = ", ".join(dict.fromkeys(n for b in cold["built"] for n in b))
    return [
        Row(f"floor: python -c '{FLOOR}'", floor["wall"], "s", cpu=floor["cpu"],
            note=f"median of {repeats}"),
        Row("paper run 0.5 s, --no-plots (new process)", med["run"]["wall"], "s",
            target=TARGET_RUN, baseline=floor["wall"], baseline_name="floor",
            cpu=med["run"]["cpu"], note=f"median of {repeats}, alternating with the floor"),
        Row("paper run 0.5 s with its figures (new process)", med["run+figures"]["wall"], "s",
            target=TARGET_FIGURES, baseline=floor["wall"], baseline_name="floor",
            cpu=med["run+figures"]["cpu"], note=f"median of {repeats}"),
        Row("six figures, two processes", two, "s", baseline=one,
            baseline_name="one process", note="in this process, matplotlib imported"),
        Row("libraries and FMUs built by a run after warmup", len(built), "builds", target=0,
            on="value", note=", ".join(built)),
        Row(f"first run 0.5 s, empty build cache ({cores} cores)",
            statistics.median(cold["wall"]), "s", target=TARGET_FIRST, on="value",
            cpu=statistics.median(cold["cpu"]), baseline=floor["wall"], baseline_name="floor",
            note=f"median of {first}; built {what}"),
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help=f"at least {MIN_REPEATS}")
    ap.add_argument("--first", type=int, default=3, help="first runs with an empty cache")
    ap.add_argument("--quick", action="store_true", help=f"{MIN_REPEATS} repeats, one first run")
    args = ap.parse_args(argv)
    print(f"{os.cpu_count()} cores; load average before: "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    table = rows(args.quick, None if args.quick else args.repeats,
                 None if args.quick else args.first)
    for r in table:
        r.group = "startup"
    print(format_table(table))
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
