"""SSP 1.0 archives (System Structure and Parameterization) of the closed loop.

An archive written by :func:`write_ssp` holds ``SystemStructure.ssd`` and two
FMUs under ``resources/``: the plant and the controller. The SSD declares both
as components with their connectors (type and unit from each FMU's model
description), connects plant.x -> controller.x, plant.v -> controller.v,
plant.a -> controller.a (for the roles the plant has) and controller.u ->
plant.<force>, binds the plant's parameter values inline (ssd:ParameterValues,
which FMPy's ``read_ssd`` and libcosim both read), declares the controller's
other outputs (``x_opt``, ...) as connectors too, for a master to record, and
gives a DefaultExperiment
with start and stop time; the communication step, which SSP 1.0 has no
attribute for, is the ``baseStepSize`` of the Open Simulation Platform's
FixedStepAlgorithm annotation, which libcosim reads.

:func:`read_ssp` reads such an archive (or any SSP whose system has a
component named ``controller`` with connectors ``x`` and ``u``) back into what
a run needs: the plant FMU (extracted from the archive), the role mapping
(from the connections to the controller's ``x``, ``v``, ``a`` and ``u``), the
plant's parameter values and the experiment. Every problem with the file is
one :class:`~cosim.errors.UserError` naming it.
"""

from __future__ import annotations

import atexit
import hashlib
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..errors import UserError

__all__ = ["SSD_NAME", "CONTROLLER", "PLANT", "SSPSystem", "write_ssp", "read_ssp",
           "CONTROLLER_ROLES"]

SSD_NAME = "SystemStructure.ssd"
#: Component names of the archives written here; :func:`read_ssp` finds the
#: controller by its name and the plant by the connection from controller.u.
CONTROLLER, PLANT = "controller", "plant"
#: The controller's connectors for the roles: (name, kind on the controller).
CONTROLLER_ROLES = {"x": "input", "v": "input", "a": "input", "u": "output"}

_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
_OSP = "com.opensimulationplatform"
#: FMI variable types -> the SSP type element (ssc: in connectors, ssv: in values).
_SSP_TYPES = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Integer": "Integer",
              "Enumeration": "Integer", "Int8": "Integer", "UInt8": "Integer",
              "Int16": "Integer", "UInt16": "Integer", "Int32": "Integer",
              "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer",
              "Boolean": "Boolean", "String": "String"}
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

for _prefix, _uri in _NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(prefix: str, tag: str) -> str:
    return f"{{{_NS[prefix]}}}{tag}"


@dataclass(frozen=True)
class SSPSystem:
    """What :func:`read_ssp` found in an SSP."""

    path: Path
    """The SSP file."""
    fmu: Path
    """The plant FMU, extracted from the archive (removed when the process ends)."""
    source: str
    """The plant component's source inside the archive (``resources/plant.fmu``)."""
    component: str
    """The plant component's name."""
    mapping: dict[str, str]
    """Role -> plant variable, from the connections to the controller."""
    parameters: dict[str, Any] = field(default_factory=dict)
    """Plant variable -> value, from the plant component's parameter bindings."""
    start: float | None = None
    stop: float | None = None
    step: float | None = None
    """The DefaultExperiment's start and stop time and the OSP base step size."""


# --- writing ---------------------------------------------------------------------------

def _description(fmu: Path):
    from fmpy import read_model_description

    try:
        return read_model_description(str(fmu))
    except Exception as exc:
        raise UserError(f"cannot read the model description of {fmu}: {exc}") from None


def _variable(md, name: str, fmu: Path, what: str):
    if "[" in name:
        raise UserError(f"{what} is {name!r}, an element of an array of {fmu.name}: SSP 1.0 "
                        "connects and parameterises scalar variables only")
    for v in md.modelVariables:
        if v.name == name:
            if getattr(v, "dimensions", None):
                raise UserError(f"{what} {name!r} of {fmu.name} is an array: SSP 1.0 connects "
                                "and parameterises scalar variables only")
            return v
    raise UserError(f"{fmu.name} has no variable {name!r} ({what})")


def _unit_of(v) -> str:
    if getattr(v, "unit", None):
        return str(v.unit)
    dt = getattr(v, "declaredType", None)
    return str(dt.unit) if dt is not None and getattr(dt, "unit", None) else ""


def _typed(parent, prefix: str, v, value: Any = None, units: dict | None = None) -> None:
    """The type element of variable ``v`` (with its unit and, for a parameter, its
    value) under ``parent``."""
    kind = _SSP_TYPES.get(str(v.type))
    if kind is None:
        raise UserError(f"variable {v.name!r} is of type {v.type}, which SSP 1.0 cannot carry")
    el = ET.SubElement(parent, _q(prefix, kind))
    if value is not None:
        if kind == "Real":
            el.set("value", repr(float(value)))
        elif kind == "Integer":
            el.set("value", str(int(value)))
        elif kind == "Boolean":
            el.set("value", "true" if value else "false")
        else:
            el.set("value", str(value))
    unit = _unit_of(v) if kind == "Real" else ""
    if unit:
        el.set("unit", unit)
        if units is not None:
            units.setdefault(unit, None)


def _unit_definitions(root, used: dict, descriptions) -> None:
    """The ssd:Units the connectors and parameters use, from the FMUs' unit definitions."""
    found = {}
    for md in descriptions:
        for u in getattr(md, "unitDefinitions", None) or []:
            found.setdefault(u.name, u)
    units = ET.SubElement(root, _q("ssd", "Units"))
    for name in used:
        el = ET.SubElement(units, _q("ssc", "Unit"), name=name)
        base = ET.SubElement(el, _q("ssc", "BaseUnit"))
        b = getattr(found.get(name), "baseUnit", None)
        if b is None:
            continue
        for exp in _BASE_UNITS:
            if getattr(b, exp, 0):
                base.set(exp, str(int(getattr(b, exp))))
        if getattr(b, "factor", 1.0) != 1.0:
            base.set("factor", repr(float(b.factor)))
        if getattr(b, "offset", 0.0) != 0.0:
            base.set("offset", repr(float(b.offset)))
    if not len(units):
        root.remove(units)


def ssd_text(plant_fmu: Path, controller_fmu: Path, mapping: Mapping[str, str],
             parameters: Mapping[str, Any], *, start: float, stop: float, step: float,
             name: str = "fpt-cosim", generator: str = "fpt-cosim") -> bytes:
    """The SystemStructure.ssd of the closed loop (see the module docstring):
    ``mapping`` is role -> plant variable (``u`` and ``x`` required, ``v`` and
    ``a`` connected when given and not empty), ``parameters`` the plant's
    values by variable name."""
    plant_fmu, controller_fmu = Path(plant_fmu), Path(controller_fmu)
    pmd, cmd = _description(plant_fmu), _description(controller_fmu)
    roles = {r: n for r, n in mapping.items() if n and r in CONTROLLER_ROLES}
    for role in ("u", "x"):
        if role not in roles:
            raise UserError(f"the plant mapping has no role {role!r}: an SSP of the loop needs "
                            "the force u and the position x")
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"name": name, "version": "1.0", "generationTool": generator})
    system = ET.SubElement(root, _q("ssd", "System"), name="closed_loop",
                           description="plant FMU driven by the fpt-cosim controller FMU")
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    units: dict[str, None] = {}

    def component(cname: str, source: str, kinds: dict[str, tuple[str, Any]]):
        comp = ET.SubElement(elements, _q("ssd", "Component"), name=cname, source=source,
                             type="application/x-fmu-sharedlibrary", implementation="CoSimulation")
        conns = ET.SubElement(comp, _q("ssd", "Connectors"))
        for cname_, (kind, v) in kinds.items():
            c = ET.SubElement(conns, _q("ssd", "Connector"), name=cname_, kind=kind)
            _typed(c, "ssc", v, units=units)
        return comp

    plant_conn = {}
    controller_conn = {}
    for role, var in roles.items():
        pv = _variable(pmd, var, plant_fmu, f"the plant's {role}")
        cv = _variable(cmd, role, controller_fmu, f"the controller's {role}")
        ckind = CONTROLLER_ROLES[role]
        if cv.causality != ckind:
            raise UserError(f"{controller_fmu.name} is not a controller FMU of these roles: "
                            f"its {role!r} has causality {cv.causality!r}, not {ckind!r}")
        plant_conn[var] = ("input" if ckind == "output" else "output", pv)
        controller_conn[role] = (ckind, cv)
    for v in cmd.modelVariables:  # the controller's other outputs, for masters to record
        if v.causality == "output" and v.name not in controller_conn \
                and str(v.type) in _SSP_TYPES and not getattr(v, "dimensions", None):
            controller_conn[v.name] = ("output", v)
    plant = component(PLANT, f"resources/{PLANT}.fmu", plant_conn)
    component(CONTROLLER, f"resources/{CONTROLLER}.fmu", controller_conn)
    if parameters:
        bindings = ET.SubElement(plant, _q("ssd", "ParameterBindings"))
        binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
        values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
        pset = ET.SubElement(values, _q("ssv", "ParameterSet"), version="1.0", name="scenario")
        params = ET.SubElement(pset, _q("ssv", "Parameters"))
        for pname, value in parameters.items():
            if isinstance(value, (list, tuple)):
                raise UserError(f"parameter {pname!r} is an array: SSP 1.0 parameterises "
                                "scalar variables only")
            v = _variable(pmd, pname, plant_fmu, "parameter")
            p = ET.SubElement(params, _q("ssv", "Parameter"), name=pname)
            _typed(p, "ssv", v, value, units)
    connections = ET.SubElement(system, _q("ssd", "Connections"))
    for role, var in roles.items():
        if CONTROLLER_ROLES[role] == "input":
            ends = (PLANT, var, CONTROLLER, role)
        else:
            ends = (CONTROLLER, role, PLANT, var)
        ET.SubElement(connections, _q("ssd", "Connection"),
                      dict(zip(("startElement", "startConnector", "endElement", "endConnector"),
                               ends)))
    _unit_definitions(root, units, (pmd, cmd))
    exp = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(float(start)),
                        stopTime=repr(float(stop)))
    notes = ET.SubElement(exp, _q("ssd", "Annotations"))
    note = ET.SubElement(notes, _q("ssc", "Annotation"), type=_OSP)
    algorithm = ET.SubElement(note, _q("osp", "Algorithm"))
    ET.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), baseStepSize=repr(float(step)))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def write_ssp(out: str | Path, plant_fmu: str | Path, controller_fmu: str | Path,
              mapping: Mapping[str, str], parameters: Mapping[str, Any], *, start: float,
              stop: float, step: float, name: str = "fpt-cosim") -> Path:
    """Write the SSP archive ``out`` of the closed loop (see :func:`ssd_text`);
    the archive is complete or absent (written beside ``out``, then renamed)."""
    from importlib import metadata

    try:
        tool = f"fpt-cosim {metadata.version('fpt-cosim')}"
    except metadata.PackageNotFoundError:  # run from a source tree
        tool = "fpt-cosim"
    out = Path(out)
    ssd = ssd_text(plant_fmu, controller_fmu, mapping, parameters, start=start, stop=stop,
                   step=step, name=name, generator=tool)
    tmp = out.with_name(f".{out.name}.part")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr(SSD_NAME, ssd)
            z.write(plant_fmu, f"resources/{PLANT}.fmu")
            z.write(controller_fmu, f"resources/{CONTROLLER}.fmu")
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"cannot write {out}: {exc.strerror or exc}") from None
    return out


# --- reading ---------------------------------------------------------------------------

#: (resolved path, mtime, size) -> what read_ssp found; the FMUs extracted into _SCRATCH.
_READ: dict[tuple, SSPSystem] = {}
_SCRATCH: list[Path] = []


def _scratch() -> Path:
    if not _SCRATCH:
        _SCRATCH.append(Path(tempfile.mkdtemp(prefix="fpt-cosim-ssp-")))
        atexit.register(shutil.rmtree, _SCRATCH[0], True)
    return _SCRATCH[0]


def _value(p) -> Any:
    text = p.value
    try:
        if p.type == "Real":
            return float(text)
        if p.type in ("Integer", "Enumeration"):
            return int(text)
        if p.type == "Boolean":
            if str(text).strip().lower() not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return str(text).strip().lower() in ("true", "1")
    except (TypeError, ValueError):
        raise UserError(f"parameter {p.name!r} has the value {text!r}, which is not "
                        f"a {p.type}") from None
    return text


def _experiment(path: Path) -> tuple[float | None, float | None, float | None]:
    """Start, stop and OSP base step of the SSD's DefaultExperiment (FMPy's
    reader skips it)."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read(SSD_NAME))
    exp = root.find("ssd:DefaultExperiment", _NS)
    if exp is None:
        return None, None, None

    def number(el, key):
        return float(el.get(key)) if el is not None and el.get(key) is not None else None

    fixed = exp.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", _NS)
    try:
        return number(exp, "startTime"), number(exp, "stopTime"), number(fixed, "baseStepSize")
    except ValueError as exc:
        raise UserError(f"SSP {path}: DefaultExperiment: {exc}") from None


def read_ssp(path: str | Path) -> SSPSystem:
    """The plant of the SSP ``path``: its FMU (extracted), role mapping,
    parameter values and experiment; a UserError naming the problem if the file
    is not such an SSP (read once per file version in a process)."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise UserError(f"SSP file {str(path)!r} does not exist") from None
    except OSError as exc:
        raise UserError(f"cannot read SSP file {str(path)!r}: {exc.strerror}") from None
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _READ:
        _READ[key] = _read(path)
    return _READ[key]


def _read(path: Path) -> SSPSystem:
    from fmpy.ssp.ssd import Component, read_ssd

    where = f"SSP {str(path)!r}"
    if path.is_dir() or not zipfile.is_zipfile(path):
        raise UserError(f"{where} is not an SSP archive (not a zip file)")
    with zipfile.ZipFile(path) as z:
        members = set(z.namelist())
    if SSD_NAME not in members:
        raise UserError(f"{where} has no {SSD_NAME}")
    try:
        ssd = read_ssd(str(path))
    except Exception as exc:  # schema violations, broken XML, a missing .ssv/.ssm
        first = str(exc).strip().splitlines()
        raise UserError(f"{where}: {SSD_NAME} cannot be read: "
                        f"{' '.join(first[:3]) or type(exc).__name__}") from None
    components = {e.name: e for e in ssd.system.elements if isinstance(e, Component)}
    controller = components.get(CONTROLLER)
    if controller is None:
        raise UserError(f"{where} has no component {CONTROLLER!r} (components: "
                        f"{', '.join(components) or 'none'})")
    declared = {c.name: c.kind for c in controller.connectors}
    for role in ("x", "u"):
        if role not in declared:
            raise UserError(f"{where}: the component {CONTROLLER!r} has no connector {role!r} "
                            f"(its connectors: {', '.join(declared) or 'none'})")
    for role, kind in CONTROLLER_ROLES.items():
        if role in declared and declared[role] != kind:
            raise UserError(f"{where}: the connector {CONTROLLER}.{role} is of kind "
                            f"{declared[role]!r}, not {kind!r}")
    ends: dict[str, tuple[str, str]] = {}  # controller role -> (plant component, connector)
    for c in ssd.system.connections:
        if c.endElement == CONTROLLER and c.endConnector in CONTROLLER_ROLES:
            ends[c.endConnector] = (c.startElement, c.startConnector)
        elif c.startElement == CONTROLLER and c.startConnector in CONTROLLER_ROLES:
            ends[c.startConnector] = (c.endElement, c.endConnector)
    if "u" not in ends or ends["u"][0] not in components or ends["u"][0] == CONTROLLER:
        raise UserError(f"{where} has no plant component: no component other than "
                        f"{CONTROLLER!r} is connected to {CONTROLLER}.u")
    plant = components[ends["u"][0]]
    if "x" not in ends:
        raise UserError(f"{where}: nothing is connected to {CONTROLLER}.x, the position")
    mapping = {}
    for role in CONTROLLER_ROLES:
        if role in ends:
            element, connector = ends[role]
            if element != plant.name:
                raise UserError(f"{where}: {CONTROLLER}.{role} is connected to "
                                f"{element}.{connector}, not to the plant {plant.name!r} "
                                f"(which {CONTROLLER}.u drives)")
            mapping[role] = connector
        elif role in declared:
            mapping[role] = ""  # declared but not connected: estimated
    source = str(plant.source or "")
    if source not in members:
        raise UserError(f"{where}: the plant component {plant.name!r} has the source "
                        f"{source!r}, which is not in the archive")
    parameters = {}
    for binding in plant.parameterBindings:
        for pset in binding.parameterValues:
            prefix = binding.prefix or ""
            for p in pset.parameters:
                name = p.name[len(prefix):] if prefix and p.name.startswith(prefix) else p.name
                parameters[name] = _value(p)
    fmu = _extract(path, source)
    _check_plant(where, fmu, plant.name, mapping, parameters)
    start, stop, step = _experiment(path)
    return SSPSystem(path.resolve(), fmu, source, plant.name, mapping, parameters, start,
                     stop, step)


def _extract(path: Path, member: str) -> Path:
    """The archive member ``member`` of ``path`` as a file of its own, under a
    folder named by its content (the same FMU, the same file)."""
    with zipfile.ZipFile(path) as z:
        data = z.read(member)
    folder = _scratch() / hashlib.sha256(data).hexdigest()[:16]
    target = folder / (Path(member).name or "plant.fmu")
    if not target.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        part = folder / f".{target.name}.part"
        part.write_bytes(data)
        part.replace(target)
    return target


def _check_plant(where: str, fmu: Path, component: str, mapping: dict[str, str],
                 parameters: dict[str, Any]) -> None:
    """Every connected connector and every parameter of the plant component is a
    variable of its FMU."""
    from fmpy import read_model_description

    try:
        md = read_model_description(str(fmu))
    except Exception as exc:
        raise UserError(f"{where}: the plant component {component!r} is not a readable FMU: "
                        f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") \
            from None
    names = {v.name for v in md.modelVariables}
    for role, var in mapping.items():
        if var and var not in names:
            raise UserError(f"{where}: {CONTROLLER}.{role} is connected to {component}.{var}, "
                            f"which is not a variable of the plant FMU")
    missing = [p for p in parameters if p not in names]
    if missing:
        raise UserError(f"{where}: the parameter binding of {component!r} sets "
                        f"{', '.join(map(repr, missing))}, not variables of the plant FMU")
