"""The ``sweep`` and ``plot-sweep`` sub-commands of ``fpt-cosim``."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import UserError, output_file
from ._common import PLACEHOLDERS

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="run many scenarios (a sweep file) on a local pool or a Dask cluster",
        description="Run every scenario of a sweep file (a scenario file with a [sweep] "
        "table; see docs/sweep.md) and collect DIR/summary.csv.")
    p.add_argument("file", nargs="?", metavar=PLACEHOLDERS["sweep_file"],
                   help="sweep file (a scenario file with a [sweep] table); without it, the "
                   "paper's scenario swept by --grid")
    p.add_out("DIR", "output folder (summary.csv, runs/)", default_text="results/<the sweep "
              "file's name>, or results/sweep with --grid alone")
    p.add_jobs(None, "local worker processes (default: the number of cores; 0: run in this "
               "process)")
    p.add_deprecated("--workers", "--jobs")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster: tcp://HOST:PORT or a scheduler file")
    p.add_argument("--resume", action="store_true",
                   help="continue a sweep in DIR: recorded runs are not run again")
    p.add_argument("--retry-failed", action="store_true",
                   help="with --resume, run the failed runs again too")
    p.add_argument("--summary-only", action="store_true",
                   help="write summary.csv only, no run folders")
    p.add_argument("--grid", action="append", default=[], metavar="SECTION.KEY=V1,V2,...",
                   help="sweep a scenario field over the values (adds to the file's "
                   "[sweep.grid]; repeatable)")
    p.add_set("override a field of the base scenario (repeatable)")
    p.add_argument("--seed", type=int, default=None, metavar=PLACEHOLDERS["seed"],
                   help="seed of the random samples (default: the file's)")
    p.add_argument("--dry-run", action="store_true",
                   help="list the runs and their ids, run nothing")
    p.add_argument("--yes", action="store_true",
                   help="run a sweep too large to start without asking (every run is set up "
                   "before the first one runs; docs/sweep.md gives the limit)")
    p.add_quiet("no progress line")
    p.set_defaults(func=_cmd_sweep, signal_points=_sweep_points)

    q = subparsers.add_parser(
        "plot-sweep", help="plot a metric of a sweep against one or two swept fields",
        description="Plot a summary metric of a finished sweep against a swept field, "
        "one line per value of a second field (--by) or as a map over two (--y).")
    q.add_argument("dir", metavar=PLACEHOLDERS["sweep_dir"],
                   help="sweep folder written by 'fpt-cosim sweep' (holding summary.csv)")
    q.add_argument("--metric", "-m", default="rms_track_err", metavar="COLUMN",
                   help="summary column to plot (default rms_track_err)")
    q.add_argument("--x", "-x", dest="x", metavar="SECTION.KEY",
                   help="swept field on the x axis (default: the first swept field)")
    q.add_argument("--by", metavar="SECTION.KEY", help="one line per value of this swept field")
    q.add_argument("--y", dest="y", metavar="SECTION.KEY",
                   help="second field: a colour map over (x, y)")
    q.add_argument("--logx", action="store_true", help="logarithmic x axis (|x|)")
    q.add_argument("--logy", action="store_true", help="logarithmic metric axis")
    q.add_out("IMAGE.png", "image file", default_text="SWEEP_DIR/<metric>.png")
    q.add_quiet("do not print the path written")
    q.set_defaults(func=_cmd_plot_sweep)


def _sweep_points() -> tuple[str, ...]:
    from ..results import RUN_POINTS
    from ..sweep.runner import SWEEP_POINTS

    return (*SWEEP_POINTS, *RUN_POINTS)     # the runs of a sweep in this process too


def _cmd_sweep(args) -> int:
    if args.file is None and not args.grid:
        raise UserError("sweep: give a sweep file or at least one --grid FIELD=V1,V2")
    if args.jobs is not None and args.jobs < 0:
        raise UserError(f"--jobs must be >= 0, got {args.jobs}")
    if args.retry_failed and not args.resume:
        raise UserError("--retry-failed goes with --resume")
    from ..sweep.runner import load_sweep, run_sweep

    sweep = load_sweep(args.file, grid=args.grid, sets=args.sets, seed=args.seed,
                       yes=args.yes or args.dry_run)
    if args.dry_run:
        for run in sweep.runs:
            print(run.index, run.run_id, run.overrides)
        return 0
    out = args.out or _default_out(args.file)
    outcome = run_sweep(sweep, out, workers=args.jobs, scheduler=args.scheduler,
                        resume=args.resume, retry_failed=args.retry_failed,
                        summary_only=args.summary_only, progress=not args.quiet)
    where = f"{outcome.out_dir / 'summary.csv'}"
    print(f"sweep: {outcome.ran} run(s) finished, {outcome.skipped} already done, "
          f"{outcome.failed} failed of {outcome.total}; {where}")
    if outcome.failed:
        print(_failures(outcome.out_dir))
    return 1 if outcome.failed else 0


def _default_out(file: str | None) -> Path:
    """A sweep's folder when ``--out`` is not given: named after its file."""
    return Path("results") / (Path(file).stem if file else "sweep")


def _failures(out_dir: Path) -> str:
    """One line on the failed runs of the sweep in ``out_dir``: how many of each
    status, and the swept values they have in common (``exactly the runs with
    tracker.adaptive = false`` when no run with those values succeeded)."""
    from collections import Counter

    from ..sweep.store import read_summary

    rows = read_summary(out_dir)
    failed = [r for r in rows if r.get("status") != "ok"]
    counts = ", ".join(f"{status} {n}" for status, n in Counter(r.get("status") for r in failed)
                       .most_common())
    shared = {f: failed[0].get(f) for f in _swept_fields(out_dir)
              if failed and all(r.get(f) == failed[0].get(f) for r in failed)}
    text = f"sweep: failed runs: {len(failed)} ({counts})"
    if shared:
        values = ", ".join(f"{f} = {_toml_value(v)}" for f, v in shared.items())
        exact = all(any(r.get(f) != v for f, v in shared.items()) for r in rows
                    if r.get("status") == "ok")
        text += f": {'exactly the runs' if exact else 'all'} with {values}"
    return text + " (each run's status and message: summary.csv, runs/<run_id>/run.json)"


def _toml_value(value) -> str:
    """``value`` as a scenario file writes it (``false``, ``-0.01``, ``"fpt"``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, str) else f"{value:g}" if isinstance(value, float) \
        else str(value)


def _cmd_plot_sweep(args) -> int:
    from .. import plots
    from ..sweep.store import read_summary

    rows = read_summary(args.dir)
    if not rows:
        raise UserError(f"{args.dir}: the summary has no rows")
    manifest_fields = _swept_fields(Path(args.dir))
    x = args.x or (manifest_fields[0] if manifest_fields else None)
    if x is None:
        raise UserError("plot-sweep: name the swept field to plot against with --x")
    for name in (x, args.by, args.y):
        if name is not None and name not in rows[0]:
            raise UserError(f"plot-sweep: {name!r} is not a column of the summary "
                            f"(fields: {', '.join(manifest_fields)})")
    if args.metric not in rows[0]:
        raise UserError(f"plot-sweep: {args.metric!r} is not a column of the summary")
    if args.by and args.y:
        raise UserError("plot-sweep: give --by or --y, not both")
    out = Path(args.out) if args.out else Path(args.dir) / f"{args.metric}.png"
    output_file(out, "the image", force=True)
    path = plots.plot_sweep(rows, metric=args.metric, x=x, by=args.by, y=args.y,
                            out_path=out, logx=args.logx, logy=args.logy)
    print(path)
    return 0


def _swept_fields(out_dir: Path) -> list[str]:
    from ..sweep.store import MANIFEST

    try:
        return [str(f) for f in json.loads((out_dir / MANIFEST).read_text())["fields"]]
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        return []
