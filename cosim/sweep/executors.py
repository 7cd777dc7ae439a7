"""Where a sweep's runs execute: a local process pool or a Dask cluster.

Both executors take the same tasks (:class:`~cosim.sweep.worker.RunTask`) and
the FMU bytes they need, and hand each finished run's record and files to a
``deliver`` callback; what happens to them is :mod:`cosim.sweep.store`'s job.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import tempfile
import uuid
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from concurrent.futures import FIRST_COMPLETED, CancelledError, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ..errors import UserError
from .worker import RunTask, execute, install_fmus

__all__ = ["execute_local", "execute_dask", "map_local", "Runner", "Deliver"]

Runner = Callable[..., tuple[dict[str, Any], dict[str, bytes]]]

#: Attempts of a run's task on a Dask cluster when the task fails (Dask's own
#: ``retries``); a worker lost mid-run is another matter: the scheduler runs its
#: tasks again elsewhere, and a task that kills several workers is ``crashed``.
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
        ctx.set_forkserver_preload(["cosim.sweep._preload"])
        return ctx
    return multiprocessing.get_context("spawn")


#: Worker processes run one scenario each: no nested BLAS/OpenMP threads
#: (Dask's nanny sets the same for its workers).
_ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


#: The environment variable naming, for the fork server's warm-up
#: (:mod:`cosim.sweep._preload`), the built-in plant FMU a sweep runs.
WARMUP_FMU = "FPT_COSIM_WARMUP_FMU"


@contextlib.contextmanager
def _worker_environment(warmup_fmu: str = ""):
    """Start worker processes (and the fork server) with ``_ONE_THREAD``
    unless the user set those variables, and with :data:`WARMUP_FMU` naming
    ``warmup_fmu``; this process's environment is restored afterwards."""
    values = dict(_ONE_THREAD, **({WARMUP_FMU: warmup_fmu} if warmup_fmu else {}))
    added = [k for k in values if k not in os.environ]
    os.environ.update({k: values[k] for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


#: The start of the name of a sweep's scratch folder (then its process id and "-").
SCRATCH_PREFIX = "fpt-cosim-sweep-"


@contextlib.contextmanager
def _scratch_folder():
    """A folder for the scratch folders of a pool's workers, removed with
    everything in it when the pool has ended (workers killed by a signal, or
    ended without running their exit handlers, leave nothing behind). The
    folders of sweeps whose process is gone (killed with -9) are removed first."""
    import shutil

    from .worker import scratch_base

    base = scratch_base()
    _remove_orphans(Path(base or tempfile.gettempdir()))
    folder = tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{os.getpid()}-", dir=base)
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _remove_orphans(base: Path) -> None:
    """Remove the scratch folders in ``base`` of sweeps whose process is gone."""
    import shutil

    for folder in base.glob(f"{SCRATCH_PREFIX}*-*"):
        pid = folder.name[len(SCRATCH_PREFIX):].split("-", 1)[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except OSError:     # alive, another user's
            pass


def _builtin_fmu(tasks: Sequence[RunTask]) -> str:
    """The path of the built-in plant FMU when a task runs it ("" otherwise):
    the fork server warms the compiled loop up on it, once for all workers
    (a user's FMU is never run there)."""
    for task in tasks:
        if task.fmu_digest and not task.scenario.plant.fmu and task.fmu_source:
            return task.fmu_source
    return ""


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's worker processes now (on Ctrl-C/SIGTERM; their runs
    are not recorded and run again on --resume)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.kill()
        except (OSError, AttributeError):
            pass


#: Runs per task at most (local pool and Dask). Each task costs the sweep's
#: process CPU whatever it holds: 5-6 ms per run with one run per task against a
#: LocalCluster on the 2-core development machine (its scheduler runs in the
#: sweep's process), 0.5-1.3 ms on the local pool (its threads, the wait for the
#: result), and a worker waits for its next task; a few runs per task share that.
RUNS_PER_TASK = 4
#: Tasks per worker (thread) at least, before runs are grouped (for the balance
#: at the end of a sweep: the last task is at most RUNS_PER_TASK runs long).
TASKS_PER_WORKER = 8


def _batches(tasks: Sequence[RunTask], threads: int) -> list[list[RunTask]]:
    """``tasks`` in groups of consecutive runs that need the same files (plant
    FMU, nominal series), at most :data:`RUNS_PER_TASK` long and small enough
    that each of ``threads`` gets :data:`TASKS_PER_WORKER` groups (one run per
    group for a short sweep)."""
    size = max(1, min(RUNS_PER_TASK, len(tasks) // (TASKS_PER_WORKER * max(1, threads))))
    groups: list[list[RunTask]] = []
    for task in tasks:
        last = groups[-1] if groups else None
        if last is not None and len(last) < size and \
                (last[0].fmu_digest, last[0].nominal_digest) == (task.fmu_digest,
                                                                  task.nominal_digest):
            last.append(task)
        else:
            groups.append([task])
    return groups


def _run_batch(runner: Runner, tasks: Sequence[RunTask], fmu: bytes | None = None,
               series: bytes | None = None) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
    """One Dask task: the runs of a group, one after the other (the runner never
    raises for a failing run)."""
    return [runner(task, fmu, series) for task in tasks]


def _run_local(runner: Runner, tasks: Sequence[RunTask]
               ) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
    """One task of the local pool: its runs one after the other; an exception
    escaping the runner is that run's error (the others are run)."""
    out = []
    for task in tasks:
        try:
            out.append(runner(task))
        except Exception as exc:
            out.append((_failure(task, "error", f"{type(exc).__name__}: {exc}"), {}))
    return out


def execute_local(tasks: Sequence[RunTask], fmus: Mapping[str, bytes], deliver: Deliver,
                  *, workers: int, runner: Runner = execute) -> None:
    """Run ``tasks`` on a pool of ``workers`` processes (0: in this process).

    A long sweep sends its runs a few per task (:func:`_batches`); a run whose
    runner raises is that run's error. When a worker process dies, the pool is replaced and the runs that were in
    flight become suspects: each is run again alone, and one that kills its
    worker while alone is recorded as ``crashed``; the others are unaffected.
    """
    if workers <= 0:
        install_fmus(dict(fmus))
        for task in tasks:
            deliver(*runner(task))
        return
    with _scratch_folder() as scratch:
        _execute_pool(tasks, fmus, deliver, workers, runner, scratch)


def _execute_pool(tasks: Sequence[RunTask], fmus: Mapping[str, bytes], deliver: Deliver,
                  workers: int, runner: Runner, scratch: str) -> None:
    """:func:`execute_local` on a pool of ``workers`` processes, their scratch
    folders in ``scratch``."""
    pending = deque(_batches(tasks, workers))
    suspects: deque[RunTask] = deque()
    ctx = _pool_context()
    fruitless = 0  # pools in a row that broke before finishing any run
    warmup = _builtin_fmu(tasks)
    while pending or suspects:
        with _worker_environment(warmup):
            pool = ProcessPoolExecutor(max_workers=min(workers, sum(map(len, pending))
                                                       + len(suspects)),
                                       mp_context=ctx, initializer=install_fmus,
                                       initargs=(dict(fmus), scratch))
            inflight: dict[Any, tuple[list[RunTask], bool]] = {}
            broken = False
            finished = 0
            try:
                while (pending or suspects or inflight) and not broken:
                    if suspects:  # one at a time, nothing else beside it
                        if not inflight:  # taken off the queue once submitted (a broken
                            group = [suspects[0]]  # pool's submit raises)
                            inflight[pool.submit(_run_local, runner, group)] = (group, True)
                            suspects.popleft()
                    else:
                        while pending and len(inflight) < 2 * workers:
                            group = pending[0]
                            inflight[pool.submit(_run_local, runner, group)] = (group, False)
                            pending.popleft()
                    done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                    for fut in done:
                        exc = fut.exception()
                        if isinstance(exc, BrokenProcessPool):
                            broken = True
                            continue
                        group, _ = inflight.pop(fut)
                        finished += 1
                        if exc is not None:
                            for task in group:
                                deliver(_failure(task, "error", f"{type(exc).__name__}: {exc}"),
                                        {})
                        else:
                            for record, files in fut.result():
                                deliver(record, files)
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
            for group, alone in inflight.values():
                if alone:
                    deliver(_failure(group[0], "crashed", "the worker process died during "
                                     "this run (run alone to confirm)"), {})
                else:
                    suspects.extend(group)


def map_local(fn: Callable[..., Any], items: Sequence[tuple], *, workers: int) -> list:
    """``fn(*item)`` for every item, the results in order, on a pool of up to
    ``workers`` processes started as :func:`execute_local`'s are (1 or less:
    in this process). An exception (Ctrl-C, SIGTERM, an error of ``fn``) kills
    the workers before it propagates."""
    if workers <= 1:
        return [fn(*item) for item in items]
    with _worker_environment():
        pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(items))),
                                   mp_context=_pool_context())
        try:
            futures = [pool.submit(fn, *item) for item in items]
            return [f.result() for f in futures]
        except BaseException:
            _stop_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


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
    is scattered to the workers once. A long sweep sends its runs a few per
    Dask task (:func:`_batches`); a task of several runs that fails or keeps
    killing workers is split, and its runs go on one per task under the rules
    that follow. Dask re-runs the task of a worker that disappears, and a task
    that keeps killing workers comes back as ``crashed``; a task that fails is
    retried by Dask (``DASK_ATTEMPTS`` attempts in all) before it is recorded as
    ``error``. A result that cannot be fetched although its task did not fail (the
    client lost its connection to a worker killed just then) is computed again,
    as often; so is a task cancelled because the only worker holding a file it
    needs died (a worker that joins after the scatter gets no copy), after the
    file is scattered again.
    """
    from distributed import Client, as_completed

    own = not isinstance(scheduler, Client)
    client = _connect(scheduler) if own else scheduler
    try:
        blobs = {d: client.scatter(data, broadcast=True, hash=True) for d, data in fmus.items()}
        session = uuid.uuid4().hex[:8]
        futures: dict[str, tuple[Any, list[RunTask], int]] = {}
        threads = sum(client.nthreads().values()) or 1

        def submit(group: list[RunTask], fetch: int):
            first = group[0]
            fut = client.submit(_run_batch, runner, group, blobs.get(first.fmu_digest),
                                blobs.get(first.nominal_digest),
                                key=f"fpt-cosim-run-{first.run_id}-{len(group)}-{session}-{fetch}",
                                pure=False, retries=DASK_ATTEMPTS - 1)
            futures[fut.key] = (fut, group, fetch)
            return fut

        pending = as_completed([submit(group, 0) for group in _batches(tasks, threads)])
        for fut in pending:
            _, group, fetch = futures.pop(fut.key)
            # result() (not status): a result lost with its worker after the
            # task finished is computed again and waited for here.
            try:
                results = fut.result()
            except Exception as exc:
                failed = fut.status == "error"   # read before release() cancels the future
                fut.release()
                killed = type(exc).__name__ == "KilledWorker"
                if not failed and not killed and fetch < DASK_ATTEMPTS - 1:
                    # The task did not fail: its result could not be fetched (the
                    # client's connection to a worker killed just then), or it was
                    # cancelled because a worker killed just then held the only copy
                    # of a file it needs (a worker that joined after the scatter has
                    # none): scatter the files again and run it again.
                    if isinstance(exc, CancelledError):
                        for digest in (group[0].fmu_digest, group[0].nominal_digest):
                            if digest in fmus:
                                blobs[digest] = client.scatter(fmus[digest], broadcast=True,
                                                               hash=False)
                    pending.add(submit(group, fetch + 1))
                    continue
                if len(group) > 1:  # which of its runs failed: each on its own
                    for task in group:
                        pending.add(submit([task], 0))
                    continue
                # The runner never raises: this is the cluster (a worker that
                # kept dying, a task that failed on every attempt).
                status = "crashed" if killed else "error"
                results = [(_failure(group[0], status, f"{type(exc).__name__}: {exc}"), {})]
            else:
                fut.release()
            for record, files in results:
                deliver(record, files)
    finally:
        if own:
            client.close()
