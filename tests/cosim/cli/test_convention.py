"""Every command's parser (cosim/cli and plant_fmu's build-plant) follows one
convention (cosim.cli._common): the same spellings, short forms and placeholders
for the same options, a description for every argument, old spellings hidden and
announced as deprecated, and the commands grouped in the top-level help."""

import argparse
import re

import pytest

from cosim.cli import COMMAND_GROUPS, build_parser, command_parsers, main
from cosim.cli._common import FLAGS

PARSERS = command_parsers()
COMMANDS = sorted(PARSERS)

#: Commands whose output is what they print (no file to write, nothing to quiet).
PRINTS_ONLY = {"inspect"}
#: Commands that write only into the caches (no -o).
CACHES_ONLY = {"warmup"}
#: Commands that draw figures.
DRAWS = {"run", "identify"}
#: The old spellings: (command, arguments, destination, value it gives).
LEGACY = [
    ("build-plant", ["--output", "plant.fmu"], "out", "plant.fmu"),
    ("sweep", ["--workers", "3"], "jobs", 3),
    ("identify", ["--no-plot"], "no_plots", True),
]


def _visible(parser):
    return [a for a in parser._actions if a.help != argparse.SUPPRESS
            and not isinstance(a, argparse._HelpAction)]


def _options(parser):
    return [a for a in _visible(parser) if a.option_strings]


def _minimal_args(name):
    """The command ``name`` with a placeholder for each required argument."""
    args = [name]
    for a in PARSERS[name]._actions:
        if not a.option_strings and a.nargs not in ("?", "*"):
            args.append("X")
        elif a.option_strings and a.required:
            args += [a.option_strings[-1], "u=u,x=x"]
    return args


@pytest.mark.parametrize("name", COMMANDS)
def test_every_argument_is_described(name):
    for a in _visible(PARSERS[name]):
        assert a.help and a.help.strip(), f"{name}: {a.option_strings or a.dest} has no help"
    for a in PARSERS[name]._actions:
        if not a.option_strings:
            assert re.fullmatch(r"[A-Z_]+(\.[a-z]+)?", a.metavar or ""), \
                f"{name}: {a.dest} placeholder {a.metavar!r}"


@pytest.mark.parametrize("name", COMMANDS)
def test_the_conventional_options_have_their_short_form_and_placeholder(name):
    for a in _options(PARSERS[name]):
        flag = next((f for f in FLAGS.values() if f.long in a.option_strings), None)
        if flag is None:
            continue
        assert sorted(a.option_strings) == sorted(filter(None, (flag.short, flag.long))), \
            f"{name}: {a.option_strings}"
        if flag.metavar:
            assert a.metavar == flag.metavar, f"{name}: {flag.long} {a.metavar}"


@pytest.mark.parametrize("name", COMMANDS)
def test_what_a_command_writes_is_out_and_it_can_be_quiet(name):
    strings = {s for a in _options(PARSERS[name]) for s in a.option_strings}
    assert ("--quiet" in strings) == (name not in PRINTS_ONLY), name
    assert ("--out" in strings) == (name not in PRINTS_ONLY | CACHES_ONLY), name
    assert ("--no-plots" in strings) == (name in DRAWS), name


@pytest.mark.parametrize("name", sorted(set(COMMANDS) - PRINTS_ONLY - CACHES_ONLY))
def test_an_empty_out_is_refused_with_the_commands_usage(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main(_minimal_args(name) + ["--out", ""])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert f"usage: fpt-cosim {name}" in err and "must not be empty" in err


def test_an_option_reads_the_same_in_every_command():
    """One placeholder per long option, one long option per short one."""
    metavars, shorts = {}, {}
    for name in COMMANDS:
        for a in _options(PARSERS[name]):
            longs = [s for s in a.option_strings if s.startswith("--")]
            for s in a.option_strings:
                if not s.startswith("--"):
                    shorts.setdefault(s, set()).update(longs)
            for s in longs:
                if a.nargs != 0 and s != "--out":      # what --out writes differs by command
                    metavars.setdefault(s, set()).add(a.metavar)
    assert {s: m for s, m in metavars.items() if len(m) > 1} == {}
    assert {s: m for s, m in shorts.items() if len(m) > 1} == {}


@pytest.mark.parametrize("name, argv, dest, value", LEGACY)
def test_old_spellings_still_work_hidden_and_say_what_replaces_them(name, argv, dest, value,
                                                                    capsys):
    parser = PARSERS[name]
    old = argv[0]
    assert not re.search(rf"{old}(?![\w-])", parser.format_help())
    args = parser.parse_args(_minimal_args(name)[1:] + argv)
    assert getattr(args, dest) == value
    err = capsys.readouterr().err.strip().splitlines()
    flag = FLAGS[dest]
    assert err == [f"fpt-cosim: warning: {old} is deprecated and will be removed; use "
                   f"{flag.short + '/' if flag.short else ''}{flag.long}"]


def test_run_takes_o_and_reports_unknown_arguments_with_its_own_usage(tmp_path, capsys):
    args = build_parser().parse_args(["run", "-o", str(tmp_path)])
    assert getattr(args, "output.dir") == str(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["run", "-o", str(tmp_path), "--no-such-option"])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.startswith("usage: fpt-cosim run ")
    assert "fpt-cosim run: error: unrecognized arguments: --no-such-option" in err


#: The group of every command in the top-level help.
GROUPS = {
    "run": "run and inspect", "plot": "run and inspect", "inspect": "run and inspect",
    "warmup": "run and inspect", "identify": "identify", "reproduce": "studies",
    "sweep": "studies", "plot-sweep": "studies", "export-controller": "exports",
    "export-ssp": "exports", "build-plant": "exports",
}


def test_the_top_level_help_lists_every_command_once_in_its_group():
    assert [title for title, _ in COMMAND_GROUPS] == ["run and inspect", "identify", "studies",
                                                      "exports"]
    listed, group = [], None
    for line in build_parser().format_help().splitlines():
        if line.endswith(":") and not line.startswith(" "):
            group = line[:-1]
        elif line.startswith("  ") and not line.startswith("   ") and group in GROUPS.values():
            listed.append((line.split()[0], group))
    assert sorted(listed) == sorted(GROUPS.items())
    assert sorted(GROUPS) == COMMANDS


def test_the_old_spellings_are_exactly_the_listed_ones():
    from cosim.cli._common import _DeprecatedAlias

    found = {(name, s) for name in COMMANDS for a in PARSERS[name]._actions
             if isinstance(a, _DeprecatedAlias) for s in a.option_strings}
    assert found == {(name, argv[0]) for name, argv, _, _ in LEGACY}
