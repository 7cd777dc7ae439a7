"""What a sweep worker does: run one scenario and hand back its record.

This module runs inside local pool processes and inside Dask workers. It
imports neither ``dask`` nor ``distributed``. A worker process keeps, for its
whole life, the plant FMUs it has been sent (extracted once, by content hash)
and one plant instance per FMU, mapping and thread, which the master resets
at the start of every run; this cache is the only state a worker keeps.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["RunTask", "install_fmus", "execute", "fmu_digest", "worker_name"]


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (pickled to the worker)."""

    run_id: str
    index: int
    overrides: dict[str, Any]
    scenario: Any
    """The resolved :class:`cosim.scenario.Scenario` of this run."""
    fmu_digest: str | None
    """SHA-256 of the plant FMU's bytes (sent separately, once per worker);
    None when the scenario's plant is not an FMU."""
    fmu_source: str = ""
    """Path of the FMU where the driver read it (recorded in run.json)."""
    keep_files: bool = True
    """Return the run folder's files (False for ``--summary-only``)."""
    nominal_digest: str = ""
    """SHA-256 of the ``nominal.file`` time series, sent like the FMU (used
    when the worker cannot read the driver's path)."""
    stage_dir: str = ""
    """Write the run folder here instead of returning its files (the local
    pool, which shares the file system with the sweep)."""
    keep: tuple[str, ...] | None = None
    """The files of the run folder to write (``[sweep] keep``; None: all)."""


def fmu_digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


_lock = threading.Lock()
_fmu_bytes: dict[str, bytes] = {}
_fmu_paths: dict[str, Path] = {}  # digest -> the FMU file on this worker
_counter = [0]

#: Plant instances a worker thread keeps (one per FMU and plant settings).
MAX_PLANTS = 4
_local = threading.local()
_scratch: Path | None = None
_scratch_base = ""


def install_fmus(fmus: dict[str, bytes], scratch: str = "") -> None:
    """Give this process the FMUs' bytes (pool initializer); extraction
    happens on first use. ``scratch``: the folder its scratch folder goes into
    (the sweep removes it when the pool has ended)."""
    global _scratch_base
    with _lock:
        for digest, data in fmus.items():
            _fmu_bytes.setdefault(digest, data)
        if scratch:
            _scratch_base = scratch


#: The environment variable naming the folder a worker's scratch folder goes into.
SCRATCH = "FPT_COSIM_SCRATCH"


def scratch_base() -> str | None:
    """Where scratch folders go: :data:`SCRATCH` if set, else in memory
    (``/dev/shm``) where there is one, since each run's folder is written there,
    read back and deleted (on a disk, that traffic from several workers made
    them wait for each other), else the temporary folder (None)."""
    base = _scratch_base or os.environ.get(SCRATCH) or None
    shm = Path("/dev/shm")
    if base is None and shm.is_dir() and os.access(shm, os.W_OK | os.X_OK):
        base = str(shm)
    return base


def _scratch_dir() -> Path:
    """This worker's scratch folder (in :func:`scratch_base`), removed when the
    process ends (the local pool's workers, which end without their exit
    handlers, have theirs in a folder the sweep removes)."""
    global _scratch
    if _scratch is None or not _scratch.is_dir():
        try:
            _scratch = Path(tempfile.mkdtemp(prefix="fpt-cosim-worker-", dir=scratch_base()))
        except OSError:
            _scratch = Path(tempfile.mkdtemp(prefix="fpt-cosim-worker-"))
        import atexit

        atexit.register(shutil.rmtree, _scratch, True)
    return _scratch


def _fmu_file(digest: str, data: bytes | None, name: str = "plant.fmu") -> Path:
    """The FMU file on this worker, written once from the bytes it was sent
    (under its original name, which FMU messages quote)."""
    with _lock:
        if digest in _fmu_paths:
            return _fmu_paths[digest]
        if data is None:
            data = _fmu_bytes.get(digest)
        if data is None:
            raise RuntimeError(f"plant FMU {digest[:12]} was not sent to this worker")
        if fmu_digest(data) != digest:
            raise RuntimeError(f"plant FMU {digest[:12]} arrived damaged")
        folder = _scratch_dir() / digest[:16]
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / (Path(name).name or "plant.fmu")
        path.write_bytes(data)
        _fmu_paths[digest] = path
        _fmu_bytes.pop(digest, None)
        return path


def _plant(task: RunTask, data: bytes | None):
    """This thread's plant for the task's FMU and plant settings, made once and
    reset by the master at the start of each run."""
    from ..plants import FMUPlant

    key, (mapping, parameters, options) = _plant_key(task)
    cache = getattr(_local, "plants", None)
    if cache is None:
        cache = _local.plants = {}
    entry = cache.pop(key, None)
    if entry is None:
        fmu_path = _fmu_file(task.fmu_digest, data, task.fmu_source or "plant.fmu")
        while len(cache) >= MAX_PLANTS:  # a sweep over plant parameters: keep a few
            _discard(cache.pop(next(iter(cache))))
        with _lock:
            _counter[0] += 1
            unzipdir = fmu_path.parent / f"unzipped-{_counter[0]}"
        cls = FMUPlant
        if task.scenario.plant.isolate:  # the FMU in a child process of this worker
            from ..plants.isolated import IsolatedPlant as cls
        try:
            plant = cls(fmu_path, mapping, parameters, unzipdir=unzipdir, **options)
        except BaseException:
            shutil.rmtree(unzipdir, ignore_errors=True)
            raise
        entry = (plant, unzipdir)
    cache[key] = entry  # most recently used last
    plant = entry[0]
    if task.fmu_source and isinstance(getattr(plant, "fmu_info", None), dict):
        plant.fmu_info["path"] = task.fmu_source  # where the driver found it
    return plant


def _plant_key(task: RunTask) -> tuple[tuple, tuple]:
    """The cache key of the task's plant, and the FMUPlant arguments it stands
    for (as :func:`cosim.master.make_plant` derives them from the scenario)."""
    from ..master import plant_arguments

    args = mapping, parameters, options = plant_arguments(task.scenario)
    return (task.fmu_digest, _freeze(mapping), _freeze(parameters), _freeze(options),
            task.scenario.plant.isolate), args


def _forget_plant(task: RunTask) -> None:
    cache = getattr(_local, "plants", None) or {}
    try:
        entry = cache.pop(_plant_key(task)[0], None)
    except Exception:
        return
    if entry is not None:
        _discard(entry)


def _freeze(d: dict[str, Any]) -> tuple:
    return tuple(sorted((k, repr(v)) for k, v in d.items()))


def _discard(entry: tuple[Any, Path]) -> None:
    plant, unzipdir = entry
    try:
        plant.close()
    except Exception:
        pass
    shutil.rmtree(unzipdir, ignore_errors=True)


def _write_failure_meta(out_dir: Path, task: RunTask, status: str, message: str) -> None:
    """A run.json for a run that failed before the master could write one."""
    from ..results import write_meta
    from ..scenario import scenario_to_dict

    write_meta(out_dir, {"scenario": scenario_to_dict(task.scenario), "status": status,
                         "message": message, "fmu": {"path": task.fmu_source or None},
                         "summary": {}})


def _finished_meta(out_dir: Path) -> bool:
    """Whether the master left a final run.json in ``out_dir`` (not one still
    saying "running": the run stopped by an exception before it ended)."""
    from ..results import RUNNING

    try:
        return json.loads((out_dir / "run.json").read_text()).get("status") != RUNNING
    except (OSError, ValueError, AttributeError):
        return False


def _plain(value: Any) -> Any:
    """numpy scalars as Python numbers (for JSON)."""
    item = getattr(value, "item", None)
    return item() if callable(item) and getattr(value, "shape", None) == () else value


def worker_name() -> str:
    """``host:pid``, or the Dask worker's address when running on one."""
    dist = sys.modules.get("distributed")
    if dist is not None:
        try:
            return str(dist.get_worker().address)
        except (ValueError, AttributeError):
            pass
    return f"{socket.gethostname()}:{os.getpid()}"


def _with_local_files(task: RunTask, series: bytes | None) -> RunTask:
    """The task, its ``nominal.file`` pointing at this worker's copy when the
    driver's path is not readable here (no shared file system)."""
    name = getattr(task.scenario.nominal, "file", "")
    if not (task.nominal_digest and name) or os.access(name, os.R_OK):
        return task
    with _lock:
        local = _scratch_dir() / f"nominal-{task.nominal_digest[:16]}{Path(name).suffix}"
        if not local.exists():
            data = series if series is not None else _fmu_bytes.get(task.nominal_digest)
            if data is None or fmu_digest(data) != task.nominal_digest:
                raise RuntimeError(f"nominal.file {name} was not sent to this worker")
            local.write_bytes(data)
    nominal = dataclasses.replace(task.scenario.nominal, file=str(local))
    return dataclasses.replace(task, scenario=dataclasses.replace(task.scenario,
                                                                   nominal=nominal))


def execute(task: RunTask, fmu: bytes | None = None, series: bytes | None = None
            ) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run one scenario; never raises for a failing run.

    Returns ``(record, files)``: ``record`` holds ``run_id``, ``index``,
    ``overrides``, ``status``, ``message``, ``summary``, ``task_time`` (s,
    wall clock), ``task_cpu`` (s, CPU time of the worker process) and
    ``worker``; ``files`` maps names in the run folder to their bytes (empty
    when ``task.keep_files`` is False or the folder was written to
    ``task.stage_dir``).
    """
    from .. import master
    from ..errors import UserError

    start, cpu_start = time.perf_counter(), time.process_time()
    status, message, summary = "error", "", {}
    files: dict[str, bytes] = {}
    with contextlib.ExitStack() as stack:
        out_dir = None
        if task.stage_dir:  # written in place, moved into the sweep by the driver
            out_dir = Path(task.stage_dir)
            shutil.rmtree(out_dir, ignore_errors=True)
            out_dir.mkdir(parents=True)
        elif task.keep_files:  # written here, sent back as bytes
            out_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(
                prefix=f"run-{task.run_id}-", dir=_scratch_dir())))
        try:
            plant = _plant(task, fmu) if task.fmu_digest else None
            scenario = _with_local_files(task, series).scenario
            result = master.run(scenario, plant=plant, out_dir=out_dir, progress=False,
                                keep=task.keep)
            status = str(result.status)
            message = str(result.message or "")
            summary = {k: _plain(v) for k, v in (result.summary or {}).items()}
        except Exception as exc:  # a failing run is a result, not a crash
            status = "setup_error" if isinstance(exc, UserError) else "error"
            message = f"{type(exc).__name__}: {exc}"
            if out_dir is not None:
                (out_dir / "error.txt").write_text(traceback.format_exc(limit=8))
                if not _finished_meta(out_dir):
                    _write_failure_meta(out_dir, task, status, message)
        if status != "ok" and task.fmu_digest:
            # An FMU that failed may not reset cleanly: the next run gets a new one.
            _forget_plant(task)
        if out_dir is not None and not task.stage_dir:
            for path in sorted(out_dir.rglob("*")):
                if path.is_file():
                    files[str(path.relative_to(out_dir))] = path.read_bytes()
    record = {
        "run_id": task.run_id,
        "index": task.index,
        "overrides": task.overrides,
        "status": status,
        "message": message,
        "summary": summary,
        "task_time": time.perf_counter() - start,
        "task_cpu": time.process_time() - cpu_start,
        "worker": worker_name(),
    }
    return record, files
