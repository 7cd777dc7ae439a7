"""What a sweep worker does: run one scenario and hand back its record.

This module runs inside local pool processes and inside Dask workers. It
imports neither ``dask`` nor ``distributed``. A worker process keeps, for its
whole life, the plant FMUs it has been sent (extracted once, by content hash)
and one plant instance per FMU, mapping and thread, which the master resets
at the start of every run; this cache is the only state a worker keeps.
"""

from __future__ import annotations

import hashlib
import os
import socket
import sys
import tempfile
import threading
import time
import traceback
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["RunTask", "install_fmus", "execute", "fmu_digest"]


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (pickled to the worker)."""

    run_id: str
    index: int
    overrides: dict[str, Any]
    scenario: Any
    """The resolved :class:`cosim.scenario.Scenario` of this run."""
    fmu_digest: str | None
    """SHA-256 of the plant FMU's bytes (sent separately, once per worker)."""
    keep_files: bool = True
    """Return the run folder's files (False for ``--summary-only``)."""
    compress: bool = False
    """zlib-compress returned files (for transfer over a network)."""


def fmu_digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


_lock = threading.Lock()
_fmu_bytes: dict[str, bytes] = {}
_fmu_dirs: dict[str, tuple[Path, Path]] = {}  # digest -> (fmu file, unzip dir)
_local = threading.local()
_scratch: Path | None = None


def install_fmus(fmus: dict[str, bytes]) -> None:
    """Give this process the FMUs' bytes (pool initializer); extraction
    happens on first use."""
    with _lock:
        for digest, data in fmus.items():
            _fmu_bytes.setdefault(digest, data)


def _scratch_dir() -> Path:
    global _scratch
    if _scratch is None:
        _scratch = Path(tempfile.mkdtemp(prefix="fpt-cosim-worker-"))
        import atexit
        import shutil

        atexit.register(shutil.rmtree, _scratch, True)
    return _scratch


def _fmu_files(digest: str, data: bytes | None) -> tuple[Path, Path]:
    """The FMU file and its extracted folder on this worker (extracted once)."""
    with _lock:
        if digest in _fmu_dirs:
            return _fmu_dirs[digest]
        if data is None:
            data = _fmu_bytes.get(digest)
        if data is None:
            raise RuntimeError(f"plant FMU {digest[:12]} was not sent to this worker")
        if fmu_digest(data) != digest:
            raise RuntimeError(f"plant FMU {digest[:12]} arrived damaged")
        import fmpy

        folder = _scratch_dir() / digest[:16]
        folder.mkdir(parents=True, exist_ok=True)
        fmu_path = folder / "plant.fmu"
        fmu_path.write_bytes(data)
        unzipdir = Path(fmpy.extract(str(fmu_path), unzipdir=str(folder / "unzipped")))
        _fmu_dirs[digest] = (fmu_path, unzipdir)
        _fmu_bytes.pop(digest, None)
        return fmu_path, unzipdir


def _plant(task: RunTask, data: bytes | None):
    """This thread's plant for the task's FMU and mapping, made once."""
    from .plant import FMUPlant

    plant_cfg = task.scenario.plant
    mapping = dict(getattr(plant_cfg, "map", None) or {})
    parameters = dict(getattr(plant_cfg, "parameters", None) or {})
    key = (task.fmu_digest, tuple(sorted(mapping.items())),
           tuple(sorted(parameters.items())))
    cache = getattr(_local, "plants", None)
    if cache is None:
        cache = _local.plants = {}
    plant = cache.get(key)
    if plant is None:
        fmu_path, unzipdir = _fmu_files(task.fmu_digest, data)
        if len(cache) >= 8:  # a sweep over plant parameters: keep a few
            old_key = next(iter(cache))
            _close(cache.pop(old_key))
        plant = FMUPlant(fmu_path, mapping=mapping or None,
                         parameters=parameters or None, unzipdir=unzipdir)
        cache[key] = plant
    return plant


def _close(plant: Any) -> None:
    for name in ("close", "terminate", "free"):
        fn = getattr(plant, name, None)
        if callable(fn):
            try:
                fn()
            except Exception:
                pass
            return


def worker_name() -> str:
    """``host:pid``, or the Dask worker's address when running on one."""
    dist = sys.modules.get("distributed")
    if dist is not None:
        try:
            return str(dist.get_worker().address)
        except (ValueError, AttributeError):
            pass
    return f"{socket.gethostname()}:{os.getpid()}"


def execute(task: RunTask, fmu: bytes | None = None) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run one scenario; never raises for a failing run.

    Returns ``(record, files)``: ``record`` holds ``run_id``, ``index``,
    ``overrides``, ``status``, ``message``, ``summary``, ``task_time`` and
    ``worker``; ``files`` maps names in the run folder to their bytes (empty
    when ``task.keep_files`` is False).
    """
    from . import master

    start = time.perf_counter()
    status, message, summary = "error", "", {}
    files: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory(prefix=f"run-{task.run_id}-",
                                     dir=_scratch_dir()) as tmp:
        out_dir = Path(tmp) if task.keep_files else None
        try:
            plant = _plant(task, fmu) if task.fmu_digest else None
            result = master.run(task.scenario, plant=plant, out_dir=out_dir)
            status = str(result.status)
            message = str(result.message or "")
            summary = dict(result.summary or {})
        except Exception as exc:  # a failing run is a result, not a crash
            status = "error"
            message = f"{type(exc).__name__}: {exc}"
            tb = traceback.format_exc(limit=6)
            if out_dir is not None:
                (out_dir / "error.txt").write_text(tb)
        if out_dir is not None:
            for path in sorted(out_dir.rglob("*")):
                if path.is_file():
                    data = path.read_bytes()
                    files[str(path.relative_to(out_dir))] = (
                        zlib.compress(data, 1) if task.compress else data)
    record = {
        "run_id": task.run_id,
        "index": task.index,
        "overrides": task.overrides,
        "status": status,
        "message": message,
        "summary": summary,
        "task_time": time.perf_counter() - start,
        "worker": worker_name(),
    }
    return record, files
