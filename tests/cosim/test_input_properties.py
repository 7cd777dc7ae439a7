"""Any text a user can give the parsers ends in a result or in one UserError
naming the problem, never in another exception (property-based, hypothesis);
and through every command: any output path (a file in the way, a path through
a file, a read-only place, odd names) and any bytes in any file argument end
in the work done or one message, never a traceback."""

import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.errors import UserError
from cosim.scenario import PAPER_SCENARIO, apply_overrides, load_scenario, parse_map, \
    scenario_from_dict
from cosim.sweep.spec import expand, grid_from_strings, parse_sweep_table

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
KEYS = st.sampled_from(["horizon.G", "fpt.a_opt", "tracker.adaptive", "plant.map.u",
                        "models.approx", "models.approx.k", "limits.u_max", "nominal.shape",
                        "timing.dt", "output.progress", "horizon.a_opt", "nope.x", "horizon"])
VALUES = st.one_of(st.text(max_size=20), st.integers(), st.floats(allow_nan=True),
                   st.booleans(), st.lists(st.integers(), max_size=3),
                   st.dictionaries(st.text(max_size=5), st.integers(), max_size=2))


def _user_error_or_result(fn, *args):
    try:
        return fn(*args)
    except UserError as exc:
        assert str(exc)                     # one message
        return None


@SETTINGS
@given(st.text(max_size=60))
def test_override_and_map_text(text):
    _user_error_or_result(lambda: apply_overrides(PAPER_SCENARIO, [text]))
    _user_error_or_result(parse_map, text)


@SETTINGS
@given(KEYS, VALUES)
def test_override_values_of_any_type(key, value):
    _user_error_or_result(apply_overrides, PAPER_SCENARIO, {key: value})


@SETTINGS
@given(st.dictionaries(st.sampled_from(["plant", "horizon", "fpt", "limits", "models", "x"]),
                       st.dictionaries(st.text(max_size=8), VALUES, max_size=3), max_size=3))
def test_scenario_tables(data):
    _user_error_or_result(scenario_from_dict, data)


@SETTINGS
@given(st.text(max_size=200))
def test_scenario_files(tmp_path_factory, text):
    f = tmp_path_factory.mktemp("s") / "s.toml"
    f.write_text(text)
    _user_error_or_result(load_scenario, f)


@SETTINGS
@given(st.lists(st.text(max_size=30), max_size=3))
def test_grid_flags(items):
    _user_error_or_result(grid_from_strings, items)


@SETTINGS
@given(st.text(max_size=200))
def test_sweep_tables(text):
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    spec = _user_error_or_result(parse_sweep_table, data.get("sweep", data))
    if spec is not None:
        _user_error_or_result(expand, spec)


@pytest.mark.parametrize("text", ["horizon.G=", "=3", "horizon.G=[1,2", 'plant.map={u=}',
                                  "limits.u_max=nan", "fpt.a_opt=inf"])
def test_examples_end_in_a_user_error(text):
    with pytest.raises(UserError):
        apply_overrides(PAPER_SCENARIO, [text])


@pytest.fixture(scope="module")
def fmu_bytes(build_fmu):
    return build_fmu("vanderpol", 2).read_bytes()


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0),
                                                          st.integers(1, 255)), max_size=4))
def test_truncated_or_corrupted_fmu_archives(fmu_bytes, tmp_path_factory, cut, flips):
    """A cut-off or damaged FMU file gives a UserError from inspect's reader and
    from the plant (it may also still be a working FMU), never another error."""
    from cosim.plants import FMUPlant, describe_fmu

    data = bytearray(fmu_bytes[: max(1, int(cut * len(fmu_bytes)))])
    for where, xor in flips:
        data[min(len(data) - 1, int(where * len(data)))] ^= xor
    f = tmp_path_factory.mktemp("bad") / "plant.fmu"
    f.write_bytes(bytes(data))
    _user_error_or_result(describe_fmu, f)
    plant = _user_error_or_result(FMUPlant, f)
    if plant is not None:
        plant.close()


# --- every command, through its command line -------------------------------------------

def _cli(argv, capsys) -> tuple[int, str]:
    """``fpt-cosim ARGV`` in this process: its exit code (argparse's usage
    errors as their SystemExit code) and stderr, which never holds a traceback
    and, for a failure, one error line."""
    from cosim.cli import main

    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:        # argparse refusing an argument: its usage and one line
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    if code:
        errors = [ln for ln in err.splitlines() if ": error:" in ln]
        assert len(errors) == 1, err
    return code, err


@pytest.fixture(scope="module")
def sources(tmp_path_factory, build_fmu):
    """What the commands read when their output is under test: a run folder, a
    sweep folder, the built-in plant FMU."""
    from cosim.cli import main

    root = tmp_path_factory.mktemp("sources")
    assert main(["run", "--model-plant", "--t-end", "0.01", "--no-plots", "--quiet",
                 "--out", str(root / "run")]) == 0
    assert main(["sweep", "--grid", "fpt.a_opt=-1e-2,-1e-3", "--set", "plant.kind=\"model\"",
                 "--set", "timing.t_end=0.01", "--jobs", "0", "--quiet", "--summary-only",
                 "--out", str(root / "sweep")]) == 0
    return {"run": root / "run", "sweep": root / "sweep", "fmu": build_fmu("vanderpol", 2)}


#: Each command that writes, with the arguments it needs besides -o OUT (where
#: a name that works makes it do all its work, the cheapest work it has).
WRITERS = {
    "run": lambda src: ["run", "--model-plant", "--t-end", "0.01", "--no-plots", "--quiet"],
    "plot": lambda src: ["plot", src["run"], "--quiet"],
    "sweep": lambda src: ["sweep", "--grid", "fpt.a_opt=-1e-2", "--set", "plant.kind=\"model\"",
                          "--set", "timing.t_end=0.01", "--jobs", "0", "--quiet",
                          "--summary-only"],
    "plot-sweep": lambda src: ["plot-sweep", src["sweep"], "--quiet"],
    "export-controller": lambda src: ["export-controller", "--quiet"],
    "export-ssp": lambda src: ["export-ssp", "--quiet"],
    "identify": lambda src: ["identify", src["fmu"], "--map", "u=u,x=x,v=v,a=a", "--duration",
                             "0.8", "--no-plots", "--quiet"],
    "reproduce": lambda src: ["reproduce", "--quick", "--quiet"],
}
#: The output paths no command can write: an existing file in the way of a
#: folder, a path through a file, a place nobody writes to, a parent that does not
#: exist (reproduce's own rule; the others make it).
BAD_PLACES = ("file", "through_a_file", "read_only")
ODD_NAMES = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="/"),
                    min_size=1, max_size=300)


def _place(kind: str, root) -> str:
    (root / "a_file").write_text("keep me")
    return {"file": root / "a_file", "through_a_file": root / "a_file" / "out",
            "read_only": "/sys/fpt-cosim-out"}[kind]


@settings(max_examples=12, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(command=st.sampled_from(sorted(WRITERS)), kind=st.sampled_from(BAD_PLACES))
def test_an_output_path_nothing_can_be_written_to_is_one_message(command, kind, sources,
                                                                 tmp_path_factory, capsys):
    """A file where a folder goes, a path through a file, a read-only place:
    one message and a non-zero exit before any work, the file left as it was
    (plot-sweep draws one image, which an existing file of its name gives way
    to)."""
    root = tmp_path_factory.mktemp("out")
    out = _place(kind, root)
    code, err = _cli([*WRITERS[command](sources), "--out", out], capsys)
    if command == "plot-sweep" and kind == "file":
        assert code == 0
        return
    assert code != 0, err
    assert (root / "a_file").read_text() == "keep me"


@settings(max_examples=40, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(command=st.sampled_from(sorted(set(WRITERS) - {"reproduce"})), name=ODD_NAMES)
def test_an_odd_output_name_is_written_or_one_message(command, name, sources, tmp_path_factory,
                                                      capsys):
    """Any name (spaces, newlines, NUL, non-ASCII, 300 characters, a leading dash
    or dot): the command writes it, or refuses it in one message."""
    root = tmp_path_factory.mktemp("odd")
    out = root / name
    code, err = _cli([*WRITERS[command](sources), f"--out={out}"], capsys)
    if code == 0 and "\x00" not in name:
        assert any(root.iterdir())


def test_reproduce_refuses_a_missing_parent(tmp_path, capsys):
    code, err = _cli(["reproduce", "--quick", "--out", tmp_path / "no" / "such" / "out"],
                     capsys)
    assert code == 2 and "does not exist" in err and not (tmp_path / "no").exists()


#: Each command's file arguments: (the arguments, with FILE where the file goes;
#: the file's name). A name ending in .toml is read as TOML.
READERS = {
    "run --config": (["run", "--config", "FILE", "--t-end", "0.01", "--no-plots"], "s.toml"),
    "run --plant": (["run", "--plant", "FILE", "--no-plots"], "p.fmu"),
    "run --ssp": (["run", "--ssp", "FILE", "--no-plots"], "s.ssp"),
    "run nominal.file": (["run", "--set", "nominal.file=\"FILE\"", "--model-plant",
                          "--t-end", "0.01", "--no-plots"], "n.csv"),
    "run models.approx": (["run", "--set", "models.approx=\"FILE\"", "--model-plant",
                           "--t-end", "0.01", "--no-plots"], "m.toml"),
    "sweep": (["sweep", "FILE", "--dry-run"], "w.toml"),
    "export-controller": (["export-controller", "--config", "FILE"], "c.toml"),
    "export-ssp --config": (["export-ssp", "--config", "FILE"], "c.toml"),
    "export-ssp --plant": (["export-ssp", "--plant", "FILE"], "p.fmu"),
    "export-ssp --controller": (["export-ssp", "--controller", "FILE"], "c.fmu"),
    "inspect": (["inspect", "FILE"], "p.fmu"),
    "identify": (["identify", "FILE", "--map", "u=u,x=x"], "p.fmu"),
    "plot run.json": (["plot", "DIR"], "run.json"),
    "plot steps.csv": (["plot", "DIR"], "steps.csv"),
    "plot horizons.csv": (["plot", "DIR"], "horizons.csv"),
    "plot horizons_detail.npz": (["plot", "DIR"], "horizons_detail.npz"),
    "plot-sweep summary.csv": (["plot-sweep", "DIR"], "summary.csv"),
    "plot-sweep sweep.json": (["plot-sweep", "DIR"], "sweep.json"),
}


def _valid_toml(data: bytes) -> bool:
    try:
        tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return False
    return True


@settings(max_examples=150, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(reader=st.sampled_from(sorted(READERS)), data=st.binary(max_size=3000))
def test_bytes_of_garbage_in_any_file_argument_are_one_message(reader, data, sources,
                                                               tmp_path_factory, capsys):
    """Whatever bytes a file argument holds (in a run or sweep folder: any one of
    its files), the command ends in one message, never a traceback."""
    import shutil

    from hypothesis import assume

    argv, name = READERS[reader]
    assume(not (name.endswith(".toml") and _valid_toml(data)))
    root = tmp_path_factory.mktemp("garbage")
    if argv[1] == "DIR":
        folder = root / "folder"
        shutil.copytree(sources["run" if argv[0] == "plot" else "sweep"], folder)
        (folder / name).write_bytes(data)
        argv = [a.replace("DIR", str(folder)) for a in argv]
    else:
        (root / name).write_bytes(data)
        argv = [a.replace("FILE", str(root / name)) for a in argv]
    _cli([*argv, *(["--out", root / "out"] if argv[0] not in ("inspect", "plot",
                                                             "plot-sweep") else [])], capsys)
