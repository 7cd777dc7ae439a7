"""The ``fpt-cosim`` command line.

Each sub-command lives in its own module, which provides
``register(subparsers)``; the parser it adds sets ``func(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..errors import Interrupted, UserError

#: Modules that contribute sub-commands, in the order ``--help`` lists them.
COMMAND_MODULES: list[str] = [
    "cosim.cli.run",
    "cosim.cli.plot",
    "cosim.cli.inspect",
    "cosim.cli.reproduce",
    "plant_fmu.cli",
    "cosim.cli.sweep",
    "cosim.cli.identify",
]


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("fpt-cosim")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fpt-cosim",
        description="Adaptive receding-horizon control by fixed point iteration, "
        "co-simulated against plant FMUs.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"fpt-cosim: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt as exc:
        print("fpt-cosim: interrupted", file=sys.stderr)
        return 128 + exc.signum if isinstance(exc, Interrupted) else 130
    except BrokenPipeError:
        # The reader of stdout went away (`fpt-cosim run | head`): whatever the
        # command wrote to disk is complete; say nothing more on the closed
        # pipe, and exit as a shell expects of a process stopped by SIGPIPE.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
