"""The variable table of a model, and everything generated from it.

A model folder holds ``variables.toml`` (this table) and the C file(s) with
the equations. From the table this module generates, at build time:

* ``modelDescription.xml`` for FMI 2.0 and for FMI 3.0,
* ``sources/buildDescription.xml`` (FMI 3.0 source FMUs),
* ``sources/model_variables.h``: the value-reference enum, the
  ``ModelVariables`` struct the model code works on, start values, state and
  derivative accessors, and the access table the FMI glue uses.

So names, value references, causalities, units and start values are written
once and cannot drift between the XML and the C code.

A table of ``[model] kind = "discrete"`` describes a discrete-time unit
instead: no continuous states, Co-Simulation only, each ``doStep`` one call of
the model's ``model_do_step``; its memory between steps is the C struct
``ModelMemory`` of the model folder's ``model_memory.h``, held in the
instance (so FMU state snapshots include it), and its outputs are declared as
depending on its inputs (direct feedthrough; see ``sources/model.h``).

A table may name a file of parameter sets (``[parameter_sets] file``, one
TOML table of ``parameter = value`` per set, e.g. Table 1 of the paper) and
the set that gives those parameters their start values
(``[parameter_sets] start``); the values are then written only there.

Two variables are reserved for the glue and added to every table:
``time`` (value reference 0, the independent variable) and ``max_substep``
(value reference 1, the largest RK4 sub-step of a Co-Simulation step, s;
not in a discrete table, which has no RK4 steps).
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "DEFAULT_MAX_SUBSTEP",
    "ModelTable",
    "TableError",
    "Variable",
    "load_table",
    "model_description_xml",
    "build_description_xml",
    "c_sources",
    "variables_header",
]

#: The ``generationTool`` of every model description this package writes.
GENERATION_TOOL = "fpt-cosim plant_fmu"

#: Default largest RK4 sub-step (s): a 1 ms communication step is split into
#: 10 sub-steps, which keeps the van der Pol plant within 1e-9 m of a tight
#: reference over 5 s (see docs/plant.md for the measured error).
DEFAULT_MAX_SUBSTEP = 1e-4

TABLE_FILE = "variables.toml"
#: The FMI glue (``plant_fmu/sources``) compiled into every FMU of an FMI version, in
#: this order before the model's own sources: the instance, FMU states, Co-Simulation
#: and Model Exchange (the same for both versions), then the version's entry points.
GLUE_SOURCES = {
    version: ("glue_instance.c", "glue_fmu_state.c", "glue_cosimulation.c",
              "glue_model_exchange.c", f"fmi{version}_functions.c")
    for version in (2, 3)
}
#: The glue's headers: the contract between glue and model, and the glue's own.
GLUE_HEADERS = ("model.h", "glue.h")
#: The generated header of every build (``variables_header``).
VARIABLES_HEADER = "model_variables.h"
#: File names a model folder's sources and headers cannot have: every FMU's
#: ``sources/`` holds these.
RESERVED_FILES = frozenset({*(f for files in GLUE_SOURCES.values() for f in files),
                            *GLUE_HEADERS, VARIABLES_HEADER})
#: The header of a discrete model's memory (``[model] kind = "discrete"``).
MEMORY_FILE = "model_memory.h"
#: Values of ``[model] kind``.
KINDS = ("continuous", "discrete")
#: The checks a model may implement (``[model] checks``): ``model_check_initialization``
#: and ``model_check_step`` of ``sources/model.h``; the glue accepts what a model does
#: not check.
CHECKS = ("initialization", "step")

_TYPES = ("Real", "Integer", "Boolean")
_CAUSALITIES = ("parameter", "input", "output", "local", "independent")
_VARIABILITIES = ("fixed", "tunable", "discrete", "continuous")
_INITIALS = ("exact", "approx", "calculated")
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class TableError(ValueError):
    """The variable table is malformed (the message names the file and entry)."""


@dataclass(frozen=True)
class Variable:
    """One row of the variable table."""

    name: str
    """FMI name (structured naming: ``der(x)`` is allowed)."""
    vr: int
    """Value reference, unique within the model."""
    type: str = "Real"
    """``Real`` (Float64 in FMI 3), ``Integer`` (Int32) or ``Boolean``."""
    causality: str = "local"
    variability: str = "continuous"
    initial: str | None = None
    """``exact``/``approx``/``calculated``; None lets FMI's default apply."""
    start: float | int | bool | None = None
    min: float | None = None
    max: float | None = None
    unit: str | None = None
    description: str = ""
    state: bool = False
    """True for a continuous state (its derivative names it)."""
    derivative: str | None = None
    """For a state derivative: the name of the state it belongs to."""
    event_indicator: bool = False
    """True for an event indicator (Model Exchange locates its zero crossings)."""
    dependencies: tuple[str, ...] | None = None
    """For an output: the names of the inputs it depends on (ModelStructure's
    ``dependencies``); None: every input in a discrete model, FMI's default
    (every known) otherwise."""

    @property
    def c_name(self) -> str:
        """The identifier of this variable in C (``der(x)`` -> ``der_x``)."""
        return re.sub(r"\W", "_", self.name).strip("_") or "_"

    @property
    def has_start(self) -> bool:
        return self.start is not None


@dataclass(frozen=True)
class ModelTable:
    """A parsed, checked variable table."""

    name: str
    """Model identifier (a C identifier; names the shared library)."""
    title: str
    description: str
    sources: tuple[str, ...]
    """C files of the model, relative to the model folder."""
    experiment: dict[str, float]
    units: dict[str, dict[str, int]]
    variables: tuple[Variable, ...]
    model_dir: Path
    raw_text: str = field(repr=False, default="")
    parameter_sets: dict[str, dict[str, float]] = field(default_factory=dict)
    """Named sets of parameter values, set -> parameter -> value (from ``[parameter_sets] file``)."""
    parameter_sets_file: Path | None = None
    """The file they came from, if any (it is part of the build's inputs)."""
    events: bool = False
    """The model has events (``[model] events = true``): its code defines
    ``model_event_update`` and ``model_step_event`` (see ``sources/model.h``),
    and the FMU offers Model Exchange only, since a Co-Simulation step of fixed
    RK4 sub-steps would not locate them."""
    kind: str = "continuous"
    """``"continuous"`` (states integrated by the glue) or ``"discrete"`` (a
    discrete-time unit: ``model_do_step`` per step, Co-Simulation only)."""
    checks: tuple[str, ...] = ()
    """The checks of :data:`CHECKS` the model's code implements (``[model] checks``)."""

    @property
    def discrete(self) -> bool:
        return self.kind == "discrete"

    @property
    def event_indicators(self) -> list[Variable]:
        return [v for v in self.variables if v.event_indicator]

    def by_name(self, name: str) -> Variable:
        for var in self.variables:
            if var.name == name:
                return var
        raise KeyError(name)

    @property
    def states(self) -> list[Variable]:
        return [v for v in self.variables if v.state]

    @property
    def derivatives(self) -> list[Variable]:
        """State derivatives, in the order of the states."""
        by_state = {v.derivative: v for v in self.variables if v.derivative}
        return [by_state[s.name] for s in self.states]

    @property
    def outputs(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "output"]

    @property
    def initial_unknowns(self) -> list[Variable]:
        """Outputs, states and derivatives whose initial value is calculated."""
        derivs = {v.name for v in self.derivatives}
        return [
            v
            for v in self.variables
            if (v.causality == "output" or v.state or v.name in derivs)
            and effective_initial(v) in ("approx", "calculated")
        ]

    def token(self, salt: str = "") -> str:
        """A GUID / instantiation token derived from the table and ``salt``."""
        digest = hashlib.sha256((self.raw_text + "\0" + salt).encode()).hexdigest()
        return "{" + str(uuid.UUID(digest[:32])) + "}"


def effective_initial(var: Variable) -> str | None:
    """The ``initial`` attribute after FMI's defaults are applied."""
    if var.initial is not None:
        return var.initial
    if var.causality == "parameter":
        return "exact"
    if var.causality in ("input", "independent"):
        return None
    if var.causality == "output":
        return "calculated"
    return "calculated" if var.start is None else "exact"


def _glue_variables(discrete: bool = False) -> list[Variable]:
    time = Variable(name="time", vr=0, causality="independent", variability="continuous",
                    unit="s", description="simulation time")
    if discrete:
        return [time]
    return [
        Variable(
            name="time",
            vr=0,
            causality="independent",
            variability="continuous",
            unit="s",
            description="simulation time",
        ),
        Variable(
            name="max_substep",
            vr=1,
            causality="parameter",
            variability="tunable",
            start=DEFAULT_MAX_SUBSTEP,
            min=1e-12,
            unit="s",
            description="largest fixed RK4 sub-step inside one Co-Simulation step; "
            "each step of size h takes ceil(h / max_substep) equal sub-steps",
        ),
    ]


def load_table(model_dir: str | Path) -> ModelTable:
    """Read and check ``<model_dir>/variables.toml``."""
    model_dir = Path(model_dir)
    path = model_dir / TABLE_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TableError(f"cannot read the variable table {path}: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TableError(f"{path}: {exc}") from None

    def fail(msg: str) -> TableError:
        return TableError(f"{path}: {msg}")

    model = data.get("model", {})
    name = model.get("name")
    if not isinstance(name, str) or not _IDENT.match(name):
        raise fail("[model] name must be a C identifier")
    unknown = set(model) - {"name", "title", "description", "sources", "events", "kind", "checks"}
    if unknown:
        raise fail(f"unknown [model] keys {sorted(unknown)}")
    events = model.get("events", False)
    if not isinstance(events, bool):
        raise fail("[model] events must be true or false")
    kind = model.get("kind", "continuous")
    if kind not in KINDS:
        raise fail(f"[model] kind must be one of {', '.join(KINDS)}, not {kind!r}")
    checks = model.get("checks", [])
    if not (isinstance(checks, list) and set(checks) <= set(CHECKS)
            and len(set(checks)) == len(checks)):
        raise fail(f"[model] checks must be a list of {', '.join(map(repr, CHECKS))} "
                   f"(each at most once), not {checks!r}")
    if kind == "discrete" and events:
        raise fail("a discrete model has no events ([model] events = true is for continuous "
                   "models)")
    if kind == "discrete" and not (model_dir / MEMORY_FILE).is_file():
        raise fail(f"a discrete model declares its memory (struct ModelMemory) in "
                   f"{MEMORY_FILE}, not found in {model_dir}")
    sources = tuple(model.get("sources", ["model.c"]))
    for src in sources:
        if not (model_dir / src).is_file():
            raise fail(f"source file {src!r} not found in {model_dir}")
        if Path(src).name in RESERVED_FILES:
            raise fail(f"source file {src!r}: the name {Path(src).name!r} is reserved for the glue "
                       f"(reserved: {', '.join(sorted(RESERVED_FILES))}); rename it")
    clashes = sorted(h.name for h in model_dir.glob("*.h") if h.name in RESERVED_FILES)
    if clashes:
        raise fail(f"header {clashes[0]!r} of the model folder: the name {clashes[0]!r} is reserved "
                   f"for the glue (reserved: {', '.join(sorted(RESERVED_FILES))}); rename it")

    experiment = {k: float(v) for k, v in data.get("experiment", {}).items()}
    unknown = set(experiment) - {"start", "stop", "step", "tolerance"}
    if unknown:
        raise fail(f"unknown [experiment] keys {sorted(unknown)}")

    units: dict[str, dict[str, int]] = {"s": {"s": 1}}
    for uname, exps in data.get("units", {}).items():
        bad = set(exps) - set(_BASE_UNITS)
        if bad:
            raise fail(f"unit {uname!r}: unknown base units {sorted(bad)}")
        units[uname] = {k: int(v) for k, v in exps.items()}

    sets_file, sets, start_set = _parameter_sets(data.get("parameter_sets"), model_dir, fail)
    rows = data.get("variable", [])
    by_name = {row.get("name"): row for row in rows}
    for set_name, values in sets.items():
        for pname in values:
            row = by_name.get(pname, {})
            if row.get("causality") != "parameter" or row.get("type", "Real") != "Real":
                raise fail(f"parameter set {set_name!r} ({sets_file.name}): {pname!r} is not "
                           "a Real parameter of this table")

    variables = _glue_variables(kind == "discrete")
    allowed = set(Variable.__dataclass_fields__)
    for i, row in enumerate(rows):
        where = f"variable #{i + 1} ({row.get('name', '?')})"
        extra = set(row) - allowed
        if extra:
            raise fail(f"{where}: unknown keys {sorted(extra)}")
        if row.get("name") in start_set:
            if "start" in row:
                raise fail(f"{where}: its start value comes from the parameter set "
                           f"{data['parameter_sets']['start']!r}; remove start here")
            row = {**row, "start": start_set[row["name"]]}
        if isinstance(row.get("dependencies"), list):
            row = {**row, "dependencies": tuple(row["dependencies"])}
        try:
            var = Variable(**row)
        except TypeError as exc:
            raise fail(f"{where}: {exc}") from None
        _check_variable(var, where, fail, units)
        variables.append(var)

    names = [v.name for v in variables]
    vrs = [v.vr for v in variables]
    for seq, what in ((names, "name"), (vrs, "value reference")):
        dup = {x for x in seq if seq.count(x) > 1}
        if dup:
            raise fail(f"duplicate {what}s {sorted(dup)} (time=0 and max_substep=1 are reserved)")
    c_names = [v.c_name for v in variables]
    dup = {x for x in c_names if c_names.count(x) > 1}
    if dup:
        raise fail(f"variables map to the same C identifier {sorted(dup)}")

    inputs = {v.name for v in variables if v.causality == "input"}
    for var in variables:
        unknown_inputs = sorted(set(var.dependencies or ()) - inputs)
        if unknown_inputs:
            raise fail(f"{var.name!r}: dependencies {unknown_inputs} are not inputs of this table")
    states = [v for v in variables if v.state]
    derivs = {v.derivative: v for v in variables if v.derivative}
    if kind == "discrete" and (states or derivs):
        raise fail("a discrete model has no continuous states or derivatives")
    for s in states:
        if s.name not in derivs:
            raise fail(f"state {s.name!r} has no derivative (add a variable with derivative = {s.name!r})")
    for d, var in derivs.items():
        if d not in {s.name for s in states}:
            raise fail(f"{var.name!r} is the derivative of {d!r}, which is not a state")
    if any(v.event_indicator for v in variables) and not events:
        raise fail("a table with event indicators needs [model] events = true (the model "
                   "code then defines model_event_update and model_step_event)")

    return ModelTable(
        name=name,
        title=str(model.get("title", name)),
        description=str(model.get("description", "")),
        sources=sources,
        experiment=experiment,
        units=units,
        variables=tuple(variables),
        model_dir=model_dir,
        raw_text=text,
        parameter_sets=sets,
        parameter_sets_file=sets_file,
        events=events,
        kind=kind,
        checks=tuple(c for c in CHECKS if c in checks),
    )


def _parameter_sets(spec, model_dir: Path, fail):
    """``(file, sets, start set)`` of a table's ``[parameter_sets]`` section
    (``(None, {}, {})`` without one)."""
    if spec is None:
        return None, {}, {}
    if not isinstance(spec, dict) or set(spec) - {"file", "start"} or "file" not in spec:
        raise fail("[parameter_sets] takes file (a TOML file in the model folder) and "
                   "optionally start (the set giving the parameters' start values)")
    path = model_dir / str(spec["file"])
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise fail(f"cannot read the parameter sets {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise fail(f"parameter sets {path}: {exc}") from None
    sets: dict[str, dict[str, float]] = {}
    for set_name, values in data.items():
        if not isinstance(values, dict):
            raise fail(f"{path.name}: {set_name!r} must be a table of parameter = value")
        for pname, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise fail(f"{path.name}: [{set_name}] {pname} must be a finite number, got {value!r}")
        sets[set_name] = {pname: float(value) for pname, value in values.items()}
    start = spec.get("start")
    if start is not None and start not in sets:
        raise fail(f"[parameter_sets] start = {start!r} is not a set of {path.name} "
                   f"(sets: {', '.join(sets) or 'none'})")
    return path, sets, (sets[start] if start is not None else {})


def _check_variable(var: Variable, where: str, fail, units) -> None:
    if not isinstance(var.vr, int) or not 2 <= var.vr < 1_000_000:
        raise fail(f"{where}: vr must be an integer in [2, 1e6)")
    if var.type not in _TYPES:
        raise fail(f"{where}: type must be one of {_TYPES}")
    if var.causality not in _CAUSALITIES or var.causality == "independent":
        raise fail(f"{where}: causality must be parameter, input, output or local")
    if var.variability not in _VARIABILITIES:
        raise fail(f"{where}: variability must be one of {_VARIABILITIES}")
    if var.initial is not None and var.initial not in _INITIALS:
        raise fail(f"{where}: initial must be one of {_INITIALS}")
    if var.causality == "parameter" and var.variability not in ("fixed", "tunable"):
        raise fail(f"{where}: a parameter is fixed or tunable")
    if var.type != "Real" and var.variability == "continuous":
        raise fail(f"{where}: only Real variables can be continuous")
    if var.unit is not None and var.unit not in units:
        raise fail(f"{where}: unit {var.unit!r} is not defined in [units]")
    init = effective_initial(var)
    needs_start = var.causality in ("parameter", "input") or init in ("exact", "approx")
    if needs_start and var.start is None:
        raise fail(f"{where}: needs a start value")
    if init == "calculated" and var.start is not None:
        raise fail(f"{where}: a calculated variable has no start value")
    if var.start is not None:
        if var.type == "Boolean" and not isinstance(var.start, bool):
            raise fail(f"{where}: Boolean start must be true or false")
        if var.type == "Integer" and (isinstance(var.start, bool) or not isinstance(var.start, int)):
            raise fail(f"{where}: Integer start must be an integer")
        if var.type == "Real" and not (
            isinstance(var.start, (int, float)) and not isinstance(var.start, bool)
            and math.isfinite(var.start)
        ):
            raise fail(f"{where}: Real start must be a finite number")
    for bound in (var.min, var.max):
        if bound is not None and not math.isfinite(bound):
            raise fail(f"{where}: min/max must be finite")
    if var.state and (var.type != "Real" or var.variability != "continuous"):
        raise fail(f"{where}: a state is a continuous Real")
    if var.dependencies is not None and (
            var.causality != "output" or not all(isinstance(d, str) for d in var.dependencies)):
        raise fail(f"{where}: dependencies (a list of input names) belongs to an output")
    if var.event_indicator and (var.type != "Real" or var.variability != "continuous"
                                or var.causality not in ("local", "output") or var.state):
        raise fail(f"{where}: an event indicator is a continuous Real local or output, "
                   "not a state")


# --------------------------------------------------------------------------
# XML


def _num(value: float | int | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def _attrs(**kw: object) -> str:
    from xml.sax.saxutils import quoteattr  # here: it imports urllib, which a run does not need

    return "".join(f" {k}={quoteattr(str(v))}" for k, v in kw.items() if v is not None)


def _units_xml(table: ModelTable, indent: str) -> list[str]:
    used = {v.unit for v in table.variables if v.unit}
    lines = [f"{indent}<UnitDefinitions>"]
    for uname in sorted(used):
        exps = {k: _num(v) for k, v in table.units[uname].items() if v}
        lines.append(f"{indent}  <Unit{_attrs(name=uname)}>")
        lines.append(f"{indent}    <BaseUnit{_attrs(**exps)}/>")
        lines.append(f"{indent}  </Unit>")
    lines.append(f"{indent}</UnitDefinitions>")
    return lines


def _experiment_xml(table: ModelTable, indent: str) -> str:
    e = table.experiment
    return f"{indent}<DefaultExperiment" + _attrs(
        startTime=_num(e["start"]) if "start" in e else None,
        stopTime=_num(e["stop"]) if "stop" in e else None,
        tolerance=_num(e["tolerance"]) if "tolerance" in e else None,
        stepSize=_num(e["step"]) if "step" in e else None,
    ) + "/>"


_LOG_CATEGORIES = (
    ("logStatusError", "Errors: bad arguments, calls in the wrong state, model failures"),
    ("logStatusDiscard", "Steps the model refused to take"),
    ("logCalls", "Lifecycle calls (instantiate, initialise, reset, terminate)"),
)


def model_description_xml(table: ModelTable, fmi_version: int, token: str) -> str:
    """``modelDescription.xml`` text for FMI ``fmi_version`` (2 or 3)."""
    if fmi_version == 2:
        return _fmi2_xml(table, token)
    if fmi_version == 3:
        return _fmi3_xml(table, token)
    raise ValueError(f"fmi_version must be 2 or 3, not {fmi_version!r}")


def _common_header(table: ModelTable) -> dict[str, str]:
    return dict(
        modelName=table.name,
        description=table.title,
        generationTool=GENERATION_TOOL,
        variableNamingConvention="structured",
    )


def _fmi2_xml(table: ModelTable, token: str) -> str:
    files = "".join(f'<File name="{s}"/>' for s in c_sources(table, 2))
    caps = dict(
        modelIdentifier=table.name,
        canGetAndSetFMUstate="true",
        canSerializeFMUstate="true",
        canNotUseMemoryManagementFunctions="true",
    )
    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    out.append(
        "<fmiModelDescription"
        + _attrs(fmiVersion="2.0", guid=token, **_common_header(table),
                 numberOfEventIndicators=str(len(table.event_indicators)))
        + ">"
    )
    if not table.discrete:
        out.append(f"  <ModelExchange{_attrs(**caps)}>")
        out.append(f"    <SourceFiles>{files}</SourceFiles>")
        out.append("  </ModelExchange>")
    if not table.events:
        variable_step = "false" if table.discrete else "true"
        out.append(f"  <CoSimulation{_attrs(**caps, canHandleVariableCommunicationStepSize=variable_step)}>")
        out.append(f"    <SourceFiles>{files}</SourceFiles>")
        out.append("  </CoSimulation>")
    out += _units_xml(table, "  ")
    out.append("  <LogCategories>")
    for cat, desc in _LOG_CATEGORIES:
        out.append(f"    <Category{_attrs(name=cat, description=desc)}/>")
    out.append("  </LogCategories>")
    out.append(_experiment_xml(table, "  "))
    out.append("  <ModelVariables>")
    index = {v.name: i + 1 for i, v in enumerate(table.variables)}
    for i, var in enumerate(table.variables):
        out.append(f"    <!-- index {i + 1} -->")
        out.append(
            "    <ScalarVariable"
            + _attrs(
                name=var.name,
                valueReference=var.vr,
                description=var.description or None,
                causality=var.causality,
                variability=var.variability,
                initial=var.initial,
            )
            + ">"
        )
        type_attrs = dict(
            unit=var.unit if var.type == "Real" else None,
            derivative=index[var.derivative] if var.derivative else None,
            start=_num(var.start) if var.start is not None else None,
            min=_num(var.min) if var.min is not None else None,
            max=_num(var.max) if var.max is not None else None,
        )
        out.append(f"      <{var.type}{_attrs(**type_attrs)}/>")
        out.append("    </ScalarVariable>")
    out.append("  </ModelVariables>")
    out.append("  <ModelStructure>")
    for tag, group in (
        ("Outputs", table.outputs),
        ("Derivatives", table.derivatives),
        ("InitialUnknowns", table.initial_unknowns),
    ):
        if group:
            out.append(f"    <{tag}>")
            for var in sorted(group, key=lambda v: index[v.name]):
                deps = _dependencies(table, var, lambda v: index[v.name]) if tag == "Outputs" else ""
                out.append(f'      <Unknown index="{index[var.name]}"{deps}/>')
            out.append(f"    </{tag}>")
    out.append("  </ModelStructure>")
    out.append("</fmiModelDescription>")
    return "\n".join(out) + "\n"


_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def _fmi3_xml(table: ModelTable, token: str) -> str:
    caps = dict(
        modelIdentifier=table.name,
        canGetAndSetFMUState="true",
        canSerializeFMUState="true",
    )
    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    out.append(
        "<fmiModelDescription"
        + _attrs(fmiVersion="3.0", instantiationToken=token, **_common_header(table))
        + ">"
    )
    if not table.discrete:
        out.append(f"  <ModelExchange{_attrs(**caps)}/>")
    if not table.events:
        variable_step = "false" if table.discrete else "true"
        out.append(
            f"  <CoSimulation{_attrs(**caps, canHandleVariableCommunicationStepSize=variable_step)}/>"
        )
    out += _units_xml(table, "  ")
    out.append("  <LogCategories>")
    for cat, desc in _LOG_CATEGORIES:
        out.append(f"    <Category{_attrs(name=cat, description=desc)}/>")
    out.append("  </LogCategories>")
    out.append(_experiment_xml(table, "  "))
    out.append("  <ModelVariables>")
    vr_of = {v.name: v.vr for v in table.variables}
    for var in table.variables:
        attrs = dict(
            name=var.name,
            valueReference=var.vr,
            description=var.description or None,
            causality=var.causality,
            variability=var.variability,
            initial=var.initial,
            unit=var.unit if var.type == "Real" else None,
            derivative=vr_of[var.derivative] if var.derivative else None,
            start=_num(var.start) if var.start is not None else None,
            min=_num(var.min) if var.min is not None else None,
            max=_num(var.max) if var.max is not None else None,
        )
        out.append(f"    <{_FMI3_TYPES[var.type]}{_attrs(**attrs)}/>")
    out.append("  </ModelVariables>")
    out.append("  <ModelStructure>")
    for tag, group in (
        ("Output", table.outputs),
        ("ContinuousStateDerivative", table.derivatives),
        ("InitialUnknown", table.initial_unknowns),
        ("EventIndicator", table.event_indicators),
    ):
        for var in group:
            deps = _dependencies(table, var, lambda v: v.vr) if tag == "Output" else ""
            out.append(f'    <{tag} valueReference="{var.vr}"{deps}/>')
    out.append("  </ModelStructure>")
    out.append("</fmiModelDescription>")
    return "\n".join(out) + "\n"


def _dependencies(table: ModelTable, var: Variable, ref) -> str:
    """The ``dependencies`` attribute of an output in ModelStructure's outputs: the
    inputs it names, or every input of a discrete model (``ref`` gives their index
    or value reference); "" otherwise (FMI's default: every known)."""
    if var.causality != "output" or (var.dependencies is None and not table.discrete):
        return ""
    names = var.dependencies
    inputs = [v for v in table.variables if v.causality == "input"
              and (names is None or v.name in names)]
    return f' dependencies="{" ".join(str(ref(v)) for v in inputs)}"'


def c_sources(table: ModelTable, fmi_version: int) -> list[str]:
    """The C files of an FMU's ``sources/`` that make its binary, in compile order:
    the glue's, then the model's (the list in the model or build description)."""
    return [*GLUE_SOURCES[fmi_version], *(Path(src).name for src in table.sources)]


def build_description_xml(table: ModelTable) -> str:
    """``sources/buildDescription.xml`` (FMI 3.0) so importers can rebuild."""
    files = "\n".join(f'      <SourceFile name="{s}"/>' for s in c_sources(table, 3))
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiBuildDescription fmiVersion="3.0">\n'
        f"  <BuildConfiguration{_attrs(modelIdentifier=table.name)}>\n"
        '    <SourceFileSet language="C99">\n'
        f"{files}\n"
        "    </SourceFileSet>\n"
        "  </BuildConfiguration>\n"
        "</fmiBuildDescription>\n"
    )


# --------------------------------------------------------------------------
# C header

_C_TYPES = {"Real": "double", "Integer": "int", "Boolean": "int"}
_C_KIND = {"Real": "VAR_REAL", "Integer": "VAR_INTEGER", "Boolean": "VAR_BOOLEAN"}


def _c_literal(var: Variable) -> str:
    if var.type == "Boolean":
        return "1" if var.start else "0"
    if var.type == "Integer":
        return str(int(var.start))
    return repr(float(var.start))


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def variables_header(table: ModelTable, fmi_version: int, token: str) -> str:
    """The generated ``model_variables.h`` for one build."""
    model_vars = [v for v in table.variables if v.causality != "independent"]
    states, derivs = table.states, table.derivatives
    max_vr = max(v.vr for v in table.variables)
    L: list[str] = []
    a = L.append
    a("/* Generated by plant_fmu.modeltable from variables.toml: do not edit. */")
    a("#ifndef MODEL_VARIABLES_H")
    a("#define MODEL_VARIABLES_H")
    a("")
    a("#include <stddef.h>")
    a("")
    a(f"#define MODEL_IDENTIFIER {table.name}")
    a(f"#define MODEL_IDENTIFIER_STRING {_c_string(table.name)}")
    a(f"#define MODEL_TOKEN {_c_string(token)}")
    a("#ifndef FMI_VERSION")
    a(f"#define FMI_VERSION {int(fmi_version)}")
    a("#endif")
    a(f"#define MODEL_N_STATES {len(states)}")
    a(f"#define MODEL_N_EVENT_INDICATORS {len(table.event_indicators)}")
    a(f"#define MODEL_HAS_EVENTS {int(table.events)}")
    a(f"#define MODEL_DISCRETE {int(table.discrete)}")
    a(f"#define MODEL_CHECKS_INITIALIZATION {int('initialization' in table.checks)}")
    a(f"#define MODEL_CHECKS_STEP {int('step' in table.checks)}")
    a(f"#define MODEL_N_VARIABLES {len(table.variables)}")
    a(f"#define MODEL_MAX_VR {max_vr}")
    a("")
    a("/* Value references. */")
    a("typedef enum {")
    for v in table.variables:
        a(f"    vr_{v.c_name} = {v.vr},")
    a("} ModelValueReference;")
    a("")
    if table.discrete:
        a(f'#include "{MEMORY_FILE}"')
        a("")
    a("/* Every variable except time; Booleans are stored as int (0/1). */")
    a("typedef struct {")
    for v in model_vars:
        a(f"    {_C_TYPES[v.type]} {v.c_name};  /* {v.name}: {v.description} */")
    if table.discrete:
        a("    ModelMemory memory;  /* the discrete model's memory between steps */")
    a("} ModelVariables;")
    a("")
    a("static inline void model_set_start_values(ModelVariables *mv)")
    a("{")
    for v in model_vars:
        a(f"    mv->{v.c_name} = {_c_literal(v) if v.has_start else ('0.0' if v.type == 'Real' else '0')};")
    a("}")
    a("")
    n = max(len(states), 1)
    a("static inline void model_get_states(const ModelVariables *mv, double s[])")
    a("{")
    a("    (void)mv; (void)s;")
    for i, v in enumerate(states):
        a(f"    s[{i}] = mv->{v.c_name};")
    a("}")
    a("")
    a("static inline void model_set_states(ModelVariables *mv, const double s[])")
    a("{")
    a("    (void)mv; (void)s;")
    for i, v in enumerate(states):
        a(f"    mv->{v.c_name} = s[{i}];")
    a("}")
    a("")
    a("static inline void model_get_derivatives(const ModelVariables *mv, double d[])")
    a("{")
    a("    (void)mv; (void)d;")
    for i, v in enumerate(derivs):
        a(f"    d[{i}] = mv->{v.c_name};")
    a("}")
    a("")
    a("static inline void model_get_event_indicators(const ModelVariables *mv, double z[])")
    a("{")
    a("    (void)mv; (void)z;")
    for i, v in enumerate(table.event_indicators):
        a(f"    z[{i}] = mv->{v.c_name};")
    a("}")
    a("")
    a(f"#define MODEL_STATE_ARRAY_SIZE {n}")
    a(f"#define MODEL_INDICATOR_ARRAY_SIZE {max(len(table.event_indicators), 1)}")
    a("")
    a("#ifdef MODEL_GLUE  /* the access table, for the glue's variable access only */")
    a("")
    a("static const ModelVariableInfo MODEL_VARIABLE_INFO[MODEL_N_VARIABLES] = {")
    for v in table.variables:
        off = "0" if v.causality == "independent" else f"offsetof(ModelVariables, {v.c_name})"
        lo = repr(float(v.min)) if v.min is not None else "-DBL_MAX"
        hi = repr(float(v.max)) if v.max is not None else "DBL_MAX"
        a(
            f"    {{{v.vr}u, {_C_KIND[v.type]}, CAUS_{v.causality.upper()}, "
            f"VARY_{v.variability.upper()}, {int(v.state)}, {off}, {lo}, {hi}, {_c_string(v.name)}}},"
        )
    a("};")
    a("")
    index = {v.vr: i for i, v in enumerate(table.variables)}
    a("/* Value reference -> row of MODEL_VARIABLE_INFO, or -1. */")
    a("static const int MODEL_VR_INDEX[MODEL_MAX_VR + 1] = {")
    row = []
    for vr in range(max_vr + 1):
        row.append(str(index.get(vr, -1)))
    for i in range(0, len(row), 16):
        a("    " + ", ".join(row[i : i + 16]) + ",")
    a("};")
    a("")
    a("#endif /* MODEL_GLUE */")
    a("")
    a("#endif /* MODEL_VARIABLES_H */")
    return "\n".join(L) + "\n"
