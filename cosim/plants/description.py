"""An FMU's model description as the master reads it: its variables, the
binding of the roles u, x, v, a to variables, and start values."""

from __future__ import annotations

import ctypes
import difflib
import itertools
import math
import re
import zipfile
from ctypes import c_double
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping


from ..errors import UserError
from ..signals import ROLES

__all__ = ["VariableInfo", "RoleBinding", "StepCalls", "describe_fmu", "role_candidates",
           "resolve_roles", "resolve_recorded", "suggest_map", "element_name", "ROLES"]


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
    derivative: str = ""
    """The variable this one is the time derivative of (its ``derivative``
    attribute; ``""``: none)."""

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
    if not path.is_file():   # a device (/dev/zero) or a pipe: reading it would not end
        raise _fail(f"{str(path)!r} is not an FMU file: it is not a regular file")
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
        clocks=clocks, interval=str(getattr(v, "intervalVariability", None) or ""),
        derivative=getattr(getattr(v, "derivative", None), "name", None) or "")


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


#: Units a position can have when an FMU defines none of them: lengths and angles.
POSITION_UNITS = frozenset({"m", "mm", "cm", "km", "um", "rad", "mrad", "deg"})
#: The base-unit exponents of a position (FMI's BaseUnit): a length or an angle.
_POSITION_DIMS = ({"m": 1}, {"rad": 1})
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _dims(unit: str, definitions: Mapping[str, Any]) -> dict[str, float] | None:
    """The exponents of ``unit``: from its FMI unit definition (its base unit), or
    read from the symbol itself (``rad/s2``, ``m/s^2``, ``N.m``); None when empty."""
    if not unit:
        return None
    base = getattr(definitions.get(unit), "baseUnit", None)
    if base is not None:
        dims = {b: float(getattr(base, b) or 0) for b in _BASE}
        return {b: e for b, e in dims.items() if e}
    dims: dict[str, float] = {}
    numerator, _, denominator = unit.replace("*", ".").partition("/")
    for sign, part in ((1, numerator), (-1, denominator)):
        for token in filter(None, re.split(r"[./]", part)):
            m = re.fullmatch(r"([A-Za-z]+)\^?(-?\d+)?", token)
            if m is None:
                return {unit: 1.0}
            dims[m.group(1)] = dims.get(m.group(1), 0.0) + sign * float(m.group(2) or 1)
    return {k: e for k, e in dims.items() if e}


def _per_second(dims: dict[str, float], power: int) -> dict[str, float]:
    out = dict(dims)
    out["s"] = out.get("s", 0.0) - power
    return {k: e for k, e in out.items() if e}


def suggest_map(variables: list[VariableInfo], unit_definitions=()) -> str:
    """A ``--map`` from the model description: the force on the first input; the
    position an output named like one (``x``, ``pos``, ...) or else one whose
    unit is a length or an angle, a state preferred; the velocity and the
    acceleration an output named like one or whose unit is the position's per
    second (squared), or which is declared the position's derivative. A role
    no output fits is left out ("" when there is no input)."""
    inputs, outputs = role_candidates(variables)
    if not inputs:
        return ""
    definitions = {u.name: u for u in unit_definitions}
    info = {v.name: v for v in variables}
    outs = [(o, info[re.sub(r"\[.*\]\Z", "", o)]) for o in outputs if o != "..."]
    states = {v.derivative for v in variables if v.derivative}
    dims = {o: _dims(v.unit, definitions) for o, v in outs}

    def named(role):
        return [o for o, _ in outs
                if re.sub(r"\[.*\]\Z", "", o).lower().split(".")[-1] in _ROLE_NAMES[role]]

    def first(candidates, prefer=()):
        return next((o for o in candidates if o in prefer), candidates[0] if candidates else None)

    x = first(named("x")) or first(
        [o for o, v in outs if dims[o] in _POSITION_DIMS or (not definitions.get(v.unit)
                                                             and v.unit in POSITION_UNITS)],
        prefer={o for o, v in outs if v.name in states})
    parts = [f"u={inputs[0]}"] + ([f"x={x}"] if x else [])
    if x is not None:
        taken, below = {x}, x
        for role, power in (("v", 1), ("a", 2)):
            want = _per_second(dims[x], power) if dims[x] is not None else None
            derived = {o for o, v in outs
                       if below and v.derivative == re.sub(r"\[.*\]\Z", "", below)}
            fits = [o for o, _ in outs if o not in taken and want is not None and dims[o] == want]
            hit = first([o for o in named(role) if o not in taken
                         and (want is None or dims[o] in (None, want))]) or first(fits, derived)
            if hit:
                parts.append(f"{role}={hit}")
                taken.add(hit)
            below = hit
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
