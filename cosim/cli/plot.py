"""The ``plot`` sub-command of ``fpt-cosim``."""

from __future__ import annotations

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("plot", help="draw Figs 2-7 of a run folder as PNG",
                              description="Draw the paper's Figs 2-7 from a run folder.")
    p.add_argument("dir", metavar="DIR", help="run folder written by 'fpt-cosim run'")
    p.add_argument("-o", "--out", metavar="DIR", help="where to put the PNGs (default: DIR)")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args) -> int:
    import os

    from ..plots import plot_run

    figs = plot_run(args.dir, args.out or args.dir, jobs=min(2, os.cpu_count() or 1))
    for f in figs:
        print(f)
    return 0
