"""One run of fpt-cosim as a tree of frozen dataclasses.

The tree has the sections ``plant``, ``models``, ``nominal``, ``horizon``,
``tracker``, ``limits``, ``timing``, ``output`` and ``master``. :data:`PAPER_SCENARIO` is the scenario of
the paper (docs/method.md states the reading choices it fixes). A scenario is loaded
from TOML with :func:`load_scenario`; every field can be overridden by a dotted
key (``fpt.a_opt=-1e-5``) through :func:`apply_overrides`. Unknown keys and
values of the wrong type raise :class:`~cosim.errors.UserError` naming the key.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

from fpt_controller import (
    SHAPES,
    VANDERPOL_PARAMETERS,
    AdaptiveTracker,
    HorizonProblem,
    VanDerPol,
    shape_trajectory,
)
from fpt_controller.trajectory import FORCE_SHARE, HOLD_SHARE
from plant_fmu import FMI_VERSIONS

from .errors import MAX_TEXT_BYTES, UserError, input_file, read_toml
from .signals import ROLES

__all__ = [
    "PlantSettings",
    "ModelSettings",
    "NominalSettings",
    "HorizonSettings",
    "TrackerSettings",
    "LimitsSettings",
    "DisturbanceSettings",
    "TimingSettings",
    "OutputSettings",
    "MasterSettings",
    "Scenario",
    "PAPER_SCENARIO",
    "load_scenario",
    "apply_overrides",
    "parse_override",
    "parse_map",
    "scenario_to_dict",
    "scenario_from_dict",
    "scenario_to_toml",
    "solver_settings",
    "legacy_keys",
    "choices_of",
    "canonical",
    "setting",
    "resolve_model",
    "absolute_paths",
    "resolve_paths",
]

#: Model settings are a preset name or a parameter table (optionally with a
#: ``preset`` entry whose values the other entries override).
ModelSpec = Union[str, dict[str, Any]]


def setting(default: Any = dataclasses.MISSING, doc: str = "", *, factory: Any = None,
            choices: Any = None, unbounded: bool = False):
    """A scenario field with its description (``doc``) and, for a word-valued
    field, its allowed values (a tuple, or a callable returning one when the
    values come from a registry that may grow); ``unbounded`` lets a number
    be ``inf`` or ``-inf`` (no limit)."""
    metadata = {"doc": doc}
    if choices is not None:
        metadata["choices"] = choices
    if unbounded:
        metadata["unbounded"] = True
    if factory is not None:
        return field(default_factory=factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def _library_default(owner: Any, name: str) -> Any:
    """The default of ``name`` in a library class (a dataclass field or an
    ``__init__`` keyword): the one home of the paper's settings."""
    if dataclasses.is_dataclass(owner):
        return next(f.default for f in dataclasses.fields(owner) if f.name == name)
    return inspect.signature(owner).parameters[name].default


def _solver_names() -> tuple[str, ...]:
    from fpt_controller import SOLVERS

    return tuple(SOLVERS)


def _deformations() -> tuple[str, ...]:
    from fpt_controller import DEFORMATIONS

    return tuple(DEFORMATIONS)


@dataclass(frozen=True)
class PlantSettings:
    """The controlled system."""

    fmu: str = setting("", 'Path of the plant FMU; "" builds and uses fpt-cosim\'s van der Pol FMU.')
    ssp: str = setting("", 'Path of an SSP archive (`fpt-cosim export-ssp` writes one) to take '
                       "the plant from instead of `fmu`: its plant FMU, the role mapping (the "
                       "connections to the controller component's x, v, a and u) and the plant's "
                       "parameter values; `map` and `parameters` given as well override those of "
                       "the SSP.")
    fmi_version: int = setting(2, "FMI version of the built-in FMU; ignored when `fmu` is given.",
                               choices=FMI_VERSIONS)
    kind: str = setting("fmu", '"fmu" (the FMU above) or "model" (the same equations in Python, '
                        "ModelPlant).", choices=("fmu", "model"))
    interface: str = setting("auto", 'FMU interface: "auto" (Co-Simulation if offered), "cs" or '
                             '"me".', choices=("auto", "cs", "me"))
    me_solver: str = setting("dopri5", 'Model Exchange only: the integrator, "dopri5" (adaptive '
                             "embedded Runge-Kutta 5(4), compiled, locating time, state and step "
                             'events) or "rk4" (`me_substeps` fixed RK4 steps, no event '
                             "location).", choices=("dopri5", "rk4"))
    me_rtol: float = setting(1e-8, 'Model Exchange, "dopri5": relative local error tolerance.')
    me_atol: float = setting(1e-10, 'Model Exchange, "dopri5": absolute local error tolerance '
                             "(in the units of each state).")
    me_substeps: int = setting(10, 'Model Exchange, "rk4": fixed RK4 steps per communication '
                               "step.")
    probe: bool = setting(True, "Before the first step, check with a short experiment on the "
                          "FMU (reset before the run) that the force drives the position's "
                          "acceleration with the sign the controller's model has (cosim.plants.probe); "
                          "a plant that fails is refused.")
    isolate: bool = setting(False, "Run the FMU in a child process (cosim.plants.isolated): an FMU "
                            "that crashes ends the run with status fmu_crashed instead of "
                            "taking the master down; costs one inter-process round trip per "
                            "step. FMU plants only.")
    map: dict[str, str] = setting(
        doc="Role -> FMU variable name for the roles u (input force), x (position), v "
        "(velocity, optional) and a (acceleration, optional). Missing roles fall back to the "
        "names u, x, v, a when the FMU has them. An element of an FMI 3 array is named "
        "`NAME[i]` (`NAME[i,j]`), indices from 1, row by row.", factory=dict)
    parameters: dict[str, Any] = setting(
        doc="FMU variable name -> start value, set before initialisation (a list for an "
        "array).", factory=dict)
    x0: float = setting(0.0, "Initial position (m) of the first plan, the generator and the "
                        "built-in plant (a user FMU starts from its own start values: set them "
                        "in `parameters`).")
    v0: float = setting(0.0, "Initial velocity (m/s), as x0; also the start of a velocity "
                        "estimate.")


@dataclass(frozen=True)
class ModelSettings:
    """Parameter sets (Table 1): preset names or tables of the van der Pol parameters."""

    plant: ModelSpec = setting("exact", "The plant's parameters (set on the built-in FMU, used "
                               "by ModelPlant).")
    approx: ModelSpec = setting("approx", "The model in the optimiser's constraints and in the "
                                "adaptive tracker.")
    generator: ModelSpec = setting("generator", "The model that generates the nominal "
                                   "trajectory.")


@dataclass(frozen=True)
class NominalSettings:
    """The nominal trajectory x^N."""

    force: float = setting(300.0, "Constant force (N) driving the generator.")
    generator: str = setting("model", '"model" (in-process generator model) or "fmu" (a second '
                             "instance of the built-in plant FMU with the generator's "
                             "parameters).", choices=("model", "fmu"))
    file: str = setting("", 'A CSV time series to follow instead of the generator ("" = '
                        "generator): a header line, a `time` column (s, on the run's clock like "
                        "timing.t0; else the first column) and the positions in the plant's "
                        "units (m, rad, ...) in column `column`; linearly interpolated onto the "
                        "grid, the first value held before its first time, the last beyond its "
                        "end.")
    column: str = setting("x", "Column of `file` holding the nominal positions.")
    shape: str = setting("", 'A standard shape to follow instead of the generator ("" = '
                         "generator; `file` wins if both are set), in the plant's units and "
                         "smoothed by 1/(smoothing s + 1)^2: " + ", ".join(map(repr, SHAPES))
                         + ".", choices=("",) + SHAPES)
    amplitude: float = setting(1.0, "Shape: height of the step or ramp, amplitude of the sine or "
                               "peak of the multisine (plant units).")
    offset: float = setting(0.0, "Shape: its value before `start` (plant units); absolute, "
                            "or from the plant's initial position with `offset_from_plant`.")
    offset_from_plant: bool = setting(False, "Shape: `offset` is measured from the plant's "
                                      "position after initialisation (true and offset 0: the "
                                      "shape starts where the plant is).")
    period: float = setting(1.0, "Shape: rise time of the ramp, period of the sine, fundamental "
                            "period of the multisine (s).")
    start: float = setting(0.0, "Shape: time (s) after timing.t0 the shape starts.")
    smoothing: float = setting(0.05, "Shape: time constant T (s) of the critically damped "
                               "low-pass 1/(T s + 1)^2 smoothing it (0 = none; refused for step "
                               "and ramp).")
    harmonics: int = setting(5, "Shape: number of sines of the multisine (Schroeder phases).")
    hold: bool = setting(False, "Shape: move it (its offset) to the nearest position where the "
                         "controller's model holds the plant at rest with a force within "
                         f"{HOLD_SHARE:.0%} of the force range's half-width ([limits]) about "
                         "its centre; refused, with the range that would, when there is none.")
    join: float = setting(0.0, "Shape: time constant (s) with which the nominal leaves the "
                          "plant's initial position and velocity and joins the shape: the "
                          "controller's model driven by a tracking law within "
                          f"{FORCE_SHARE:.0%} of the force range's half-width; refused, with "
                          "the range that would, when it does not join within the run (0 = "
                          "the shape itself, which starts at rest).")


@dataclass(frozen=True)
class HorizonSettings:
    """The receding-horizon problem, eq. (10a); the solver's own settings are in
    the section named after it (``[fpt]``, ``[newton]``)."""

    solver: str = setting("fpt", "The horizon solver: a name registered in "
                          "`fpt_controller.SOLVERS`.", choices=_solver_names)
    G: int = setting(_library_default(HorizonProblem, "G"),
                     "Grid points per horizon (x_1..x_G).")
    a_x: float = setting(_library_default(HorizonProblem, "a_x"),
                         "A_x (m), tracking cost scale.")
    alpha_x: float = setting(_library_default(HorizonProblem, "alpha_x"),
                             "alpha_x, tracking cost exponent.")
    a_u: float = setting(_library_default(HorizonProblem, "a_u"),
                         "A_u (N), control cost scale.")
    alpha_u: float = setting(_library_default(HorizonProblem, "alpha_u"),
                             "alpha_u, control cost exponent.")
    b_u: float = setting(_library_default(HorizonProblem, "b_u"), "B_u, control cost weight.")
    terminal_weight: float = setting(_library_default(HorizonProblem, "terminal_weight"),
                                     "Weight of a terminal cost (0 = none, as in the paper).")
    replan_every: int = setting(8, "Steps executed per plan before re-planning (1..G-2; the "
                                "paper's reading: G-2).")
    start: str = setting("chained", '"chained" (x_1, x_2 from the previous plan) or "measured" '
                         "(from the plant).", choices=("chained", "measured"))
    warm_shift: int = setting(0, "Warm start: entry j of the new u, lambda is entry j + "
                              "warm_shift of the previous plan's (last value held); 0 reuses "
                              "them as they are.")
    eigenvalues: bool = setting(False, "Compute the eigenvalues of J^T J per iteration (Fig. 6; "
                                "slow).")


@dataclass(frozen=True)
class TrackerSettings:
    """The adaptive tracker, section 4."""

    adaptive: bool = setting(True, "Deform the desired acceleration by eq. (8a); off = plain "
                             "inverse dynamics.")
    lambda_: float = setting(_library_default(AdaptiveTracker, "lambda_"),
                             "Lambda (1/s) of the PD-type desired acceleration.")
    a_dc: float = setting(_library_default(AdaptiveTracker, "a_dc"),
                          "A_dc of the one-dimensional fixed point iteration.")
    t_on: float = setting(0.008, "Time (s) the adaptivity switches on: the start of the 2nd "
                          "horizon.")
    deformation: str = setting(_library_default(AdaptiveTracker, "deformation"),
                               '"fpt" (eq. (8a)) or "tanh".', choices=_deformations)


@dataclass(frozen=True)
class LimitsSettings:
    """Limits of the force applied to the plant (none by default, as in the paper)."""

    u_min: float = setting(-math.inf, "Smallest force (N) the plant may be given (-inf: none).",
                           unbounded=True)
    u_max: float = setting(math.inf, "Largest force (N) the plant may be given (inf: none).",
                           unbounded=True)
    du_max: float = setting(math.inf, "Largest change of the force per second (N/s; inf: "
                            "none).", unbounded=True)
    strict: bool = setting(False, "Refuse a run whose nominal needs more force than the limits "
                           "allow (else a warning).")


@dataclass(frozen=True)
class DisturbanceSettings:
    """Perturbations of the loop (none by default, as in the paper): noise on the
    measurement the controller is given, and a force added to the plant's input
    that the controller does not see."""

    noise_x: float = setting(0.0, "Standard deviation (m) of white noise on the position the "
                             "controller is given (the plant and the recorded x are not "
                             "affected).")
    noise_v: float = setting(0.0, "Standard deviation (m/s) of white noise on the velocity the "
                             "controller is given.")
    seed: int = setting(0, "Seed of the measurement noise (the same seed, the same noise).")
    force_step: float = setting(0.0, "Force (N) added to the plant's input from "
                                "force_step_time on; the recorded u is the controller's force, "
                                "without it.")
    force_step_time: float = setting(0.0, "Time (s) the step force starts.")
    force_sine: float = setting(0.0, "Amplitude (N) of a sine force added to the plant's input.")
    force_sine_hz: float = setting(1.0, "Frequency (Hz) of the sine force.")

    @property
    def active(self) -> bool:
        """Whether any perturbation is set."""
        return bool(self.noise_x or self.noise_v or self.force_step or self.force_sine)


@dataclass(frozen=True)
class TimingSettings:
    """The master's clock."""

    t0: float = setting(0.0, "Start time (s).")
    t_end: float = setting(5.0, "End time (s); the run has round((t_end - t0) / dt) steps.")
    dt: float = setting(_library_default(HorizonProblem, "dt"),
                        "Communication step and planning grid (s).")


@dataclass(frozen=True)
class OutputSettings:
    """What a run writes."""

    dir: str = setting("results", "Run folder (steps.csv, horizons.csv, run.json, figures).")
    plots: bool = setting(True, "Draw Figs 2-7 into the run folder after the run.")
    progress: str = setting("auto", 'Progress bar on stderr: "auto" (on a terminal, once a '
                            'run takes over 1 s), "on" (always, also into a log) or "off".',
                            choices=("auto", "on", "off"))
    variables: list[str] = setting(
        doc="FMU variables to record at every step besides the roles (any floating-point or "
        "integer variable; an array element as `NAME[i]`), into `outputs.csv` with their units "
        "in run.json; checked against the model description before the run. FMU plants only; "
        "the run takes the Python loop.", factory=list)
    format: str = setting("csv", 'Result files: "csv" (`steps.csv`, `horizons.csv`, '
                          '`outputs.csv`), "mat" (`run.mat` in their place: the same columns '
                          'for MATLAB) or "both".',
                          choices=("csv", "mat", "both"))


@dataclass(frozen=True)
class MasterSettings:
    """How the master runs the loop (not what it computes: both loops give the same steps)."""

    loop: str = setting("auto", 'The master loop: "compiled" (C, Co-Simulation FMUs with the '
                        "fpt, newton or projected solver and a controller model of the family; "
                        'see docs/cosim.md), "python" (any plant, model and solver) or "auto" '
                        "(compiled when the run allows it, else python).",
                        choices=("auto", "compiled", "python"))
    realtime: float = setting(0.0, "Pace the steps against the wall clock: 0 runs them as "
                              "fast as it can; FACTOR > 0 starts step k no earlier than "
                              "t_start + k dt / FACTOR, so simulated time runs FACTOR times "
                              "as fast as the wall clock (1: real time). A late step starts "
                              "at once and the schedule is kept (docs/cosim.md). Paced runs "
                              "take the Python loop.")


@dataclass(frozen=True)
class Scenario:
    """A complete run; :data:`PAPER_SCENARIO` is the paper's.

    ``solvers`` holds, per registered solver, the values of its scenario
    settings (the section ``[<solver name>]`` of a scenario file); the chosen
    solver's options object is :meth:`solver_options`.
    """

    plant: PlantSettings = field(default_factory=PlantSettings)
    models: ModelSettings = field(default_factory=ModelSettings)
    nominal: NominalSettings = field(default_factory=NominalSettings)
    horizon: HorizonSettings = field(default_factory=HorizonSettings)
    tracker: TrackerSettings = field(default_factory=TrackerSettings)
    limits: LimitsSettings = field(default_factory=LimitsSettings)
    disturbance: DisturbanceSettings = field(default_factory=DisturbanceSettings)
    timing: TimingSettings = field(default_factory=TimingSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    master: MasterSettings = field(default_factory=MasterSettings)
    solvers: dict[str, dict[str, Any]] = field(default_factory=lambda: _solver_defaults())

    @property
    def n_steps(self) -> int:
        """Number of communication steps from t0 to t_end."""
        return int(round((self.timing.t_end - self.timing.t0) / self.timing.dt))

    def __getstate__(self) -> dict[str, Any]:
        """The fields only: the conversion :func:`scenario_to_dict` keeps on the
        object is not pickled (a sweep sends a scenario per run)."""
        state = dict(self.__dict__)
        state.pop(_DICT_CACHE, None)
        return state

    def solver_options(self, name: str | None = None):
        """The options object of solver ``name`` (default: ``horizon.solver``)."""
        name = self.horizon.solver if name is None else name
        return _make_options(name, self.solvers.get(name, {}))


# --- the solvers' sections, derived from the registry -------------------------

_SCALARS = (bool, int, float, str)
#: The most steps a run counts (so that step numbers and times stay exact).
MAX_STEPS = 1e15


@dataclass(frozen=True)
class SolverSetting:
    """One scenario setting of a solver: a field of its options class."""

    solver: str
    name: str
    type: Any
    default: Any
    doc: str
    choices: tuple | None
    legacy: str | None
    cli: str | None

    @property
    def key(self) -> str:
        return f"{self.solver}.{self.name}"

    @property
    def base_type(self) -> Any:
        """The scalar type of the value (``float`` for ``float | None``)."""
        args = [a for a in typing.get_args(self.type) if a is not type(None)]
        return args[0] if len(args) == 1 else self.type


def solver_settings(name: str) -> tuple[SolverSetting, ...]:
    """The settings a scenario file can give solver ``name``: every field of its
    options class except those marked ``scenario: False``; ``None`` as a default
    means "not set" (the key is then absent from a written scenario file)."""
    from fpt_controller import OPTIONS

    return _settings_of(name, OPTIONS[name])


@functools.lru_cache(maxsize=None)
def _settings_of(name: str, cls: type) -> tuple[SolverSetting, ...]:
    """:func:`solver_settings` of the options class ``cls`` (read once per class:
    every run reads them for its run.json, and the type hints are slow to resolve)."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if meta.get("scenario", True) is False:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        st = SolverSetting(name, f.name, meta.get("scenario_type", hints[f.name]), default,
                           meta.get("doc", ""), meta.get("choices"), meta.get("legacy"),
                           meta.get("cli"))
        if st.base_type in _SCALARS:  # else only settable from Python (a matrix, a callable)
            out.append(st)
    return tuple(out)


def _solver_defaults() -> dict[str, dict[str, Any]]:
    return {name: {s.name: s.default for s in solver_settings(name)} for name in _solver_names()}


def _make_options(name: str, values: Mapping[str, Any]):
    from fpt_controller import OPTIONS

    try:
        return OPTIONS[name](**values)
    except (TypeError, ValueError) as exc:
        raise UserError(f"settings of solver '{name}': {exc}") from None


def choices_of(key: str) -> tuple | None:
    """The allowed values of the scenario key ``"section.name"`` (None: any value
    of its type)."""
    section, name = key.split(".", 1)
    if section in _solver_names():
        return next((s.choices for s in solver_settings(section) if s.name == name), None)
    owner = {f.name: f for f in dataclasses.fields(Scenario)}[section]
    cls = typing.get_type_hints(Scenario)[owner.name]
    choices = {f.name: f for f in dataclasses.fields(cls)}[name].metadata.get("choices")
    return tuple(choices()) if callable(choices) else choices


def legacy_keys() -> dict[str, str]:
    """Keys older scenario files used for solver settings -> their key now
    (``horizon.a_opt`` -> ``fpt.a_opt``); both are accepted on input."""
    return {s.legacy: s.key for name in _solver_names() for s in solver_settings(name)
            if s.legacy}


PAPER_SCENARIO = Scenario()

#: Settings holding file paths; relative ones in a TOML file are relative to it
#: (and so are model files, the ``models.*`` strings ending in ``.toml``).
_PATH_KEYS = (("plant", "fmu"), ("plant", "ssp"), ("nominal", "file"))


def _path_keys(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    """``(section, key)`` of every non-empty file path in scenario data."""
    out = [(sec, key) for sec, key in _PATH_KEYS
           if isinstance(data.get(sec), dict) and isinstance(data[sec].get(key), str)
           and data[sec][key]]
    models = data.get("models")
    if isinstance(models, dict):
        out += [("models", k) for k, v in models.items()
                if isinstance(v, str) and v.endswith(".toml")]
    return out


# --- conversion and checking -------------------------------------------------

def _type_name(tp) -> str:
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        tp, "a table"
    )


def _coerce(key: str, value: Any, tp, unbounded: bool = False) -> Any:
    """``value`` converted to the field type ``tp``, or UserError naming ``key``
    (a float must be finite unless ``unbounded``, which allows +-inf)."""
    if type(value).__module__ == "numpy" and hasattr(value, "item"):
        value = value.item()  # numpy scalars from sweeps: plain Python values
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        alts = typing.get_args(tp)
        if value is None and type(None) in alts:
            return None
        for alt in alts:
            if alt is not type(None):
                try:
                    return _coerce(key, value, alt)
                except UserError:
                    pass
        if tp == ModelSpec:
            raise UserError(f"setting '{key}' must be a preset name or a parameter table, "
                            f"got {value!r}")
        raise UserError(f"setting '{key}' must be "
                        f"{' or '.join(_type_name(a) for a in alts if a is not type(None))}, "
                        f"got {value!r}")
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise UserError(f"setting '{key}' must be a list, got {value!r}")
        (it,) = typing.get_args(tp)
        return [_coerce(f"{key}[{i}]", v, it) for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, Mapping):
            raise UserError(f"setting '{key}' must be a table, got {value!r}")
        _, vt = typing.get_args(tp)
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise UserError(f"setting '{key}' has a non-string key {k!r}")
            out[k] = v if vt is Any else _coerce(f"{key}.{k}", v, vt)
        return out
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "on", "off", "yes", "no"):
            return value.lower() in ("true", "on", "yes")
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value)
            if math.isfinite(value) or (unbounded and math.isinf(value)):
                return value
    elif tp is str:
        if isinstance(value, str):
            return value
    raise UserError(f"setting '{key}' must be {_type_name(tp)}, got {value!r}")


@functools.lru_cache(maxsize=None)
def _type_hints(cls) -> dict[str, Any]:
    """The resolved field types of a settings class (resolving them is slow, and
    a sweep builds a scenario per run)."""
    return typing.get_type_hints(cls)


def _build(cls, data: Mapping[str, Any], prefix: str = ""):
    """A dataclass ``cls`` from a (possibly partial) nested mapping."""
    hints = _type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            where = f"{prefix}{key}"
            raise UserError(f"unknown setting '{where}' (known in "
                            f"{prefix.rstrip('.') or 'the scenario'}: {', '.join(sorted(names))})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        tp = hints[f.name]
        value = data[f.name]
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            if not isinstance(value, Mapping):
                raise UserError(f"'{key}' must be a table of settings, got {value!r}")
            kwargs[f.name] = _build(tp, value, key + ".")
        elif value is None and f.metadata.get("unbounded"):
            kwargs[f.name] = f.default      # null in run.json (strict JSON): no limit
        else:
            kwargs[f.name] = _coerce(key, value, tp, f.metadata.get("unbounded", False))
    return cls(**kwargs)


def _check_choice(key: str, value: Any, choices: Any) -> None:
    allowed = choices() if callable(choices) else choices
    if value not in allowed:
        raise UserError(f"setting '{key}' must be one of {', '.join(map(repr, allowed))}, "
                        f"got {value!r}")


def _solver_sections(given: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Every registered solver's settings: the defaults, updated by ``given``
    (section name -> table), each value checked and the whole checked by the
    solver's options class."""
    out = {}
    for name in _solver_names():
        table = given.get(name, {})
        if not isinstance(table, Mapping):
            raise UserError(f"'{name}' must be a table of settings, got {table!r}")
        known = {s.name: s for s in solver_settings(name)}
        values = {k: s.default for k, s in known.items()}
        for key, value in table.items():
            if key not in known:
                raise UserError(f"unknown setting '{name}.{key}' (known in {name}: "
                                f"{', '.join(sorted(known))})")
            s = known[key]
            value = _coerce(s.key, value, s.type)
            if s.choices is not None:
                _check_choice(s.key, value, s.choices)
            values[key] = value
        _make_options(name, values)
        out[name] = values
    return out


def _validate(s: Scenario) -> Scenario:
    for section in dataclasses.fields(s):
        if section.name == "solvers":
            continue
        values = getattr(s, section.name)
        for f in dataclasses.fields(values):
            if "choices" in f.metadata:
                _check_choice(f"{section.name}.{f.name}", getattr(values, f.name),
                              f.metadata["choices"])
    if s.plant.fmu and s.plant.ssp:
        raise UserError(f"settings 'plant.fmu' and 'plant.ssp' both name a plant "
                        f"({s.plant.fmu!r}, {s.plant.ssp!r}): give one of them")
    for role in s.plant.map:
        if role not in ROLES:
            raise UserError(f"unknown role 'plant.map.{role}' (roles: {', '.join(ROLES)})")
    h, t = s.horizon, s.timing
    if h.G < 3:
        raise UserError(f"setting 'horizon.G' must be at least 3, got {h.G}")
    if not 1 <= h.replan_every <= h.G - 2:
        raise UserError(f"setting 'horizon.replan_every' must be between 1 and G-2 = {h.G - 2}, "
                        f"got {h.replan_every}")
    if h.warm_shift < 0:
        raise UserError(f"setting 'horizon.warm_shift' must be >= 0, got {h.warm_shift}")
    if t.dt <= 0:
        raise UserError(f"setting 'timing.dt' must be positive, got {t.dt}")
    if t.t_end <= t.t0:
        raise UserError(f"setting 'timing.t_end' must exceed timing.t0 = {t.t0}, got {t.t_end}")
    steps = (t.t_end - t.t0) / t.dt
    if not steps <= MAX_STEPS:
        raise UserError(f"settings 'timing.t_end' = {t.t_end:g} and 'timing.dt' = {t.dt:g} s give "
                        f"{steps:.3g} steps, more than a run counts ({MAX_STEPS:.0e})")
    if s.n_steps < 1:
        raise UserError(f"setting 'timing.t_end' = {t.t_end} gives no step of dt = {t.dt} s "
                        f"after t0 = {t.t0}")
    lim = s.limits
    if not lim.u_min < lim.u_max:
        raise UserError(f"settings 'limits.u_min' = {lim.u_min} and 'limits.u_max' = {lim.u_max}: "
                        "u_min must be smaller than u_max")
    if not lim.du_max > 0:
        raise UserError(f"setting 'limits.du_max' must be > 0 (N/s), got {lim.du_max}")
    d = s.disturbance
    for name in ("noise_x", "noise_v"):
        if not getattr(d, name) >= 0:
            raise UserError(f"setting 'disturbance.{name}' must be >= 0, got {getattr(d, name)}")
    if not d.force_sine_hz > 0:
        raise UserError(f"setting 'disturbance.force_sine_hz' must be > 0, got {d.force_sine_hz}")
    if not s.master.realtime >= 0:
        raise UserError(f"setting 'master.realtime' must be >= 0 (0: not paced), "
                        f"got {s.master.realtime}")
    n = s.nominal
    if not n.join >= 0:
        raise UserError(f"setting 'nominal.join' must be >= 0 (s; 0: no join), got {n.join}")
    if (n.hold or n.join) and (n.file or not n.shape):
        raise UserError("settings 'nominal.hold' and 'nominal.join' apply to a shape "
                        "(nominal.shape, without nominal.file)")
    if n.shape:
        try:
            shape_trajectory(n.shape, 1, t.dt, amplitude=n.amplitude, offset=n.offset,
                             period=n.period, start=n.start, smoothing=n.smoothing,
                             harmonics=n.harmonics)
        except ValueError as exc:  # the message starts with the parameter's name
            name, _, rest = str(exc).partition(" ")
            raise UserError(f"setting 'nominal.{name}' {rest} (nominal.shape = {n.shape!r})") \
                from None
    if s.plant.me_substeps < 1:
        raise UserError(f"setting 'plant.me_substeps' must be >= 1, got {s.plant.me_substeps}")
    for key in ("me_rtol", "me_atol"):
        if not getattr(s.plant, key) > 0:
            raise UserError(f"setting 'plant.{key}' must be > 0, got {getattr(s.plant, key)}")
    for f in dataclasses.fields(s.models):
        model = resolve_model(getattr(s.models, f.name), f.name)
        if f.name == "plant" and s.plant.kind == "fmu" and not s.plant.fmu and not s.plant.ssp \
                and not isinstance(model, VanDerPol):
            raise UserError("setting 'models.plant' gives the built-in FMU its parameters: it "
                            "must be a van der Pol preset or table (a plant of another model "
                            "is an FMU of its own, or plant.kind = \"model\")")
    return s


def resolve_model(spec: Any, role: str):
    """The model a ``models.<role>`` setting names: a Table 1 preset name
    ("exact", "approx", "generator"); a table of van der Pol parameters (with an
    optional ``preset`` the others override); a table of the model family
    (``f``, ``g`` and optionally ``eps``, ``x_range``, ``v_range``, ``name``,
    ``units``: :class:`fpt_controller.AffineModel`); the path of a model TOML
    file (``*.toml``); or a Python model of one's own, ``"module:Class"``."""
    from fpt_controller import AffineModel, load_model, preset

    key = f"models.{role}"
    try:
        if isinstance(spec, str):
            if spec.endswith(".toml"):
                return AffineModel.from_toml(input_file(spec, f"the model file of {key}",
                                                        MAX_TEXT_BYTES))
            if ":" in spec:
                return load_model(spec)
            return preset(spec)
        table = dict(spec)
        if "f" in table or "g" in table:
            return AffineModel.from_dict(table)
        base = preset(table.pop("preset", _DEFAULT_PRESET[role]))
        unknown = [k for k in table if k not in VANDERPOL_PARAMETERS]
        if unknown:
            raise UserError(f"unknown setting '{key}.{unknown[0]}' (known: preset, "
                            f"{', '.join(VANDERPOL_PARAMETERS)}; or f and g for a model of "
                            "the family)")
        for k, v in table.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise UserError(f"setting '{key}.{k}' must be a number, got {v!r}")
        return dataclasses.replace(base, **{k: float(v) for k, v in table.items()})
    except (ValueError, TypeError, OSError) as exc:
        raise UserError(f"setting '{key}': {exc}") from None
    except RecursionError:
        raise UserError(f"setting '{key}': the model file nests tables too deeply") from None


#: The preset a van der Pol table starts from when it names none.
_DEFAULT_PRESET = {"plant": "exact", "approx": "approx", "generator": "generator"}


# --- public API ----------------------------------------------------------------

def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The scenario as nested plain dicts (JSON and TOML serialisable): one
    section per settings class, then one per registered solver, named after it
    (a setting that is not set is None).

    A scenario is frozen, so the conversion is made once per scenario object
    (and solver registry) and kept on it; each call returns a fresh copy, which
    the caller may change. A run asks for it several times (run.json at its
    start and end, scenario.toml), a sweep once per run for the same base."""
    from fpt_controller import OPTIONS

    registry = tuple(OPTIONS.items())
    cached = s.__dict__.get(_DICT_CACHE)
    if cached is None or cached[0] != registry:
        cached = (registry, _as_dict(s))
        object.__setattr__(s, _DICT_CACHE, cached)
    return _copy_tree(cached[1])


#: Where :func:`scenario_to_dict` keeps its conversion on a scenario object.
_DICT_CACHE = "_as_dict"


def _copy_tree(o: Any) -> Any:
    """A copy of nested dicts, lists and tuples (their leaves are immutable)."""
    t = type(o)
    if t is dict:
        return {k: _copy_tree(v) for k, v in o.items()}
    if t is list:
        return [_copy_tree(v) for v in o]
    if t is tuple:
        return tuple(_copy_tree(v) for v in o)
    return o


def _as_dict(s: Scenario) -> dict[str, Any]:
    """:func:`scenario_to_dict` computed."""
    sections = dataclasses.asdict(s)
    given = sections.pop("solvers")
    data = {}
    for section, values in sections.items():
        data[section] = values
        if section == "horizon":  # the solvers' sections follow the one that chooses them
            for name in _solver_names():
                data[name] = {st.name: given.get(name, {}).get(st.name, st.default)
                              for st in solver_settings(name)}
    return data


def canonical(data: Mapping[str, Any]) -> dict[str, Any]:
    """``data`` (a copy) with the keys of older scenario files under their names now."""
    data = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
    for old, new in legacy_keys().items():
        section, key = old.split(".")
        if isinstance(data.get(section), dict) and key in data[section]:
            value = data[section].pop(key)
            new_section, new_key = new.split(".")
            target = data.setdefault(new_section, {})
            if not isinstance(target, dict) or new_key in target:
                raise UserError(f"setting '{old}' is the older name of '{new}': give one of them")
            target[new_key] = value
    return data


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """A validated scenario from nested dicts; missing entries take the paper's values."""
    data = canonical(data)
    names = _solver_names()
    sections = [f.name for f in dataclasses.fields(Scenario) if f.name != "solvers"]
    for key in data:
        if key not in sections and key not in names:
            raise UserError(f"unknown setting '{key}' (sections: "
                            f"{', '.join(sections + list(names))})")
    solvers = _solver_sections({n: data.pop(n) for n in names if n in data})
    return _validate(dataclasses.replace(_build(Scenario, data), solvers=solvers))


def parse_override(text: str) -> tuple[str, Any]:
    """``"a.b=v"`` as ``("a.b", value)``: v is read as a TOML value when it is one
    (numbers, true/false, quoted strings, inline tables), else as a bare string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UserError(f"override {text!r} is not of the form KEY=VALUE (e.g. horizon.G=20)")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    except RecursionError:
        raise UserError(f"override {key}: the value nests arrays or tables too deeply") from None
    return key, value


def parse_map(text: str) -> dict[str, str]:
    """``"u=F,x=pos"`` as ``{"u": "F", "x": "pos"}``; ``v=`` / ``a=`` map to "" (estimate)."""
    out = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        role, sep, name = item.partition("=")
        role, name = role.strip(), name.strip()
        if not sep or not role or (not name and role not in ("v", "a")):
            raise UserError(f"--map entry {item!r} is not ROLE=VARIABLE (e.g. --map u=F,x=pos; "
                            "v= or a= with no name: estimate it)")
        if role in out:
            raise UserError(f"--map maps the role {role!r} twice ({role}={out[role]} and "
                            f"{item}): map each role once")
        out[role] = name
    return out


def apply_overrides(scenario: Scenario,
                    overrides: Mapping[str, object] | Sequence[str] = ()) -> Scenario:
    """A copy of ``scenario`` with dotted keys replaced.

    ``overrides`` is a mapping ``{"fpt.a_opt": -1e-5}`` or a sequence of
    ``"fpt.a_opt=-1e-5"`` strings. Keys one level into a table field set one
    entry of it (``plant.map.u=F``, ``models.plant.k=120``; a preset name is then
    kept as the table's ``preset`` entry). The keys of older scenario files
    (:func:`legacy_keys`) are accepted too.
    """
    if isinstance(overrides, Mapping):
        items = list(overrides.items())
    else:
        items = [parse_override(o) if isinstance(o, str) else tuple(o) for o in overrides]
    data = scenario_to_dict(scenario)
    legacy = legacy_keys()
    for key, value in items:
        key = legacy.get(key, key)
        parts = key.split(".")
        section = parts[0]
        if section not in data:
            raise UserError(f"unknown setting '{key}' (sections: {', '.join(data)})")
        if len(parts) < 2:
            raise UserError(f"setting '{key}' names a section; use '{key}.NAME=VALUE'")
        name = parts[1]
        if name not in data[section]:
            raise UserError(f"unknown setting '{section}.{name}' (known in {section}: "
                            f"{', '.join(sorted(data[section]))})")
        if len(parts) == 2:
            data[section][name] = value
        else:   # an entry of a table field; its name may hold dots (damper.d)
            current = data[section][name]
            if isinstance(current, str) and section == "models":
                current = {"preset": current}
            if not isinstance(current, dict):
                raise UserError(f"setting '{section}.{name}' is not a table; "
                                f"'{key}' cannot be set")
            current = dict(current)
            current[".".join(parts[2:])] = value
            data[section][name] = current
    return scenario_from_dict(data)


def resolve_paths(data: Mapping[str, Any], base: str | Path) -> bool:
    """Make the relative file paths in scenario data (the FMU, the nominal's CSV,
    model files) absolute against the folder ``base``, in place; True when one
    was relative."""
    relative = [(sec, key) for sec, key in _path_keys(data)
                if not Path(data[sec][key]).is_absolute()]
    for sec, key in relative:
        data[sec][key] = str((Path(base) / data[sec][key]).resolve())
    return bool(relative)


def absolute_paths(s: Scenario, base: str | Path = ".") -> Scenario:
    """``s`` with its file paths made absolute against ``base``: a scenario.toml
    written next to the results then reruns from anywhere."""
    data = scenario_to_dict(s)
    return scenario_from_dict(data) if resolve_paths(data, base) else s


def load_scenario(path: str | Path | None = None,
                  overrides: Mapping[str, object] | Sequence[str] = ()) -> Scenario:
    """The scenario in the TOML file ``path`` (entries it lacks take the paper's
    values; ``None`` = the paper's scenario), with ``overrides`` applied.

    Relative paths in the file (``plant.fmu``, ``plant.ssp``, ``nominal.file``, model files) are
    taken relative to the file's folder; those in overrides relative to the
    current one.
    """
    scenario = PAPER_SCENARIO
    if path is not None:
        p = Path(path)
        data = read_toml(p, "scenario file")
        resolve_paths(data, p.parent)  # relative paths in a file: relative to it
        scenario = scenario_from_dict(data)
    return apply_overrides(scenario, overrides)


def _set_only(o: Any) -> Any:
    """``o`` without the settings that are not set (None): TOML has no null."""
    if isinstance(o, Mapping):
        return {k: _set_only(v) for k, v in o.items() if v is not None}
    return o


def scenario_to_toml(s: Scenario) -> str:
    """The scenario as TOML text that :func:`load_scenario` reads back identically
    (written by tomli-w, which writes any value a scenario holds, arrays
    included, and quotes keys that need it)."""
    import tomli_w

    return tomli_w.dumps(_set_only(scenario_to_dict(s)))
