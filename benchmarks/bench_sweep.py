"""Sweep throughput and scheduling overhead (not a test; prints figures).

A sweep of ``--runs`` (default 64) scenarios of ``--t-end`` (default 1 s)
against the built-in plant FMU, with 1 and 2 workers on the local process pool
and on a ``dask.distributed.LocalCluster`` (started before timing, its workers
warmed up by a short sweep, as an existing cluster would be). The
configurations are interleaved and repeated (``--repeat``) because the
machine may be shared: each figure is the median over the repeats, with the
fastest in brackets.

- runs/s: runs / sweep wall time (in the calling process, from the first task
  submitted to the last record written);
- speed-up: runs/s with 2 workers / runs/s with 1 worker;
- overhead per run: (workers x wall time - sum of task times) / runs, the
  worker time not spent in runs; for 1 worker exactly "the sweep's wall time
  minus the sum of the run times, divided by runs". Task time is the run's
  whole time on the worker (plant reset, master, run folder files);
- CPU per run: CPU time of the worker process per run; when it stays the same
  with 2 workers while the task time grows, the workers waited for a CPU
  (other load on the machine), not for each other.

- floor: the same runs one after another in this process through the worker's
  own function, no pool (median CPU per run, and the compiled loop's part):
  the most one worker can give, whatever the pool and the driver do.

Targets: 1 worker >= 100 runs/s of 1 s runs; 2 workers >= 1.85x the throughput
of 1; overhead < 50 ms/run. ``--keep`` sets the runs' ``[sweep] keep``.
Finally the whole command (``python -m cosim sweep``, fresh process) is timed.

What bounds the figures (the 2-core development machine, measured in one
process with the floor above): a 1 s run's compiled loop alone is 5.1-5.3 ms
(about 190 runs/s); the whole run with ``keep = ["run.json"]`` 7.7-8 ms of CPU
(about 125-130 runs/s: setup, metrics, run.json), with every file 19-21 ms
(about 50 runs/s: steps.csv's 15 000 numbers formatted as %.17g take about 5
ms, the compressed npz about 5 ms). A 1-worker sweep adds the pool's start
(the first result after about 60-90 ms: the worker forked from the warmed fork
server, its plant FMU instantiated, its first group of runs) and 0.3-0.5 ms per
run of the driver's CPU. So 100 runs/s per worker is reachable only with ``keep = ["run.json"]``
or no folders, and on an otherwise idle machine; every file needs faster
number formatting than Python's. Two workers on two cores share them with the
driver (local pool: 0.3-0.5 ms of CPU per run; a LocalCluster's client and
scheduler about 2.5 ms per run with runs sent four per task), and any other
load on the machine comes out of the workers' share: the speed-up is only
meaningful when ``cpu ms`` stays close to ``task ms``.

    python benchmarks/bench_sweep.py [--runs 64] [--t-end 1.0] [--repeat 3]
                                     [--summary-only] [--keep FILES] [--no-dask]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from cosim.sweep import load_sweep, run_sweep  # noqa: E402


def sweep_file(folder: Path, runs: int, t_end: float, keep: str | None = None) -> Path:
    path = folder / f"bench-{runs}x{t_end}{'-' + keep.replace(',', '-') if keep else ''}.toml"
    keep_line = "" if keep is None else "keep = " + (
        f'"{keep}"' if keep in ("all", "none") else str(keep.split(",")).replace("'", '"'))
    path.write_text(f"""
[timing]
t_end = {t_end}

[sweep]
seed = 1
{keep_line}

[sweep.random]
samples = {runs}
"fpt.a_opt" = {{ log_uniform = [-1e-2, -1e-3] }}
""")
    return path


def _self_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def measure(sweep, out: Path, *, workers: int, scheduler=None, summary_only: bool) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    cpu0 = _self_cpu()
    outcome = run_sweep(sweep, out, workers=workers, scheduler=scheduler,
                        summary_only=summary_only, progress=False)
    driver_cpu = _self_cpu() - cpu0
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(records) == len(sweep.runs), "every run recorded once"
    n = len(records)
    task = sum(r["task_time"] for r in records)
    shutil.rmtree(out, ignore_errors=True)
    return {
        "wall": outcome.wall_time,
        "runs_per_s": n / outcome.wall_time,
        "overhead_ms": 1e3 * (workers * outcome.wall_time - task) / n,
        "task_ms": 1e3 * task / n,
        "cpu_ms": 1e3 * sum(r["task_cpu"] for r in records) / n,
        "loop_ms": 1e3 * sum(r["summary"].get("wall_time", 0.0) for r in records) / n,
        "driver_cpu_ms": 1e3 * driver_cpu / n,
        "failed": sum(r["status"] != "ok" for r in records),
    }


def summarise(results: list[dict]) -> dict:
    out = {k: statistics.median(r[k] for r in results) for k in results[0]}
    out["best_runs_per_s"] = max(r["runs_per_s"] for r in results)
    out["best_overhead_ms"] = min(r["overhead_ms"] for r in results)
    return out


TARGET_RUNS_PER_S = 100.0
TARGET_SPEEDUP = 1.85


def measure_floor(sweep, folder: Path, runs: int = 32) -> dict:
    """What one run costs with no pool, no driver and no other process: the
    sweep's first ``runs`` runs one after another in this process through the
    worker's own function (warm: two runs first), each writing its folder as a
    local worker does. ``run_ms`` is the median CPU time per run (the whole
    task: plant reset, master, files), ``loop_ms`` the median of the compiled
    loop's wall time alone; 1000 / each is the most runs/s one worker can give."""
    import dataclasses

    from cosim.sweep import worker
    from cosim.sweep.runner import _resolve_tasks

    tasks, fmus = _resolve_tasks(sweep, keep_files=True)
    worker.install_fmus(fmus)
    tasks = [dataclasses.replace(t, stage_dir=str(folder / f"run{i}"))
             for i, t in enumerate(tasks[:runs])]
    for task in tasks[:2]:
        worker.execute(task)
    cpu, loop = [], []
    for task in tasks:
        record, _ = worker.execute(task)
        cpu.append(record["task_cpu"])
        loop.append(record["summary"].get("wall_time", float("nan")))
    shutil.rmtree(folder, ignore_errors=True)
    return {"run_ms": 1e3 * statistics.median(cpu), "loop_ms": 1e3 * statistics.median(loop)}


def measure_all(runs: int, t_end: float, repeat: int, *, summary_only: bool = False,
                dask: bool = True, keep: str | None = None, log=print) -> dict:
    """The medians of every configuration: ``{(kind, workers): summary}``."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        sweep = load_sweep(sweep_file(tmp, runs, t_end, keep))
        log(f"{runs} runs of {t_end} s, {os.cpu_count()} cores, "
            f"{'summary only' if summary_only else 'keep = ' + (keep or 'all')}, median of "
            f"{repeat} [best]; load average before: "
            f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")

        # first: builds or loads the FMU and the compiled core, starts the
        # local pool's fork server (which a sweep command does once)
        (tmp / "w").mkdir()
        t = time.perf_counter()
        run_sweep(load_sweep(sweep_file(tmp / "w", 1, 0.05)), tmp / "warm", workers=1,
                  progress=False)
        log(f"first sweep of this process (fork server start and warm-up): "
            f"{time.perf_counter() - t:.2f} s")

        configs: dict = {}
        clusters = {}
        clients = {}
        try:
            if dask:
                from distributed import Client, LocalCluster

                for workers in (1, 2):
                    clusters[workers] = LocalCluster(n_workers=workers, threads_per_worker=1,
                                                     processes=True, dashboard_address=":0")
                    clients[workers] = Client(clusters[workers])
                    run_sweep(load_sweep(sweep_file(tmp / "w", 2 * workers, 0.05)),
                              tmp / f"warm-dask{workers}", scheduler=clients[workers],
                              progress=False)
            for i in range(repeat):
                for workers in (1, 2):
                    configs.setdefault(("local pool", workers), []).append(measure(
                        sweep, tmp / "m", workers=workers, summary_only=summary_only))
                    if workers in clients:
                        configs.setdefault(("LocalCluster", workers), []).append(measure(
                            sweep, tmp / "m", workers=workers, scheduler=clients[workers],
                            summary_only=summary_only))
        finally:
            for c in clients.values():
                c.close()
            for c in clusters.values():
                c.close()
        table = {key: summarise(v) for key, v in configs.items()}
        table["floor"] = measure_floor(sweep, tmp / "floor")
        return table
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def rows(quick: bool = False) -> list:
    """Runs/s per worker (1 s runs) with every file and with ``keep = ["run.json"]``, and
    the 2-worker speed-up, on the local pool and on Dask."""
    from _table import Row

    try:
        import distributed  # noqa: F401
        dask = True
    except ImportError:
        dask = False
    runs, repeat = (16, 1) if quick else (64, 3)
    out = []
    for keep in (None, "run.json"):
        table = measure_all(runs, 1.0, repeat, dask=dask, keep=keep, log=lambda m: None)
        what = "all files" if keep is None else f'keep = ["{keep}"]'
        for kind in ("local pool", "LocalCluster"):
            if (kind, 1) not in table:
                continue
            one, two = table[kind, 1], table[kind, 2]
            note = (f"median of {repeat}, {runs} runs of 1 s; CPU {one['cpu_ms']:.1f} ms/run, "
                    f"loop {one['loop_ms']:.1f} ms/run")
            out.append(Row(f"{kind}, 1 worker, {what}", one["runs_per_s"], "runs/s",
                           target=TARGET_RUNS_PER_S, goal=">=", on="value", note=note))
            out.append(Row(f"{kind}, 2 workers vs 1, {what}", two["runs_per_s"], "runs/s",
                           target=TARGET_SPEEDUP, goal=">=", baseline=one["runs_per_s"],
                           baseline_name="1 worker",
                           note=f"median of {repeat}; 2 workers: CPU {two['cpu_ms']:.1f} of "
                                f"task {two['task_ms']:.1f} ms/run (less CPU than task time: "
                                "the workers waited for a core)"))
        floor = table["floor"]
        out.append(Row(f"one run in-process, no pool (the floor), {what}",
                       1e3 / floor["run_ms"], "runs/s",
                       note=f"median CPU {floor['run_ms']:.1f} ms/run, of which the compiled "
                            f"loop {floor['loop_ms']:.1f} ms (alone: "
                            f"{1e3 / floor['loop_ms']:.0f} runs/s)"))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--summary-only", action="store_true",
                    help="no run folders (less data sent back and written)")
    ap.add_argument("--keep", metavar="FILES",
                    help='[sweep] keep of the runs: "all", "none" or file names, comma-separated')
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()

    table = measure_all(args.runs, args.t_end, args.repeat, summary_only=args.summary_only,
                        dask=not args.no_dask, keep=args.keep)
    print()
    print(f"{'':13s} {'workers':>7s} {'runs/s':>15s} {'overhead ms/run':>17s} "
          f"{'task ms':>8s} {'cpu ms':>7s} {'loop ms':>8s} {'driver cpu ms':>13s} failed")
    floor = table.pop("floor")
    for (kind, workers), r in table.items():
        print(f"{kind:13s} {workers:7d} {r['runs_per_s']:7.2f} [{r['best_runs_per_s']:5.2f}] "
              f"{r['overhead_ms']:8.1f} [{r['best_overhead_ms']:5.1f}] {r['task_ms']:8.1f} "
              f"{r['cpu_ms']:7.1f} {r['loop_ms']:8.1f} {r['driver_cpu_ms']:13.1f} "
              f"{r['failed']:6.0f}")
    print()
    for kind in ("local pool", "LocalCluster"):
        if (kind, 1) in table and (kind, 2) in table:
            one, two = table[kind, 1], table[kind, 2]
            speedup = two["runs_per_s"] / one["runs_per_s"]
            best = two["best_runs_per_s"] / one["best_runs_per_s"]
            worst = max(one["overhead_ms"], two["overhead_ms"])
            print(f"{kind:13s} speed-up 2 vs 1 worker: {speedup:.2f}x median, {best:.2f}x best "
                  f"(target >= {TARGET_SPEEDUP}x); 1 worker {one['runs_per_s']:.1f} runs/s "
                  f"(target >= {TARGET_RUNS_PER_S:g}); overhead per run <= {worst:.1f} ms "
                  "(target < 50 ms)")

    print(f"floor: one run in this process, no pool: {floor['run_ms']:.1f} ms CPU "
          f"({1e3 / floor['run_ms']:.0f} runs/s), of which the compiled loop "
          f"{floor['loop_ms']:.1f} ms ({1e3 / floor['loop_ms']:.0f} runs/s)")

    # what a user sees: the whole command, in a fresh process
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-cli-"))
    path = sweep_file(tmp, args.runs, args.t_end, args.keep)
    print()
    for workers in (1, 2):
        out = tmp / f"cli{workers}"
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "cosim", "sweep", str(path), "--out", str(out),
                        "--jobs", str(workers), "--quiet"]
                       + (["--summary-only"] if args.summary_only else []),
                       cwd=ROOT, check=False, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t
        print(f"whole command, {workers} worker(s): {wall:6.2f} s, {args.runs / wall:6.2f} "
              "runs/s (process start, imports, fork server and warm-up included)")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
