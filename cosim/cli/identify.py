"""The ``identify`` sub-command of ``fpt-cosim``."""

from __future__ import annotations

__all__ = ["register"]


def register(subparsers) -> None:
    from ..scenario import choices_of

    p = subparsers.add_parser(
        "identify", help="fit a model to a plant FMU and write a scenario that controls it",
        description="Run excitation experiments on a plant FMU, fit xdd = f(x, v) + g(x, v) u "
        "over the model family's terms (sparse regression), and write the model, a complete "
        "scenario (run it with 'fpt-cosim run --config OUT') and a figure of the fit.")
    p.add_argument("fmu", metavar="PLANT.fmu")
    p.add_argument("--map", metavar="ROLES", required=True,
                   help="roles to FMU variables: u=INPUT,x=POS[,v=VEL][,a=ACC]")
    p.add_argument("--out", metavar="FILE", required=True, help="scenario file to write")
    p.add_argument("--u-range", metavar="LO,HI", default="-1,1",
                   help="force range of the experiments and limits of the scenario "
                   "(plant units; default -1,1; a negative LO needs the = form, --u-range=-5,5)")
    p.add_argument("--duration", type=float, default=20.0, metavar="S",
                   help="total excitation time over the experiments (s; default 20)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="excitation seed (default 0)")
    p.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                   help="start value of an FMU variable (repeatable)")
    p.add_argument("--fmi-interface", choices=choices_of("plant.interface"), default="auto",
                   help="FMU interface (default auto: Co-Simulation if offered)")
    p.add_argument("--isolate", action="store_true",
                   help="run the FMU in a child process (as run --isolate)")
    p.add_argument("--no-plot", action="store_true", help="do not draw the fit figure")
    p.set_defaults(func=cmd_identify)


def cmd_identify(args) -> int:
    from ..identify import identify, parse_u_range, report
    from ..scenario import parse_map, parse_override

    params = dict(parse_override(p) for p in args.param)
    result = identify(args.fmu, parse_map(args.map), out=args.out,
                      u_range=parse_u_range(args.u_range), duration=args.duration, seed=args.seed,
                      parameters=params, interface=args.fmi_interface, plot=not args.no_plot,
                      isolate=args.isolate)
    print(report(result))
    return 0
