"""How ``fpt-cosim reproduce`` runs its stages: the worker pool and the record
of what was done.

A reproduction is a sequence of named stages (:class:`Stage`, listed in
:data:`cosim.reproduction.cases.STAGES`) run one after the other by
:func:`run_stages`. After each stage ``reproduce.json`` in the output folder
says which stages are done (``status`` ``running``), so whatever stops the
reproduction leaves a folder that says what it holds:

* Ctrl-C marks it ``interrupted``, an error ``failed`` with the error's
  message, and either propagates.

The co-simulations of a stage run on the sweep's local executor
(:func:`cosim.sweep.executors.execute_local`: the same worker processes,
environment and crash handling as ``fpt-cosim sweep``), other work of a stage
on its pool (:func:`cosim.sweep.executors.map_local`).
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Stage", "Pool", "run_stages", "save_manifest", "MANIFEST"]

#: The file in the output folder that records what the reproduction did.
MANIFEST = "reproduce.json"


# --------------------------------------------------------------------------- pool
def _tasks(items: Sequence[tuple[str, Path, Mapping[str, Any]]]):
    """The sweep tasks of (key, run folder, scenario overrides) and the plant
    FMUs' bytes by digest: each run writes its folder in place."""
    from ..master import plant_path
    from ..scenario import load_scenario
    from ..sweep.worker import RunTask, fmu_digest

    fmus: dict[str, bytes] = {}
    known: dict[Path, tuple[str, str]] = {}
    tasks = []
    for i, (key, folder, overrides) in enumerate(items):
        scenario = load_scenario(None, dict(overrides))
        digest, source = None, ""
        if scenario.plant.kind == "fmu":
            path = plant_path(scenario).resolve()
            if path not in known:
                data = path.read_bytes()
                known[path] = (fmu_digest(data), str(path))
                fmus[known[path][0]] = data
            digest, source = known[path]
        tasks.append(RunTask(key, i, dict(overrides), scenario, digest, source,
                             stage_dir=str(folder)))
    return tasks, fmus


class Pool:
    """Runs a reproduction's work in up to ``jobs`` worker processes (in this
    process for one job)."""

    def __init__(self, jobs: int):
        self.jobs = max(1, int(jobs))
        """Worker processes at most."""

    @property
    def _workers(self) -> int:
        return self.jobs if self.jobs > 1 else 0

    def run(self, items: Sequence[tuple[str, Path, Mapping[str, Any]]],
            on_result: Callable[[dict[str, Any]], None]) -> None:
        """Run the scenario of every (key, run folder, overrides) into its folder;
        ``on_result`` gets each run's record (``run_id`` is the key, ``status``,
        ``message``, ``summary``, ``task_time``) as it finishes."""
        from ..sweep.executors import execute_local
        from ..sweep.worker import execute

        tasks, fmus = _tasks(items)

        def deliver(record: dict[str, Any], files: dict[str, bytes]) -> None:
            if record.get("status") == "interrupted":   # Ctrl-C reached the run first
                raise KeyboardInterrupt
            on_result(record)

        execute_local(tasks, fmus, deliver, workers=self._workers, runner=execute)

    def map(self, fn: Callable, *iterables) -> list:
        """``fn`` over the arguments, in the workers; the results in order."""
        from ..sweep.executors import map_local

        return map_local(fn, list(zip(*iterables)), workers=self._workers)


# ------------------------------------------------------------------------- stages
@dataclass(frozen=True)
class Stage:
    """One named step of a reproduction."""

    name: str
    """Its name in ``reproduce.json``."""
    label: str
    """What it does, as the log and the messages say it."""
    run: Callable[[Any], None]
    """The step itself, given the reproduction's state."""


def save_manifest(root: Path, manifest: Mapping[str, Any]) -> None:
    """``manifest`` as ``root``/reproduce.json."""
    (root / MANIFEST).write_text(json.dumps(manifest, indent=2, default=_plain))


def _plain(value):
    """numpy numbers in the manifest as JSON numbers."""
    return float(value)


def run_stages(stages: Sequence[Stage], state: Any, root: Path,
               manifest: dict[str, Any]) -> None:
    """Run ``stages`` in order on ``state`` (its ``stage`` attribute set to the
    one running), recording each one done in ``manifest`` (written to
    ``root``/reproduce.json after each). Ctrl-C marks the manifest
    ``interrupted``, an error ``failed``; either propagates."""
    manifest.setdefault("times", {})
    done = manifest.setdefault("stages", [])
    manifest["status"] = "running"
    save_manifest(root, manifest)
    for stage in stages:
        t0 = time.perf_counter()
        state.stage = stage
        try:
            stage.run(state)
        except KeyboardInterrupt:
            _mark(root, manifest, "interrupted", stage, "interrupted")
            raise
        except BaseException as exc:
            _mark(root, manifest, "failed", stage, f"{type(exc).__name__}: {exc}")
            raise
        wall = time.perf_counter() - t0
        manifest["times"][stage.name] = wall
        done.append({"name": stage.name, "label": stage.label, "time": wall})
        save_manifest(root, manifest)
    manifest["status"] = "done"
    save_manifest(root, manifest)


def _mark(root: Path, manifest: dict[str, Any], status: str, stage: Stage, message: str) -> None:
    """``manifest`` marked ``status`` at ``stage``, written (best effort: the
    reason it stopped is what matters)."""
    manifest.update({"status": status, "stopped_in": stage.name, "message": message})
    with contextlib.suppress(OSError):
        save_manifest(root, manifest)

