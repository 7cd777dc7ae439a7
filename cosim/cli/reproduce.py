"""The ``reproduce`` sub-command of ``fpt-cosim``."""

from __future__ import annotations

import os
import sys

from plant_fmu import FMI_VERSIONS

from ..errors import UserError

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce", help="reproduce the paper: run every case, judge every claim, write a report",
        description="Run the paper's cases (A_opt = -1e-5, -1e-2, -1e-2 without adaptivity), a "
        "well-posed variant (Newton, long horizon, measured start) and a trade-off study "
        "against the plant FMU, then write DIR/report.md and DIR/report.html with a verdict "
        "for every claim of the paper computed from the runs.")
    p.add_out("DIR", "output folder", default="reproduction")
    p.add_argument("--quick", action="store_true",
                   help="shortened runs (0.4 s, fewer G and trade-off points), for a first look")
    p.add_jobs(min(2, os.cpu_count() or 1), "runs in parallel (default: min(2, cores))")
    p.add_argument("--fmi", type=int, choices=FMI_VERSIONS, default=2,
                   help="FMI version of the built-in plant FMU (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the robustness sweeps on this Dask scheduler (tcp://HOST:8786) "
                        "instead of the local pool")
    p.add_quiet("print only errors (no progress of the stages)")
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args) -> int:
    if args.jobs < 1:
        raise UserError("--jobs must be at least 1")
    from ..reproduction.cases import reproduce
    from ..reproduction.driver import ReproductionInterrupted

    log = (lambda message: None) if args.quiet else None
    try:
        reproduce(args.out, quick=args.quick, jobs=args.jobs,
                  common={"plant.fmi_version": args.fmi}, scheduler=args.scheduler, log=log)
    except ReproductionInterrupted as exc:   # SIGINT: 130, SIGTERM: 143
        print(f"fpt-cosim: {exc.message}", file=sys.stderr)
        return 128 + exc.signum
    return 0
