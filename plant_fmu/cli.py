"""``fpt-cosim build-plant``: build the van der Pol plant FMU."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from .build import FMI_VERSIONS, BuildError, build

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``build-plant`` sub-command. Its parser is the one ``fpt-cosim``'s
    command table makes (``cosim.cli._common.CommandParser``), whose methods declare
    the options every command spells the same way (this package imports nothing
    of cosim's, so it uses them on the parser it is given)."""
    parser = subparsers.add_parser(
        "build-plant",
        help="build the van der Pol plant FMU (FMI 2.0 or 3.0)",
        description="Compile the van der Pol plant of eq. (9) into a Co-Simulation + "
        "Model Exchange FMU. Builds are cached by a hash of the sources.",
    )
    parser.add_argument("--fmi", type=int, choices=FMI_VERSIONS, default=2, help="FMI version (default 2)")
    parser.add_out("PLANT.fmu", "a .fmu file to write, or a folder to put it in",
                   default_text="the cache, $FPT_COSIM_CACHE or ~/.cache/fpt-cosim")
    parser.add_deprecated("--output", "--out")
    parser.add_force("rebuild even if a cached build exists")
    parser.add_quiet("print only errors (not the path written)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else None
    try:
        if out is not None and out.suffix.lower() == ".fmu":
            built = build(args.fmi, force=args.force)  # into the cache, then copy
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(built, out)
            result = out
        else:
            result = build(args.fmi, out, force=args.force)
    except (BuildError, OSError) as exc:
        # plant_fmu does not import cosim, so it reports like UserError would:
        # one message on stderr and a non-zero exit code.
        print(f"fpt-cosim: error: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(result)
    return 0
