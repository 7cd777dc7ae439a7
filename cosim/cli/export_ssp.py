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
    p.add_argument("--config", metavar="FILE", help="scenario TOML file")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="sets",
                   help="override a scenario setting (repeatable)")
    p.add_argument("--out", metavar="FILE", required=True, help="the SSP archive to write")
    p.add_argument("--plant", metavar="FMU", help="plant FMU instead of the built-in one")
    p.add_argument("--map", metavar="ROLES",
                   help="roles to plant variables: u=INPUT,x=POS[,v=VEL][,a=ACC]")
    p.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                   help="value of a plant parameter (repeatable)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                   help="FMI version of the controller FMU and the built-in plant "
                   "(default: plant.fmi_version; fmpy.ssp and libcosim run FMI 2 only)")
    p.add_argument("--controller", metavar="FMU",
                   help="put this controller FMU in the archive instead of building one")
    p.set_defaults(func=cmd_export_ssp)


def cmd_export_ssp(args) -> int:
    from ..export.archive import export_ssp
    from ..scenario import load_scenario
    from .run import plant_overrides

    scenario = load_scenario(args.config, list(args.sets) + plant_overrides(args))
    out = export_ssp(scenario, args.out, fmi_version=args.fmi, controller_fmu=args.controller)
    print(f"wrote {out}")
    return 0
