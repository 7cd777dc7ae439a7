"""How ``fpt-cosim reproduce`` runs its stages: the output folder, the worker
pool, signals and the record of what was done.

A reproduction is a sequence of named stages (:class:`Stage`, listed in
:data:`cosim.reproduction.cases.STAGES`) run one after the other by
:func:`run_stages`. After each stage ``reproduce.json`` in the output folder
says which stages are done (``status`` ``running``), so whatever stops the
reproduction leaves a folder that says what it holds:

* the first SIGINT or SIGTERM ends the stage in progress (its worker processes
  are killed), marks ``reproduce.json`` ``interrupted`` with the stage it
  stopped and the stages done, and raises :class:`ReproductionInterrupted`
  (the command line prints its message and exits with 128 + the signal's
  number, 130 or 143); further signals while it stops are ignored;
* an error marks it ``failed`` with the error's message and propagates.

The co-simulations of a stage run on the sweep's local executor
(:func:`cosim.sweep.executors.execute_local`: the same worker processes,
environment and crash handling as ``fpt-cosim sweep``), other work of a stage
on its pool (:func:`cosim.sweep.executors.map_local`).

For tests of the interruption, the project's hook :data:`SIGNAL_AT`
(:data:`cosim.errors.SIGNAL_AT`; ``SIGNAME@POINT``, e.g.
``SIGTERM@g_study:result``) makes the process send itself that signal at a
named point: ``STAGE:start`` before a stage
runs, ``STAGE:result`` after each co-simulation of a stage has been recorded
(in the stages that run co-simulations; the others may still be running in the
workers).
"""

from __future__ import annotations

import contextlib
import json
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import errors
from ..errors import Interrupted, UserError, checkpoint, signal_points

__all__ = ["Stage", "Pool", "Signals", "ReproductionInterrupted", "prepare_out", "run_stages",
           "save_manifest", "checkpoint", "check_signal_at", "SIGNAL_AT", "EVENTS", "MANIFEST"]

#: The file in the output folder that records what the reproduction did.
MANIFEST = "reproduce.json"
#: The project's test hook (:data:`cosim.errors.SIGNAL_AT`): a signal the process
#: sends itself at a named point (``SIGNAME@POINT``).
SIGNAL_AT = errors.SIGNAL_AT
#: The signals that interrupt a reproduction.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


# ------------------------------------------------------------------ output folder
def prepare_out(out: str | Path) -> Path:
    """The output folder ``out``, created if it is missing (its parent must
    exist) and checked to be writable; a :class:`UserError` naming the cause
    otherwise (empty name, a file, a missing parent, a read-only place)."""
    if not str(out).strip():
        raise UserError("the output folder is empty: name the folder to write the "
                        "reproduction into")
    root = Path(out)
    where = f"cannot write the reproduction into {str(root)!r}"
    if root.exists() and not root.is_dir():
        raise UserError(f"{where}: it is a file, not a folder")
    parent = root.absolute().parent
    if not root.exists() and not parent.is_dir():
        raise UserError(f"{where}: its parent folder {str(parent)!r} does not exist"
                        if not parent.exists() else
                        f"{where}: {str(parent)!r} is not a folder")
    try:
        root.mkdir(exist_ok=True)
        with tempfile.TemporaryFile(dir=root):
            pass
    except OSError as exc:
        raise UserError(f"{where}: {exc.strerror or exc}") from None
    return root


# ------------------------------------------------------------------------ signals
class ReproductionInterrupted(Interrupted):
    """A reproduction stopped by a signal; ``message`` says what it interrupted
    and where the stages done are."""

    def __init__(self, signum: int, message: str):
        super().__init__(signum, signal.Signals(signum).name)
        self.message = message


class Signals:
    """SIGINT and SIGTERM as interruptions while a reproduction runs (in the
    main thread): the first raises (KeyboardInterrupt for SIGINT, as Python's
    own handler, :class:`cosim.errors.Interrupted` for SIGTERM), later ones are
    noted and ignored, so that stopping is not itself interrupted."""

    def __init__(self):
        self.signum = 0
        """The first signal received (0: none)."""

    def _handler(self, signum, frame):
        if self.signum:
            return
        self.signum = signum
        raise self.exception()

    def exception(self) -> KeyboardInterrupt:
        """The exception of the signal received (SIGINT's when none was)."""
        if self.signum in (0, signal.SIGINT):
            return KeyboardInterrupt()
        return Interrupted(self.signum, signal.Signals(self.signum).name)

    def stopping(self, exc: BaseException) -> int:
        """Note ``exc`` (an interruption raised here or by a handler of a stage,
        such as a sweep's) as the first signal; its number."""
        if not self.signum:
            self.signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
        return self.signum

    @contextlib.contextmanager
    def installed(self) -> Iterator[Signals]:
        """The handlers in place for the block (the previous ones restored after);
        outside the main thread, nothing is installed."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {s: signal.signal(s, self._handler) for s in SIGNALS}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)


#: The events of a stage that are points of :data:`SIGNAL_AT` (``STAGE:EVENT``).
EVENTS = ("start", "result")


def check_signal_at(stages: Sequence[Stage]) -> None:
    """A :class:`UserError` when :data:`SIGNAL_AT` is set but names no signal or
    no point of ``stages`` (a misspelt test hook would never fire)."""
    signal_points([f"{stage.name}:{event}" for stage in stages for event in EVENTS])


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

    def __init__(self, jobs: int, signals: Signals):
        self.jobs = max(1, int(jobs))
        """Worker processes at most."""
        self.signals = signals
        """The reproduction's signal handling (an interrupted run stops it)."""

    @property
    def _workers(self) -> int:
        return self.jobs if self.jobs > 1 else 0

    def run(self, items: Sequence[tuple[str, Path, Mapping[str, Any]]], stage: str,
            on_result: Callable[[dict[str, Any]], None]) -> None:
        """Run the scenario of every (key, run folder, overrides) into its folder;
        ``on_result`` gets each run's record (``run_id`` is the key, ``status``,
        ``message``, ``summary``, ``task_time``) as it finishes."""
        from ..sweep.executors import execute_local
        from ..sweep.worker import execute

        tasks, fmus = _tasks(items)

        def deliver(record: dict[str, Any], files: dict[str, bytes]) -> None:
            if record.get("status") == "interrupted":   # the signal reached the run first
                raise self.signals.exception()
            on_result(record)
            checkpoint(f"{stage}:result")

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
    """Its name in ``reproduce.json`` and in the points of :data:`SIGNAL_AT`."""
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


def run_stages(stages: Sequence[Stage], state: Any, root: Path, manifest: dict[str, Any],
               signals: Signals) -> None:
    """Run ``stages`` in order on ``state`` (its ``stage`` attribute set to the
    one running), recording each one done in ``manifest`` (written to
    ``root``/reproduce.json after each). A signal marks the manifest
    ``interrupted`` and raises :class:`ReproductionInterrupted`; an error marks
    it ``failed`` and propagates."""
    manifest.setdefault("times", {})
    done = manifest.setdefault("stages", [])
    manifest["status"] = "running"
    save_manifest(root, manifest)
    for i, stage in enumerate(stages, 1):
        t0 = time.perf_counter()
        state.stage = stage
        try:
            checkpoint(f"{stage.name}:start")
            stage.run(state)
        except KeyboardInterrupt as exc:
            signum = signals.stopping(exc)
            message = (f"interrupted by {signal.Signals(signum).name} during stage {i} of "
                       f"{len(stages)}, {stage.label!r} ({stage.name}); "
                       + _kept(done, root))
            _mark(root, manifest, "interrupted", stage, message)
            raise ReproductionInterrupted(signum, message) from None
        except BaseException as exc:
            _mark(root, manifest, "failed", stage, f"{type(exc).__name__}: {exc}")
            raise
        wall = time.perf_counter() - t0
        manifest["times"][stage.name] = wall
        done.append({"name": stage.name, "label": stage.label, "time": wall})
        save_manifest(root, manifest)
    manifest["status"] = "done"
    save_manifest(root, manifest)


def _kept(done: Sequence[Mapping[str, Any]], root: Path) -> str:
    if not done:
        return f"no stage was done; {root / MANIFEST} says so"
    names = ", ".join(d["name"] for d in done)
    return (f"the {len(done)} stage{'s' if len(done) != 1 else ''} done ({names}) are kept in "
            f"{root}, as {root / MANIFEST} records (status \"interrupted\"); the report is "
            "written only at the end")


def _mark(root: Path, manifest: dict[str, Any], status: str, stage: Stage, message: str) -> None:
    """``manifest`` marked ``status`` at ``stage``, written (best effort: the
    reason it stopped is what matters)."""
    manifest.update({"status": status, "stopped_in": stage.name, "message": message})
    with contextlib.suppress(OSError):
        save_manifest(root, manifest)

