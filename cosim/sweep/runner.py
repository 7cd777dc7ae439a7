"""Many co-simulations at once: expansion, bookkeeping and progress of a sweep.

A sweep file (see :mod:`cosim.sweep.spec`) expands to a list of runs, each a
set of overrides of one base scenario. The runs execute on a local process
pool (default) or on an existing ``dask.distributed`` cluster
(``--scheduler``); the plant FMU's bytes are sent to the workers, which need
no shared file system, and each worker keeps its FMU instance across runs.
Results go to one folder (see :mod:`cosim.sweep.store`); an interrupted
sweep continues with ``--resume``.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import (Interrupted, UserError, check_memory, checkpoint, format_bytes, how,
                      output_folder, read_toml, sigterm_interrupts)
from .executors import Runner, execute_dask, execute_local
from .spec import RunSpec, SweepSpec, expand, grid_from_strings, parse_sweep_table
from .store import SweepStore
from .worker import RunTask, execute, fmu_digest

__all__ = [
    "Sweep",
    "SweepOutcome",
    "SweepInterrupted",
    "load_sweep",
    "run_sweep",
    "Progress",
    "check_sweep_size",
    "CONFIRM_RUNS",
    "SWEEP_POINTS",
]

#: Sweeps of more runs than this run only when asked explicitly (``yes``, ``--yes``):
#: every run is expanded and checked before the first one runs.
CONFIRM_RUNS = 10_000
#: Memory and time it takes to expand and check one run before the sweep starts
#: (measured: 4.5 kB and 1.8 ms per run on the 2-core development machine; taken
#: from above).
RUN_SETUP_BYTES, RUN_SETUP_SECONDS = 6_000, 2e-3
#: The point of :data:`cosim.errors.SIGNAL_AT` in a sweep: after a run's record is stored.
SWEEP_POINTS = ("sweep:result",)


class SweepInterrupted(Interrupted):
    """A sweep stopped by a signal; ``message`` says what is kept."""

    def __init__(self, signum: int, message: str):
        super().__init__(signum)
        self.message = message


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
               sets: Sequence[str] = (), seed: int | None = None, yes: bool = False) -> Sweep:
    """Read a sweep file and add the command line's ``--grid FIELD=V1,V2`` and
    ``--set FIELD=V``.

    The sweep file is a scenario file (the base of every run; entries it lacks
    take the paper's values) with a ``[sweep]`` table, or holds only the
    ``[sweep]`` table with ``base = "scenario.toml"`` (relative to the sweep
    file). Without ``path`` the base is the paper's scenario. A sweep of more
    than :data:`CONFIRM_RUNS` runs needs ``yes`` (:func:`check_sweep_size`).
    """
    from ..scenario import (PAPER_SCENARIO, apply_overrides, load_scenario, resolve_paths,
                            scenario_from_dict)

    table: dict[str, Any] = {}
    base = PAPER_SCENARIO
    if path is not None:
        path = Path(path)
        data = read_toml(path, "sweep file")
        table = data.pop("sweep", {})
        if not isinstance(table, dict):
            raise UserError(f"{path}: [sweep] must be a table")
        if table.get("base"):
            if data:
                raise UserError(f"{path}: give the base scenario either as [sweep] "
                                "base = FILE or as tables in this file, not both")
            base = load_scenario(path.parent / str(table["base"]))
        else:
            resolve_paths(data, path.parent)  # relative to the sweep file
            try:
                base = scenario_from_dict(data)
            except UserError as exc:
                raise UserError(f"{path}: {exc}") from None
    table = dict(table)
    if grid:
        merged = dict(table.get("grid", {})) if isinstance(table.get("grid", {}), dict) else {}
        extra = grid_from_strings(grid)
        again = [name for name in extra if name in merged]
        if again:
            raise UserError(f"--grid {again[0]}: the sweep file sweeps it already ([sweep.grid]); "
                            "give its values in one place")
        merged.update(extra)
        table["grid"] = merged
    if seed is not None:
        table["seed"] = seed
    spec = parse_sweep_table(table)
    check_sweep_size(spec, yes)
    if sets:
        base = apply_overrides(base, list(sets))
    return Sweep(base, spec, tuple(expand(spec)), str(path or ""))


def check_sweep_size(spec: SweepSpec, yes: bool = False) -> None:
    """Refuse, before anything is expanded, a sweep whose runs cannot be set up
    in the memory available, and one of more than :data:`CONFIRM_RUNS` runs
    unless ``yes``; both messages give the number and its factors."""
    n = len(spec)
    if n <= CONFIRM_RUNS and n * RUN_SETUP_BYTES < (64 << 20):
        return
    factors = " x ".join(f"{len(f.rows)} {'/'.join(f.fields)}" for f in spec.factors)
    what = f"the sweep's {n} runs ({factors})"
    check_memory(n * RUN_SETUP_BYTES, what + " to set up")
    if n > CONFIRM_RUNS and not yes:
        raise UserError(f"{what} are more than {CONFIRM_RUNS}: setting them up takes about "
                        f"{format_bytes(n * RUN_SETUP_BYTES)} and "
                        f"{_clock(n * RUN_SETUP_SECONDS)} before the first run; pass --yes to "
                        "run them, or sweep fewer values")


def _resolve_tasks(sweep: Sweep, *, keep_files: bool, stream=None
                   ) -> tuple[list[RunTask], dict[str, bytes]]:
    """Scenarios of every run (checked here, before anything runs) and the
    bytes of the files they need on a worker (plant FMUs, nominal time
    series), by content hash. With ``stream``, a long sweep says every few
    seconds how far the checking is."""
    from ..scenario import apply_overrides

    fmus: dict[str, bytes] = {}
    digests: dict[tuple[str, int], tuple[str, str]] = {}
    series: dict[str, str] = {}
    tasks = []
    shown = time.perf_counter()
    for run in sweep.runs:
        if stream is not None and time.perf_counter() - shown > 2.0:
            shown = time.perf_counter()
            stream.write(f"sweep: checked {run.index} of {len(sweep.runs)} runs\n")
            stream.flush()
        try:
            scenario = apply_overrides(sweep.base, run.overrides)
        except UserError as exc:
            raise UserError(f"sweep run {run.index} ({run.overrides}): {exc}") from None
        if scenario.plant.kind == "fmu" and scenario.plant.ssp:
            scenario = _without_ssp(scenario)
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
                             digest, source, keep_files=keep_files, nominal_digest=nominal,
                             keep=sweep.spec.keep))
    return tasks, fmus


def _without_ssp(scenario):
    """The scenario with the plant of its SSP (``plant.ssp``) as ``plant.fmu``,
    ``plant.map`` and ``plant.parameters``: the FMU travels to the workers as any
    plant FMU does, and no worker needs the SSP file."""
    from ..master import plant_arguments, plant_path

    mapping, parameters, _ = plant_arguments(scenario)
    plant = dataclasses.replace(scenario.plant, ssp="", fmu=str(plant_path(scenario)),
                                map=mapping, parameters=parameters)
    return dataclasses.replace(scenario, plant=plant)


def _fmu_path(fmu: str, fmi_version: int) -> Path:
    if fmu:
        from ..errors import input_file

        return input_file(fmu, "plant FMU")
    import plant_fmu

    try:
        return Path(plant_fmu.build(fmi_version))
    except plant_fmu.BuildError as exc:
        raise UserError(str(exc)) from None


def manifest_of(sweep: Sweep) -> dict[str, Any]:
    from ..scenario import scenario_to_dict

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


def run_sweep(sweep: Sweep, out_dir: str | Path, *, workers: int | None = None,
              scheduler: Any = None, resume: bool = False, retry_failed: bool = False,
              summary_only: bool = False, progress: bool = True,
              runner: Runner = execute, stream=None) -> SweepOutcome:
    """Run every run of ``sweep`` not yet recorded in ``out_dir``.

    ``workers``: local pool size (default: the number of cores; 0 runs in this
    process). ``scheduler``: run on a Dask cluster instead (address, scheduler
    file or ``distributed.Client``). ``runner`` is the worker-side function
    (replaceable for tests of the bookkeeping). sweep.json's ``status`` says
    "running", then "done" or "interrupted". The first SIGINT or SIGTERM stops
    the workers, writes summary.csv of the runs done and raises
    :class:`SweepInterrupted`.
    """
    # every run's scenario is checked before the output folder is touched
    output_folder(out_dir, "the sweep")
    summary_only = summary_only or sweep.spec.keep == ()
    all_tasks, all_fmus = _resolve_tasks(sweep, keep_files=not summary_only,
                                         stream=(stream or sys.stderr) if progress else None)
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
        used = {t.fmu_digest for t in tasks} | {t.nominal_digest for t in tasks}
        fmus = {d: data for d, data in all_fmus.items() if d in used}
        before_failed = sum(1 for t in all_tasks if t.run_id in skip
                            and store.records[t.run_id].get("status") != "ok")
        bar = Progress(len(sweep.runs), len(all_tasks) - len(tasks), stream, enabled=progress,
                       already_failed=before_failed)
        run = _SweepRun(store, bar)
        with sigterm_interrupts() as ints:
            _execute(run, tasks, fmus, ints, scheduler=scheduler, workers=workers,
                     runner=runner)
        failed = sum(1 for r in store.rows() if r.get("status") != "ok")
        return SweepOutcome(Path(out_dir), len(sweep.runs), len(all_tasks) - len(tasks),
                            bar.new, failed, run.wall, run.task_time)
    finally:
        store.close()


class _SweepRun:
    """The bookkeeping of one call of :func:`run_sweep`: each finished run's
    record into the store, the progress line, summary.csv every few seconds."""

    def __init__(self, store: SweepStore, bar: Progress):
        self.store, self.bar = store, bar
        self.task_time = 0.0
        self.wall = 0.0
        self._last_summary = time.perf_counter()

    def deliver(self, record: dict[str, Any], files: dict[str, bytes]) -> None:
        if record.get("status") == "interrupted":
            return  # stopped by Ctrl-C, not a result: runs again on --resume
        if self.store.add(record, files):
            bt = record.get("task_time")
            self.task_time += bt if isinstance(bt, float) and bt == bt else 0.0
            self.bar.update(record.get("status") == "ok")
            now = time.perf_counter()
            if now - self._last_summary > 2.0:
                self.store.write_summary()
                self._last_summary = now
            checkpoint(SWEEP_POINTS[0])


def _execute(run: _SweepRun, tasks, fmus, ints, *, scheduler, workers, runner) -> None:
    """Run ``tasks`` on the cluster or the local pool; a signal stops the workers
    (they are killed), summary.csv and sweep.json are written, and
    :class:`SweepInterrupted` says what is kept."""
    store, bar = run.store, run.bar
    start = time.perf_counter()
    store.set_status("running")
    try:
        if tasks:
            if scheduler is not None:
                execute_dask(tasks, fmus, run.deliver, scheduler=scheduler, runner=runner)
            else:
                n = (os.cpu_count() or 1) if workers is None else workers
                execute_local(tasks, fmus, run.deliver, workers=n, runner=runner)
    except KeyboardInterrupt as exc:
        with ints.stopping():
            run.wall = time.perf_counter() - start
            signum = ints.first or getattr(exc, "signum", 2)
            message = (f"interrupted ({how(signum)}) after {bar.new} run(s) of this sweep "
                       f"({bar.done} of {bar.total} recorded): they are kept in "
                       f"{store.out_dir} (summary.csv; sweep.json says \"interrupted\"), and "
                       "--resume runs the others")
            store.write_summary()
            store.clean_stages()     # the folders of the runs the workers were in
            bar.close()
            store.set_status("interrupted", message)
        raise SweepInterrupted(signum, message) from None
    run.wall = time.perf_counter() - start
    store.write_summary()
    bar.close()
    store.set_status("done")
