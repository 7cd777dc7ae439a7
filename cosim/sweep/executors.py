"""Where a sweep's runs execute: a local process pool or a Dask cluster.

Both executors take the same tasks (:class:`~cosim.sweep.worker.RunTask`) and
the FMU bytes they need, and hand each finished run's record and files to a
``deliver`` callback; what happens to them is :mod:`cosim.sweep.store`'s job.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import uuid
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ..errors import UserError
from .worker import RunTask, execute, install_fmus

__all__ = ["execute_local", "execute_dask", "Runner", "Deliver"]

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
    warmup = _builtin_fmu(tasks)
    while pending or suspects:
        with _worker_environment(warmup):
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
    killing workers comes back as ``crashed``; a task that fails is retried by
    Dask (``DASK_ATTEMPTS`` attempts in all) before it is recorded as ``error``.
    A result that cannot be fetched although its task did not fail (the client
    lost its connection to a worker killed just then) is computed again, as
    often.
    """
    from distributed import Client, as_completed

    own = not isinstance(scheduler, Client)
    client = _connect(scheduler) if own else scheduler
    try:
        blobs = {d: client.scatter(data, broadcast=True, hash=True) for d, data in fmus.items()}
        session = uuid.uuid4().hex[:8]
        futures, fetches = {}, {}

        def submit(task: RunTask, fetch: int):
            fut = client.submit(runner, task, blobs.get(task.fmu_digest),
                                blobs.get(task.nominal_digest),
                                key=f"fpt-cosim-run-{task.run_id}-{session}-{fetch}", pure=False,
                                retries=DASK_ATTEMPTS - 1)
            futures[fut.key] = (fut, task)
            fetches[task.run_id] = fetch
            return fut

        pending = as_completed([submit(task, 0) for task in tasks])
        for fut in pending:
            _, task = futures.pop(fut.key)
            # result() (not status): a result lost with its worker after the
            # task finished is computed again and waited for here.
            try:
                record, files = fut.result()
            except Exception as exc:
                fetch = fetches[task.run_id]
                if (fut.status != "error" and type(exc).__name__ != "KilledWorker"
                        and fetch < DASK_ATTEMPTS - 1):
                    # The task did not fail: its result could not be fetched (the
                    # client's connection to a worker killed just then): run it again.
                    fut.release()
                    pending.add(submit(task, fetch + 1))
                    continue
                # The runner never raises: this is the cluster (a worker that
                # kept dying, a task that failed on every attempt).
                status = "crashed" if type(exc).__name__ == "KilledWorker" else "error"
                record, files = _failure(task, status, f"{type(exc).__name__}: {exc}"), {}
            fut.release()
            deliver(record, files)
    finally:
        if own:
            client.close()


