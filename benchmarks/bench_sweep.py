"""Sweep throughput and scheduling overhead (not a test; prints figures).

A sweep of ``--runs`` (default 64) scenarios of ``--t-end`` (default 1 s)
against the built-in plant FMU, run with 1 and 2 workers on the local process
pool and on a ``dask.distributed.LocalCluster`` (started before timing; its
workers are warmed up with one run each, as an existing cluster would be).

Figures per configuration:

- runs/s: runs / sweep wall time;
- speed-up of 2 workers over 1;
- overhead per run: (workers x wall time - sum of task times) / runs, the
  worker time not spent running scenarios (for 1 worker this is the sweep's
  wall time minus the sum of the run times, divided by runs); task time is
  the whole run on the worker (plant reset, master, run folder files);
- setup per run: task time minus the master loop's own wall time (nominal
  trajectory, controller set-up, files), for information.

Targets (issue 6): 2 workers >= 1.8x the throughput of 1; overhead < 50 ms/run.

    python benchmarks/bench_sweep.py [--runs 64] [--t-end 1.0] [--summary-only]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.sweep import load_sweep, run_sweep  # noqa: E402


def sweep_file(folder: Path, runs: int, t_end: float) -> Path:
    path = folder / f"bench-{runs}x{t_end}.toml"
    path.write_text(f"""
[timing]
t_end = {t_end}

[sweep]
seed = 1

[sweep.random]
samples = {runs}
"horizon.a_opt" = {{ log_uniform = [-1e-2, -1e-3] }}
""")
    return path


def measure(sweep, out: Path, *, workers: int, scheduler=None, summary_only: bool) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    outcome = run_sweep(sweep, out, workers=workers, scheduler=scheduler,
                        summary_only=summary_only, progress=False)
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(records) == len(sweep.runs), "every run recorded once"
    failed = sum(r["status"] != "ok" for r in records)
    task = sum(r["task_time"] for r in records)
    loop = sum(r["summary"].get("wall_time", 0.0) for r in records)
    n = len(records)
    return {
        "workers": workers,
        "wall": outcome.wall_time,
        "runs_per_s": n / outcome.wall_time,
        "overhead_ms": 1e3 * (workers * outcome.wall_time - task) / n,
        "setup_ms": 1e3 * (task - loop) / n,
        "mean_task_s": task / n,
        "failed": failed,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--summary-only", action="store_true",
                    help="no run folders (less data shipped back)")
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    sweep = load_sweep(sweep_file(tmp, args.runs, args.t_end))
    rows = []
    print(f"{args.runs} runs of {args.t_end} s, {os.cpu_count()} cores, "
          f"{'summary only' if args.summary_only else 'with run folders'}")

    # one run in this process first: builds the FMU and fills caches on disk
    (tmp / "w").mkdir()
    run_sweep(load_sweep(sweep_file(tmp / "w", 1, 0.05)), tmp / "warm", workers=0,
              progress=False)

    for workers in (1, 2):
        r = measure(sweep, tmp / f"local{workers}", workers=workers,
                    summary_only=args.summary_only)
        rows.append(("local pool", r))
        print(_line("local pool", r), flush=True)

    if not args.no_dask:
        from distributed import Client, LocalCluster

        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster, Client(cluster) as client:
                warmup = load_sweep(sweep_file(tmp / "w", 2 * workers, 0.05))
                run_sweep(warmup, tmp / f"warm-dask{workers}", scheduler=client, progress=False)
                r = measure(sweep, tmp / f"dask{workers}", workers=workers, scheduler=client,
                            summary_only=args.summary_only)
            rows.append(("LocalCluster", r))
            print(_line("LocalCluster", r), flush=True)

    print()
    for kind in ("local pool", "LocalCluster"):
        by = {r["workers"]: r for k, r in rows if k == kind}
        if 1 in by and 2 in by:
            speedup = by[2]["runs_per_s"] / by[1]["runs_per_s"]
            worst = max(by[1]["overhead_ms"], by[2]["overhead_ms"])
            print(f"{kind:13s} speed-up 2 vs 1 worker: {speedup:.2f}x (target >= 1.8x: "
                  f"{'met' if speedup >= 1.8 else 'NOT met'}); overhead per run "
                  f"<= {worst:.1f} ms (target < 50 ms: {'met' if worst < 50 else 'NOT met'})")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _line(kind: str, r: dict) -> str:
    return (f"{kind:13s} {r['workers']} worker(s): {r['runs_per_s']:6.3f} runs/s, wall "
            f"{r['wall']:7.2f} s, task {r['mean_task_s']:.3f} s/run, overhead "
            f"{r['overhead_ms']:6.1f} ms/run, setup+files {r['setup_ms']:5.1f} ms/run, "
            f"failed {r['failed']}")


if __name__ == "__main__":
    sys.exit(main())
