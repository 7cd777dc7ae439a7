"""The ``export-controller`` sub-command of ``fpt-cosim``."""

from __future__ import annotations

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export-controller", help="write the controller as a Co-Simulation FMU",
        description="Build the scenario's controller (the horizon solver, fpt, newton or "
        "projected, and the adaptive tracker, with its model, settings and nominal trajectory) "
        "into an FMI 2.0 or 3.0 Co-Simulation FMU that runs in any master without Python: "
        "inputs x, v, a, x_ref, output the force u (docs/export.md).")
    p.add_config()
    p.add_set()
    p.add_out("CONTROLLER.fmu", "the FMU to write", default="controller.fmu")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    p.add_force("replace an existing file of that name")
    p.add_quiet("print only errors (not the path written)")
    p.set_defaults(func=cmd_export_controller)


def cmd_export_controller(args) -> int:
    from ..export.controller import export_controller
    from ..scenario import absolute_paths, load_scenario

    s = absolute_paths(load_scenario(args.config, args.sets))
    path = export_controller(s, args.out, args.fmi, force=args.force)
    if not args.quiet:
        print(f"controller FMU (FMI {args.fmi}.0)  {path}")
    return 0
