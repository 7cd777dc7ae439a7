"""Plants the master can drive: the :class:`Plant` protocol, :class:`FMUPlant`
(any FMI 2.0 / 3.0 FMU through FMPy) and :class:`ModelPlant` (in-process).

Roles
-----
The master knows a plant by four roles: ``u`` (the input force, N), ``x``
(position, m), ``v`` (velocity, m/s) and ``a`` (acceleration, m/s^2). An FMU's
variables are mapped to roles by name (``{"u": "F", "x": "pos"}``); roles not
mapped fall back to a variable of the role's own name when the FMU has one.
``u`` and ``x`` are required, ``v`` and ``a`` optional. A role can name one
element of an FMI 3 array, numbered from 1 along each dimension (``pos[2]``,
``pos[1,3]``); a whole array is refused. x, v and a read Float64 or Float32
variables (FMI 2: Real); u sets a Float64, Float32 or integer variable (FMI 2:
Real or Integer), an integer one with the force rounded to the nearest integer
(halves to even) and clipped to the type's range and the variable's min/max.
Roles v and a that are not read are estimated:

* no velocity: v is the backward difference of the positions,
  ``v_{k+1} = (x_{k+1} - x_k) / dt`` (starting from ``v0``);
* no acceleration: a is the change of velocity over the last step,
  ``a_k = (v_{k+1} - v_k) / dt`` -- the mean acceleration the input ``u_k``
  produced (with estimated velocities, the second difference of positions).

Timing of the outputs
---------------------
After ``set_input(u_k)`` and ``step(t_k, dt)``, :meth:`Plant.outputs` returns
``(x_{k+1}, v_{k+1}, a_k)``: position and velocity at the new time, and the
acceleration realised in response to ``u_k``. With an acceleration output the
FMU's value is read right after ``u_k`` is set, at ``(x_k, v_k, u_k)`` -- the
plant's instantaneous response -- so this needs an FMU whose acceleration output
depends directly on its input (feed-through), as the van der Pol FMU's does.
"""

from __future__ import annotations

import ctypes
import difflib
import itertools
import math
import re
import shutil
import tempfile
import weakref
import zipfile
from ctypes import byref, c_double, c_int, c_uint
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Protocol, runtime_checkable

from fpt_controller.models import rk4

from .errors import UserError
from .signals import ROLES

__all__ = [
    "Plant",
    "FMUPlant",
    "ModelPlant",
    "FMUError",
    "VariableInfo",
    "RoleBinding",
    "describe_fmu",
    "role_candidates",
    "resolve_roles",
    "ROLES",
]

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}

# --- FMI instance states ---------------------------------------------------------
# The states of the FMI 2.0 / 3.0 state machines an FMUPlant can be in, as far as
# they decide which calls the importer may still make (FMUPlant.fmi_state):
LOADED = "loaded"                  # library loaded, no instance (or instantiation failed)
INSTANTIATED = "instantiated"      # instantiated or reset, before initialisation mode
INITIALIZATION = "initialization"  # between Enter- and ExitInitializationMode
STEP = "step"                      # CS: step mode (FMI 2 "stepComplete")
STEP_FAILED = "step_failed"        # FMI 2 CS: doStep returned Discard ("stepFailed")
EVENT = "event"                    # ME: event mode
CONTINUOUS = "continuous"          # ME: continuous-time mode
TERMINATED = "terminated"          # Terminate returned OK or Warning
ERROR = "error"                    # a call returned Error: only FreeInstance (or Reset)
FATAL = "fatal"                    # a call returned Fatal: no further call at all
FREED = "freed"                    # instance freed and library unloaded

# Where Terminate is allowed: after a completed initialisation, in step, event or
# continuous-time mode, and (FMI 2 CS) after a discarded step. Neither standard
# allows it in the instantiated state or in initialisation mode.
_TERMINABLE = frozenset({STEP, STEP_FAILED, EVENT, CONTINUOUS})

# Model Exchange: the most discrete-state updates of one event iteration, and the
# most events in one communication step (more means the model chatters).
_ME_EVENT_ITERATIONS = 100
_ME_EVENTS_PER_STEP = 1000
#: The integrators of Model Exchange FMUs (the choices of plant.me_solver).
ME_SOLVERS = ("dopri5", "rk4")

# The live instances of each FMU (by GUID / instantiationToken). FMI 2.0 allows
# no further call to any instance of an FMU after one returned Fatal, so a Fatal
# moves every live instance of that FMU to FATAL as well (an instance made
# later loads the library afresh and is not affected).
_LIVE: dict[str, "weakref.WeakSet[FMUPlant]"] = {}

# FMUs after Fatal: their library stays loaded (unloading runs the FMU's own
# finalisers, code of an FMU the standard declares corrupted), and the objects
# their callbacks point into are kept alive for the rest of the process.
_ABANDONED: list[Any] = []

# FMI 2.0 log messages pass through FMPy's native proxy (it formats their printf
# arguments), which keeps ONE logger for the whole process: the last one
# registered. So every FMI 2.0 instance registers the same function, which hands
# each message to the instance named by the componentEnvironment it was given.
_FMI2_LOG_TARGETS: dict[int, Any] = {}
_fmi2_logger = None


def _route_fmi2_log(env, instance_name, status, category, message) -> None:
    target = _FMI2_LOG_TARGETS.get(env or 0)
    if target is not None:
        target(status, category, message)


def _fmi2_callbacks(log) -> tuple[Any, int]:
    """Callbacks for one FMI 2.0 instance whose messages go to ``log``, and its key."""
    global _fmi2_logger
    from fmpy import fmi2
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    if _fmi2_logger is None:
        _fmi2_logger = fmi2CallbackLoggerTYPE(_route_fmi2_log)
    key = max(_FMI2_LOG_TARGETS, default=0) + 1
    _FMI2_LOG_TARGETS[key] = log
    cb = fmi2CallbackFunctions()
    cb.logger = _fmi2_logger
    cb.allocateMemory = fmi2.defaultCallbacks.allocateMemory
    cb.freeMemory = fmi2.defaultCallbacks.freeMemory
    cb.componentEnvironment = key
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))
    except Exception:
        pass
    return cb, key


class FMUError(UserError):
    """An FMU call returned Discard, Error or Fatal (or asked to terminate).

    ``status`` is the run status word: "fmu_discard", "fmu_error", "fmu_fatal",
    "fmu_terminated" or "fmu_init_failed".
    """

    exit_code = 3

    def __init__(self, message: str, status: str = "fmu_error"):
        super().__init__(message)
        self.status = status


@runtime_checkable
class Plant(Protocol):
    """What the master needs from a plant.

    ``reset(t0)`` (re)initialises at time t0 (state from the plant's start
    values); ``set_input(u)`` sets the force for the coming step; ``step(t, dt)``
    advances from t to t + dt; ``outputs()`` returns ``(x, v, a)`` as described
    in the module docstring. ``close()`` releases resources.
    """

    def reset(self, t0: float = 0.0) -> None: ...
    def set_input(self, u: float) -> None: ...
    def step(self, t: float, dt: float) -> None: ...
    def outputs(self) -> tuple[float, float, float]: ...
    def close(self) -> None: ...


# --- in-process plant -------------------------------------------------------------

class ModelPlant:
    """A second-order model ``xdd = model.f(x, xd, u)`` integrated in Python with
    classical RK4, ``ceil(dt / max_substep)`` equal sub-steps per communication
    step: the same scheme and default sub-step as the van der Pol FMU's internal
    integrator, so both give the same trajectories to round-off."""

    def __init__(self, model: Any, x0: float = 0.0, v0: float = 0.0,
                 max_substep: float = 1e-4):
        self.model = model
        self.x0, self.v0 = float(x0), float(v0)
        if not max_substep > 0:
            raise ValueError(f"max_substep must be > 0, got {max_substep!r}")
        self.max_substep = float(max_substep)
        self._dt = None
        self.fmu_info = {"path": None, "guid": None, "fmi_version": None, "kind": "model"}
        self.reset()

    def reset(self, t0: float = 0.0) -> None:
        """Back to the initial state ``(x0, v0)`` at time ``t0`` (s), force 0."""
        self.time = float(t0)
        self._x, self._v, self._u = self.x0, self.v0, 0.0
        self._a = float(self.model.f(self._x, self._v, 0.0))

    def set_input(self, u: float) -> None:
        self._u = u
        self._a = float(self.model.f(self._x, self._v, u))

    def step(self, t: float, dt: float) -> None:
        if dt != self._dt:
            self._dt = dt
            self._n = max(1, math.ceil(dt / self.max_substep - 1e-9))
        n = self._n
        x, v = rk4(self.model.f, self._x, self._v, self._u, dt / n, n)
        self._x, self._v = float(x), float(v)
        self.time = t + dt

    def outputs(self) -> tuple[float, float, float]:
        return self._x, self._v, self._a

    def close(self) -> None:
        pass


# --- model description ---------------------------------------------------------------

@dataclass(frozen=True)
class VariableInfo:
    """One FMU variable as ``fpt-cosim inspect`` lists it."""

    name: str
    causality: str
    variability: str
    type: str
    unit: str
    start: str
    description: str
    value_reference: int
    shape: tuple[int, ...] = ()
    """FMI 3 array: the number of elements along each dimension (``()``: a scalar)."""
    dimensions: tuple[str, ...] = ()
    """Each dimension's size as declared: a number, or the structural parameter
    that holds it."""
    clocks: tuple[str, ...] = ()
    """FMI 3: the clocks this variable is updated by."""
    interval: str = ""
    """A clock's ``intervalVariability``."""

    @property
    def size(self) -> int:
        """The number of values (1 for a scalar)."""
        return math.prod(self.shape)


def _traced(name: str, f, trace):
    """``f`` (an FMI function) reporting ``(name, result)`` to ``trace`` after each call."""
    def call(*args):
        res = f(*args)
        trace(name, res)
        return res
    call.argnames = getattr(f, "argnames", None)
    call.argtypes = getattr(f, "argtypes", None)
    call.restype = getattr(f, "restype", None)
    return call


def _fail(msg: str) -> UserError:
    return UserError(msg)


def _escapes(name: str) -> bool:
    """Whether the zip entry ``name`` is absolute or climbs out with ``..``."""
    parts = name.replace("\\", "/").split("/")
    return name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":") or ".." in parts


def _read_description(path: Path):
    """The FMU's model description, or UserError saying why there is none."""
    from fmpy import read_model_description

    if not path.exists():
        raise _fail(f"FMU {str(path)!r} does not exist")
    if path.is_dir():
        raise _fail(f"{str(path)!r} is a folder, not an FMU file")
    if not zipfile.is_zipfile(path):
        raise _fail(f"{str(path)!r} is not an FMU: it is not a zip archive")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise _fail(f"{str(path)!r} is not a readable FMU archive: {exc}") from None
    escaping = sorted(n for n in names if _escapes(n))
    if escaping:
        raise _fail(f"{str(path)!r} is refused: its archive has entries that would be extracted "
                    f"outside its folder ({', '.join(map(repr, escaping[:3]))})")
    if "modelDescription.xml" not in names:
        raise _fail(f"{str(path)!r} is not an FMU: the archive has no modelDescription.xml")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # lxml, schema or attribute errors all mean "malformed"
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise _fail(f"{str(path)!r} has a malformed modelDescription.xml: {text}") from None
    if md.fmiVersion not in ("2.0",) and not str(md.fmiVersion).startswith("3."):
        raise _fail(f"{str(path)!r} is an FMI {md.fmiVersion} FMU; fpt-cosim supports FMI 2.0 "
                    "and 3.0")
    return md, names


def _var_type(v) -> str:
    return str(v.type)


def _unit(v) -> str:
    if getattr(v, "unit", None):
        return str(v.unit)
    dt = getattr(v, "declaredType", None)
    if dt is not None and getattr(dt, "unit", None):
        return str(dt.unit)
    return ""


def _variable_info(v) -> VariableInfo:
    dims = tuple(str(d.start) if d.start is not None else
                 (d.variable.name if d.variable is not None else f"vr {d.valueReference}")
                 for d in getattr(v, "dimensions", None) or ())
    clocks = tuple(c.name if hasattr(c, "name") else str(c)
                   for c in getattr(v, "clocks", None) or ())
    return VariableInfo(
        name=v.name, causality=str(v.causality), variability=str(v.variability),
        type=_var_type(v), unit=_unit(v), start="" if v.start is None else str(v.start),
        description=v.description or "", value_reference=int(v.valueReference),
        shape=tuple(int(n) for n in (getattr(v, "shape", None) or ())), dimensions=dims,
        clocks=clocks, interval=str(getattr(v, "intervalVariability", None) or ""))


def describe_fmu(fmu_path: str | Path) -> tuple[Any, list[VariableInfo]]:
    """``(model_description, variables)`` of an FMU (for ``fpt-cosim inspect``),
    read from its modelDescription.xml alone: the FMU's binary is not loaded."""
    md, _ = _read_description(Path(fmu_path))
    return md, [_variable_info(v) for v in md.modelVariables]


# --- roles -------------------------------------------------------------------------

#: Types a role can be mapped to: x, v and a read floating-point outputs; the force
#: u is set on a floating-point or integer input (rounded and clipped, see INT_RANGES).
FLOAT_TYPES = frozenset({"Real", "Float64", "Float32"})
#: Integer input types and the range of their values. A force set on one is rounded
#: to the nearest integer (halves to even) and clipped to this range and to the
#: variable's own min/max.
INT_RANGES: dict[str, tuple[int, int]] = {
    "Integer": (-2 ** 31, 2 ** 31 - 1),
    "Int8": (-2 ** 7, 2 ** 7 - 1), "UInt8": (0, 2 ** 8 - 1),
    "Int16": (-2 ** 15, 2 ** 15 - 1), "UInt16": (0, 2 ** 16 - 1),
    "Int32": (-2 ** 31, 2 ** 31 - 1), "UInt32": (0, 2 ** 32 - 1),
    "Int64": (-2 ** 63, 2 ** 63 - 1), "UInt64": (0, 2 ** 64 - 1),
}
INPUT_TYPES = FLOAT_TYPES | frozenset(INT_RANGES)
#: Types read and written without conversion (the per-step fast path).
_DOUBLE_TYPES = frozenset({"Real", "Float64"})

_INDEXED = re.compile(r"(?P<name>.+?)\[(?P<index>\s*\d+\s*(?:,\s*\d+\s*)*)\]\Z")


def element_name(name: str, index: tuple[int, ...]) -> str:
    """``pos[2]``: element ``index`` (1-based, one per dimension) of array ``name``."""
    return f"{name}[{','.join(map(str, index))}]"


def _elements(info: VariableInfo, limit: int = 4) -> list[str]:
    """The names a role can be mapped to for ``info``: itself (a scalar) or its
    elements, the first ``limit - 1`` and the last when there are more."""
    if not info.shape:
        return [info.name]
    if info.size == 0:
        return []
    idx = list(itertools.islice(itertools.product(*(range(1, n + 1) for n in info.shape)),
                                limit))
    names = [element_name(info.name, i) for i in idx]
    if info.size > limit:
        names[-1:] = ["...", element_name(info.name, info.shape)]
    return names


def role_candidates(variables: list[VariableInfo],
                    detail: bool = False) -> tuple[list[str], list[str]]:
    """``(inputs, outputs)``: what the force u can be mapped to (floating-point
    inputs first, then integer inputs), and what x, v and a can (floating-point
    outputs; locals when there are no outputs); array elements by name; no
    clocked variables. With
    ``detail``, each name is followed by ``[causality, type (not Float64), unit]``."""
    def label(v, name):
        if not detail or name == "...":
            return name
        extra = [v.causality] + ([v.type] if v.type not in _DOUBLE_TYPES else []) + \
            ([v.unit] if v.unit else [])
        return f"{name} [{', '.join(extra)}]"

    def pick(types, causality):
        return [label(v, n) for v in variables
                if v.type in types and v.causality == causality and not v.clocks
                for n in _elements(v)]
    inputs = pick(_DOUBLE_TYPES, "input") + pick({"Float32"}, "input") + pick(INT_RANGES, "input")
    return inputs, pick(FLOAT_TYPES, "output") or pick(FLOAT_TYPES, "local")


@dataclass(frozen=True)
class RoleBinding:
    """The FMU variable (or array element) a role is mapped to."""

    variable: Any
    """FMPy's model variable."""
    label: str
    """The name as mapped: ``pos`` or ``pos[2]``."""
    index: int = 0
    """The element's position in the variable's values (row-major, from 0)."""
    size: int = 1
    """The number of values of the variable."""

    @property
    def type(self) -> str:
        return _var_type(self.variable)

    @property
    def direct(self) -> bool:
        """A scalar Float64 (FMI 2 Real): read and set without conversion."""
        return self.size == 1 and self.type in _DOUBLE_TYPES


def _bind(role: str | None, text: str, by_name: dict) -> RoleBinding | str:
    """The binding of ``role=text``, or a sentence saying why there is none.
    ``role`` None binds a recorded variable (``output.variables``): any
    floating-point or integer variable that is not clocked."""
    where, hint = (f"{role}={text}", f"{role}=") if role else (repr(text), "")
    v = by_name.get(text)
    index: tuple[int, ...] | None = None
    if v is None:
        m = _INDEXED.match(text)
        if m is None or m["name"] not in by_name:
            near = difflib.get_close_matches(m["name"] if m else text, list(by_name), n=3)
            return (f"{where}: the FMU has no variable {text!r}"
                    + (f" (near names: {', '.join(near)})" if near else ""))
        v = by_name[m["name"]]
        index = tuple(int(i) for i in m["index"].split(","))
    info = _variable_info(v)
    types = INPUT_TYPES if role in ("u", None) else FLOAT_TYPES
    if info.type not in types:
        kind = "a number" if role in ("u", None) else "a floating-point number"
        return f"{where}: {info.name!r} is of type {info.type}, not {kind}"
    if role == "u" and info.causality != "input":
        return f"u={text}: {info.name!r} has causality {info.causality!r}, not 'input'"
    if role not in ("u", None) and info.causality not in ("output", "local"):
        return f"{role}={text}: {info.name!r} has causality {info.causality!r}, not 'output'"
    if info.clocks:
        return (f"{where}: {info.name!r} changes only when its clock "
                f"{', '.join(info.clocks)} ticks, and fpt-cosim does not drive clocks")
    if index is None:
        if info.shape:
            return (f"{where}: {info.name!r} is an array of shape {info.shape}; "
                    f"{'map' if role else 'name'} one "
                    f"element, e.g. {hint}{element_name(info.name, (1,) * len(info.shape))} "
                    "(indices start at 1)")
        return RoleBinding(v, text)
    if not info.shape:
        return f"{where}: {info.name!r} is a scalar, not an array"
    if len(index) != len(info.shape) or any(not 1 <= i <= n for i, n in zip(index, info.shape)):
        return (f"{where}: no such element of {info.name!r}, an array of shape "
                f"{info.shape} (indices start at 1)")
    flat = 0
    for i, n in zip(index, info.shape):
        flat = flat * n + (i - 1)
    return RoleBinding(v, element_name(info.name, index), flat, info.size)


def resolve_recorded(md, names, path: Path) -> list[RoleBinding]:
    """The variables (or array elements) ``names`` to record at every step,
    checked as the roles are; one UserError naming every name that is not one."""
    by_name = {v.name: v for v in md.modelVariables}
    found = [_bind(None, str(n).strip(), by_name) for n in names]
    problems = [f for f in found if isinstance(f, str)]
    labels = [b.label for b in found if isinstance(b, RoleBinding)]
    twice = sorted({n for n in labels if labels.count(n) > 1})
    if twice:
        problems.append(f"{', '.join(map(repr, twice))} named more than once")
    if problems:
        raise _fail(f"output.variables: cannot record from FMU {path.name!r}: "
                    + "; ".join(problems))
    return found


_CTYPES = {"Real": c_double, "Float64": c_double, "Float32": ctypes.c_float,
           "Integer": ctypes.c_int32, "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8,
           "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32,
           "UInt32": ctypes.c_uint32, "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64}


def _int_bounds(v) -> tuple[int, int] | None:
    """The values an integer input ``v`` takes: its type's range within its own
    min/max (None for a floating-point variable)."""
    tp = _var_type(v)
    if tp in FLOAT_TYPES:
        return None
    lo, hi = INT_RANGES[tp]
    if getattr(v, "min", None) not in (None, ""):
        lo = max(lo, int(float(v.min)))
    if getattr(v, "max", None) not in (None, ""):
        hi = min(hi, int(float(v.max)))
    return lo, hi


def _call(f) -> int:
    """``f()``: the FMI call of a typed accessor, in the place of an FMI function."""
    return f()

def _resolve_mapping(md, mapping: Mapping[str, str], path: Path) -> dict[str, RoleBinding]:
    """Role -> model variable (or array element), checked; one UserError listing
    the candidates."""
    unknown_roles = set(mapping) - set(ROLES)
    if unknown_roles:
        raise _fail(f"unknown role(s) {', '.join(sorted(unknown_roles))} in the mapping "
                    "(roles: u=input force, x=position, v=velocity, a=acceleration)")
    by_name = {v.name: v for v in md.modelVariables}
    infos = [_variable_info(v) for v in md.modelVariables]
    inputs, outputs = role_candidates(infos, detail=True)
    if not inputs:
        have = [f"{v.name} ({v.type}{', shape ' + str(v.shape) if v.shape else ''})"
                for v in infos if v.causality == "input"]
        raise _fail(f"FMU {path.name!r} has no numeric input variable to drive with the force "
                    f"(its inputs: {', '.join(have) or 'none'})")
    problems = []
    chosen: dict[str, RoleBinding] = {}
    for role in ROLES:
        name = mapping.get(role)
        if name == "" and role in ("v", "a"):
            continue  # explicitly not read: estimated
        if name is None:
            found = _bind(role, role, by_name) if role in by_name else None
            if isinstance(found, RoleBinding):
                chosen[role] = found
            elif role in ("u", "x"):
                problems.append(f"role {role} is not mapped and the FMU has no suitable "
                                f"variable named {role!r}")
            continue
        found = _bind(role, name, by_name)
        if isinstance(found, RoleBinding):
            chosen[role] = found
        else:
            problems.append(found)
    if problems:
        lines = [f"cannot map the roles onto FMU {path.name!r}:"]
        lines += [f"  {p}" for p in problems]
        lines.append(f"  inputs that can take u: {', '.join(inputs)}")
        lines.append(f"  outputs that can serve x, v, a: {', '.join(outputs) or 'none'}")
        lines.append("  map them with --map u=NAME,x=NAME[,v=NAME][,a=NAME] (an array "
                     "element as NAME[i], from 1)")
        raise _fail("\n".join(lines))
    return chosen


def resolve_roles(fmu_path: str | Path, mapping: Mapping[str, str] | None = None
                  ) -> dict[str, str]:
    """Role -> variable name (``pos[2]`` for an array element) as :class:`FMUPlant`
    binds ``mapping`` onto the FMU ``fmu_path``: the roles it leaves out
    that the FMU has by their own names included, those mapped to "" left out."""
    path = Path(fmu_path)
    md, _ = _read_description(path)
    return {role: b.label for role, b in _resolve_mapping(md, dict(mapping or {}), path).items()}


@dataclass(frozen=True)
class StepCalls:
    """What a master needs to make a Co-Simulation step from compiled code
    (:meth:`FMUPlant.step_calls`): the instance, the addresses of its
    set/get/doStep functions (FMI 2.0 ``fmi2SetReal``, ``fmi2GetReal``,
    ``fmi2DoStep``; FMI 3.0 the ``Float64`` ones and ``fmi3DoStep``), their
    names for error messages, and the value references of the roles."""

    fmi3: bool
    component: int
    set_real: int
    get_real: int
    do_step: int
    set_name: str
    get_name: str
    do_step_name: str
    u_vr: int
    a_vr: int | None
    out_vrs: tuple[int, ...]
    has_v: bool
    has_a: bool


_ROLE_NAMES = {
    "x": ("x", "pos", "position", "y", "q", "s", "displacement"),
    "v": ("v", "vel", "velocity", "xd", "xdot", "ydot", "qd", "speed"),
    "a": ("a", "acc", "accel", "acceleration", "xdd", "xddot", "yddot", "qdd"),
}


def suggest_map(inputs: list[str], outputs: list[str]) -> str:
    """A --map guess from variable names (the first input; usual output names,
    an array's first element)."""
    if not inputs:
        return ""
    parts = [f"u={inputs[0]}"]
    for role, names in _ROLE_NAMES.items():
        hit = next((o for o in outputs
                    if re.sub(r"\[.*\]\Z", "", o).lower().split(".")[-1] in names), None)
        if hit:
            parts.append(f"{role}={hit}")
    return ",".join(parts)


# --- start values ------------------------------------------------------------------

def _only_in_initialization_mode(v) -> bool:
    """Variables FMPy sets in initialisation mode that it did not set before."""
    from fmpy.simulation import settable_in_initialization_mode, settable_in_instantiated

    return settable_in_initialization_mode(v) and not settable_in_instantiated(v)


def _settable(v) -> bool:
    """Whether a start value can be given to ``v``: FMPy's rules (settable when
    instantiated or in initialisation mode) without calculated parameters,
    outputs and structural parameters."""
    from fmpy.simulation import settable_in_initialization_mode, settable_in_instantiated

    return (v.causality not in ("calculatedParameter", "output", "independent",
                                "structuralParameter")
            and v.variability != "constant" and _var_type(v) not in ("Binary", "Clock")
            and (settable_in_instantiated(v) or settable_in_initialization_mode(v)))


def _scalar_start(v, value: Any) -> Any:
    """One value for ``v`` of its type, or ValueError."""
    tp = _var_type(v)
    if tp == "Boolean":
        if isinstance(value, bool):
            return value
        raise ValueError(f"{v.name!r} is of type Boolean, got {value!r} (true or false)")
    if tp == "String":
        if isinstance(value, str):
            return value
        raise ValueError(f"{v.name!r} is of type String, got {value!r} (a quoted string)")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{v.name!r} is of type {tp}, got {value!r}")
    if tp in FLOAT_TYPES:
        if not math.isfinite(value):
            raise ValueError(f"{v.name!r} must be finite, got {value!r}")
        return float(value)
    if isinstance(value, float) and not value.is_integer():
        raise ValueError(f"{v.name!r} is of type {tp}, got {value!r} (an integer)")
    value = int(value)
    lo, hi = INT_RANGES.get(tp, INT_RANGES["Int64"] if tp == "Enumeration" else
                            INT_RANGES["Integer"])
    if not lo <= value <= hi:
        raise ValueError(f"{v.name!r} is of type {tp}, whose values are {lo}..{hi}; "
                         f"got {value}")
    return value


def _start_value(v, value: Any, md) -> Any:
    """``value`` as the start value of ``v`` (an array as the flat list of its
    elements, row-major), or ValueError saying why it cannot be set."""
    if v.causality == "structuralParameter":
        sized = [w.name for w in md.modelVariables
                 if any(d.variable is v for d in getattr(w, "dimensions", None) or ())]
        what = f" (it sets the size of {', '.join(sized)})" if sized else ""
        raise ValueError(f"{v.name!r} is a structural parameter{what}: the FMU runs with the "
                         "sizes its model description declares")
    if not _settable(v):
        raise ValueError(f"{v.name!r} ({v.causality}, {v.variability}) cannot be set")
    shape = tuple(getattr(v, "shape", None) or ())
    if not shape:
        if isinstance(value, (list, tuple)):
            raise ValueError(f"{v.name!r} is a scalar, got a list of {len(value)} values")
        return _scalar_start(v, value)

    def flat(x):
        return [e for item in x for e in flat(item)] if isinstance(x, (list, tuple)) else [x]
    values = flat(value) if isinstance(value, (list, tuple)) else None
    if values is None or len(values) != math.prod(shape):
        got = f"{len(values)} values" if values is not None else repr(value)
        raise ValueError(f"{v.name!r} is an array of shape {shape}: give all "
                         f"{math.prod(shape)} values as a list (e.g. [1, 2, 3]), got {got}")
    return [_scalar_start(v, e) for e in values]


# --- FMU plant ---------------------------------------------------------------------

class ClosingPlant:
    """A plant that is closed by ``with`` and, failing that, when it is collected."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


class FMUPlant(ClosingPlant):
    """Any FMI 2.0 or 3.0 FMU as a :class:`Plant`, through FMPy.

    Co-Simulation FMUs are stepped with doStep; Model Exchange FMUs (when
    ``interface="me"`` or the FMU offers nothing else) are integrated by the
    master: with ``me_solver="dopri5"`` (default) by the compiled embedded
    Runge-Kutta integrator of :mod:`cosim.me_integrator` (tolerances
    ``me_rtol``, ``me_atol``), which stops at time events, at state events
    (zero crossings of the event indicators, located to 1e-12 s) and at step
    events for the event iteration, each recorded in ``me_events`` as
    ``(time, "time"|"state"|"step")``; with ``me_solver="rk4"`` by
    ``me_substeps`` fixed RK4 steps per communication step in Python (no
    event location; FMUs with event indicators are refused; a step event
    asked for at the end of a communication step is handled there). Every
    FMI call's status is checked: Warning is
    tolerated (counted in ``warnings``), Discard, Error and Fatal raise
    :class:`FMUError`.

    Parameters
    ----------
    fmu_path : path of the ``.fmu``.
    mapping : role -> variable name or FMI 3 array element (``pos[2]``, see the
        module docstring); "" for v or a ignores the FMU's variable and
        estimates the role.
    parameters : variable name -> start value (a list for an array), set by
        FMPy's rules when the FMU is reset (see ``_set_start_values``).
    unzipdir : where to extract the FMU (default: a temporary folder removed by
        :meth:`close`).
    interface : "auto" (Co-Simulation when offered), "cs" or "me".
    me_solver : Model Exchange integrator, "dopri5" or "rk4".
    me_rtol, me_atol : relative and absolute local error tolerances of "dopri5".
    me_substeps : RK4 steps per communication step of "rk4".
    v0 : initial velocity of the velocity estimate when the FMU has no velocity.
    instance_name : FMI instance name.
    fmi_trace : optional ``trace(function_name, result)``, called after every
        FMI function of the FMU returns (and with ``("freeLibrary", None)`` when
        the library is unloaded): for tests of the calling sequence. The calls
        the compiled "dopri5" integrator makes are not reported, except one
        that failed.

    FMI state machine
    -----------------
    ``fmi_state`` follows the instance through the states of the FMI 2.0 / 3.0
    state machines (the module constants LOADED ... FREED), updated from the
    status of every call, and :meth:`close` makes only the calls the standard
    allows in the state reached:

    * step, event or continuous-time mode, or (FMI 2 CS) a step that returned
      Discard: Terminate, then FreeInstance;
    * instantiated, initialisation mode not completed, terminated, or after
      Error (from any call, Terminate included): FreeInstance only;
    * after Fatal: nothing -- no FMI call, and the library is not unloaded
      (see ``_ABANDONED``); the extraction folder is removed all the same;
    * no instance: the library is unloaded.

    The library is unloaded once, after FreeInstance. FMI 3.0 keeps a CS
    instance in step mode after doStep returned Discard, so it is terminated;
    FMI 2.0 moves it to stepFailed, from which Terminate is allowed too.
    """

    def __init__(self, fmu_path: str | Path, mapping: Mapping[str, str] | None = None,
                 parameters: Mapping[str, Any] | None = None, unzipdir: str | Path | None = None,
                 *, interface: str = "auto", me_solver: str = "dopri5", me_rtol: float = 1e-8,
                 me_atol: float = 1e-10, me_substeps: int = 10, v0: float = 0.0,
                 instance_name: str = "plant", fmi_trace: Any = None):
        import fmpy

        self.path = Path(fmu_path)
        md, names = _read_description(self.path)
        self.md = md
        self.fmi3 = str(md.fmiVersion).startswith("3.")
        self.bindings = _resolve_mapping(md, dict(mapping or {}), self.path)
        self.roles = {role: b.variable for role, b in self.bindings.items()}
        self.parameters = self._check_parameters(dict(parameters or {}))
        if interface == "auto":
            interface = "cs" if md.coSimulation is not None else "me"
        if interface == "cs" and md.coSimulation is None:
            raise _fail(f"FMU {self.path.name!r} has no Co-Simulation interface (try "
                        "plant.interface=me)")
        if interface == "me" and md.modelExchange is None:
            raise _fail(f"FMU {self.path.name!r} has no Model Exchange interface")
        self.interface = interface
        if me_solver not in ME_SOLVERS:
            raise _fail(f"unknown Model Exchange solver {me_solver!r} (choose from "
                        f"{', '.join(ME_SOLVERS)})")
        if not (me_rtol > 0 and me_atol > 0):
            raise _fail(f"Model Exchange tolerances must be > 0, got rtol {me_rtol!r}, "
                        f"atol {me_atol!r}")
        self.me_solver, self.me_rtol, self.me_atol = me_solver, float(me_rtol), float(me_atol)
        self.me_substeps = int(me_substeps)
        self.me_events: list[tuple[float, str]] = []
        iface = md.coSimulation if interface == "cs" else md.modelExchange
        plat = fmpy.platform_tuple if self.fmi3 else fmpy.platform
        lib = f"binaries/{plat}/{iface.modelIdentifier}{fmpy.sharedLibraryExtension}"
        if lib not in names:
            have = sorted({n.split("/")[1] for n in names
                           if n.startswith("binaries/") and n.count("/") >= 2})
            hint = ""
            if any(n.startswith("sources/") for n in names):
                hint = (f"; it ships C sources: add a binary with 'python -m fmpy compile "
                        f"{self.path}'")
            raise _fail(f"FMU {self.path.name!r} has no binary for this platform ({plat}: "
                        f"missing {lib}); it has binaries for: {', '.join(have) or 'none'}{hint}")
        self._own_unzipdir = unzipdir is None
        self.unzipdir = Path(unzipdir) if unzipdir else Path(tempfile.mkdtemp(prefix="fpt-cosim-fmu-"))
        try:
            fmpy.extract(str(self.path), str(self.unzipdir))
        except Exception as exc:
            self._cleanup_dir()
            raise _fail(f"cannot extract FMU {self.path.name!r}: {exc}") from None
        self.guid = md.guid if not self.fmi3 else md.instantiationToken
        step = md.defaultExperiment.stepSize if md.defaultExperiment else None
        self.fmu_info = {"path": str(self.path.resolve()), "guid": self.guid,
                         "fmi_version": md.fmiVersion, "interface": interface,
                         "model_name": md.modelName, "generation_tool": md.generationTool,
                         "mapping": {r: b.label for r, b in self.bindings.items()},
                         "units": {r: _unit(v) for r, v in self.roles.items()},
                         "default_step": float(step) if step else None,
                         "variable_step": bool(md.coSimulation is not None and md.coSimulation
                                               .canHandleVariableCommunicationStepSize)}
        self.v0 = float(v0)
        self.warnings = 0
        self.log: list[str] = []
        self._fmu = None
        self._instantiated = False
        self.fmi_state = LOADED
        self._trace = fmi_trace
        self.recorded: list[RoleBinding] = []
        self._load(iface.modelIdentifier, instance_name)
        _LIVE.setdefault(str(self.guid), weakref.WeakSet()).add(self)
        try:
            self._prepare_buffers()
        except Exception:
            self.close()
            raise

    # --- setup -------------------------------------------------------------------

    def _check_parameters(self, params: dict[str, Any]) -> dict[str, Any]:
        """The start values ``params`` converted to their variables' types (arrays
        as flat lists), or one UserError naming every value that cannot be set."""
        by_name = {v.name: v for v in self.md.modelVariables}
        bad, out = [], {}
        for name, value in params.items():
            v = by_name.get(name)
            try:
                if v is None:
                    raise ValueError(f"{name!r} is not a variable of the FMU")
                out[name] = _start_value(v, value, self.md)
            except ValueError as exc:
                bad.append(str(exc))
        if bad:
            params_ = [v.name for v in self.md.modelVariables if _settable(v)]
            raise _fail(f"cannot set parameters of FMU {self.path.name!r}: {'; '.join(bad)} "
                        f"(settable: {', '.join(params_) or 'none'})")
        return out

    def _load(self, model_identifier: str, instance_name: str) -> None:
        from fmpy import fmi2, fmi3

        kwargs = dict(guid=self.guid, modelIdentifier=model_identifier,
                      unzipDirectory=str(self.unzipdir), instanceName=instance_name)
        try:
            if self.fmi3:
                cls = fmi3.FMU3Slave if self.interface == "cs" else fmi3.FMU3Model
            else:
                cls = fmi2.FMU2Slave if self.interface == "cs" else fmi2.FMU2Model
            self._fmu = cls(**kwargs)
        except Exception as exc:
            self._cleanup_dir()
            raise _fail(f"cannot load the shared library of FMU {self.path.name!r}: {exc}") from None
        self._fn = self._fmu._functions
        if self._trace is not None:
            for name, f in list(self._fn.items()):
                self._fn[name] = _traced(name, f, self._trace)

    def _logger3(self, env, status, category, message) -> None:
        self._log(status, category, message)

    def _log(self, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.log.append(f"[{_STATUS.get(status, status)}] {text}")
        del self.log[:-20]

    def _instantiate(self) -> None:
        fmu = self._fmu
        try:
            if self.fmi3:
                fmu.instantiate(logMessage=self._logger3)
            else:
                self._callbacks, self._log_key = _fmi2_callbacks(self._log)
                fmu.instantiate(callbacks=self._callbacks)
        except Exception as exc:
            raise FMUError(f"FMU {self.path.name!r} failed to instantiate: {exc}{self._last_log()}",
                           "fmu_init_failed") from None
        self._comp = fmu.component
        self._instantiated = True
        self.fmi_state = INSTANTIATED

    def _prepare_buffers(self) -> None:
        r = self.roles
        self._u_vr = (c_uint * 1)(r["u"].valueReference)
        self._u_buf = (c_double * 1)()
        self._has_v = "v" in r
        self._has_a = "a" in r
        out = [r["x"]] + ([r["v"]] if self._has_v else [])
        self._out_vr = (c_uint * len(out))(*[v.valueReference for v in out])
        self._out_buf = (c_double * len(out))()
        self._n_out = len(out)
        if self._has_a:
            self._a_vr = (c_uint * 1)(r["a"].valueReference)
            self._a_buf = (c_double * 1)()
        self._set_name, self._get_name = (("fmi3SetFloat64", "fmi3GetFloat64") if self.fmi3
                                          else ("fmi2SetReal", "fmi2GetReal"))
        self._set, self._get = self._fn[self._set_name], self._fn[self._get_name]
        # Roles on Float32 or integer variables or on array elements are read and set
        # through typed accessors (_bind_typed_calls) behind the same _set / _get
        # calls; with scalar Float64 variables only, _set and _get are the FMI
        # functions themselves.
        self._typed = not all(b.direct for b in self.bindings.values())
        if self._typed:
            self._set = self._get = _call
        if self.fmi3:
            self._evt, self._term = ctypes.c_bool(), ctypes.c_bool()
            self._early, self._last = ctypes.c_bool(), c_double()
            self._do_step_args = (byref(self._evt), byref(self._term), byref(self._early),
                                  byref(self._last))

    def _accessor(self, binding: RoleBinding, kind: str):
        """``(name, function, vr array, value buffer)`` of the FMI getter (kind
        "Get") or setter ("Set") of ``binding``'s variable."""
        tp = binding.type  # FMI 2: Real or Integer, FMI 3: Float64, Float32, Int8 ...
        name = f"fmi3{kind}{tp}" if self.fmi3 else f"fmi2{kind}{tp}"
        return (name, self._fn[name], (c_uint * 1)(binding.variable.valueReference),
                (_CTYPES[tp] * binding.size)())

    def _reader(self, comp, bindings: list[RoleBinding], out) -> Any:
        """A call that reads ``bindings`` into ``out[0], out[1], ...`` as floats
        and returns the worst status (naming the failing getter in _get_name)."""
        parts = [(*self._accessor(b, "Get"), b.index, b.size) for b in bindings]
        n3 = self.fmi3

        def read() -> int:
            worst = 0
            for k, (name, f, vr, buf, i, n) in enumerate(parts):
                st = f(comp, vr, 1, buf, n) if n3 else f(comp, vr, 1, buf)
                if st:
                    if st > 1:
                        self._get_name = name
                        return st
                    worst = 1
                out[k] = buf[i]
            return worst
        return read

    def _writer(self, comp, binding: RoleBinding) -> Any:
        """A call that sets ``binding`` to ``_u_buf[0]``, converted to its type
        (rounded and clipped for an integer type); an array input's other
        elements keep the values read after initialisation."""
        name, f, vr, buf = self._accessor(binding, "Set")
        i, n, src, n3 = binding.index, binding.size, self._u_buf, self.fmi3
        if n > 1:
            get_name, get, _, _ = self._accessor(binding, "Get")
            self._check(get(comp, vr, 1, buf, n), get_name, self._t)
        lo_hi = _int_bounds(binding.variable)

        if lo_hi is None:
            def write() -> int:
                buf[i] = src[0]
                return f(comp, vr, 1, buf, n) if n3 else f(comp, vr, 1, buf)
        else:
            lo, hi = lo_hi

            def write() -> int:
                u = src[0]
                if u != u:
                    raise FMUError(f"FMU {self.path.name!r}: the force is not a number at "
                                   f"t = {self._t:.6g} s; {binding.label!r} is an integer",
                                   "fmu_error")
                buf[i] = lo if u <= lo else hi if u >= hi else round(u)
                return f(comp, vr, 1, buf, n) if n3 else f(comp, vr, 1, buf)
        self._set_name = name
        return write

    def _last_log(self) -> str:
        msgs = [m for m in self.log if not m.startswith("[OK]")]
        return f" (FMU log: {msgs[-1]})" if msgs else ""

    def _check(self, status: int, function: str, t: float | None = None) -> None:
        """Raise FMUError for Discard/Error/Fatal; count Warning."""
        if status == 1:
            self.warnings += 1
            return
        if status == 0:
            return
        self._failed(status, function)
        label = _STATUS.get(status, f"illegal status {status}")
        when = f" at t = {t:.6g} s" if t is not None else ""
        kind = {2: "fmu_discard", 3: "fmu_error", 4: "fmu_fatal"}.get(status, "fmu_error")
        raise FMUError(f"FMU {self.path.name!r}: {function} returned {label}{when}"
                       f"{self._last_log()}", kind)

    def _failed(self, status: int, function: str = "") -> None:
        """The state after a call returned ``status`` (> Warning)."""
        if status == 4:
            self.fmi_state = FATAL
            for other in list(_LIVE.get(str(self.guid), ())):
                if other is not self and other._fmu is not None:
                    other.fmi_state = FATAL
                    other._fatal_elsewhere = True
        elif status == 2:
            # Discard leaves the instance usable, except that an FMI 2.0 CS
            # step that returned it moves the slave to stepFailed
            if function.endswith("DoStep") and not self.fmi3:
                self.fmi_state = STEP_FAILED
        else:  # Error, Pending (never asked for) or an illegal status
            if self.fmi_state != FATAL:
                self.fmi_state = ERROR

    def _fmi2_discarded(self, t: float) -> None:
        """After fmi2DoStep returned Discard, ask fmi2GetBooleanStatus(fmi2Terminated)
        as FMI 2.0 intends: True means the slave has ended the simulation
        (status fmu_terminated), else the step was refused (fmu_discard)."""
        self._failed(2, "fmi2DoStep")
        flag = ctypes.c_int(0)
        try:
            st = self._fn["fmi2GetBooleanStatus"](self._comp, 3, byref(flag))  # fmi2Terminated
        except Exception:
            st = 3
        if st in (3, 4):  # an Error or Fatal of the query itself decides the state
            self._failed(st, "fmi2GetBooleanStatus")
        terminated = st in (0, 1) and bool(flag.value)
        what = ("; fmi2GetBooleanStatus(fmi2Terminated) says the FMU ended the simulation"
                if terminated else "")
        raise FMUError(f"FMU {self.path.name!r}: fmi2DoStep returned Discard at t = {t:.6g} s"
                       f"{what}{self._last_log()}",
                       "fmu_terminated" if terminated else "fmu_discard")

    def _set_start_values(self, settable) -> None:
        """Set the start values of the variables ``settable(variable)`` accepts, by
        FMPy's own rules (fmpy.simulation.apply_start_values: the setter of the
        variable's type, arrays as all their elements)."""
        from fmpy.fmi1 import FMICallException
        from fmpy.simulation import apply_start_values

        by_name = {v.name: v for v in self.md.modelVariables}
        for name, value in self.parameters.items():
            if not settable(by_name[name]):
                continue
            try:
                apply_start_values(self._fmu, self.md, {name: value})
            except FMICallException as exc:
                self._failed(exc.status, exc.function)
                raise FMUError(f"FMU {self.path.name!r} rejected parameter {name} = {value!r}: "
                               f"{exc}{self._last_log()}", "fmu_init_failed") from None

    # --- Plant protocol ------------------------------------------------------------

    def reset(self, t0: float = 0.0) -> None:
        """Instantiate (or reset) the FMU, set start values and initialise at t0."""
        from fmpy.fmi1 import FMICallException
        from fmpy.simulation import settable_in_instantiated

        if self.fmi_state == FATAL:
            where = "another instance of this FMU" if getattr(self, "_fatal_elsewhere", False) \
                else "a call"
            raise FMUError(f"FMU {self.path.name!r} cannot be reset: {where} returned Fatal "
                           "before", "fmu_fatal")
        if self._fmu is None:
            raise FMUError(f"FMU {self.path.name!r} cannot be reset: it was closed",
                           "fmu_error")
        if not self._instantiated:
            self._instantiate()
        else:
            self._check(self._fn["fmi3Reset" if self.fmi3 else "fmi2Reset"](self._comp),
                        "Reset")
            self.fmi_state = INSTANTIATED
        fmu = self._fmu
        self._t = float(t0)
        step = "initialisation"
        try:
            if not self.fmi3:
                step = "fmi2SetupExperiment"
                fmu.setupExperiment(startTime=t0)
            self._set_start_values(settable_in_instantiated)
            step = "EnterInitializationMode"
            fmu.enterInitializationMode(**({"startTime": t0} if self.fmi3 else {}))
            self.fmi_state = INITIALIZATION
            self._set_start_values(_only_in_initialization_mode)
            step = "ExitInitializationMode"
            fmu.exitInitializationMode()
            self.fmi_state = STEP if self.interface == "cs" else EVENT
            if self.interface == "me":
                step = "event iteration after initialisation"
                self._me_settle()
        except FMICallException as exc:
            self._failed(exc.status, exc.function)
            raise FMUError(f"FMU {self.path.name!r} failed to initialise: {exc.function} "
                           f"returned {_STATUS.get(exc.status, exc.status)}{self._last_log()}",
                           "fmu_init_failed") from None
        except FMUError:
            raise
        except Exception as exc:
            raise FMUError(f"FMU {self.path.name!r} failed to initialise ({step}): {exc}"
                           f"{self._last_log()}", "fmu_init_failed") from None
        if self.interface == "me":
            self.me_events = []
            self._me_prepare()
        self._bind_calls()
        self._read_initial()

    def _bind_calls(self) -> None:
        """Argument tuples of the per-step FMI calls (after instantiation)."""
        c, n3 = self._comp, self.fmi3
        if self._typed:
            self._bind_typed_calls(c)
        else:
            self._set_u_args = (c, self._u_vr, 1, self._u_buf) + ((1,) if n3 else ())
            self._get_a_args = (c, self._a_vr, 1, self._a_buf) + ((1,) if n3 else ()) \
                if self._has_a else ()
            self._get_out_args = (c, self._out_vr, self._n_out, self._out_buf) + \
                ((self._n_out,) if n3 else ())
        if self.interface == "cs":
            self._do_step = self._fn["fmi3DoStep" if n3 else "fmi2DoStep"]
            self._do_step_name = "fmi3DoStep" if n3 else "fmi2DoStep"
        if self.recorded:
            self._read_recorded = self._recorded_reader(c)

    def _bind_typed_calls(self, c) -> None:
        b = self.bindings
        self._set_u_args = (self._writer(c, b["u"]),)
        self._get_out_args = (self._reader(c, [b["x"]] + ([b["v"]] if self._has_v else []),
                                           self._out_buf),)
        self._get_a_args = (self._reader(c, [b["a"]], self._a_buf),) if self._has_a else ()

    def record_variables(self, names) -> dict[str, str]:
        """Read the variables (or array elements, ``pos[2]``) ``names`` at every
        :meth:`recorded_values` from now on; checked against the model
        description (UserError naming the ones that are not there). Returns
        each one's name as recorded and its unit ("" when it declares none)."""
        self.recorded = resolve_recorded(self.md, names, self.path)
        self._recorded_buf = (c_double * len(self.recorded))()
        if self._instantiated:
            self._read_recorded = self._recorded_reader(self._comp)
        return {b.label: _unit(b.variable) for b in self.recorded}

    def _recorded_reader(self, comp):
        """The call that reads the recorded variables into ``_recorded_buf``: one
        FMI call when they are all scalar Float64 (FMI 2: Real), else one typed
        call per variable (:meth:`_reader`)."""
        b, buf = self.recorded, self._recorded_buf
        if not all(x.direct for x in b):
            return self._reader(comp, b, buf)
        name = "fmi3GetFloat64" if self.fmi3 else "fmi2GetReal"
        get, n = self._fn[name], len(b)
        vrs = (c_uint * n)(*[x.variable.valueReference for x in b])
        args = (comp, vrs, n, buf) + ((n,) if self.fmi3 else ())

        def read() -> int:
            st = get(*args)
            if st > 1:
                self._get_name = name
            return st
        return read

    def recorded_values(self) -> list[float]:
        """The values of the variables of :meth:`record_variables`, read from the
        FMU now (after :meth:`step`: at the new time, as :meth:`outputs`)."""
        st = self._read_recorded()
        if st:
            self._check(st, self._get_name, self._t)
        return self._recorded_buf[:]

    def step_calls(self) -> StepCalls | None:
        """The per-step FMI calls of this Co-Simulation instance as C entry points,
        for a master that makes them from compiled code (:mod:`cosim.fastloop`);
        None for Model Exchange, roles on other than scalar Float64 (FMI 2.0 Real)
        variables, a traced instance, or one not in step mode."""
        if self.interface != "cs" or self._typed or self._trace is not None \
                or self.fmi_state != STEP:
            return None
        def address(name: str) -> int:
            return ctypes.cast(self._fn[name], ctypes.c_void_p).value

        return StepCalls(
            fmi3=self.fmi3, component=int(self._comp), set_real=address(self._set_name),
            get_real=address(self._get_name), do_step=address(self._do_step_name),
            set_name=self._set_name, get_name=self._get_name, do_step_name=self._do_step_name,
            u_vr=int(self._u_vr[0]), a_vr=int(self._a_vr[0]) if self._has_a else None,
            out_vrs=tuple(int(v) for v in self._out_vr), has_v=self._has_v, has_a=self._has_a)

    def step_state(self) -> tuple[float, float, float, float]:
        """``(x, v, a, t)``: the outputs of the last step and the plant's time."""
        return self._x, self._v, self._a, self._t

    def resume(self, x: float, v: float, a: float, t: float, warnings: int = 0) -> None:
        """Take over the state after steps made through :meth:`step_calls`: the
        outputs, the time, and the number of calls that returned Warning."""
        self._x, self._v, self._a, self._t = x, v, a, t
        self.warnings += warnings

    def raise_status(self, status: int, function: str, t: float) -> None:
        """The FMUError of an FMI call made through :meth:`step_calls` that
        returned ``status`` (> Warning), as :meth:`set_input` and :meth:`step` raise it."""
        self._check(status, function, t)

    def _terminated(self, t: float) -> FMUError:
        return FMUError(f"FMU {self.path.name!r} asked to terminate the simulation at "
                        f"t = {t:.6g} s{self._last_log()}", "fmu_terminated")

    def raise_terminated(self, t: float) -> None:
        """The FMUError of an FMI 3.0 doStep at ``t`` that asked to terminate."""
        raise self._terminated(t)

    def set_input(self, u: float) -> None:
        self._u_buf[0] = u
        st = self._set(*self._set_u_args)
        if st:
            self._check(st, self._set_name, self._t)
        if self._has_a:
            st = self._get(*self._get_a_args)
            if st:
                self._check(st, self._get_name, self._t)
            self._a = self._a_buf[0]

    def step(self, t: float, dt: float) -> None:
        if self.interface == "cs":
            if self.fmi3:
                st = self._do_step(self._comp, t, dt, True, *self._do_step_args)
                if st:
                    self._check(st, "fmi3DoStep", t)
                if self._term.value:
                    raise self._terminated(t)
            else:
                st = self._do_step(self._comp, t, dt, 1)
                if st:
                    if st == 2:
                        self._fmi2_discarded(t)
                    self._check(st, "fmi2DoStep", t)
        else:
            self._me_step(t, dt)
        self._t = t + dt
        st = self._get(*self._get_out_args)
        if st:
            self._check(st, self._get_name, self._t)
        buf = self._out_buf
        x = buf[0]
        v_old = self._v
        v = buf[1] if self._has_v else (x - self._x) / dt
        if not self._has_a:
            self._a = (v - v_old) / dt
        self._x, self._v = x, v

    def _read_initial(self) -> None:
        st = self._get(*self._get_out_args)
        if st:
            self._check(st, self._get_name, self._t)
        self._x = self._out_buf[0]
        self._v = self._out_buf[1] if self._has_v else self.v0
        self._a = math.nan
        if self._has_a:
            self._check(self._get(*self._get_a_args), self._get_name, self._t)
            self._a = self._a_buf[0]

    def outputs(self) -> tuple[float, float, float]:
        return self._x, self._v, self._a

    def read_outputs(self) -> tuple[float, float, float]:
        """The outputs read from the FMU now (``outputs`` returns those of the
        last step): after :meth:`set_input`, an output with direct feedthrough
        shows the new input."""
        self._read_initial()
        return self.outputs()

    def close(self) -> None:
        """End the instance as the FMI state machine allows (see the class
        docstring), unload the library, remove the extraction folder."""
        fmu, self._fmu = getattr(self, "_fmu", None), None
        if fmu is not None:
            try:
                self._shut_down(fmu)
            except Exception:
                pass
        self._instantiated = False
        _FMI2_LOG_TARGETS.pop(getattr(self, "_log_key", None), None)
        self._cleanup_dir()

    def _shut_down(self, fmu) -> None:
        p = "fmi3" if self.fmi3 else "fmi2"
        if self.fmi_state in _TERMINABLE:
            try:
                st = self._fn[p + "Terminate"](self._comp)
            except Exception:
                st = 3
            if st in (0, 1):
                self.fmi_state = TERMINATED
            else:
                self._failed(st if st in (3, 4) else 3, p + "Terminate")
        if self.fmi_state == FATAL:
            _ABANDONED.append((fmu, getattr(self, "_callbacks", None)))
            return
        if self.fmi_state != LOADED:
            self._fn[p + "FreeInstance"](self._comp)
        self.fmi_state = FREED
        fmu.freeLibrary()
        if self._trace is not None:
            self._trace("freeLibrary", None)

    def _cleanup_dir(self) -> None:
        if getattr(self, "_own_unzipdir", False):
            shutil.rmtree(self.unzipdir, ignore_errors=True)


    # --- Model Exchange ---------------------------------------------------------------

    def _me_settle(self) -> None:
        """Event iteration after initialisation, then continuous-time mode."""
        self._me_t_next = math.inf
        self._me_event_iteration(self._t, "initialisation")

    def _me_event_iteration(self, t: float, kind: str) -> bool:
        """Event mode at time t: iterate until the discrete states settle, take
        the next time event, return to continuous-time mode. Whether the
        continuous states changed."""
        from fmpy.fmi1 import FMICallException

        fmu = self._fmu
        init = kind == "initialisation"
        changed = False
        try:
            if not init:
                fmu.enterEventMode()
                self.fmi_state = EVENT
            update = fmu.updateDiscreteStates if self.fmi3 else fmu.newDiscreteStates
            for _ in range(_ME_EVENT_ITERATIONS):
                need, terminate, _, values_changed, next_defined, next_time = update()
                changed = changed or bool(values_changed)
                if terminate:
                    word = "fmu_init_failed" if init else "fmu_terminated"
                    raise FMUError(f"FMU {self.path.name!r} asked to terminate "
                                   + ("during initialisation" if init else
                                      f"the simulation at t = {t:.6g} s (in event mode)")
                                   + self._last_log(), word)
                if not need:
                    break
            else:
                raise FMUError(f"FMU {self.path.name!r}: the event iteration at t = {t:.6g} s "
                               f"did not settle in {_ME_EVENT_ITERATIONS} updates",
                               "fmu_init_failed" if init else "fmu_error")
            self._me_t_next = float(next_time) if next_defined else math.inf
            fmu.enterContinuousTimeMode()
        except FMICallException as exc:
            if init:
                raise
            self._failed(exc.status, exc.function)
            raise FMUError(f"FMU {self.path.name!r}: {exc.function} returned "
                           f"{_STATUS.get(exc.status, exc.status)} at t = {t:.6g} s (event mode)"
                           f"{self._last_log()}", {2: "fmu_discard", 4: "fmu_fatal"}
                           .get(exc.status, "fmu_error")) from None
        self.fmi_state = CONTINUOUS
        if not init:
            self.me_events.append((t, kind))
        return changed

    def _me_prepare(self) -> None:
        n = int(self.md.numberOfContinuousStates)
        if n < 1:
            raise _fail(f"FMU {self.path.name!r} (Model Exchange) has no continuous states")
        self._nx = n
        self._nz = int(self.md.numberOfEventIndicators or 0)
        self._xs = (c_double * n)()
        self._dx = (c_double * n)()
        p = "fmi3" if self.fmi3 else "fmi2"
        self._f_set_time = self._fn[p + "SetTime"]
        self._f_set_states = self._fn[p + "SetContinuousStates"]
        self._f_get_der = self._fn[p + "GetDerivatives" if not self.fmi3
                                   else "fmi3GetContinuousStateDerivatives"]
        self._f_completed = self._fn[p + "CompletedIntegratorStep"]
        self._enter_event = (ctypes.c_bool if self.fmi3 else c_int)()
        self._terminate = (ctypes.c_bool if self.fmi3 else c_int)()
        st = self._fn[p + "GetContinuousStates"](self._comp, self._xs, n)
        self._check(st, "GetContinuousStates", self._t)
        if self.me_solver == "dopri5":
            from . import me_integrator as mi

            if ctypes.sizeof(ctypes.c_void_p) != 8:
                raise _fail("plant.me_solver = \"dopri5\" calls the FMU from compiled code "
                            "on 64-bit platforms only; use \"rk4\" here")

            der = "fmi3GetContinuousStateDerivatives" if self.fmi3 else "fmi2GetDerivatives"
            self._me_names = [der if f == "GetDerivatives" else p + f for f in mi.FUNCTIONS]
            dll = self._fmu.dll
            addresses = [ctypes.cast(getattr(dll, name), ctypes.c_void_p).value
                         for name in self._me_names]
            ws = mi.Workspace(addresses, self._comp, n, self._nz, self.me_rtol, self.me_atol)
            ws.y[:] = self._xs[:n]
            self._ws, self._ws_stats = ws, ws.stats
            self._me_read_indicators()
        elif self._nz:
            raise _fail(f"FMU {self.path.name!r} has {self._nz} event indicator(s), which "
                        "plant.me_solver = \"rk4\" does not locate; use \"dopri5\"")

    def _me_read_indicators(self) -> None:
        if self._nz:
            buf = (c_double * self._nz)()
            self._check(self._fn[("fmi3" if self.fmi3 else "fmi2") + "GetEventIndicators"](
                self._comp, buf, self._nz), "GetEventIndicators", self._t)
            self._ws.z_ref[:] = buf[:]

    def _me_after_event(self) -> None:
        """States and indicators read back after an event (their values may have changed)."""
        n = self._nx
        st = self._fn[("fmi3" if self.fmi3 else "fmi2") + "GetContinuousStates"](
            self._comp, self._xs, n)
        self._check(st, "GetContinuousStates", self._t)
        self._ws.y[:] = self._xs[:n]
        self._me_read_indicators()

    def _me_derivatives(self, t: float, states: list[float]) -> list[float]:
        xs, n, comp = self._xs, self._nx, self._comp
        for i in range(n):
            xs[i] = states[i]
        st = self._f_set_time(comp, t)
        if st:
            self._check(st, "SetTime", t)
        st = self._f_set_states(comp, xs, n)
        if st:
            self._check(st, "SetContinuousStates", t)
        st = self._f_get_der(comp, self._dx, n)
        if st:
            self._check(st, "GetDerivatives", t)
        return self._dx[:n]

    def _me_step(self, t: float, dt: float) -> None:
        if self.me_solver == "dopri5":
            self._me_step_dopri5(t, dt)
        else:
            self._me_step_rk4(t, dt)

    def _me_step_dopri5(self, t: float, dt: float) -> None:
        """From t to t + dt with the compiled DOPRI5 integrator, stopping at every
        time, state and step event for the event iteration."""
        t_end = t + dt
        tol = 1e-12 * max(1.0, abs(t_end))
        status = None
        if self._me_t_next > t_end + tol:
            status = self._ws.run(t, t_end)
            if status == 0:  # no event: the common case
                stats, w = self._ws_stats, self._ws.WARNINGS
                if stats[w]:
                    self.warnings += int(stats[w])
                    stats[w] = 0
                return
        self._me_step_events(t, t_end, tol, status)

    def _me_step_events(self, t: float, t_end: float, tol: float, status: int | None) -> None:
        """The step from t to t_end with its events; ``status`` is that of an
        integration from t already made (it stopped before t_end), or None."""
        from . import me_integrator as mi

        ws = self._ws
        t_now, events = t, 0
        while True:
            if status is None:
                t_next = self._me_t_next
                if t_next <= t_now + tol:
                    kind = "time"  # due now
                else:
                    time_event = t_next <= t_end + tol
                    target = t_end if t_next >= t_end - tol else t_next
                    status = ws.run(t_now, target)
                    if status == mi.REACHED:
                        status, t_now = None, target
                        if not time_event:
                            break
                        kind = "time"
            if status is not None:  # stopped before the target
                t_now = ws.time
                self._me_stopped(status, t_now)
                kind = "state" if status == mi.STATE_EVENT else "step"
                status = None
            events += 1
            if events > _ME_EVENTS_PER_STEP:
                raise FMUError(f"FMU {self.path.name!r}: more than {_ME_EVENTS_PER_STEP} events "
                               f"between t = {t:.6g} s and {t_end:.6g} s (chattering)",
                               "fmu_error")
            if kind == "time":
                self._check(self._f_set_time(self._comp, t_now), "SetTime", t_now)
            self._me_event_iteration(t_now, kind)
            self._me_after_event()
            if t_now >= t_end - tol:
                break
        self.warnings += int(ws.stats[ws.WARNINGS])
        ws.stats[ws.WARNINGS] = 0

    def _me_stopped(self, status: int, t: float) -> None:
        """Raise FMUError unless the integrator stopped at a state or step event."""
        from . import me_integrator as mi

        ws = self._ws
        if status == mi.FMI_FAILED:
            fn, st = ws.failed
            name = self._me_names[mi.FUNCTIONS.index(fn)]
            if self._trace is not None:
                self._trace(name, st)
            self._check(st, name, t)
        if status == mi.TERMINATE:
            raise FMUError(f"FMU {self.path.name!r} asked to terminate the simulation at "
                           f"t = {t:.6g} s{self._last_log()}", "fmu_terminated")
        if status not in (mi.STATE_EVENT, mi.STEP_EVENT):
            raise FMUError(f"FMU {self.path.name!r}: the Model Exchange integration stopped at "
                           f"t = {t:.6g} s: {mi.STATUS_NAMES[status]} (plant.me_rtol = "
                           f"{self.me_rtol:g}, plant.me_atol = {self.me_atol:g})", "fmu_error")

    def _me_step_rk4(self, t: float, dt: float) -> None:
        n = self._nx
        y = self._xs[:n]
        h = dt / self.me_substeps
        der = self._me_derivatives
        for s in range(self.me_substeps):
            ts = t + s * h
            k1 = der(ts, y)
            k2 = der(ts + h / 2, [y[i] + h / 2 * k1[i] for i in range(n)])
            k3 = der(ts + h / 2, [y[i] + h / 2 * k2[i] for i in range(n)])
            k4 = der(ts + h, [y[i] + h * k3[i] for i in range(n)])
            y = [y[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(n)]
        xs = self._xs
        for i in range(n):
            xs[i] = y[i]
        self._check(self._f_set_time(self._comp, t + dt), "SetTime", t + dt)
        self._check(self._f_set_states(self._comp, xs, n), "SetContinuousStates", t + dt)
        if self.fmi3:
            st = self._f_completed(self._comp, True, byref(self._enter_event),
                                   byref(self._terminate))
        else:
            st = self._f_completed(self._comp, 1, byref(self._enter_event), byref(self._terminate))
        self._check(st, "CompletedIntegratorStep", t + dt)
        if self._terminate.value:
            raise FMUError(f"FMU {self.path.name!r} asked to terminate the simulation at "
                           f"t = {t + dt:.6g} s{self._last_log()}", "fmu_terminated")
        if self._enter_event.value:
            if self._me_event_iteration(t + dt, "step"):
                st = self._fn[("fmi3" if self.fmi3 else "fmi2") + "GetContinuousStates"](
                    self._comp, self._xs, n)
                self._check(st, "GetContinuousStates", t + dt)
