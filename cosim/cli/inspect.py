"""The ``inspect`` sub-command of ``fpt-cosim``."""

from __future__ import annotations

from ._common import PLACEHOLDERS

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("inspect", help="list an FMU's variables (what to --map)",
                              description="List an FMU's variables with causality, type, "
                              "array shape and unit, its structural parameters, clocks and "
                              "units, to choose the --map of 'fpt-cosim run'. Only the model "
                              "description is read: the FMU's binary is not loaded.")
    p.add_argument("fmu", metavar=PLACEHOLDERS["plant"],
                   help="the FMU to describe (FMI 2.0 or 3.0; only its modelDescription.xml "
                   "is read)")
    p.set_defaults(func=cmd_inspect)


def _shape(v) -> str:
    """``[3]``, or ``[n=3]`` when the structural parameter n holds the size."""
    if not v.shape:
        return ""
    dims = [d if d.isdigit() else f"{d}={n}" for d, n in zip(v.dimensions, v.shape)]
    return f"[{','.join(dims)}]"


def _base_unit(unit) -> str:
    """``kg.m.s-2`` (with a factor and offset when they are not 1 and 0)."""
    b = unit.baseUnit
    if b is None:
        return "(no base unit)"
    parts = [f"{name}{'' if e == 1 else e}" for name in ("kg", "m", "s", "A", "K", "mol", "cd",
                                                          "rad")
             if (e := int(getattr(b, name) or 0))]
    text = ".".join(parts) or "1"
    if b.factor not in (None, 1, 1.0):
        text = f"{b.factor:g} {text}"
    if b.offset not in (None, 0, 0.0):
        text += f" + {b.offset:g}"
    return text


def _sections(md, variables) -> list[str]:
    """Structural parameters, clocks and units, one line each."""
    out = []
    sized: dict[str, list[str]] = {}
    for v in variables:
        for d in v.dimensions:
            if not d.isdigit():
                sized.setdefault(d, []).append(v.name)
    structural = [v for v in variables if v.causality == "structuralParameter"]
    if structural:
        out.append("structural parameters (fixed: --param cannot change them):")
        for v in structural:
            what = f"; sets the size of {', '.join(sized[v.name])}" if v.name in sized else ""
            out.append(f"  {v.name} = {v.start or '?'} ({v.type}{what})")
    clocks = [v for v in variables if v.type == "Clock"]
    if clocks:
        out.append("clocks (fpt-cosim does not drive them):")
        for c in clocks:
            ticked = [v.name for v in variables if c.name in v.clocks]
            upd = f"; updates {', '.join(ticked)}" if ticked else ""
            out.append(f"  {c.name} ({c.causality}, interval {c.interval or 'unspecified'}{upd})")
    used = {v.unit for v in variables if v.unit}
    units = [u for u in md.unitDefinitions if u.name in used]
    if units:
        out.append("units:")
        for u in units:
            display = ", ".join(d.name for d in u.displayUnits)
            out.append(f"  {u.name} = {_base_unit(u)}"
                       + (f" (display units: {display})" if display else ""))
    return out


def cmd_inspect(args) -> int:
    import fmpy

    from ..plants import describe_fmu, role_candidates, suggest_map

    md, variables = describe_fmu(args.fmu)
    kinds = [k for k, v in (("Co-Simulation", md.coSimulation), ("Model Exchange",
                                                                 md.modelExchange)) if v]
    try:
        platforms = ", ".join(fmpy.supported_platforms(args.fmu)) or "none"
    except Exception:
        platforms = "?"
    print(f"model      {md.modelName} (FMI {md.fmiVersion}; {', '.join(kinds) or 'no interface'})")
    print(f"guid       {md.guid if md.guid else getattr(md, 'instantiationToken', '')}")
    print(f"platforms  {platforms}")
    rows = [("name", "causality", "variability", "type", "shape", "unit", "start",
             "description")]
    for v in variables:
        rows.append((v.name, v.causality, v.variability, v.type, _shape(v), v.unit, v.start,
                     v.description))
    widths = [max(len(r[i]) for r in rows) for i in range(7)]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:7], widths)) + "  " + r[7])
    extra = _sections(md, variables)
    if extra:
        print()
        print("\n".join(extra))
    ins, outs = role_candidates(variables)
    print()
    print(f"inputs for the force u:       {', '.join(ins) or 'none'}")
    print(f"outputs for x, v, a:          {', '.join(outs) or 'none'}")
    if any(v.shape for v in variables):
        print("array elements are mapped one at a time, numbered from 1: NAME[1] is the first")
    if any(v.type not in ("Real", "Float64", "Float32") for v in variables
           if v.causality == "input" and any(n.split("[")[0] == v.name for n in ins)):
        print("a force on an integer input is rounded to the nearest integer and clipped "
              "to its range")
    guess = suggest_map(variables, md.unitDefinitions)
    if guess:
        print(f"suggested mapping (check it): --map {guess}")
        if "x=" not in guess:
            print("no output looks like a position (by its name or unit): name it with x=")
    return 0
