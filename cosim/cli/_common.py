"""The conventions every ``fpt-cosim`` command follows, in one place.

Every sub-command's parser is a :class:`CommandParser` (the ``parser_class`` of
the sub-command table in :mod:`cosim.cli`), so a command declares its common
options through the parser's own methods and they read the same everywhere:

==========================  =====================================================
option                      meaning
==========================  =====================================================
``-o/--out``                what the command writes (a folder or a file); never empty
``-q/--quiet``              print only errors
``--no-plots``              draw no figures (where a command draws any)
``-j/--jobs N``             processes working at once
``-s/--set SECTION.KEY=VALUE``  override one scenario field (repeatable)
``-c/--config SCENARIO.toml``   the scenario file
``-f/--force``              replace what exists instead of reusing it
==========================  =====================================================

Spellings used before these (``--output``, ``--workers``, ``--no-plot``) stay
as hidden aliases that say, in one line on stderr, which option replaces them
(:meth:`CommandParser.add_deprecated`). A long option of the table declared by
hand with ``add_argument`` gets its short form and placeholder all the same.

The module imports nothing of the project, so ``plant_fmu``'s ``build-plant``
(which must not import ``cosim``) uses the same methods on the parser it is
given.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

__all__ = ["CommandParser", "Flag", "FLAGS", "PLACEHOLDERS", "nonempty"]


@dataclass(frozen=True)
class Flag:
    """One option of the convention."""

    long: str
    """The long form, e.g. ``--out``."""
    short: str | None
    """The short form, e.g. ``-o`` (None: none)."""
    metavar: str | None
    """The placeholder of its value (None: the option takes no value, or the
    command names what it writes, as ``-o DIR`` or ``-o FILE.fmu``)."""
    help: str
    """Its help text (a command may say more)."""


#: The options of the convention, by name.
FLAGS: dict[str, Flag] = {
    "out": Flag("--out", "-o", None, "what to write"),
    "quiet": Flag("--quiet", "-q", None, "print only errors"),
    "no_plots": Flag("--no-plots", None, None, "do not draw the figures"),
    "jobs": Flag("--jobs", "-j", "N", "processes working at once"),
    "set": Flag("--set", "-s", "SECTION.KEY=VALUE",
                "override a scenario field, e.g. --set fpt.a_opt=-1e-5 (repeatable)"),
    "config": Flag("--config", "-c", "SCENARIO.toml",
                   "scenario file (default: the paper's scenario)"),
    "force": Flag("--force", "-f", None, "replace what exists instead of reusing it"),
}

#: Placeholders of the values several commands take, so they read the same everywhere.
PLACEHOLDERS: dict[str, str] = {
    "plant": "PLANT.fmu",
    "map": "ROLE=VARIABLE,...",
    "param": "NAME=VALUE",
    "run_dir": "RUN_DIR",
    "sweep_dir": "SWEEP_DIR",
    "sweep_file": "SWEEP.toml",
    "seed": "N",
}

#: The help of ``--map``, the same wherever a plant's variables are mapped.
MAP_HELP = ("roles to the plant's variables: u=INPUT,x=POSITION[,v=VELOCITY]"
            "[,a=ACCELERATION] ('fpt-cosim inspect PLANT.fmu' suggests one)")

_BY_LONG = {f.long: f for f in FLAGS.values()}


def nonempty(text: str) -> str:
    """An ``--out`` value: any path but the empty one."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty: name the file or folder to write")
    return text


class _DeprecatedAlias(argparse.Action):
    """An old spelling of an option: does what ``target`` does, after a
    one-line note on stderr naming the option that replaces it."""

    def __init__(self, option_strings, dest, target: argparse.Action, **_):
        super().__init__(option_strings, dest, nargs=target.nargs, const=target.const,
                         default=argparse.SUPPRESS, type=target.type, choices=target.choices,
                         help=argparse.SUPPRESS, metavar=target.metavar)
        self.target = target

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"fpt-cosim: warning: {option_string} is deprecated and will be removed; use "
              f"{'/'.join(self.target.option_strings)}", file=sys.stderr)
        self.target(parser, namespace, values, option_string)


class CommandParser(argparse.ArgumentParser):
    """The parser of one sub-command: :class:`argparse.ArgumentParser` with the
    convention's options as methods (see the module docstring)."""

    def add_argument(self, *names, **kwargs):
        """As argparse's, but a long option of :data:`FLAGS` declared without its
        short form or placeholder gets them."""
        flag = next((_BY_LONG[n] for n in names if n in _BY_LONG), None)
        if flag is not None:
            if flag.short and flag.short not in names:
                names = (flag.short, *names)
            if flag.metavar and "metavar" not in kwargs and kwargs.get("action") not in (
                    "store_true", "store_false", "count"):
                kwargs["metavar"] = flag.metavar
        return super().add_argument(*names, **kwargs)

    def _flag(self, name: str, help: str | None, **kwargs):
        f = FLAGS[name]
        return self.add_argument(*filter(None, (f.short, f.long)), help=help or f.help,
                                 **kwargs)

    def add_out(self, metavar: str, what: str, default: str | None = None,
                default_text: str | None = None, dest: str = "out", required: bool = False):
        """``-o/--out METAVAR``: ``what`` the command writes; ``default_text``
        says in the help what happens without it (default: ``default``)."""
        shown = default_text or default
        text = what + (f" (default: {shown})" if shown and not required else "")
        return self._flag("out", text, metavar=metavar, type=nonempty, default=default,
                          dest=dest, required=required)

    def add_quiet(self, help: str | None = None):
        """``-q/--quiet``."""
        return self._flag("quiet", help, action="store_true")

    def add_no_plots(self, help: str | None = None):
        """``--no-plots``."""
        return self._flag("no_plots", help, action="store_true")

    def add_jobs(self, default: int | None, help: str | None = None):
        """``-j/--jobs N``."""
        return self._flag("jobs", help, type=int, default=default, metavar=FLAGS["jobs"].metavar)

    def add_set(self, help: str | None = None):
        """``-s/--set SECTION.KEY=VALUE`` (repeatable; ``args.sets``)."""
        return self._flag("set", help, action="append", default=[], dest="sets",
                          metavar=FLAGS["set"].metavar)

    def add_config(self, help: str | None = None):
        """``-c/--config SCENARIO.toml``."""
        return self._flag("config", help, default=None, metavar=FLAGS["config"].metavar)

    def add_force(self, help: str | None = None):
        """``-f/--force``."""
        return self._flag("force", help, action="store_true")

    def add_plant_options(self):
        """``--plant``, ``--map`` and ``--param``: a plant FMU and how to drive it."""
        self.add_argument("--plant", metavar=PLACEHOLDERS["plant"],
                          help="plant FMU to control instead of the built-in one")
        self.add_map()
        self.add_param()

    def add_map(self, required: bool = False):
        """``--map ROLE=VARIABLE,...``."""
        return self.add_argument("--map", metavar=PLACEHOLDERS["map"], required=required,
                                 help=MAP_HELP)

    def add_param(self):
        """``--param NAME=VALUE`` (repeatable)."""
        return self.add_argument("--param", metavar=PLACEHOLDERS["param"], action="append",
                                 default=[], help="start value of a plant FMU variable "
                                 "(repeatable)")

    def add_deprecated(self, old: str, new: str) -> None:
        """Keep ``old`` as a hidden spelling of the option ``new`` (declared before)."""
        target = self._option_string_actions[new]
        self.add_argument(old, action=_DeprecatedAlias, dest=target.dest, target=target)
