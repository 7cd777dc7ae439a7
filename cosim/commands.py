"""The ``run``, ``plot`` and ``inspect`` sub-commands of ``fpt-cosim``."""

from __future__ import annotations

import sys
from pathlib import Path

from .errors import UserError

__all__ = ["register", "parse_map"]


def parse_map(text: str) -> dict[str, str]:
    """``"u=F,x=pos"`` as ``{"u": "F", "x": "pos"}``; ``v=`` / ``a=`` map to "" (estimate)."""
    out = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        role, sep, name = item.partition("=")
        role, name = role.strip(), name.strip()
        if not sep or not role or (not name and role not in ("v", "a")):
            raise UserError(f"--map entry {item!r} is not ROLE=VARIABLE (e.g. --map u=F,x=pos; "
                            "v= or a= with no name: estimate it)")
        out[role] = name
    return out


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="run a scenario (default: the paper's) and write its run folder",
        description="Run the adaptive receding-horizon controller against a plant FMU "
        "(default: the built-in van der Pol FMU, the paper's scenario) and write steps.csv, "
        "horizons.csv, run.json and Figs 2-7 to the output folder.")
    p.add_argument("--config", metavar="FILE", help="scenario TOML file")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="sets",
                   help="override a scenario setting, e.g. --set horizon.a_opt=-1e-5 (repeatable)")
    p.add_argument("--plant", metavar="FMU", help="plant FMU to control instead of the built-in one")
    p.add_argument("--map", metavar="ROLES",
                   help="roles to FMU variables: u=INPUT,x=POS[,v=VEL][,a=ACC]")
    p.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                   help="start value of an FMU variable (repeatable)")
    p.add_argument("--fmi", type=int, choices=(2, 3), help="FMI version of the built-in FMU")
    p.add_argument("--model-plant", action="store_true",
                   help="use the in-process model instead of an FMU")
    p.add_argument("--out", metavar="DIR", help="run folder (default: output.dir = ./results)")
    p.add_argument("--t-end", type=float, metavar="S", help="end time (s)")
    p.add_argument("--solver", choices=("fpt", "newton"), help="horizon solver")
    p.add_argument("--a-opt", type=float, metavar="A",
                   help="A_opt of the FPT solver (negative: write --a-opt=-1e-5)")
    p.add_argument("--iterations", type=int, metavar="N", help="FPT iterations per horizon")
    p.add_argument("--replan-every", type=int, metavar="R", help="steps per plan (1..G-2)")
    p.add_argument("--start", choices=("chained", "measured"), help="start of each horizon")
    p.add_argument("--no-adaptive", action="store_true", help="switch the adaptive deformation off")
    p.add_argument("--eigenvalues", action="store_true", help="record eigenvalues of J^T J (Fig. 6)")
    p.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", action="store_true", help="always show the progress bar")
    g.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser("plot", help="draw Figs 2-7 of a run folder as PNG",
                              description="Draw the paper's Figs 2-7 from a run folder.")
    p.add_argument("dir", metavar="DIR", help="run folder written by 'fpt-cosim run'")
    p.add_argument("-o", "--out", metavar="DIR", help="where to put the PNGs (default: DIR)")
    p.set_defaults(func=cmd_plot)

    p = subparsers.add_parser("inspect", help="list an FMU's variables (what to --map)",
                              description="List an FMU's variables with causality, type and "
                              "unit, to choose the --map of 'fpt-cosim run'.")
    p.add_argument("fmu", metavar="FMU")
    p.set_defaults(func=cmd_inspect)


def _overrides(args) -> list:
    ov: list = list(args.sets)
    if args.plant:
        ov.append(("plant.fmu", str(args.plant)))
    if args.map is not None:
        ov.append(("plant.map", parse_map(args.map)))
    for item in args.param:
        from .scenario import parse_override

        name, value = parse_override(item)
        ov.append((f"plant.parameters.{name}", value))
    for flag, key in (("fmi", "plant.fmi_version"), ("t_end", "timing.t_end"),
                      ("solver", "horizon.solver"), ("a_opt", "horizon.a_opt"),
                      ("iterations", "horizon.iterations"),
                      ("replan_every", "horizon.replan_every"), ("start", "horizon.start"),
                      ("out", "output.dir")):
        value = getattr(args, flag)
        if value is not None:
            ov.append((key, value))
    if args.model_plant:
        ov.append(("plant.kind", "model"))
    if args.no_adaptive:
        ov.append(("tracker.adaptive", False))
    if args.eigenvalues:
        ov.append(("horizon.eigenvalues", True))
    if args.no_plots:
        ov.append(("output.plots", False))
    if args.progress:
        ov.append(("output.progress", "on"))
    if args.no_progress or args.quiet:
        ov.append(("output.progress", "off"))
    return ov


def cmd_run(args) -> int:
    from .master import format_summary, run
    from .scenario import load_scenario

    scenario = load_scenario(args.config, _overrides(args))
    out = Path(scenario.output.dir)
    result = run(scenario, out_dir=out)
    if not args.quiet:
        print(format_summary(result))
    if result.ok and scenario.output.plots:
        from .plots import plot_run

        figs = plot_run(out, out)
        if not args.quiet:
            print(f"figures             {len(figs)} PNG files in {out}")
    if not result.ok:
        print(f"fpt-cosim: error: {result.message} (status {result.status}; the partial run "
              f"is in {out})", file=sys.stderr)
    return result.exit_code


def cmd_plot(args) -> int:
    from .plots import plot_run

    figs = plot_run(args.dir, args.out or args.dir)
    for f in figs:
        print(f)
    return 0


def cmd_inspect(args) -> int:
    import fmpy

    from .plant import describe_fmu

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
    rows = [("name", "causality", "variability", "type", "unit", "start", "description")]
    for v in variables:
        rows.append((v.name, v.causality, v.variability, v.type, v.unit, v.start, v.description))
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:6], widths)) + "  " + r[6])
    real = [v for v in variables if v.type in ("Real", "Float64")]
    ins = [v.name for v in real if v.causality == "input"]
    outs = [v.name for v in real if v.causality == "output"]
    print()
    print(f"real inputs (role u):        {', '.join(ins) or 'none'}")
    print(f"real outputs (roles x, v, a): {', '.join(outs) or 'none'}")
    guess = suggest_map(ins, outs)
    if guess:
        print(f"suggested mapping (check it): --map {guess}")
    return 0


_ROLE_NAMES = {
    "x": ("x", "pos", "position", "y", "q", "s", "displacement"),
    "v": ("v", "vel", "velocity", "xd", "xdot", "ydot", "qd", "speed"),
    "a": ("a", "acc", "accel", "acceleration", "xdd", "xddot", "yddot", "qdd"),
}


def suggest_map(inputs: list[str], outputs: list[str]) -> str:
    """A --map guess from variable names (first real input; usual output names)."""
    if not inputs:
        return ""
    parts = [f"u={inputs[0]}"]
    for role, names in _ROLE_NAMES.items():
        hit = next((o for o in outputs if o.lower().split(".")[-1] in names), None)
        if hit:
            parts.append(f"{role}={hit}")
    return ",".join(parts)
