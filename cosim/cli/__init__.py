"""The ``fpt-cosim`` command line.

Each sub-command lives in its own module, which provides
``register(subparsers)``; the parser it adds (a :class:`cosim.cli._common.CommandParser`,
whose methods declare the options every command spells the same way) sets
``func(args) -> int``. The top-level help lists the commands in the groups of
:data:`COMMAND_GROUPS`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

import signal

from ..errors import SIGNAL_AT, Interruptions, UserError, how, signal_points

#: The sub-commands as the top-level help groups them: (group title, the modules
#: that contribute its commands), in the order ``--help`` lists them.
COMMAND_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("run and inspect", ("cosim.cli.run", "cosim.cli.plot", "cosim.cli.inspect",
                         "cosim.cli.warmup")),
    ("identify", ("cosim.cli.identify",)),
    ("studies", ("cosim.cli.reproduce", "cosim.cli.sweep")),
    ("exports", ("cosim.cli.export_controller", "cosim.cli.export_ssp", "plant_fmu.cli")),
)
#: Every module that contributes sub-commands.
COMMAND_MODULES: list[str] = [m for _, modules in COMMAND_GROUPS for m in modules]


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("fpt-cosim")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
        return "(not installed)"


class _Commands:
    """The sub-command table as a command module sees it: ``add_parser`` as
    argparse's, with the one-line ``help`` kept for the grouped listing of the
    top-level help instead of argparse's flat one."""

    def __init__(self, subparsers) -> None:
        self._subparsers = subparsers
        self.listed: list[tuple[str, str]] = []

    def add_parser(self, name: str, *, help: str = "", **kwargs):
        self.listed.append((name, help))
        kwargs.setdefault("description", help)
        return self._subparsers.add_parser(name, **kwargs)


def _listing(groups: list[tuple[str, list[tuple[str, str]]]]) -> str:
    """The commands, group by group, each with its one-line help."""
    import textwrap

    width = max(len(name) for _, cmds in groups for name, _ in cmds) + 4
    lines = []
    for title, cmds in groups:
        lines.append(f"{title}:")
        for name, text in cmds:
            wrapped = textwrap.wrap(text, 78 - width) or [""]
            lines.append(f"  {name.ljust(width - 2)}{wrapped[0]}")
            lines += [" " * width + more for more in wrapped[1:]]
        lines.append("")
    return "\n".join(lines) + "'fpt-cosim COMMAND -h' lists the options of a command."


def build_parser() -> argparse.ArgumentParser:
    from ._common import CommandParser

    parser = argparse.ArgumentParser(
        prog="fpt-cosim", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Adaptive receding-horizon control by fixed point iteration, "
        "co-simulated against plant FMUs.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True,
                                       parser_class=CommandParser, title="commands",
                                       help="one of the commands below")
    groups = []
    for title, modules in COMMAND_GROUPS:
        table = _Commands(subparsers)
        for name in modules:
            importlib.import_module(name).register(table)
        groups.append((title, table.listed))
    parser.epilog = _listing(groups)
    return parser


def command_parsers(parser: argparse.ArgumentParser | None = None) -> dict[str, argparse.ArgumentParser]:
    """Every sub-command's parser, by command name."""
    parser = parser or build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def main(argv: list[str] | None = None) -> int:
    """Run the command ``argv`` and return its exit code. Without ``argv`` (the
    program itself: ``fpt-cosim``, ``python -m cosim``) the command line is
    ``sys.argv`` and the process ends here (:func:`_end`)."""
    rc = _main(argv)
    if argv is None:
        _end(rc)
    return rc


def _parse(argv: list[str] | None) -> argparse.Namespace:
    """The command line parsed; an unknown argument is reported with the usage
    of its command (``fpt-cosim run -x``), not the top-level one."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        command_parsers(parser)[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def _main(argv: list[str] | None) -> int:
    """The command's exit code. SIGINT and SIGTERM interrupt it the same way
    from the first line on (:class:`cosim.errors.Interruptions`, whose phases
    the command names); a command declares the points of
    :data:`cosim.errors.SIGNAL_AT` it has as ``signal_points`` (a function
    giving them, called only when the hook is set)."""
    ints = Interruptions()
    try:
        with ints.installed() as ints:
            args = _parse(argv)
            points = getattr(args, "signal_points", None)
            if points is not None and os.environ.get(SIGNAL_AT):   # a misspelt hook is refused
                signal_points(points() if callable(points) else points)
            return int(args.func(args) or 0)
    except UserError as exc:
        print(f"fpt-cosim: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt as exc:
        first = ints.first or getattr(exc, "signum", signal.SIGINT)
        later = "".join(f"; {how(n)} again during {phase}" for n, phase in ints.later())
        said = getattr(exc, "message", "") or f"interrupted ({how(first)})"
        print(f"fpt-cosim: {said}{later}", file=sys.stderr)
        return 128 + first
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
