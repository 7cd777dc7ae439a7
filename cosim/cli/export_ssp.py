"""The ``export-ssp`` sub-command of ``fpt-cosim``."""

from __future__ import annotations


__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export-ssp", help="write the closed loop of a scenario as an SSP archive "
        "(plant FMU + controller FMU)",
        description="Write an SSP 1.0 archive of the scenario's closed loop: the plant FMU "
        "(the built-in one unless --plant), the controller FMU built from the scenario, their "
        "connections, the plant's parameter values and the experiment (t0, t_end, dt). "
        "'fpt-cosim run --ssp FILE' runs its plant; fmpy.ssp and libcosim run both FMUs.")
    p.add_config()
    p.add_set()
    p.add_out("SYSTEM.ssp", "the SSP archive to write", default="system.ssp")
    p.add_plant_options()
    p.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                   help="FMI version of the controller FMU and the built-in plant "
                   "(default: plant.fmi_version; fmpy.ssp and libcosim run FMI 2 only)")
    p.add_argument("--controller", metavar="CONTROLLER.fmu",
                   help="put this controller FMU in the archive instead of building one")
    p.add_force("replace an existing file of that name")
    p.add_quiet("print only errors (not the path written)")
    p.set_defaults(func=cmd_export_ssp)


def cmd_export_ssp(args) -> int:
    from ..export.archive import export_ssp
    from ..scenario import load_scenario
    from .run import plant_overrides

    scenario = load_scenario(args.config, list(args.sets) + plant_overrides(args))
    out = export_ssp(scenario, args.out, fmi_version=args.fmi, controller_fmu=args.controller,
                     force=args.force)
    if not args.quiet:
        print(f"wrote {out}")
    return 0
