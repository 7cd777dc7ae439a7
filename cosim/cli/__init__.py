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
    "cosim.cli.export_ssp",
    "cosim.cli.reproduce",
    "plant_fmu.cli",
    "cosim.cli.sweep",
    "cosim.cli.identify",
    "cosim.cli.warmup",
    "cosim.cli.export_controller",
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
    """Run the command ``argv`` and return its exit code. Without ``argv`` (the
    program itself: ``fpt-cosim``, ``python -m cosim``) the command line is
    ``sys.argv`` and the process ends here (:func:`_end`)."""
    rc = _main(argv)
    if argv is None:
        _end(rc)
    return rc


def _main(argv: list[str] | None) -> int:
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


def _end(rc: int) -> None:
    """End the process with ``rc`` once the command is done: output flushed and the
    exit handlers run (temporary folders removed), as at a normal exit, but
    without tearing down every imported module one by one, which with matplotlib
    loaded took longer than a short run (0.3 to 1.5 s). Where another
    thread is still running, the interpreter exits normally instead."""
    import threading

    if threading.active_count() > 1 and any(not t.daemon for t in threading.enumerate()
                                            if t is not threading.main_thread()):
        return
    import atexit

    try:
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(rc)


if __name__ == "__main__":
    sys.exit(main())
