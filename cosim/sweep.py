"""Many co-simulations at once: ``fpt-cosim sweep`` and ``fpt-cosim plot-sweep``.

A sweep file (see :mod:`cosim.sweep_spec`) expands to a list of runs, each a
set of overrides of one base scenario. The runs execute on a local process
pool (default) or on an existing ``dask.distributed`` cluster
(``--scheduler``); the plant FMU's bytes are sent to the workers, which need
no shared file system, and each worker keeps its FMU instance across runs.
Results go to one folder (see :mod:`cosim.sweep_store`); an interrupted
sweep continues with ``--resume``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import multiprocessing
import os
import signal
import sys
import time
import tomllib
import uuid
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import UserError
from .sweep_spec import RunSpec, SweepSpec, expand, grid_from_strings, parse_sweep_table
from .sweep_store import SweepStore, read_summary
from .sweep_worker import RunTask, execute, fmu_digest, install_fmus

__all__ = [
    "Sweep",
    "SweepOutcome",
    "load_sweep",
    "run_sweep",
    "register",
    "execute_local",
    "execute_dask",
    "Progress",
]


@dataclass(frozen=True)
class Sweep:
    """A sweep ready to run: the base scenario and the expanded runs."""

    base: Any
    """The :class:`cosim.scenario.Scenario` every run starts from."""
    spec: SweepSpec
    runs: tuple[RunSpec, ...]
    source: str = ""
    """Where the sweep came from (file path), for the manifest."""


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out_dir: Path
    total: int
    """Runs in the sweep."""
    skipped: int
    """Runs already recorded (``--resume``) and not run again."""
    ran: int
    """Runs finished in this call."""
    failed: int
    """Of all recorded runs, those whose status is not ``ok``."""
    wall_time: float
    """Seconds spent in this call (from the first task to the last record)."""
    task_time: float
    """Sum of the workers' task times of the runs finished in this call."""


# --------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------
def load_sweep(path: str | Path | None = None, *, grid: Sequence[str] = (),
               sets: Sequence[str] = (), seed: int | None = None) -> Sweep:
    """Read a sweep file and add the command line's ``--grid FIELD=V1,V2`` and
    ``--set FIELD=V``.

    The sweep file is a scenario file (the base of every run; entries it lacks
    take the paper's values) with a ``[sweep]`` table, or holds only the
    ``[sweep]`` table with ``base = "scenario.toml"`` (relative to the sweep
    file). Without ``path`` the base is the paper's scenario.
    """
    from .scenario import PAPER_SCENARIO, apply_overrides, load_scenario, scenario_from_dict

    table: dict[str, Any] = {}
    base = PAPER_SCENARIO
    if path is not None:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise UserError(f"sweep file {path} does not exist") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise UserError(f"cannot read sweep file {path}: {exc}") from None
        table = data.pop("sweep", {})
        if not isinstance(table, dict):
            raise UserError(f"{path}: [sweep] must be a table")
        if table.get("base"):
            if data:
                raise UserError(f"{path}: give the base scenario either as [sweep] "
                                "base = FILE or as tables in this file, not both")
            base = load_scenario(path.parent / str(table["base"]))
        else:
            for section, key in _file_settings():  # relative to the sweep file
                table_ = data.get(section)
                value = table_.get(key) if isinstance(table_, dict) else None
                if isinstance(value, str) and value and not Path(value).is_absolute():
                    table_[key] = str((path.parent / value).resolve())
            try:
                base = scenario_from_dict(data)
            except UserError as exc:
                raise UserError(f"{path}: {exc}") from None
    table = dict(table)
    if grid:
        merged = dict(table.get("grid", {}))
        merged.update(grid_from_strings(grid))
        table["grid"] = merged
    if seed is not None:
        table["seed"] = seed
    spec = parse_sweep_table(table)
    if sets:
        base = apply_overrides(base, list(sets))
    return Sweep(base, spec, tuple(expand(spec)), str(path or ""))


def _file_settings() -> tuple[tuple[str, str], ...]:
    """Scenario settings that hold file paths (as cosim.scenario knows them)."""
    from . import scenario

    return tuple(getattr(scenario, "_PATH_KEYS", (("plant", "fmu"), ("nominal", "file"))))


def _resolve_tasks(sweep: Sweep, *, keep_files: bool
                   ) -> tuple[list[RunTask], dict[str, bytes]]:
    """Scenarios of every run (checked here, before anything runs) and the
    bytes of the files they need on a worker (plant FMUs, nominal time
    series), by content hash."""
    from .scenario import apply_overrides

    fmus: dict[str, bytes] = {}
    digests: dict[tuple[str, int], tuple[str, str]] = {}
    series: dict[str, str] = {}
    tasks = []
    for run in sweep.runs:
        try:
            scenario = apply_overrides(sweep.base, run.overrides)
        except UserError as exc:
            raise UserError(f"sweep run {run.index} ({run.overrides}): {exc}") from None
        digest, source = None, ""
        if scenario.plant.kind == "fmu":
            key = (str(scenario.plant.fmu or ""), int(scenario.plant.fmi_version))
            if key not in digests:
                fmu_path = _fmu_path(*key)
                data = fmu_path.read_bytes()
                digests[key] = (fmu_digest(data), str(fmu_path.resolve()))
                fmus[digests[key][0]] = data
            digest, source = digests[key]
        nominal = ""
        if getattr(scenario.nominal, "file", ""):
            name = str(scenario.nominal.file)
            if name not in series:
                try:
                    data = Path(name).read_bytes()
                except OSError as exc:
                    raise UserError(f"sweep run {run.index}: cannot read nominal.file "
                                    f"{name}: {exc.strerror}") from None
                series[name] = fmu_digest(data)
                fmus[series[name]] = data
            nominal = series[name]
        tasks.append(RunTask(run.run_id, run.index, dict(run.overrides), scenario,
                             digest, source, keep_files=keep_files, nominal_digest=nominal))
    return tasks, fmus


def _fmu_path(fmu: str, fmi_version: int) -> Path:
    if fmu:
        path = Path(fmu)
        if not path.is_file():
            raise UserError(f"plant FMU {path} does not exist")
        return path
    import plant_fmu

    try:
        return Path(plant_fmu.build(fmi_version))
    except plant_fmu.BuildError as exc:
        raise UserError(str(exc)) from None


def manifest_of(sweep: Sweep) -> dict[str, Any]:
    from .scenario import scenario_to_dict

    return {
        "format": 1,
        "source": sweep.source,
        "seed": sweep.spec.seed,
        "fields": list(sweep.spec.fields),
        "base": scenario_to_dict(sweep.base),
        "runs": [{"index": r.index, "run_id": r.run_id, "overrides": r.overrides}
                 for r in sweep.runs],
    }


# --------------------------------------------------------------------------
# progress
# --------------------------------------------------------------------------
class Progress:
    """One line on a stream: runs done/failed of the total and the time left."""

    def __init__(self, total: int, already: int, stream=None, *, enabled: bool = True,
                 already_failed: int = 0):
        self.total = total
        self.done = already
        self.failed = already_failed
        self.new = 0
        self.start = time.perf_counter()
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = 0.0

    def update(self, ok: bool) -> None:
        self.done += 1
        self.new += 1
        self.failed += 0 if ok else 1
        now = time.perf_counter()
        if self.enabled and (self.tty and now - self._last > 0.1
                             or now - self._last > 5.0 or self.done == self.total):
            self._last = now
            self._show(now)

    def _show(self, now: float, end: str = "") -> None:
        elapsed = now - self.start
        left = self.total - self.done
        eta = elapsed / self.new * left if self.new else float("nan")
        line = (f"sweep: {self.done}/{self.total} done, {self.failed} failed, "
                f"elapsed {_clock(elapsed)}, ETA {_clock(eta) if left else '0:00:00'}")
        if self.tty:
            self.stream.write("\r" + line.ljust(72) + end)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self._show(time.perf_counter(), end="\n")


def _clock(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


# --------------------------------------------------------------------------
# execution
# --------------------------------------------------------------------------
Runner = Callable[..., tuple[dict[str, Any], dict[str, bytes]]]

#: Times a run is submitted to a Dask cluster when its result cannot be
#: fetched (Dask itself re-runs tasks of lost workers a few times first).
DASK_ATTEMPTS = 3
Deliver = Callable[[dict[str, Any], dict[str, bytes]], None]


def _failure(task: RunTask, status: str, message: str) -> dict[str, Any]:
    return {"run_id": task.run_id, "index": task.index, "overrides": task.overrides,
            "status": status, "message": message, "summary": {},
            "task_time": float("nan"), "task_cpu": float("nan"), "worker": ""}


def _pool_context():
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        # The fork server imports and warms the controller once; every worker
        # forks from it ready to run.
        ctx.set_forkserver_preload(["cosim._sweep_preload"])
        return ctx
    return multiprocessing.get_context("spawn")


#: Worker processes run one scenario each: no nested BLAS/OpenMP threads
#: (Dask's nanny sets the same for its workers).
_ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _worker_environment():
    """Start worker processes (and the fork server) with ``_ONE_THREAD``
    unless the user set those variables; this process's environment is
    restored afterwards."""
    added = [k for k in _ONE_THREAD if k not in os.environ]
    os.environ.update({k: _ONE_THREAD[k] for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's worker processes now (on Ctrl-C/SIGTERM; their runs
    are not recorded and run again on --resume)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.kill()
        except (OSError, AttributeError):
            pass


def execute_local(tasks: Sequence[RunTask], fmus: Mapping[str, bytes], deliver: Deliver,
                  *, workers: int, runner: Runner = execute) -> None:
    """Run ``tasks`` on a pool of ``workers`` processes (0: in this process).

    When a worker process dies, the pool is replaced and the runs that were in
    flight become suspects: each is run again alone, and one that kills its
    worker while alone is recorded as ``crashed``; the others are unaffected.
    """
    if workers <= 0:
        install_fmus(dict(fmus))
        for task in tasks:
            deliver(*runner(task))
        return
    pending = deque(tasks)
    suspects: deque[RunTask] = deque()
    ctx = _pool_context()
    fruitless = 0  # pools in a row that broke before finishing any run
    while pending or suspects:
        with _worker_environment():
            pool = ProcessPoolExecutor(max_workers=min(workers, len(pending) + len(suspects)),
                                       mp_context=ctx, initializer=install_fmus,
                                       initargs=(dict(fmus),))
            inflight: dict[Any, tuple[RunTask, bool]] = {}
            broken = False
            finished = 0
            try:
                while (pending or suspects or inflight) and not broken:
                    if suspects:  # one at a time, nothing else beside it
                        if not inflight:
                            inflight[pool.submit(runner, suspects[0])] = (suspects[0], True)
                            suspects.popleft()
                    else:
                        while pending and len(inflight) < 2 * workers:
                            inflight[pool.submit(runner, pending[0])] = (pending[0], False)
                            pending.popleft()
                    done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                    for fut in done:
                        exc = fut.exception()
                        if isinstance(exc, BrokenProcessPool):
                            broken = True
                            continue
                        task, _ = inflight.pop(fut)
                        finished += 1
                        if exc is not None:
                            deliver(_failure(task, "error", f"{type(exc).__name__}: {exc}"), {})
                        else:
                            deliver(*fut.result())
            except BrokenProcessPool:
                broken = True
            except BaseException:
                _stop_workers(pool)
                pool.shutdown(wait=True, cancel_futures=True)
                raise
            # Never shutdown(wait=False): CPython's executor thread can then hang
            # interpreter exit. A broken pool's workers are killed first, so
            # waiting is short.
            if broken:
                _stop_workers(pool)
            pool.shutdown(wait=True, cancel_futures=True)
        if broken:
            fruitless = 0 if finished else fruitless + 1
            if fruitless >= 3 and not any(alone for _, alone in inflight.values()):
                raise UserError("the sweep's worker processes die before finishing any run "
                                "(can they import cosim? a script run as `python -` cannot "
                                "start them); try --workers 0 to see the error")
            for task, alone in inflight.values():
                if alone:
                    deliver(_failure(task, "crashed", "the worker process died during "
                                     "this run (run alone to confirm)"), {})
                else:
                    suspects.append(task)


def _connect(scheduler: str):
    try:
        from distributed import Client
    except ImportError:
        raise UserError("--scheduler needs Dask: pip install 'fpt-cosim[distributed]'") from None
    try:
        if "://" not in scheduler and Path(scheduler).is_file():
            return Client(scheduler_file=scheduler, timeout="30s")
        return Client(scheduler, timeout="30s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise UserError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None


def execute_dask(tasks: Sequence[RunTask], fmus: Mapping[str, bytes], deliver: Deliver,
                 *, scheduler: Any, runner: Runner = execute) -> None:
    """Run ``tasks`` on a ``dask.distributed`` cluster.

    ``scheduler`` is an address (``tcp://host:port``), a scheduler file, or an
    existing ``distributed.Client``. Each FMU (and nominal time series file)
    is scattered to the workers once;
    Dask re-runs the task of a worker that disappears, and a task that keeps
    killing workers comes back as ``crashed``.
    """
    from distributed import Client, as_completed

    own = not isinstance(scheduler, Client)
    client = _connect(scheduler) if own else scheduler
    try:
        blobs = {d: client.scatter(data, broadcast=True, hash=True) for d, data in fmus.items()}
        session = uuid.uuid4().hex[:8]
        futures: dict[str, tuple[Any, RunTask, int]] = {}

        def submit(task: RunTask, attempt: int):
            fut = client.submit(runner, task, blobs.get(task.fmu_digest),
                                blobs.get(task.nominal_digest),
                                key=f"fpt-cosim-run-{task.run_id}-{session}-{attempt}",
                                pure=False)
            futures[fut.key] = (fut, task, attempt)
            return fut

        pending = as_completed([submit(task, 0) for task in tasks])
        for fut in pending:
            _, task, attempt = futures.pop(fut.key)
            # result() (not status): a result lost with its worker after the
            # task finished is computed again and waited for here.
            try:
                record, files = fut.result()
            except Exception as exc:
                # The runner never raises: this is the cluster (a worker that
                # kept dying, a result that could not be fetched).
                killed = type(exc).__name__ == "KilledWorker"
                if not killed and attempt < DASK_ATTEMPTS - 1:
                    fut.release()
                    pending.add(submit(task, attempt + 1))
                    continue
                record = _failure(task, "crashed" if killed else "error",
                                  f"{type(exc).__name__}: {exc}")
                files = {}
            fut.release()
            deliver(record, files)
    finally:
        if own:
            client.close()


def run_sweep(sweep: Sweep, out_dir: str | Path, *, workers: int | None = None,
              scheduler: Any = None, resume: bool = False, retry_failed: bool = False,
              summary_only: bool = False, progress: bool = True,
              runner: Runner = execute, stream=None) -> SweepOutcome:
    """Run every run of ``sweep`` not yet recorded in ``out_dir``.

    ``workers``: local pool size (default: the number of cores; 0 runs in this
    process). ``scheduler``: run on a Dask cluster instead (address, scheduler
    file or ``distributed.Client``). ``runner`` is the worker-side function
    (replaceable for tests of the bookkeeping).
    """
    # every run's scenario is checked before the output folder is touched
    all_tasks, all_fmus = _resolve_tasks(sweep, keep_files=not summary_only)
    store = SweepStore(out_dir, manifest_of(sweep), resume=resume)
    try:
        store.clean_stages()
        skip = store.done(retry_failed=retry_failed) if resume else set()
        tasks = [t for t in all_tasks if t.run_id not in skip]
        if scheduler is None and not summary_only:
            # local workers share this file system: they write run folders in place
            store.runs_dir.mkdir(exist_ok=True)
            tasks = [dataclasses.replace(t, stage_dir=str(store.stage_dir(t.run_id)))
                     for t in tasks]
        skipped = len(all_tasks) - len(tasks)
        used = {t.fmu_digest for t in tasks} | {t.nominal_digest for t in tasks}
        fmus = {d: data for d, data in all_fmus.items() if d in used}
        before_failed = sum(1 for t in all_tasks if t.run_id in skip
                            and store.records[t.run_id].get("status") != "ok")
        bar = Progress(len(sweep.runs), skipped, stream, enabled=progress,
                       already_failed=before_failed)
        last_summary = [time.perf_counter()]
        task_time = [0.0]

        def deliver(record: dict[str, Any], files: dict[str, bytes]) -> None:
            if record.get("status") == "interrupted":
                return  # stopped by Ctrl-C, not a result: runs again on --resume
            if store.add(record, files):
                bt = record.get("task_time")
                task_time[0] += bt if isinstance(bt, float) and bt == bt else 0.0
                bar.update(record.get("status") == "ok")
                now = time.perf_counter()
                if now - last_summary[0] > 2.0:
                    store.write_summary()
                    last_summary[0] = now

        start = time.perf_counter()
        restore = _terminate_as_interrupt()
        try:
            if tasks:
                if scheduler is not None:
                    execute_dask(tasks, fmus, deliver, scheduler=scheduler, runner=runner)
                else:
                    n = (os.cpu_count() or 1) if workers is None else workers
                    execute_local(tasks, fmus, deliver, workers=n, runner=runner)
        finally:
            restore()
            wall = time.perf_counter() - start
            store.write_summary()
            bar.close()
        failed = sum(1 for r in store.rows() if r.get("status") != "ok")
        return SweepOutcome(Path(out_dir), len(sweep.runs), skipped, bar.new, failed,
                            wall, task_time[0])
    finally:
        store.close()


def _terminate_as_interrupt() -> Callable[[], None]:
    """While a sweep runs, SIGTERM stops it like Ctrl-C (records kept, summary
    written, workers stopped). Returns a function restoring the previous
    handler. Only possible in the main thread; elsewhere it does nothing."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, previous)


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------
def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep", help="run many scenarios (a sweep file) on a local pool or a Dask cluster",
        description="Run every scenario of a sweep file (a scenario file with a [sweep] "
        "table; see docs/sweep.md) and collect DIR/summary.csv.")
    p.add_argument("file", nargs="?", help="sweep file (TOML); without it, the paper's "
                   "scenario swept by --grid")
    p.add_argument("--out", "-o", required=True, metavar="DIR", help="output folder")
    p.add_argument("--workers", "-j", type=int, default=None, metavar="N",
                   help="local worker processes (default: the number of cores)")
    p.add_argument("--scheduler", metavar="ADDR",
                   help="run on a Dask cluster: tcp://HOST:PORT or a scheduler file")
    p.add_argument("--resume", action="store_true",
                   help="continue a sweep in DIR: recorded runs are not run again")
    p.add_argument("--retry-failed", action="store_true",
                   help="with --resume, run the failed runs again too")
    p.add_argument("--summary-only", action="store_true",
                   help="write summary.csv only, no run folders")
    p.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2,...",
                   help="sweep FIELD over the values (adds to the file's [sweep.grid])")
    p.add_argument("--set", action="append", default=[], dest="sets", metavar="FIELD=V",
                   help="change the base scenario")
    p.add_argument("--seed", type=int, default=None, help="seed of the random samples")
    p.add_argument("--dry-run", action="store_true",
                   help="list the runs and their ids, run nothing")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    p.set_defaults(func=_cmd_sweep)

    q = subparsers.add_parser(
        "plot-sweep", help="plot a metric of a sweep against one or two swept fields",
        description="Plot a summary metric of a finished sweep against a swept field, "
        "one line per value of a second field (--by) or as a map over two (--y).")
    q.add_argument("dir", help="sweep folder (holding summary.csv)")
    q.add_argument("--metric", "-m", default="rms_track_err", help="summary column")
    q.add_argument("--x", "-x", dest="x", help="swept field on the x axis "
                   "(default: the first swept field)")
    q.add_argument("--by", help="one line per value of this swept field")
    q.add_argument("--y", dest="y", help="second field: a colour map over (x, y)")
    q.add_argument("--logx", action="store_true", help="logarithmic x axis (|x|)")
    q.add_argument("--logy", action="store_true", help="logarithmic metric axis")
    q.add_argument("--out", "-o", help="image file (default DIR/<metric>.png)")
    q.set_defaults(func=_cmd_plot_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    if args.file is None and not args.grid:
        raise UserError("sweep: give a sweep file or at least one --grid FIELD=V1,V2")
    if args.workers is not None and args.workers < 0:
        raise UserError("--workers must be >= 0")
    if args.retry_failed and not args.resume:
        raise UserError("--retry-failed goes with --resume")
    sweep = load_sweep(args.file, grid=args.grid, sets=args.sets, seed=args.seed)
    if args.dry_run:
        for run in sweep.runs:
            print(run.index, run.run_id, run.overrides)
        return 0
    outcome = run_sweep(sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                        resume=args.resume, retry_failed=args.retry_failed,
                        summary_only=args.summary_only, progress=not args.quiet)
    where = f"{outcome.out_dir / 'summary.csv'}"
    print(f"sweep: {outcome.ran} run(s) finished, {outcome.skipped} already done, "
          f"{outcome.failed} failed of {outcome.total}; {where}")
    return 1 if outcome.failed else 0


def _cmd_plot_sweep(args: argparse.Namespace) -> int:
    from . import plots

    rows = read_summary(args.dir)
    if not rows:
        raise UserError(f"{args.dir}: the summary has no rows")
    manifest_fields = _swept_fields(Path(args.dir))
    x = args.x or (manifest_fields[0] if manifest_fields else None)
    if x is None:
        raise UserError("plot-sweep: name the swept field to plot against with --x")
    for name in (x, args.by, args.y):
        if name is not None and name not in rows[0]:
            raise UserError(f"plot-sweep: {name!r} is not a column of the summary "
                            f"(fields: {', '.join(manifest_fields)})")
    if args.metric not in rows[0]:
        raise UserError(f"plot-sweep: {args.metric!r} is not a column of the summary")
    if args.by and args.y:
        raise UserError("plot-sweep: give --by or --y, not both")
    out = Path(args.out) if args.out else Path(args.dir) / f"{args.metric}.png"
    path = plots.plot_sweep(rows, metric=args.metric, x=x, by=args.by, y=args.y,
                            out_path=out, logx=args.logx, logy=args.logy)
    print(path)
    return 0


def _swept_fields(out_dir: Path) -> list[str]:
    import json

    try:
        return list(json.loads((out_dir / "sweep.json").read_text())["fields"])
    except (OSError, ValueError, KeyError):
        return []
