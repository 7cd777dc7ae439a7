"""The ``plot`` sub-command of ``fpt-cosim``."""

from __future__ import annotations

import os

from ._common import PLACEHOLDERS

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("plot", help="draw Figs 2-7 of a run folder as PNG",
                              description="Draw the paper's Figs 2-7 from a run folder.")
    p.add_argument("dir", metavar=PLACEHOLDERS["run_dir"],
                   help="run folder written by 'fpt-cosim run'")
    p.add_out("DIR", "where to put the PNGs", default_text="RUN_DIR")
    p.add_jobs(min(2, os.cpu_count() or 1), "processes drawing at once (default: up to 2)")
    p.add_quiet("do not list the files written")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args) -> int:
    from ..errors import UserError
    from ..plots import plot_run

    if args.jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {args.jobs}")
    figs = plot_run(args.dir, args.out or args.dir, jobs=args.jobs)
    if not args.quiet:
        for f in figs:
            print(f)
    return 0
