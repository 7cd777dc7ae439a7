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
isolated FMU died); "interrupted" (SIGINT or SIGTERM); "output_error" (the
run folder could not be written); "internal_error" (an unexpected exception,
re-raised after writing). A setup error (settings, sizes, the FMU, the
mapping, an output folder that cannot take the run) raises UserError before
the run folder is touched; from then on whatever was recorded is in the run
folder in every case: the recorder streams its rows there as the run goes,
and run.json says "running" from the start of the loop until every other file
is in place.

A run is a sequence of named steps (:func:`_run`): check, set up, start the
folder, loop, finish; SIGINT and SIGTERM end it the same way in any of them
(:class:`cosim.errors.Interruptions`; docs/cosim.md has the table).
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

from .errors import (Interruptions, UserError, check_memory, checkpoint, format_bytes, how,
                     input_file)
from .metrics import run_metrics
from .plants import FMUError, FMUPlant, ModelPlant
from .results import (
    LOOP_POINT,
    SETUP_POINT,
    WRITE_POINT,
    Recorder,
    RunFolder,
    RunFolderError,
    check_run_folder,
    mapped,
    package_versions,
    write_meta,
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
           "EXIT_CODES", "ProgressBar", "Pacer", "check_run_size"]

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

        system = read_ssp(input_file(p.ssp, "plant.ssp"))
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

        return read_ssp(input_file(p.ssp, "plant.ssp")).fmu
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
    from .plants.probe import RESOLUTION, probe_plant

    lim = s.limits
    du = min(1.0, 0.25 * (lim.u_max - lim.u_min))
    gain = float(model.f_u(x, xd, 0.0))
    sign = math.copysign(1.0, gain)
    dt = s.timing.dt
    expected = abs(gain) * du * (2.0 * dt) ** 2 / 2.0   # d_2 by the controller's model
    if math.isfinite(expected) and expected <= 10.0 * RESOLUTION * max(1.0, abs(x)):
        raise UserError(f"timing.dt = {dt:g} s is too short for this plant: by the controller's "
                        f"model a force of +-{du:g} N moves the position by about "
                        f"{expected:.2g} m in two steps, which the check of the plant before "
                        "the run cannot tell from no response (nor can a controller whose "
                        "finite differences divide by dt^2); use a longer timing.dt")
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


#: Forces estimated at a time by :func:`check_feasibility`.
FEASIBILITY_BLOCK = 65536


def check_feasibility(s: Scenario, model, positions) -> list[str]:
    """Warnings about a nominal that needs more force (or force rate) than
    ``[limits]`` allow, estimated from ``model``; with ``limits.strict`` a
    UserError instead."""
    from fpt_controller import required_force

    lim = s.limits
    lo, hi, step, last = math.inf, -math.inf, 0.0, None
    # a window of positions at a time (two more than the forces it gives): the
    # same forces as the whole nominal at once, without its temporaries
    for start in range(0, max(0, len(positions) - 2), FEASIBILITY_BLOCK):
        need = required_force(model, positions[start:start + FEASIBILITY_BLOCK + 2],
                              s.timing.dt)
        if not np.all(np.isfinite(need)):
            return []
        lo, hi = min(lo, float(need.min())), max(hi, float(need.max()))
        edges = need if last is None else np.concatenate(([last], need))
        if edges.size > 1:
            step = max(step, float(np.max(np.abs(np.diff(edges)))))
        last = need[-1]
    if last is None:
        return []
    out = []
    if lo < lim.u_min or hi > lim.u_max:
        out.append(f"the nominal needs forces from {lo:.4g} to {hi:.4g} N (estimated with the "
                   f"controller's model), beyond the limits [{lim.u_min:g}, {lim.u_max:g}] N: "
                   "the force will saturate and the plant fall behind the nominal")
    rate = step / s.timing.dt
    if rate > lim.du_max:
        out.append(f"the nominal needs the force to change by up to {rate:.4g} N/s, beyond "
                   f"limits.du_max = {lim.du_max:g} N/s")
    if out and lim.strict:
        raise UserError(out[0] + " (refused: limits.strict = true)")
    return out


# --- sizes ---------------------------------------------------------------------------

#: Bytes per grid point of a horizon that the controller's problem and solver hold
#: at most (arrays of G, banded matrices of a few bands): an estimate from above
#: (about 190 were measured at G = 1e8).
GRID_POINT_BYTES = 512
#: Bytes per entry of a solve's iteration history (||grad Psi||, eigenvalues when
#: asked) held by the solver and the recorder together: an estimate from above.
HISTORY_BYTES = 64
#: Bytes per step a run holds besides the recorder's buffers: the nominal's
#: position, and per-step lists of a disturbed run.
STEP_BYTES, DISTURBED_STEP_BYTES = 8, 3 * 32
#: Bytes of the run folder per step (steps.csv, the spool) and per entry of a
#: horizon's row in the detail (spool and npz): estimates from above.
FOLDER_STEP_BYTES, FOLDER_ENTRY_BYTES = 400, 16


def _iteration_setting(s: Scenario, history_length: int) -> str:
    """The scenario key that sets the length of the iteration history."""
    from .scenario import solver_settings

    name = s.horizon.solver
    values = s.solvers.get(name, {})
    return next((st.key for st in solver_settings(name) if st.base_type is int
                 and values.get(st.name) == history_length - 1), f"the {name} iterations")


def _count(n: int) -> str:
    """A count as a message shows it: in full up to 10^12, else to 3 digits."""
    return str(n) if n < 10**12 else f"{float(n):.3g}"


def run_sizes(s: Scenario, history_length: int) -> dict[str, tuple[str, float, float]]:
    """What a run of ``s`` takes beyond the interpreter, by the setting it grows
    with: ``{key: (what, memory bytes, folder bytes)}``, estimates from above."""
    h = s.horizon
    n = float(s.n_steps)
    n_h = math.ceil(n / h.replan_every)
    per_step = STEP_BYTES + (DISTURBED_STEP_BYTES if s.disturbance.active else 0)
    entries = (1 + (2 if h.eigenvalues else 0)) * history_length
    return {
        "timing.t_end": (f"{_count(s.n_steps)} steps of dt = {s.timing.dt:g} s", per_step * n,
                         FOLDER_STEP_BYTES * n),
        "horizon.G": (f"horizons of {_count(h.G)} grid points", GRID_POINT_BYTES * float(h.G),
                      FOLDER_ENTRY_BYTES * 4.0 * h.G * n_h),
        _iteration_setting(s, history_length): (f"an iteration history of "
                                                f"{_count(history_length)} entries per horizon",
                                                HISTORY_BYTES * float(history_length),
                                                FOLDER_ENTRY_BYTES * float(entries) * n_h),
    }


def check_run_size(s: Scenario, history_length: int, out_dir: Path | None = None) -> None:
    """Refuse a run whose memory (or, with ``out_dir``, run folder) would not fit
    in what is available, naming the setting it grows with; before anything is
    allocated."""
    sizes = run_sizes(s, history_length)
    key, (what, _, _) = max(sizes.items(), key=lambda kv: kv[1][1])
    check_memory(sum(m for _, m, _ in sizes.values()), f"{key} ({what})")
    if out_dir is None:
        return
    import shutil

    disk = sum(d for _, _, d in sizes.values())
    folder = Path(out_dir).absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if disk > free:
        key, (what, _, _) = max(sizes.items(), key=lambda kv: kv[1][2])
        raise UserError(f"{key} ({what}) would write about {format_bytes(disk)} into the run "
                        f"folder, more than the {format_bytes(free)} free on its disk")


def _read_time_series(path: Path, column: str) -> tuple[np.ndarray, np.ndarray]:
    """(time, positions) from a CSV file with a header line (``nominal.file``)."""
    where = f"nominal.file {str(path)!r}"
    input_file(path, "nominal.file")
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


def paper_model_on_user_fmu(s: Scenario) -> bool:
    """Whether the scenario drives an FMU of its own (``plant.fmu`` or
    ``plant.ssp``) with the paper's van der Pol set: the case
    :func:`unidentified_plant` judges from the FMU's description."""
    return s.plant.kind == "fmu" and bool(s.plant.fmu or s.plant.ssp) \
        and s.models.approx == PAPER_SCENARIO.models.approx


def unidentified_plant(s: Scenario, fmu_info: dict) -> str:
    """Why the controller cannot drive the scenario's plant FMU, with the command
    that identifies a model of it, or "": the paper's van der Pol set
    (``models.approx`` as the paper's) is no model of a user FMU that is not a
    build of the built-in plant (``run --plant`` identifies one, docs/identify.md)."""
    import shlex

    import tomli_w

    if not paper_model_on_user_fmu(s) or _builtin_plant(fmu_info):
        return ""
    user_fmu = s.plant.fmu or s.plant.ssp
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


#: The phases of a run as :class:`cosim.errors.Interruptions` names them.
SETUP, LOOP, WRITE = "setup", "loop", "final write"


def run(scenario: Scenario, *, plant=None, out_dir: str | Path | None = None,
        progress: bool | str | Callable[[int, int], None] | None = None,
        keep=None, force: bool = False) -> RunResult:
    """Run ``scenario`` and return its :class:`RunResult`.

    Warnings raised while it runs (numpy's overflow in a diverging run, an
    FMU library's own) are recorded, not printed: they are the result's and
    run.json's ``diagnostics``.

    Parameters
    ----------
    scenario : the resolved scenario.
    plant : a :class:`~cosim.plants.Plant` to drive instead of the scenario's own
        (the caller keeps ownership; it is reset, not closed).
    out_dir : write the run folder here (also after a failure): a new folder,
        or one holding an earlier run, which the run replaces.
    progress : True / False / "auto" (a bar on stderr after ~1 s, on a terminal
        only), a callable ``progress(k, n_steps)``, or None for
        ``scenario.output.progress``.
    keep : the data files of the run folder to write (names of
        :data:`cosim.results.RESULT_FILES`; None: all); run.json is always written.
    force : write into ``out_dir`` even when it holds files that are not a run's
        (they stay; the run's files replace those of the same names).

    Setup problems (bad FMU, mapping, settings, sizes, an output folder that
    cannot take the run) raise UserError and change nothing on disk; failures
    during the run (FMU status, divergence, a signal) are returned as the
    result's status. SIGINT and SIGTERM (:class:`cosim.errors.Interruptions`)
    end the loop with status "interrupted"; while the folder is written a first
    signal waits for the end of the writing, a second stops it.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with Interruptions().installed() as ints:
            return _run(_Run(scenario, plant, out_dir, progress, caught, keep, force, ints))


class _Run:
    """One run as it goes, through the steps of :func:`_run`: :meth:`check`
    (before anything), :meth:`set_up` (plant, controller, nominal, the first
    plan, the loop), :meth:`start_folder`, :meth:`loop` and :meth:`finish`."""

    def __init__(self, scenario, plant, out_dir, progress, caught: list, keep, force: bool,
                 ints: Interruptions):
        self.s = absolute_paths(scenario)
        self.plant = plant
        self.own_plant = plant is None
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.progress, self.caught, self.keep, self.force = progress, caught, keep, force
        self.ints = ints
        self.fmu_info: dict[str, Any] = {"path": self.s.plant.fmu or None, "guid": None,
                                         "fmi_version": None}
        self.notes: list[str] = []
        self.fast = None
        """The compiled loop (:class:`cosim.compiled_loop.CompiledLoop`), or None."""
        self.loop_note = ""
        self.rec: Recorder | None = None
        self.folder: RunFolder | None = None
        self.wall = 0.0
        self.at = 0
        """The step the loop was at when it stopped."""
        self.solver = self.approx = self.problem = self.tracker = self.nominal = None

    # --- before anything ----------------------------------------------------------
    def check(self) -> None:
        """Refuse what cannot run before anything is made: sizes beyond the
        memory, a run folder that cannot take the run. Nothing is written."""
        from fpt_controller import SOLVERS

        s = self.s
        self.solver = SOLVERS[s.horizon.solver](s.solver_options())
        if self.out_dir is not None:
            check_run_folder(self.out_dir, force=self.force)
        check_run_size(s, self.solver.history_length, self.out_dir)

    # --- set up -------------------------------------------------------------------
    def set_up(self) -> None:
        """The plant, the controller, the nominal, the first plan and the loop."""
        s = self.s
        h, t0 = s.horizon, s.timing.t0
        n_steps = s.n_steps
        self.rec = rec = Recorder(n_steps, -(-n_steps // h.replan_every), h.G,
                                  self.solver.history_length)
        self.approx, self.problem, self.tracker = make_controller(s)
        if self.plant is None:
            self.plant = make_plant(s)
        plant = self.plant
        self.fmu_info = dict(getattr(plant, "fmu_info", self.fmu_info))
        if self.own_plant and s.plant.ssp and s.plant.kind == "fmu":
            self.fmu_info["ssp"] = s.plant.ssp  # the FMU's path is where it was extracted to
        if s.output.variables:
            rec.record_outputs(_recorded_units(plant, s.output.variables))
        # the run starts from where the plant is: its state after initialisation
        # starts the generated nominal and the first plan
        plant.reset(t0)
        checkpoint(SETUP_POINT)
        x_start, xd_start, _ = plant.outputs()
        if self.own_plant and s.plant.kind == "fmu" and s.plant.probe \
                and _probe(s, self.approx, plant, x_start, xd_start, self.fmu_info):
            plant.reset(t0)
        refusal = unidentified_plant(s, self.fmu_info) if self.own_plant else ""
        if refusal:
            raise UserError(refusal)
        self.notes += _step_notes(self.fmu_info, s.timing.dt)
        self.nominal = make_nominal(s, n_steps + h.G, x_start, xd_start)
        self.notes += check_feasibility(s, self.approx, self.nominal.positions[:n_steps + 2])
        self._first_plan()
        self.fast, self.loop_note = _choose_loop(s, plant, self.solver, self.problem,
                                                 self.tracker, self.nominal.positions, rec)

    def _first_plan(self) -> None:
        """One re-plan before the clock starts, on the run's own first nominal
        window: the compiled core is built (on first use) or loaded here, not in
        the loop."""
        from fpt_controller import initial_guess, warm_start

        h, problem = self.s.horizon, self.problem
        first = self.solver.solve(problem, 0.0, 0.0, self.nominal.positions[:h.G],
                                  initial_guess(problem, 0.0, 0.0), eigenvalues=h.eigenvalues)
        warm_start(problem, first, float(first.x[h.replan_every]),
                   float(first.x[h.replan_every + 1]), h.warm_shift)

    # --- the folder and the loop -----------------------------------------------------
    def start_folder(self) -> None:
        """Mark the run folder (run.json "running"), remove an earlier run's
        files, and stream the recorder's rows into it."""
        if self.out_dir is None:
            return
        s = self.s
        self.folder = RunFolder(self.out_dir, s.output.format, self.keep)
        self.folder.start({"scenario": scenario_to_dict(s), "message": "started",
                           "fmu": self.fmu_info, "versions": package_versions()}, self.rec)

    def loop(self) -> tuple[str, str]:
        """Run the steps (the compiled loop or the Python loop); ``(status,
        message)`` of how they ended. An FMU's failure, a signal, a run folder
        that cannot take the rows end the loop with their status; any other
        exception is a bug: the folder is written, then it propagates."""
        s, rec = self.s, self.rec
        t0, dt = s.timing.t0, s.timing.dt
        bar = _progress(self.progress, s)
        gc_was_enabled = gc.isenabled()
        gc.disable()  # no collector pauses inside the fixed-rate loop (it allocates little)
        start, flushed = time.perf_counter(), rec.flush_time
        try:
            ended = self.fast.run(bar) if self.fast is not None else _python_loop(self, bar)
            if bar is not None:
                bar(rec.k, s.n_steps)
            return ended
        except FMUError as exc:
            return exc.status, str(exc)
        except KeyboardInterrupt as exc:
            return "interrupted", (f"interrupted ({how(exc)}) at t = {t0 + self._at() * dt:.6g} s "
                                   f"after {rec.k} steps")
        except RunFolderError as exc:
            return "output_error", (f"{exc}; the run stopped at t = {t0 + self._at() * dt:.6g} s "
                                    f"after {rec.k} steps")
        except Exception as exc:  # a bug: keep what was recorded, then let it surface
            self.wall = time.perf_counter() - start - (rec.flush_time - flushed)
            self.finish("internal_error", f"{type(exc).__name__} at t = "
                        f"{t0 + self._at() * dt:.6g} s: {exc}")
            raise
        finally:
            if gc_was_enabled:
                gc.enable()
            self.wall = time.perf_counter() - start - (rec.flush_time - flushed)
            if hasattr(bar, "close"):
                bar.close()

    def _at(self) -> int:
        return self.fast.at if self.fast is not None else self.at

    # --- the end ------------------------------------------------------------------------
    def finish(self, status: str, message: str) -> RunResult:
        """Metrics, the rest of the run folder and run.json last; the result. A
        first signal while this runs is kept for its end (the folder is then
        complete, the status "interrupted"); a second one stops the writing and
        marks the folder incomplete."""
        ints = self.ints
        with ints.entered(WRITE, defer=True):
            try:
                return self._finish(status, message)
            except KeyboardInterrupt as exc:
                with ints.stopping():
                    return self._stopped_writing(exc, status, message)

    def _result(self, status: str, message: str) -> RunResult:
        s, rec = self.s, self.rec
        summary = run_metrics(rec.step_columns(), rec.horizon_columns(), rec.detail(),
                              dt=s.timing.dt, wall_time=self.wall,
                              replan_every=s.horizon.replan_every, realtime=s.master.realtime)
        diagnostics = list(dict.fromkeys(
            f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})"
            for w in self.caught))
        return RunResult(status, message, {}, {}, {}, summary, s, self.fmu_info,
                         warnings=list(self.notes), diagnostics=diagnostics,
                         signum=self.ints.first if status == "interrupted" else 0,
                         loop="compiled" if self.fast is not None else "python",
                         loop_note=self.loop_note)

    def _meta(self, result: RunResult) -> dict[str, Any]:
        s, rec = self.s, self.rec
        meta = {"scenario": scenario_to_dict(s), "status": result.status,
                "message": result.message, "warnings": result.warnings,
                "diagnostics": result.diagnostics, "fmu": self.fmu_info,
                "master": {"loop": result.loop, "note": result.loop_note},
                "units": plant_units(self.fmu_info.get("units")),
                "versions": package_versions(), "summary": result.summary}
        if rec.output_units:
            meta["outputs"] = {"file": "outputs.csv", "units": rec.output_units}
        return meta

    def _finish(self, status: str, message: str) -> RunResult:
        rec = self.rec
        written = None
        try:
            rec.flush()
        except RunFolderError as exc:
            written = exc
        result = self._result(status, message)
        self._arrays(result)
        checkpoint(WRITE_POINT)
        if self.folder is None and self.out_dir is not None:
            self.start_folder()   # an FMU that failed in the setup: its folder
            try:
                rec.flush()
            except RunFolderError as exc:
                written = exc
        if self.folder is not None:
            if written is None:
                try:
                    toml = scenario_to_toml(self.s) if self.keep is None \
                        or "scenario.toml" in self.keep else None
                    meta = self.folder.finish_files(rec, self._meta(result), toml)
                    self._deferred(result)
                    meta.update(status=result.status, message=result.message)
                    write_meta(self.out_dir, meta)
                    result.out_dir = self.out_dir
                except RunFolderError as exc:
                    written = exc
            if written is not None:
                self._unwritten(result, written)
        if self._deferred(result) and result.out_dir is not None:
            write_meta(self.out_dir, {**self._meta(result), "horizon_status_codes": {
                str(c): n for n, c in rec.status_legend().items()}})
        return result

    def _arrays(self, result: RunResult) -> None:
        """The result's columns: the recorder's arrays, memory-mapped from the
        spool for a long run."""
        rec = self.rec
        result.steps = mapped(rec.step_columns())
        result.horizons = mapped(rec.horizon_columns())
        result.detail = mapped(rec.detail())
        result.outputs = mapped(rec.output_columns())

    def _deferred(self, result: RunResult) -> bool:
        """A first signal that came while the folder was written: the result
        says so (True when it changed it)."""
        ints = self.ints
        if result.status == "interrupted" or not ints.received \
                or ints.received[0][1] != WRITE:
            return False
        result.message = (f"the run ended ({result.status}: {result.message}), then was "
                          f"interrupted ({how(ints.first)}) while its folder was written; "
                          "the folder is complete")
        result.status, result.signum = "interrupted", ints.first
        return True

    def _unwritten(self, result: RunResult, exc: RunFolderError) -> None:
        """The folder could not be written: status "output_error" with the run's
        own in the message, run.json marked incomplete (if it can still be)."""
        result.message = (f"{exc}; the run's results are not all on disk (the run itself "
                          f"ended with status {result.status}: {result.message})")
        result.status = "output_error"
        try:
            write_meta(self.out_dir, {**self._meta(result), "incomplete": True})
        except RunFolderError:
            pass

    def _stopped_writing(self, exc: KeyboardInterrupt, status: str, message: str) -> RunResult:
        """A second signal stopped the final write: the folder marked incomplete."""
        try:
            result = self._result("interrupted", "")
        except Exception:
            result = RunResult("interrupted", "", {}, {}, {}, _no_steps(self.s), self.s,
                               self.fmu_info)
        first = self.ints.first
        result.signum = first
        if status != "interrupted":
            message = (f"the run ended ({status}: {message}), then was interrupted "
                       f"({how(first)}) while its folder was written")
        result.message = (f"{message}; interrupted again ({how(exc)}) while the run folder "
                          "was written: the folder is incomplete")
        try:
            self._arrays(result)
        except Exception:
            pass
        if self.out_dir is not None and (self.out_dir / "run.json").exists():
            try:
                write_meta(self.out_dir, {**self._meta(result), "incomplete": True})
            except RunFolderError:
                pass
        return result

    def close(self) -> None:
        """Close the plant this run made (once)."""
        if self.own_plant and self.plant is not None:
            plant, self.plant = self.plant, None
            plant.close()


def _run(r: _Run) -> RunResult:
    """The steps of one run: check, set up, start the folder, loop, finish."""
    r.check()
    try:
        try:
            with r.ints.entered(SETUP):
                r.set_up()
        except FMUError as exc:
            return r.finish(exc.status, str(exc))
        except KeyboardInterrupt as exc:
            with r.ints.stopping():
                r.close()
            return _interrupted_setup(r, exc)
        with r.ints.entered(LOOP):
            try:
                r.start_folder()
            except KeyboardInterrupt as exc:
                return r.finish("interrupted", f"interrupted ({how(exc)}) before the first step")
            status, message = r.loop()
        return r.finish(status, message)
    finally:
        with r.ints.stopping():
            r.close()
            if r.rec is not None:
                r.rec.close()


def _interrupted_setup(r: _Run, exc: KeyboardInterrupt) -> RunResult:
    """A signal during the setup: nothing was written (a folder holding an
    earlier run keeps it)."""
    where = f"; {r.out_dir} is as it was" if r.out_dir is not None and r.out_dir.exists() \
        else ""
    return RunResult("interrupted", f"interrupted ({how(exc)}) during setup: nothing was "
                     f"written{where}", {}, {}, {}, _no_steps(r.s), r.s, r.fmu_info,
                     signum=getattr(exc, "signum", 2))


def _no_steps(s: Scenario) -> dict[str, Any]:
    """The summary of a run that recorded nothing."""
    return run_metrics({}, {}, {}, dt=s.timing.dt, replan_every=s.horizon.replan_every)


def _python_loop(r: _Run, bar) -> tuple[str, str]:
    """The steps of the run in Python (the reference loop: any plant, model and
    solver); ``(status, message)``. ``r.at`` is the step it stopped at."""
    from fpt_controller import initial_guess, warm_start

    s, rec, plant, problem, tracker = r.s, r.rec, r.plant, r.problem, r.tracker
    h, tm = s.horizon, s.timing
    dt, t0, G, R = tm.dt, tm.t0, h.G, h.replan_every
    n_steps = s.n_steps
    status, message = "ok", "completed"
    x_nom_all = r.nominal.positions  # n_steps + G points: every window k..k+G-1 is inside
    x_nom = x_nom_all.item  # x_nom(k): the Python float of step k (no list of the run's length)
    solve_time = math.nan
    # the step's signals carry the names of cosim.signals (the CSV columns)
    x, xd, _ = plant.outputs()
    xdd_prev = None
    plan = None
    solve, eig = r.solver.solve, h.eigenvalues
    chained = h.start == "chained"
    set_input, step, outputs = plant.set_input, plant.step, plant.outputs
    if rec.output_units:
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
    if pacer is not None:
        pacer.begin(clock())
    try:
        for k in range(n_steps):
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
                record((t, x_nom(k), x_opt, xd_opt, xdd_opt, x, xd, math.nan,
                        tracker.xdd_des, tracker.r, u, controller_time, hz, tracker.saturated,
                        lateness))
                status = "controller_diverged"
                message = f"the controller's force is not finite (u = {u}) at t = {t:.6g} s"
                break
            set_input(u + force_d[k] if disturbed else u)
            step(t, dt)
            x_next, xd_next, xdd = outputs()
            record((t, x_nom(k), x_opt, xd_opt, xdd_opt, x, xd, xdd,
                    tracker.xdd_des, tracker.r, u, controller_time, hz, tracker.saturated,
                    lateness))
            if not (isfinite(x_next) and isfinite(xd_next)):
                status = "plant_diverged"
                message = (f"the plant's outputs are not finite (x = {x_next}, xd = {xd_next}) "
                           f"at t = {t + dt:.6g} s")
                break
            xdd_prev, x, xd = xdd, x_next, xd_next
            if not (k & 255):
                if bar is not None:
                    bar(k, n_steps)
                if k:
                    checkpoint(LOOP_POINT)
        else:
            if pace is not None:  # a paced run ends when its last step's slot does
                pace(n_steps)
    finally:
        r.at = k
    return status, message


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
    the next step (row 0, the values after initialisation, read now): the
    buffer's row ``k - k0`` holds the values at t_k, the same instant as the
    step's x."""
    read, inner = plant.recorded_values, plant.step
    rec.outputs[rec.k - rec.k0] = read()

    def step(t: float, dt: float) -> None:
        inner(t, dt)
        rec.outputs[rec.k - rec.k0 + 1] = read()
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
