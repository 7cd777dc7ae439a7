"""The ``identify`` sub-command of ``fpt-cosim``."""

from __future__ import annotations

from ._common import PLACEHOLDERS

__all__ = ["register"]


def register(subparsers) -> None:
    from ..scenario import choices_of

    p = subparsers.add_parser(
        "identify", help="fit a model to a plant FMU and write a scenario that controls it",
        description="Run excitation experiments on a plant FMU, fit xdd = f(x, v) + g(x, v) u "
        "over the model family's terms (sparse regression), and write the model, a complete "
        "scenario (run it with 'fpt-cosim run --config OUT') and a figure of the fit.")
    p.add_argument("fmu", metavar=PLACEHOLDERS["plant"],
                   help="the plant FMU to identify (FMI 2.0 or 3.0, Co-Simulation or Model "
                   "Exchange)")
    p.add_map(required=True)
    p.add_out("SCENARIO.toml", "the scenario to write; the model and the fit figure go "
              "beside it (<stem>_model.toml, <stem>_fit.png)", default_text="PLANT.toml, "
              "named after the FMU, in the current folder")
    p.add_argument("--u-range", metavar="LO,HI", default=None,
                   help="force range of the experiments and limits of the scenario "
                   "(plant units; default -1,1; a negative LO needs the = form, --u-range=-5,5)")
    p.add_argument("--duration", type=float, default=20.0, metavar="S",
                   help="total excitation time over the experiments (s; default 20)")
    p.add_argument("--seed", type=int, default=0, metavar=PLACEHOLDERS["seed"],
                   help="excitation seed (default 0)")
    p.add_param()
    p.add_argument("--fmi-interface", choices=choices_of("plant.interface"), default="auto",
                   help="FMU interface (default auto: Co-Simulation if offered)")
    p.add_argument("--isolate", action="store_true",
                   help="run the FMU in a child process (as run --isolate)")
    p.add_argument("--no-sizing", action="store_true",
                   help="write fixed horizon settings (the longest horizon tried, the default "
                   "re-planning interval and iteration budget) instead of sizing them from solve "
                   "times measured on the identified model (docs/identify.md)")
    p.add_no_plots("do not draw the fit figure")
    p.add_deprecated("--no-plot", "--no-plots")
    p.add_force("replace the files of those names (the scenario, the model, the figure)")
    p.add_quiet("print only errors (not the identified model)")
    p.set_defaults(func=cmd_identify)


#: Memory per sample of the excitation (the recorded signals, their derivatives
#: and the regression's matrices; 710 bytes measured at 1 ms, taken from above).
SAMPLE_BYTES = 1000


def _checked(args) -> str:
    """The scenario file to write, after the checks that come before any
    experiment: the FMU a regular file, the memory the excitation needs, and
    every file identify writes new, or replaced with --force."""
    import inspect
    from pathlib import Path

    from ..errors import check_memory, input_file, output_file
    from ..identify import identify

    input_file(args.fmu, "plant FMU")
    dt = inspect.signature(identify).parameters["dt"].default   # identify's sampling step
    if args.duration > 0:
        check_memory(args.duration / dt * SAMPLE_BYTES,
                     f"--duration {args.duration:g} s ({args.duration / dt:.3g} samples of "
                     f"{dt:g} s)")
    out = args.out or Path(args.fmu).with_suffix(".toml").name
    stem = Path(out).with_suffix("")
    names = [(out, "the scenario"), (stem.parent / f"{stem.name}_model.toml", "the model")]
    if not args.no_plots:
        names.append((stem.parent / f"{stem.name}_fit.png", "the fit figure"))
    for path, what in names:
        output_file(path, what, force=args.force, parents=True)
    return out


def cmd_identify(args) -> int:
    from ..identify import DEFAULT_U_RANGE, identify, parse_u_range, report
    from ..scenario import parse_map, parse_override

    params = dict(parse_override(p) for p in args.param)
    out = _checked(args)
    result = identify(args.fmu, parse_map(args.map), out=out,
                      u_range=parse_u_range(args.u_range) if args.u_range else DEFAULT_U_RANGE,
                      duration=args.duration, seed=args.seed,
                      parameters=params, interface=args.fmi_interface, plot=not args.no_plots,
                      isolate=args.isolate, size=not args.no_sizing)
    if not args.quiet:
        print(report(result))
    return 0
