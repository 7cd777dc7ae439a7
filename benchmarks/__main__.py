"""All benchmarks, one table: ``python -m benchmarks [--quick] [--out DIR] [--only NAME ...]``.

Every module ``benchmarks/bench_*.py`` that has a ``rows(quick=False)``
function (returning :class:`_table.Row` objects) is run in turn, in this
process; the figures are printed as one table -- each with its target, its
ratio to the baseline measured in the same module run, and pass or short --
and written as JSON to ``--out`` (default ``results/bench/<UTC time>.json``).
A module without ``rows`` is listed with the command that runs it on its own.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import os
import platform
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(1, str(HERE.parent))

from _table import Row, format_table, write_json  # noqa: E402


def modules() -> list[str]:
    return sorted(p.stem for p in HERE.glob("bench_*.py"))


def collect(names: list[str], quick: bool, log=print) -> tuple[list[Row], dict[str, str]]:
    """The rows of each module, and per module what became of it."""
    rows: list[Row] = []
    outcome: dict[str, str] = {}
    for name in names:
        group = name.removeprefix("bench_")
        module = importlib.import_module(name)
        if not hasattr(module, "rows"):
            outcome[group] = f"no rows(): run python benchmarks/{name}.py"
            rows.append(Row(f"(not in the table: python benchmarks/{name}.py)", float("nan"), "",
                            group=group))
            continue
        log(f"benchmarks: {group} ...")
        t = time.perf_counter()
        try:
            got = list(module.rows(quick=quick))
        except Exception as exc:  # one module failing does not lose the others' figures
            outcome[group] = f"failed: {type(exc).__name__}: {exc}"
            traceback.print_exc(limit=4, file=sys.stderr)
            rows.append(Row(f"(failed: {type(exc).__name__}: {exc})", float("nan"), "",
                            group=group))
            continue
        for r in got:
            r.group = group
        rows += got
        outcome[group] = f"{len(got)} rows in {time.perf_counter() - t:.1f} s"
    return rows, outcome


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and runs in every module")
    ap.add_argument("--out", metavar="DIR", default="results/bench",
                    help="folder of the JSON table (default results/bench)")
    ap.add_argument("--only", nargs="+", metavar="NAME", choices=[m.removeprefix("bench_")
                                                                   for m in modules()],
                    help="only these modules (e.g. startup sweep)")
    args = ap.parse_args(argv)
    names = [f"bench_{n}" for n in args.only] if args.only else modules()
    started = _dt.datetime.now(_dt.timezone.utc)
    load = os.getloadavg()
    rows, outcome = collect(names, args.quick)
    print()
    print(format_table(rows))
    stamp = started.strftime("%Y%m%dT%H%M%SZ")
    path = write_json(rows, Path(args.out) / f"{stamp}.json", started=started.isoformat(),
                      quick=args.quick, cores=os.cpu_count(), python=platform.python_version(),
                      load_before=load, load_after=os.getloadavg(), modules=outcome)
    short = sum(r.passed is False for r in rows)
    print(f"\n{sum(r.passed is True for r in rows)} pass, {short} short; load average "
          f"{load[0]:.2f} before, {os.getloadavg()[0]:.2f} after; table in {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
