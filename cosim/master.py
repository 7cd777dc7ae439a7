"""The co-simulation master: one fixed-step loop closing the controller around a plant.

The master owns time: step ``k`` runs at ``t_k = t0 + k dt`` on an integer
counter. Every ``R = horizon.replan_every`` steps it plans a horizon of G grid
points (eq. (10a)) starting at the current grid index -- chained from the last
plan (x_1, x_2 = the planned points at the new start) or from the plant's
measured state -- warm-started from the previous plan. In each step it takes
the planned position, velocity and acceleration at the step (finite differences
on the planned grid), asks the adaptive tracker for the force, sets it on the
plant, steps the plant by dt and reads its response.

The steps are made by the loop below (the reference) or, for a Co-Simulation
FMU with a compiled solver and model, by the same loop compiled
(:mod:`cosim.compiled_loop`; ``master.loop`` chooses), which gives the same results.

A run ends with a status: "ok"; "controller_diverged" (a horizon solve
diverged or the force is not finite); "plant_diverged" (the plant's outputs are
not finite); "fmu_discard", "fmu_error", "fmu_fatal", "fmu_terminated",
"fmu_init_failed" (an FMU call failed); "fmu_crashed" (the process of an
isolated FMU died); "interrupted" (Ctrl-C, or SIGTERM for
the command line); "setup_error"; "output_error" (the run folder could not be
written); "internal_error" (an unexpected exception, re-raised after writing).
Whatever was recorded is written to the run folder in every case: its run.json
says "running" from the start of the run until every other file is in place.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import math
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import Interrupted, UserError
from .metrics import run_metrics
from .plants import FMUError, FMUPlant, ModelPlant
from .results import (
    RunFolderError,
    Recorder,
    package_versions,
    start_run_folder,
    write_meta,
    write_run,
)
from .scenario import (
    PAPER_SCENARIO,
    Scenario,
    absolute_paths,
    resolve_model,
    scenario_to_dict,
    scenario_to_toml,
)
from .signals import plant_units
from .summary import format_summary  # noqa: F401 - its home is cosim.summary

__all__ = ["run", "RunResult", "resolve_model", "make_plant", "make_controller", "make_nominal",
           "EXIT_CODES", "ProgressBar", "Pacer"]

#: Process exit code of ``fpt-cosim run`` per run status.
EXIT_CODES = {
    "ok": 0, "setup_error": 2, "controller_diverged": 4, "plant_diverged": 4,
    "fmu_discard": 3, "fmu_error": 3, "fmu_fatal": 3, "fmu_terminated": 3,
    "fmu_init_failed": 3, "fmu_crashed": 3, "interrupted": 130, "output_error": 5,
}

@dataclass
class RunResult:
    """Outcome of :func:`run`: recorded columns, summary metrics and status."""

    status: str
    message: str
    steps: dict[str, np.ndarray]
    horizons: dict[str, np.ndarray]
    detail: dict[str, np.ndarray]
    summary: dict[str, Any]
    scenario: Scenario
    fmu: dict[str, Any] = field(default_factory=dict)
    out_dir: Path | None = None
    warnings: list[str] = field(default_factory=list)
    """What the run found worth saying before it started (also in run.json)."""
    diagnostics: list[str] = field(default_factory=list)
    """The Python warnings raised during the run, each once (also in run.json)."""
    loop: str = "python"
    """The loop that ran the steps: "compiled" or "python" (run.json's ``master``)."""
    loop_note: str = ""
    """Why the Python loop ran where ``master.loop`` is "auto" ("" otherwise)."""
    signum: int = 0
    """The signal that interrupted the run (0: Ctrl-C or none)."""
    outputs: dict[str, np.ndarray] = field(default_factory=dict)
    """``time`` and the recorded FMU variables (``output.variables``; outputs.csv)."""

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def exit_code(self) -> int:
        """:data:`EXIT_CODES` of the status; 128 + the signal's number for a run
        interrupted by a signal other than SIGINT (143 for SIGTERM)."""
        if self.status == "interrupted" and self.signum:
            return 128 + self.signum
        return EXIT_CODES.get(self.status, 1)


def _interruption(exc: KeyboardInterrupt) -> tuple[str, int]:
    """How the run was interrupted (for its message) and the signal's number."""
    if isinstance(exc, Interrupted):
        return f"interrupted ({exc.name})", exc.signum
    return "interrupted (Ctrl-C)", 0


# --- building the parts -----------------------------------------------------------

def builtin_fmu(fmi_version: int) -> Path:
    """The van der Pol plant FMU, built (and cached) on demand."""
    try:
        import plant_fmu
    except ImportError as exc:  # pragma: no cover - broken installation
        raise UserError(f"cannot import plant_fmu to build the plant FMU: {exc}") from None
    try:
        return Path(plant_fmu.build(fmi_version))
    except plant_fmu.BuildError as exc:
        raise UserError(f"cannot build the plant FMU: {exc}") from None


def plant_arguments(s: Scenario) -> tuple[dict[str, str], dict[str, Any], dict[str, Any]]:
    """``(mapping, parameters, options)`` of the FMU plant the scenario describes:
    the built-in FMU gets the parameters of ``models.plant`` and the initial
    state, a user FMU only ``plant.parameters``, the plant of an SSP
    (``plant.ssp``) its mapping and parameter values, updated by ``plant.map``
    and ``plant.parameters``."""
    p = s.plant
    mapping = dict(p.map)
    if p.ssp:
        from .export.ssp import read_ssp

        system = read_ssp(p.ssp)
        mapping = {**system.mapping, **p.map}
        params = {**system.parameters, **p.parameters}
    elif p.fmu:
        params = dict(p.parameters)
    else:
        params = {**dataclasses.asdict(resolve_model(s.models.plant, "plant")),
                  "x0": p.x0, "v0": p.v0, **p.parameters}
    return mapping, params, {"interface": p.interface, "me_solver": p.me_solver,
                             "me_rtol": p.me_rtol, "me_atol": p.me_atol,
                             "me_substeps": p.me_substeps, "v0": p.v0}


def plant_path(s: Scenario) -> Path:
    """The plant FMU of the scenario: ``plant.fmu``, the plant of the SSP
    ``plant.ssp`` (extracted from it), or the built-in FMU."""
    p = s.plant
    if p.ssp:
        from .export.ssp import read_ssp

        return read_ssp(p.ssp).fmu
    return Path(p.fmu) if p.fmu else builtin_fmu(p.fmi_version)


def make_plant(s: Scenario):
    """The plant the scenario names (an FMUPlant or a ModelPlant), not yet reset."""
    p = s.plant
    if p.kind == "model":
        return ModelPlant(resolve_model(s.models.plant, "plant"), x0=p.x0, v0=p.v0)
    path = plant_path(s)
    mapping, params, options = plant_arguments(s)
    if p.isolate:
        from .plants.isolated import IsolatedPlant

        return IsolatedPlant(path, mapping, params, **options)
    return FMUPlant(path, mapping, params, **options)


def make_controller(s: Scenario):
    """``(model, problem, tracker)``: the controller's model (``models.approx``), the
    horizon problem and the adaptive tracker of the scenario."""
    from fpt_controller import AdaptiveTracker, HorizonProblem

    h = s.horizon
    approx = resolve_model(s.models.approx, "approx")
    try:
        problem = HorizonProblem(approx, G=h.G, dt=s.timing.dt, a_x=h.a_x, alpha_x=h.alpha_x,
                                 a_u=h.a_u, alpha_u=h.alpha_u, b_u=h.b_u,
                                 terminal_weight=h.terminal_weight,
                                 u_min=s.limits.u_min, u_max=s.limits.u_max)
        tracker = AdaptiveTracker(approx, lambda_=s.tracker.lambda_, a_dc=s.tracker.a_dc,
                                  enabled=s.tracker.adaptive, t_on=s.tracker.t_on,
                                  deformation=s.tracker.deformation,
                                  u_min=s.limits.u_min, u_max=s.limits.u_max,
                                  du_max=s.limits.du_max)
    except ValueError as exc:
        raise UserError(f"controller settings: {exc}") from None
    return approx, problem, tracker


def make_nominal(s: Scenario, n_points: int, x0: float | None = None,
                 v0: float | None = None):
    """The nominal trajectory on ``n_points`` grid points from t0: the CSV time
    series ``nominal.file`` if set, else the shape ``nominal.shape`` if set, else
    the generator. A generated one starts at ``(x0, v0)`` (default ``plant.x0``,
    ``plant.v0``), a shape with ``nominal.offset_from_plant`` at ``x0 +
    nominal.offset``: the run passes the plant's state after initialisation."""
    from fpt_controller import (NominalTrajectory, VanDerPol, generator_trajectory,
                                shape_trajectory)

    n, dt, force = s.nominal, s.timing.dt, s.nominal.force
    x0 = s.plant.x0 if x0 is None else float(x0)
    v0 = s.plant.v0 if v0 is None else float(v0)
    if n.file:
        t, x = _read_time_series(Path(n.file), n.column)
        grid = s.timing.t0 + dt * np.arange(n_points)
        return NominalTrajectory(np.interp(grid, t, x), dt, s.timing.t0)  # ends held
    if n.shape:
        try:
            pos = shape_trajectory(n.shape, n_points, dt, amplitude=n.amplitude,
                                   offset=n.offset + (x0 if n.offset_from_plant else 0.0),
                                   period=n.period, start=n.start, smoothing=n.smoothing,
                                   harmonics=n.harmonics)
        except ValueError as exc:
            raise UserError(f"nominal settings: {exc}") from None
        if n.hold or n.join:
            pos = _from_plant_state(s, pos, x0, v0)
        return NominalTrajectory(pos, dt, s.timing.t0)
    gen = resolve_model(s.models.generator, "generator")
    if s.nominal.generator == "model":
        if type(gen) is VanDerPol:  # frozen: its values are the key
            return _generated_nominal(gen, float(force), dt, n_points, x0, v0, s.timing.t0)
        pos = generator_trajectory(gen, force, dt, n_points - 1, x0, v0)
    else:
        params = {**dataclasses.asdict(gen), "x0": x0, "v0": v0}
        g = FMUPlant(builtin_fmu(s.plant.fmi_version), {}, params, instance_name="generator")
        try:
            g.reset(s.timing.t0)
            pos = np.empty(n_points)
            pos[0] = g.outputs()[0]
            g.set_input(force)
            t0 = s.timing.t0
            for i in range(1, n_points):
                g.step(t0 + (i - 1) * dt, dt)
                pos[i] = g.outputs()[0]
        finally:
            g.close()
    return NominalTrajectory(pos, dt, s.timing.t0)


def _from_plant_state(s: Scenario, pos, x0: float, v0: float):
    """A shape moved to where the controller's model holds the plant
    (``nominal.hold``) and joined from the plant's state (``nominal.join``),
    fpt_controller.trajectory; a UserError with the limits that would do."""
    from fpt_controller.trajectory import NominalError, hold_position, join_trajectory

    n, lim = s.nominal, s.limits
    model = resolve_model(s.models.approx, "approx")
    try:
        if n.hold:
            centre = n.offset + (x0 if n.offset_from_plant else 0.0)
            pos = pos + (hold_position(model, centre, lim.u_min, lim.u_max) - centre)
        if n.join:
            pos = join_trajectory(model, pos, s.timing.dt, x0, v0, lim.u_min, lim.u_max,
                                  time_constant=n.join)
    except NominalError as exc:
        hint = "" if exc.u_range is None else \
            f" (--set limits.u_min={exc.u_range[0]:.4g} --set limits.u_max={exc.u_range[1]:.4g})"
        raise UserError(f"nominal: {exc}{hint}") from None
    return pos


def _generated_nominal(gen, force: float, dt: float, n_points: int, x0: float, v0: float,
                       t0: float):
    """The generator's nominal for these inputs, made once per process: the runs
    of a sweep that does not vary them share it (a NominalTrajectory is frozen,
    its positions read-only). The floats are keyed by their exact bits (-0.0 is
    not 0.0 here: it starts the positions), the generator by its repr too."""
    return _nominal_of(gen, repr(gen), n_points,
                       *(float(v).hex() for v in (force, dt, x0, v0, t0)))


@functools.lru_cache(maxsize=8)
def _nominal_of(gen, key: str, n_points: int, force: str, dt: str, x0: str, v0: str, t0: str):
    from fpt_controller import NominalTrajectory, generator_trajectory

    force, dt, x0, v0, t0 = (float.fromhex(v) for v in (force, dt, x0, v0, t0))
    return NominalTrajectory(generator_trajectory(gen, force, dt, n_points - 1, x0, v0), dt, t0)


#: Plants that passed the probe in this process (a sweep probes each plant once).
_PROBED: set[tuple] = set()


def _probe(s: Scenario, model, plant, x: float, xd: float, fmu_info: dict) -> bool:
    """Refuse a plant this controller cannot drive (:mod:`cosim.plants.probe`), found
    by a short experiment on the plant itself (reset before each part); True
    when it ran, and the caller must reset the plant again before the run."""
    from .plants.probe import probe_plant

    lim = s.limits
    du = min(1.0, 0.25 * (lim.u_max - lim.u_min))
    sign = math.copysign(1.0, float(model.f_u(x, xd, 0.0)))
    names = fmu_info.get("mapping") or {}
    path = Path(fmu_info.get("path") or "")
    stamp = (path.stat().st_mtime_ns, path.stat().st_size) if path.is_file() else None
    key = (str(path), stamp, repr(plant_arguments(s)), s.timing.t0, s.timing.dt, du, sign)
    if key in _PROBED:
        return False
    probe_plant(plant, s.timing.t0, s.timing.dt, du, sign, names.get("x", "x"),
                names.get("u", "u"))
    _PROBED.add(key)
    return True


def _step_notes(fmu_info: dict, dt: float) -> list[str]:
    """A warning when ``dt`` does not suit the step the FMU declares: its
    DefaultExperiment stepSize, when it is another and the FMU does not say it
    can take communication steps of any size."""
    default = fmu_info.get("default_step")
    if not default or fmu_info.get("interface") != "cs" or fmu_info.get("variable_step"):
        return []
    if math.isclose(dt, default, rel_tol=1e-9) or math.isclose(dt / default, round(dt / default),
                                                               rel_tol=1e-9):
        return []
    return [f"timing.dt = {dt:g} s is not a multiple of the FMU's default step {default:g} s, "
            "and the FMU does not declare canHandleVariableCommunicationStepSize"]


def check_feasibility(s: Scenario, model, positions) -> list[str]:
    """Warnings about a nominal that needs more force (or force rate) than
    ``[limits]`` allow, estimated from ``model``; with ``limits.strict`` a
    UserError instead."""
    from fpt_controller import required_force

    lim = s.limits
    need = required_force(model, positions, s.timing.dt)
    if not need.size or not np.all(np.isfinite(need)):
        return []
    out = []
    lo, hi = float(need.min()), float(need.max())
    if lo < lim.u_min or hi > lim.u_max:
        out.append(f"the nominal needs forces from {lo:.4g} to {hi:.4g} N (estimated with the "
                   f"controller's model), beyond the limits [{lim.u_min:g}, {lim.u_max:g}] N: "
                   "the force will saturate and the plant fall behind the nominal")
    rate = float(np.max(np.abs(np.diff(need)))) / s.timing.dt if need.size > 1 else 0.0
    if rate > lim.du_max:
        out.append(f"the nominal needs the force to change by up to {rate:.4g} N/s, beyond "
                   f"limits.du_max = {lim.du_max:g} N/s")
    if out and lim.strict:
        raise UserError(out[0] + " (refused: limits.strict = true)")
    return out


def _read_time_series(path: Path, column: str) -> tuple[np.ndarray, np.ndarray]:
    """(time, positions) from a CSV file with a header line (``nominal.file``)."""
    where = f"nominal.file {str(path)!r}"
    try:
        with open(path, encoding="utf-8-sig") as f:  # a byte-order mark is no column name
            names = [n.strip().strip('"') for n in f.readline().strip().split(",")]
            data = np.loadtxt(f, delimiter=",", ndmin=2)
    except FileNotFoundError:
        raise UserError(f"{where} does not exist") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"{where} is not a CSV file of numbers with one header line: {exc}") \
            from None
    if column not in names:
        raise UserError(f"{where} has no column {column!r} (columns: {', '.join(names)}); "
                        "set nominal.column")
    if data.shape[0] < 1 or data.shape[1] != len(names):
        raise UserError(f"{where} has no data rows matching its header")
    t = data[:, names.index("time") if "time" in names else 0]
    x = data[:, names.index(column)]
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))) or np.any(np.diff(t) <= 0):
        raise UserError(f"{where}: times must increase strictly and all values be finite")
    return t, x


# --- progress ------------------------------------------------------------------------

class ProgressBar:
    """The run's progress on stderr (tqdm), shown once a run has taken ``delay`` s;
    called as ``bar(k, n_steps)``."""

    def __init__(self, delay: float = 1.0):
        self.delay = delay
        self._bar = None

    def __call__(self, k: int, n: int) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=n, unit="step", delay=self.delay, mininterval=0.1,
                             leave=False, file=sys.stderr, dynamic_ncols=True)
        self._bar.update(k - self._bar.n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _progress(progress, s: Scenario):
    """The progress callback of a run: ``output.progress`` "auto" draws a bar only
    when stderr is a terminal (a log gets no bar), "on" always, "off" never."""
    if callable(progress):
        return progress
    if progress is None:
        progress = {"auto": "auto", "on": True, "off": False}[s.output.progress]
    if progress is False or (progress == "auto" and not sys.stderr.isatty()):
        return None
    return ProgressBar(delay=0.0 if progress is True else 1.0)


# --- pacing ---------------------------------------------------------------------------

class Pacer:
    """Soft real-time pacing of the steps (``master.realtime``), as OMSimulator's
    ``--realTime``: :meth:`wait` holds step ``k`` until its start time
    ``start + k * period`` on ``clock`` and returns how late the step starts; a
    run of n steps ends with ``wait(n)``, so it lasts its schedule.

    The schedule is fixed by the first step and never shifted: a step whose
    start time has passed starts at once and is late by the difference; the
    steps after it start as soon as each one's own start time has come, never
    before it, so a run behind its schedule runs only the steps already due
    back to back until it has caught up, and ends when its schedule does.

    The wait sleeps until ``spin`` seconds before the start time, then polls the
    clock until it has come (``time.sleep`` wakes up late, about 0.1 ms on the
    development machine; docs/cosim.md has the figures). ``clock`` and
    ``sleep`` can be replaced (the tests drive a simulated clock).
    """

    #: Seconds before a start time at which the wait stops sleeping and polls
    #: (longer than time.sleep's usual overshoot; docs/cosim.md has the measurements).
    SPIN = 2e-4

    def __init__(self, period: float, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep, spin: float | None = None):
        if not period > 0:
            raise ValueError(f"the period must be > 0, got {period}")
        self.period, self.clock, self.sleep = period, clock, sleep
        self.spin = self.SPIN if spin is None else spin
        self.start = math.nan

    def begin(self, start: float | None = None) -> None:
        """Fix the schedule: step 0 starts at ``start`` (default: now)."""
        self.start = self.clock() if start is None else start

    def wait(self, k: int) -> float:
        """Wait for the start time of step ``k``; how late it starts (s, >= 0)."""
        due = self.start + k * self.period
        clock = self.clock
        now = clock()
        if due - now > self.spin:
            self.sleep(due - now - self.spin)
            now = clock()
        while now < due:
            now = clock()
        return now - due


# --- the loop ---------------------------------------------------------------------------

def _builtin_plant(fmu_info: dict) -> bool:
    """Whether the FMU is a build of the built-in van der Pol plant (any path: an
    SSP's copy, a build with other parameters), whose model the paper's is."""
    from plant_fmu.modeltable import GENERATION_TOOL

    return fmu_info.get("model_name") == "vanderpol" \
        and fmu_info.get("generation_tool") == GENERATION_TOOL


def unidentified_plant(s: Scenario, fmu_info: dict) -> str:
    """Why the controller cannot drive the scenario's plant FMU, with the command
    that identifies a model of it, or "": the paper's van der Pol set
    (``models.approx`` as the paper's) is no model of a user FMU that is not a
    build of the built-in plant (``run --plant`` identifies one, docs/identify.md)."""
    import shlex

    import tomli_w

    user_fmu = s.plant.fmu or s.plant.ssp
    if s.plant.kind != "fmu" or not user_fmu or s.models.approx != PAPER_SCENARIO.models.approx \
            or _builtin_plant(fmu_info):
        return ""
    mapping, params, _ = plant_arguments(s)
    fmu = Path(fmu_info.get("path") or user_fmu)
    out = f"{fmu.stem}.toml"
    words = ["fpt-cosim", "identify", str(fmu), "--map", ",".join(f"{r}={v}" for r, v in
                                                                mapping.items())]
    words += [f"--param={k}={tomli_w.dumps({'v': v})[4:].strip()}" for k, v in params.items()]
    if math.isfinite(s.limits.u_min) and math.isfinite(s.limits.u_max):
        words.append(f"--u-range={float(s.limits.u_min)!r},{float(s.limits.u_max)!r}")
    if s.plant.interface != "auto":
        words += ["--fmi-interface", s.plant.interface]
    words += ["--isolate"] * s.plant.isolate + ["--out", out]
    return (f"the controller's model is the paper's van der Pol set '{s.models.approx}' (eq. 9), "
            f"not a model of {fmu.name}: identify one first, {shlex.join(words)}, then run "
            f"fpt-cosim run --config {out} (fpt-cosim run --plant {fmu.name} --map ... does both)")


def _choose_loop(s: Scenario, plant, solver, problem, tracker, positions, rec):
    """``(compiled loop or None, note)``: the compiled loop (:mod:`cosim.compiled_loop`,
    compiled or loaded here, before the clock starts) when ``master.loop`` is
    "compiled", or "auto" and the run allows it; None runs the Python loop below,
    and the note says why where "auto" chose it. "compiled" for a run that does not
    allow it is a UserError saying why."""
    if s.master.loop == "python":
        return None, ""
    from .compiled_loop import CompiledLoop, compiled_loop

    why = compiled_loop(s, plant, solver, problem, tracker)
    if why:
        if s.master.loop == "compiled":
            raise UserError(f"master.loop = compiled, but {why} (master.loop = auto runs "
                            "such a run in the Python loop)")
        return None, why
    fast = CompiledLoop(s, plant, solver, problem, tracker, positions, rec)
    fast.prepare()
    return fast, ""


def run(scenario: Scenario, *, plant=None, out_dir: str | Path | None = None,
        progress: bool | str | Callable[[int, int], None] | None = None,
        keep=None) -> RunResult:
    """Run ``scenario`` and return its :class:`RunResult`.

    Warnings raised while it runs (numpy's overflow in a diverging run, an
    FMU library's own) are recorded, not printed: they are the result's and
    run.json's ``diagnostics``.

    Parameters
    ----------
    scenario : the resolved scenario.
    plant : a :class:`~cosim.plants.Plant` to drive instead of the scenario's own
        (the caller keeps ownership; it is reset, not closed).
    out_dir : write the run folder here (also after a failure).
    progress : True / False / "auto" (a bar on stderr after ~1 s, on a terminal
        only), a callable ``progress(k, n_steps)``, or None for
        ``scenario.output.progress``.
    keep : the data files of the run folder to write (names of
        :data:`cosim.results.RESULT_FILES`; None: all); run.json is always written.

    Setup problems (bad FMU, mapping, settings) raise UserError after writing a
    run folder with status "setup_error"; failures during the run (FMU status,
    divergence, Ctrl-C) are returned as the result's status.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        return _run(scenario, plant, out_dir, progress, caught, keep)


def _run(scenario, plant, out_dir, progress, caught: list, keep=None) -> RunResult:
    from fpt_controller import SOLVERS, initial_guess, warm_start

    s = absolute_paths(scenario)
    h, tm = s.horizon, s.timing
    dt, t0, G, R = tm.dt, tm.t0, h.G, h.replan_every
    n_steps = s.n_steps
    n_h = -(-n_steps // R)
    try:
        solver = SOLVERS[h.solver](s.solver_options())
    except UserError as exc:
        _finish(s, Recorder(n_steps, n_h, G, 1), "setup_error", str(exc), {}, 0.0, out_dir,
                caught=caught, keep=keep)
        raise
    rec = Recorder(n_steps, n_h, G, solver.history_length)
    own_plant = plant is None
    fmu_info: dict[str, Any] = {"path": s.plant.fmu or None, "guid": None, "fmi_version": None}
    status, message = "ok", "completed"
    wall = 0.0
    bar = None

    notes: list[str] = []
    fast, loop_note = None, ""
    signum = 0

    def finish(status: str, message: str) -> RunResult:
        return _finish(s, rec, status, message, fmu_info, wall, out_dir, notes, caught, signum,
                       ("compiled" if fast is not None else "python", loop_note), keep)

    if out_dir is not None:  # a folder that cannot be written is refused before the run
        start_run_folder(out_dir, {"scenario": scenario_to_dict(s), "message": "started",
                                   "fmu": fmu_info, "versions": package_versions()})

    try:
        # --- setup -----------------------------------------------------------------
        try:
            approx, problem, tracker = make_controller(s)
            if plant is None:
                plant = make_plant(s)
            fmu_info = dict(getattr(plant, "fmu_info", fmu_info))
            if own_plant and s.plant.ssp and s.plant.kind == "fmu":
                fmu_info["ssp"] = s.plant.ssp  # the FMU's path is where it was extracted to
            if s.output.variables:
                rec.record_outputs(_recorded_units(plant, s.output.variables))
            # the run starts from where the plant is: its state after initialisation
            # starts the generated nominal and the first plan
            plant.reset(t0)
            x_start, xd_start, _ = plant.outputs()
            if own_plant and s.plant.kind == "fmu" and s.plant.probe \
                    and _probe(s, approx, plant, x_start, xd_start, fmu_info):
                plant.reset(t0)
            notes += _step_notes(fmu_info, dt)
            refusal = unidentified_plant(s, fmu_info) if own_plant else ""
            if refusal:
                raise UserError(refusal)
            nominal = make_nominal(s, n_steps + G, x_start, xd_start)
            notes += check_feasibility(s, approx, nominal.positions[:n_steps + 2])
            # one re-plan before the clock starts, on the run's own first nominal window:
            # the compiled core is built (on first use) or loaded here, not in the loop
            first = solver.solve(problem, 0.0, 0.0, nominal.positions[:G],
                                 initial_guess(problem, 0.0, 0.0), eigenvalues=h.eigenvalues)
            warm_start(problem, first, float(first.x[R]), float(first.x[R + 1]), h.warm_shift)
            fast, loop_note = _choose_loop(s, plant, solver, problem, tracker, nominal.positions,
                                           rec)
        except FMUError as exc:
            return finish(exc.status, str(exc))
        except UserError as exc:
            finish("setup_error", str(exc))
            raise

        # --- loop --------------------------------------------------------------------
        bar = _progress(progress, s)
        x_nom_all = nominal.positions  # n_steps + G points: every window k..k+G-1 is inside
        x_nom = x_nom_all.tolist()
        solve_time = math.nan
        # the step's signals carry the names of cosim.signals (the CSV columns)
        x, xd, _ = plant.outputs()
        xdd_prev = None
        plan = None
        solve, eig = solver.solve, h.eigenvalues
        chained = h.start == "chained"
        set_input, step, outputs = plant.set_input, plant.step, plant.outputs
        if rec.output_units and fast is None:
            step = _recording_step(plant, rec)
        tracker_step = tracker.step
        record = rec.step
        clock = time.perf_counter
        isfinite = math.isfinite
        inv_dt, inv_dt2 = 1.0 / dt, 1.0 / (dt * dt)
        plan_x = plan_xd = plan_xdd = ()
        # [disturbance]: noise on what the controller measures, a force it does not see
        noise_x, noise_v, force_d = _disturbances(s, n_steps)
        disturbed = s.disturbance.active
        xm, xdm = x, xd
        # master.realtime: each step waits for its start time on the wall clock
        pacer = Pacer(dt / s.master.realtime, clock) if s.master.realtime > 0 else None
        pace = pacer.wait if pacer is not None else None
        lateness = math.nan
        hz = -1
        k = 0
        gc_was_enabled = gc.isenabled()
        gc.disable()  # no collector pauses inside the fixed-rate loop (it allocates little)
        wall_start = clock()
        if pacer is not None:
            pacer.begin(wall_start)
        try:
            if fast is not None:  # the compiled loop (cosim.compiled_loop): the same steps
                status, message = fast.run(bar)
            for k in range(0 if fast is not None else n_steps):  # the Python loop
                t = t0 + k * dt
                if pace is not None:
                    lateness = pace(k)
                c0 = clock()
                if disturbed:
                    xm, xdm = x + noise_x[k], xd + noise_v[k]
                else:
                    xm, xdm = x, xd
                j = k % R
                if j == 0:
                    # re-plan from grid index k
                    if plan is None:  # the first plan starts from the plant's state
                        x1, x2 = xm, xm + dt * xdm
                        X0 = initial_guess(problem, x1, x2)
                    else:
                        if chained:
                            x1, x2 = float(plan.x[R]), float(plan.x[R + 1])
                        else:
                            x1, x2 = xm, xm + dt * xdm
                        X0 = warm_start(problem, plan, x1, x2, h.warm_shift)
                    ts = clock()
                    res = solve(problem, x1, x2, x_nom_all[k:k + G], X0, eigenvalues=eig)
                    solve_time = clock() - ts
                    hz += 1
                    if not res.success:
                        rec.horizon(t, res, solve_time)
                        status = "controller_diverged"
                        message = (f"the horizon solve diverged at t = {t:.6g} s "
                                   f"(horizon {hz}, {res.status}: {res.message})")
                        break
                    plan = res
                    px = res.x.tolist()
                    plan_x = px[:R]
                    plan_xd = [(px[i + 1] - px[i]) * inv_dt for i in range(R)]
                    plan_xdd = [(px[i + 2] - 2.0 * px[i + 1] + px[i]) * inv_dt2 for i in range(R)]
                x_opt, xd_opt, xdd_opt = plan_x[j], plan_xd[j], plan_xdd[j]
                u = tracker_step(t, xm, xdm, x_opt, xd_opt, xdd_opt, xdd_prev)
                controller_time = clock() - c0
                if j == 0:
                    rec.horizon(t, plan, solve_time)  # recording is not the controller's time
                if not isfinite(u):
                    record((t, x_nom[k], x_opt, xd_opt, xdd_opt, x, xd, math.nan,
                            tracker.xdd_des, tracker.r, u, controller_time, hz, tracker.saturated,
                            lateness))
                    status = "controller_diverged"
                    message = f"the controller's force is not finite (u = {u}) at t = {t:.6g} s"
                    break
                set_input(u + force_d[k] if disturbed else u)
                step(t, dt)
                x_next, xd_next, xdd = outputs()
                record((t, x_nom[k], x_opt, xd_opt, xdd_opt, x, xd, xdd,
                        tracker.xdd_des, tracker.r, u, controller_time, hz, tracker.saturated,
                        lateness))
                if not (isfinite(x_next) and isfinite(xd_next)):
                    status = "plant_diverged"
                    message = (f"the plant's outputs are not finite (x = {x_next}, xd = {xd_next}) "
                               f"at t = {t + dt:.6g} s")
                    break
                xdd_prev, x, xd = xdd, x_next, xd_next
                if bar is not None and not (k & 255):
                    bar(k, n_steps)
            else:
                if pace is not None:  # a paced run ends when its last step's slot does
                    pace(n_steps)
        except FMUError as exc:
            status, message = exc.status, str(exc)
        except KeyboardInterrupt as exc:
            k = k if fast is None else fast.at
            status = "interrupted"
            how, signum = _interruption(exc)
            message = f"{how} at t = {t0 + k * dt:.6g} s after {rec.k} steps"
        except Exception as exc:  # a bug: keep what was recorded, then let it surface
            k = k if fast is None else fast.at
            wall = clock() - wall_start
            finish("internal_error", f"{type(exc).__name__} at t = {t0 + k * dt:.6g} s: {exc}")
            raise
        finally:
            if gc_was_enabled:
                gc.enable()
        wall = clock() - wall_start
        if bar is not None:
            bar(rec.k, n_steps)
            if hasattr(bar, "close"):
                bar.close()
        return finish(status, message)
    except KeyboardInterrupt as exc:
        how, signum = _interruption(exc)
        return finish("interrupted", f"{how} during setup")
    finally:
        if own_plant and plant is not None:
            plant.close()


def _recorded_units(plant, names: list[str]) -> dict[str, str]:
    """Name -> unit of the FMU variables ``output.variables`` records, checked
    against the plant's model description."""
    if not hasattr(plant, "record_variables"):
        raise UserError(f"output.variables records variables of an FMU, which this run's plant "
                        f"({type(plant).__name__}) does not offer: it needs plant.kind = "
                        "\"fmu\"")
    return plant.record_variables(names)


def _recording_step(plant, rec: Recorder):
    """``plant.step`` that then reads the recorded FMU variables into the row of
    the next step (row 0, the values after initialisation, read now): row k
    holds the values at t_k, the same instant as the step's x."""
    read, inner, rows = plant.recorded_values, plant.step, rec.outputs
    rows[rec.k] = read()

    def step(t: float, dt: float) -> None:
        inner(t, dt)
        rows[rec.k + 1] = read()
    return step


def _disturbances(s: Scenario, n_steps: int) -> tuple[list[float], list[float], list[float]]:
    """Per step: the noise on the measured position and velocity, and the force
    added to the plant's input (``[disturbance]``; empty lists when none is set)."""
    d = s.disturbance
    if not d.active:
        return [], [], []
    rng = np.random.default_rng(d.seed)
    noise = rng.standard_normal((2, n_steps))
    t = s.timing.t0 + s.timing.dt * np.arange(n_steps)
    force = (d.force_step * (t >= d.force_step_time - 1e-12)
             + d.force_sine * np.sin(2.0 * np.pi * d.force_sine_hz * t))
    return (d.noise_x * noise[0]).tolist(), (d.noise_v * noise[1]).tolist(), force.tolist()


def _finish(s: Scenario, rec: Recorder, status: str, message: str, fmu_info: dict,
            wall: float, out_dir, notes: list[str] = (), caught: list = (),
            signum: int = 0, loop: tuple[str, str] = ("python", ""), keep=None) -> RunResult:
    steps, horizons, detail = rec.step_columns(), rec.horizon_columns(), rec.detail()
    summary = run_metrics(steps, horizons, detail, dt=s.timing.dt, wall_time=wall,
                          replan_every=s.horizon.replan_every, realtime=s.master.realtime)
    diagnostics = list(dict.fromkeys(f"{w.category.__name__}: {w.message} ({Path(w.filename).name}"
                                     f":{w.lineno})" for w in caught))
    result = RunResult(status, message, steps, horizons, detail, summary, s, fmu_info,
                       warnings=list(notes), diagnostics=diagnostics, signum=signum,
                       loop=loop[0], loop_note=loop[1], outputs=rec.output_columns())
    if out_dir is not None:
        meta = {"scenario": scenario_to_dict(s), "status": status, "message": message,
                "warnings": list(notes), "diagnostics": diagnostics, "fmu": fmu_info,
                "master": {"loop": loop[0], "note": loop[1]},
                "units": plant_units(fmu_info.get("units")), "versions": package_versions(),
                "summary": summary}
        if rec.output_units:
            meta["outputs"] = {"file": "outputs.csv", "units": rec.output_units}
        toml = scenario_to_toml(s) if keep is None or "scenario.toml" in keep else None
        _write_folder(result, out_dir, rec, meta, toml, keep)
    return result


def _write_folder(result: RunResult, out_dir, rec: Recorder, meta: dict, toml: str | None,
                  keep=None) -> None:
    """Write the run folder of ``result``. When that fails (a full disk, a
    read-only folder) the result becomes "output_error", with the run's own
    status in its message; when a second Ctrl-C stops the writing, the run stays
    "interrupted". Either way run.json marks the folder ``incomplete`` if it
    can still be written, and otherwise keeps saying "running"."""
    try:
        result.out_dir = write_run(out_dir, rec, meta, toml, result.scenario.output.format,
                                   keep=keep)
        return
    except RunFolderError as exc:
        result.message = (f"{exc}; the run's results are not all on disk (the run itself "
                          f"ended with status {result.status}: {result.message})")
        result.status = "output_error"
    except KeyboardInterrupt:
        result.message += ("; interrupted again while the run folder was written: "
                           "the folder is incomplete")
    try:
        write_meta(out_dir, {**meta, "status": result.status, "message": result.message,
                             "incomplete": True})
    except (RunFolderError, KeyboardInterrupt):
        pass
