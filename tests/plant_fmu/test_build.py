"""plant_fmu's build step: cache, errors, generated files, rebuild from sources, CLI."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

import plant_fmu
from conftest import TEST_MODELS
from cosim import cli
from plant_fmu import BuildError, modeltable

builder = sys.modules["plant_fmu.build"]  # the module (plant_fmu.build is the function)
MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture
def compile_spy(monkeypatch):
    """Counts real compilations (the compiler still runs)."""
    calls = []
    real = builder._compile

    def spy(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(builder, "_compile", spy)
    return calls


def test_rebuild_with_unchanged_sources_does_not_recompile(tmp_path, compile_spy):
    first = plant_fmu.build(2, tmp_path)
    assert len(compile_spy) == 1
    stamp = first.stat().st_mtime_ns
    again = plant_fmu.build(2, tmp_path)
    assert again == first and len(compile_spy) == 1
    assert first.stat().st_mtime_ns == stamp
    forced = plant_fmu.build(2, tmp_path, force=True)
    assert forced == first and len(compile_spy) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [first.name]  # no temp files left


def test_fmi_versions_are_cached_separately(tmp_path, compile_spy):
    assert plant_fmu.build(2, tmp_path) != plant_fmu.build(3, tmp_path)
    assert len(compile_spy) == 2


def test_a_changed_source_is_rebuilt(tmp_path, compile_spy):
    model = tmp_path / "duffing"
    shutil.copytree(MODELS / "duffing", model)
    first = plant_fmu.build_model(model, 2, tmp_path / "out")
    with open(model / "model.c", "a") as f:
        f.write("\n/* an edit */\n")
    second = plant_fmu.build_model(model, 2, tmp_path / "out")
    assert second != first and len(compile_spy) == 2
    assert plant_fmu.build_model(model, 2, tmp_path / "out") == second and len(compile_spy) == 2


def test_default_cache_dir_honours_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("FPT_COSIM_CACHE", str(tmp_path / "c"))
    assert plant_fmu.default_cache_dir() == tmp_path / "c"
    path = plant_fmu.build(3)
    assert path.parent == tmp_path / "c" and path.is_file()
    monkeypatch.delenv("FPT_COSIM_CACHE")
    assert plant_fmu.default_cache_dir() == Path.home() / ".cache" / "fpt-cosim"


def test_missing_compiler_is_one_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "no-such-compiler-anywhere")
    with pytest.raises(BuildError, match="No C compiler found") as exc:
        plant_fmu.build(2, tmp_path)
    assert "apt-get install gcc" in str(exc.value)
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))  # nothing on PATH at all
    with pytest.raises(BuildError, match="No C compiler found"):
        plant_fmu.build(2, tmp_path)


def test_unwritable_output_folder_is_a_build_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(BuildError, match="cannot write the FMU"):
        plant_fmu.build(2, blocker / "sub")


def test_compile_error_is_reported_with_the_compiler_output(tmp_path):
    model = tmp_path / "broken"
    shutil.copytree(MODELS / "msd_noacc", model)
    (model / "model.c").write_text('#include "model.h"\nthis is not C;\n')
    with pytest.raises(BuildError, match="compiling msd_noacc .* failed") as exc:
        plant_fmu.build_model(model, 2, tmp_path / "out")
    assert "model.c" in str(exc.value)


def test_bad_version_and_bad_table_raise_build_error(tmp_path):
    with pytest.raises(BuildError, match=r"one of \(2, 3\)"):
        plant_fmu.build(4, tmp_path)
    model = tmp_path / "dup"
    shutil.copytree(MODELS / "msd_noacc", model)
    text = (model / "variables.toml").read_text().replace("vr = 11", "vr = 10")
    (model / "variables.toml").write_text(text)
    with pytest.raises(BuildError, match="duplicate value references"):
        plant_fmu.build_model(model, 2, tmp_path / "out")
    (model / "variables.toml").write_text(text.replace("vr = 10\n", "vr = 1\n", 1))
    with pytest.raises(BuildError, match="vr must be"):
        plant_fmu.build_model(model, 2, tmp_path / "out")


def test_a_changed_parameter_set_is_rebuilt_with_its_start_values(tmp_path, compile_spy):
    model = tmp_path / "vanderpol"
    shutil.copytree(plant_fmu.VANDERPOL_DIR, model)
    first = plant_fmu.build_model(model, 2, tmp_path / "out")
    sets = model / "table1.toml"
    sets.write_text(sets.read_text().replace("k = 100.0", "k = 101.5", 1))
    second = plant_fmu.build_model(model, 2, tmp_path / "out")
    assert second != first and len(compile_spy) == 2
    starts = {v.name: v.start for v in read_model_description(str(second)).modelVariables}
    assert float(starts["k"]) == 101.5 and float(starts["m"]) == 1.0
    assert "sources/table1.toml" not in zipfile.ZipFile(second).namelist()  # data, not a source


@pytest.mark.parametrize("edit, match", [
    (lambda t, s: (t.replace('start = "exact"', 'start = "nope"'), s), "'nope' is not a set"),
    (lambda t, s: (t.replace('file = "table1.toml"', 'file = "missing.toml"'), s),
     "cannot read the parameter sets"),
    (lambda t, s: (t, s + "\n[extra]\nx = 1.0\n"), "'x' is not a Real parameter"),
    (lambda t, s: (t, s.replace("m = 1.0", 'm = "heavy"', 1)), "m must be a finite number"),
    (lambda t, s: (t.replace('unit = "kg"', 'start = 1.0\nunit = "kg"', 1), s),
     "start value comes from the parameter set"),
    (lambda t, s: (t.replace('start = "exact"', 'start = "exact"\nbogus = 1'), s),
     r"\[parameter_sets\] takes file"),
])
def test_bad_parameter_sets_are_table_errors(tmp_path, edit, match):
    model = tmp_path / "vanderpol"
    shutil.copytree(plant_fmu.VANDERPOL_DIR, model)
    table, sets = model / "variables.toml", model / "table1.toml"
    new_table, new_sets = edit(table.read_text(), sets.read_text())
    table.write_text(new_table)
    sets.write_text(new_sets)
    with pytest.raises(modeltable.TableError, match=match):
        modeltable.load_table(model)


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace("events = true\n", ""), r"needs \[model\] events = true"),
    (lambda t: t.replace('name = "z_floor"', 'name = "z_floor"\nstate = true'),
     "an event indicator is a continuous Real local or output"),
    (lambda t: t.replace("events = true", 'events = "yes"'), "events must be true or false"),
    (lambda t: t.replace("events = true", "event = true"), r"unknown \[model\] keys \['event'\]"),
])
def test_bad_event_declarations_are_table_errors(tmp_path, edit, match):
    model = tmp_path / "ball"
    shutil.copytree(MODELS / "bouncing_ball", model)
    table = model / "variables.toml"
    table.write_text(edit(table.read_text()))
    with pytest.raises(modeltable.TableError, match=match):
        modeltable.load_table(model)


@pytest.mark.parametrize("checks, match", [
    ('"step"', "checks must be a list of 'initialization', 'step'"),
    ('["step", "stop"]', r"not \['step', 'stop'\]"),
    ('["step", "step"]', "each at most once"),
])
def test_bad_checks_are_table_errors(tmp_path, checks, match):
    model = tmp_path / "msd"
    shutil.copytree(MODELS / "msd", model)
    table = model / "variables.toml"
    table.write_text(table.read_text().replace('checks = ["step"]', f"checks = {checks}"))
    with pytest.raises(modeltable.TableError, match=match):
        modeltable.load_table(model)


def test_the_glue_calls_the_checks_a_table_lists(fmu_paths):
    """msd checks its steps (its refusal of a non-finite state is tested with the
    models), faulty its initial point too; the van der Pol plant checks nothing."""
    def flags(model):
        header = _read(fmu_paths[model, 2], "sources/model_variables.h")
        return tuple(int(header.split(f"#define MODEL_CHECKS_{c} ")[1][0])
                     for c in ("INITIALIZATION", "STEP"))

    assert flags("msd") == (0, 1) and flags("faulty") == (1, 1)
    vdp = _read(fmu_paths["vanderpol", 2], "sources/model_variables.h")
    assert "#define MODEL_CHECKS_INITIALIZATION 0" in vdp and "#define MODEL_CHECKS_STEP 0" in vdp


@pytest.mark.parametrize("version", [2, 3])
def test_a_model_with_events_declares_its_indicators_and_model_exchange_only(fmu_paths, version):
    from fmpy.validation import validate_fmu

    fmu = fmu_paths["bouncing_ball", version]
    md = read_model_description(str(fmu))
    assert md.numberOfEventIndicators == 1
    assert md.modelExchange is not None and md.coSimulation is None
    header = _read(fmu, "sources/model_variables.h")
    assert "#define MODEL_N_EVENT_INDICATORS 1" in header and "#define MODEL_HAS_EVENTS 1" in header
    assert "z[0] = mv->z_floor;" in header
    assert validate_fmu(str(fmu)) == []
    plain = read_model_description(str(fmu_paths["msd", version]))
    assert plain.numberOfEventIndicators == 0 and plain.coSimulation is not None


@pytest.mark.parametrize("version", [2, 3])
def test_the_binary_refuses_co_simulation_for_a_model_with_events(unzipped, version):
    from fmpy import fmi2, fmi3

    u = unzipped["bouncing_ball", version]
    messages = []
    token = u.md.guid if version == 2 else u.md.instantiationToken
    cls = fmi2.FMU2Slave if version == 2 else fmi3.FMU3Slave
    fmu = cls(guid=token, unzipDirectory=u.dir, modelIdentifier="bouncing_ball",
              instanceName="cs")
    try:
        with pytest.raises(Exception, match="[Ff]ailed to instantiate"):
            if version == 2:
                fmu.instantiate(loggingOn=True, callbacks=None)
            else:
                fmu.instantiate(logMessage=lambda *a: messages.append(a[-1]))
        if version == 3:
            assert any(b"Model Exchange only" in m for m in messages)
    finally:
        fmu.freeLibrary()


# -- one table, generated files ------------------------------------------------


def _read(fmu: Path, name: str) -> str:
    with zipfile.ZipFile(fmu) as zf:
        return zf.read(name).decode()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", ["vanderpol", "duffing", "msd_noacc", "faulty", "msd", "pendulum",
                                   "firstorder", "feedthrough", "bouncing_ball"])
def test_header_and_model_description_come_from_one_table(fmu_paths, model, version):
    fmu = fmu_paths[model, version]
    md = read_model_description(str(fmu))
    header = _read(fmu, "sources/model_variables.h")
    table = modeltable.load_table(plant_fmu.VANDERPOL_DIR if model == "vanderpol" else MODELS / model)
    enum = {m[0]: int(m[1]) for m in re.findall(r"^\s+vr_(\w+) = (\d+),$", header, re.M)}
    xml = {modeltable.Variable(name=v.name, vr=0).c_name: v.valueReference for v in md.modelVariables}
    assert enum == xml == {v.c_name: v.vr for v in table.variables}
    starts = dict(re.findall(r"^\s+mv->(\w+) = ([^;]+);$", header, re.M))
    for v in md.modelVariables:
        if v.start is not None:
            c_name = modeltable.Variable(name=v.name, vr=0).c_name
            if v.type == "Boolean":
                assert int(starts[c_name]) == (v.start in ("true", "1", True))
            else:
                assert float(starts[c_name]) == float(v.start)
    token = md.guid if version == 2 else md.instantiationToken
    assert f'#define MODEL_TOKEN "{token}"' in header
    assert f"#define FMI_VERSION {version}" in header


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_holds_binary_and_complete_sources(fmu_paths, version):
    import fmpy

    fmu = fmu_paths["vanderpol", version]
    md = read_model_description(str(fmu))
    files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert files == [*modeltable.GLUE_SOURCES[version], "model.c"]
    assert f"fmi{version}_functions.c" in files  # the entry points of this version only
    assert not any(f.startswith(f"fmi{5 - version}") for f in files)
    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
    platform = fmpy.platform if version == 2 else fmpy.platform_tuple
    assert f"binaries/{platform}/vanderpol.so" in names or sys.platform != "linux"
    headers = {"sources/model.h", "sources/glue.h", "sources/model_variables.h"}
    assert {f"sources/{f}" for f in files} | headers <= names
    assert ("sources/buildDescription.xml" in names) == (version == 3)


def test_every_file_of_the_glue_goes_into_an_fmu():
    """No file in plant_fmu/sources is left out of the builds (nor listed without existing)."""
    on_disk = {p.name for p in builder.GLUE_DIR.iterdir() if p.suffix in (".c", ".h")}
    assert on_disk == {f for version in plant_fmu.FMI_VERSIONS for f in builder.GLUE_FILES[version]}
    shared = set(builder.GLUE_FILES[2]) & set(builder.GLUE_FILES[3])
    assert on_disk - shared == {"fmi2_functions.c", "fmi3_functions.c"}


@pytest.mark.parametrize("model", ["vanderpol", *TEST_MODELS])
@pytest.mark.parametrize("version", [2, 3])
def test_every_listed_source_is_in_the_fmu(fmu_paths, model, version):
    """The model (or build) description names files of sources/, as the build copied
    them (msd_int's "../msd/model.c" is sources/model.c)."""
    fmu = fmu_paths[model, version]
    files = read_model_description(str(fmu)).buildConfigurations[0].sourceFileSets[0].sourceFiles
    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
    assert files[:len(modeltable.GLUE_SOURCES[version])] == list(modeltable.GLUE_SOURCES[version])
    assert {f"sources/{f}" for f in files} <= names


@pytest.mark.parametrize("name, kind", [("glue_instance.c", "source"), ("sub/fmi3_functions.c", "source"),
                                        ("glue.h", "header"), ("model.h", "header"),
                                        ("model_variables.h", "header")])
def test_a_model_file_with_the_name_of_a_glue_file_is_a_table_error(tmp_path, name, kind):
    """It would replace the glue's file of that name in sources/ (headers are copied
    whether listed or not)."""
    model = tmp_path / "msd"
    shutil.copytree(MODELS / "msd", model)
    (model / name).parent.mkdir(exist_ok=True)
    (model / name).write_text("/* not the glue's */\n")
    if kind == "source":
        table = model / "variables.toml"
        table.write_text(table.read_text().replace('sources = ["model.c"]', f'sources = ["model.c", "{name}"]'))
    with pytest.raises(modeltable.TableError, match=f"{Path(name).name!r} is reserved for the glue"):
        modeltable.load_table(model)


@pytest.mark.parametrize("version", [2, 3])
def test_sources_in_the_fmu_rebuild_an_identical_binary(fmu_paths, tmp_path, version):
    """Compile only what the .fmu lists (plus the importer's FMI headers)."""
    fmu = fmu_paths["vanderpol", version]
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(tmp_path / "u")
    src = tmp_path / "u" / "sources"
    md = read_model_description(str(fmu))
    files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    lib = next((tmp_path / "u" / "binaries").rglob("vanderpol.*"))
    lib.unlink()
    cc = builder.find_compiler()
    subprocess.run(
        [*cc, *builder.CFLAGS, "-I", str(src), "-I", str(builder.fmi_header_dir()),
         *(str(src / f) for f in files), "-o", str(lib), "-lm"],
        check=True,
    )
    rebuilt = tmp_path / "rebuilt.fmu"
    builder._zip_tree(tmp_path / "u", rebuilt)
    a = simulate_fmu(str(fmu), stop_time=0.5, start_values={"u": 300.0})
    b = simulate_fmu(str(rebuilt), stop_time=0.5, start_values={"u": 300.0})
    np.testing.assert_array_equal(a["x"], b["x"])


@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_compile_rebuilds_the_binary(fmu_paths, tmp_path, version):
    """`fmpy compile` (CMake) turns the sources in the .fmu into a working binary."""
    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed, and `fmpy compile` needs it (pip install cmake)")
    fmu = tmp_path / "v.fmu"
    with zipfile.ZipFile(fmu_paths["vanderpol", version]) as zin, zipfile.ZipFile(fmu, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item))
    proc = subprocess.run([sys.executable, "-m", "fmpy", "compile", str(fmu)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert validate_fmu(str(fmu)) == []
    a = simulate_fmu(str(fmu_paths["vanderpol", version]), stop_time=0.5, start_values={"u": 300.0})
    b = simulate_fmu(str(fmu), stop_time=0.5, start_values={"u": 300.0})
    np.testing.assert_allclose(b["x"], a["x"], rtol=0, atol=1e-12)


# -- command line --------------------------------------------------------------


def test_cli_is_registered():
    assert "plant_fmu.cli" in cli.COMMAND_MODULES


@pytest.mark.parametrize("version", [2, 3])
def test_cli_build_plant_writes_the_named_file(monkeypatch, tmp_path, capsys, version):
    monkeypatch.setenv("FPT_COSIM_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "dist" / f"plant{version}.fmu"
    assert cli.main(["build-plant", "--fmi", str(version), "-o", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert validate_fmu(str(out)) == []
    assert read_model_description(str(out)).fmiVersion == f"{version}.0"


def test_cli_build_plant_into_a_folder_and_reports_errors(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("FPT_COSIM_CACHE", str(tmp_path / "cache"))
    assert cli.main(["build-plant", "-o", str(tmp_path / "here")]) == 0
    printed = Path(capsys.readouterr().out.strip())
    assert printed.parent == tmp_path / "here" and printed.suffix == ".fmu" and printed.is_file()
    monkeypatch.setenv("CC", "no-such-compiler-anywhere")
    assert cli.main(["build-plant", "--force"]) != 0
    err = capsys.readouterr().err
    assert err.startswith("fpt-cosim: error: No C compiler found") and err.count("\n") == 1


def test_user_doc_lists_every_variable_with_its_value_reference():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "plant.md").read_text()
    rows = dict(re.findall(r"^\| `([^`]+)` \| (\d+) \|", doc, re.M))
    table = modeltable.load_table(plant_fmu.VANDERPOL_DIR)
    assert rows == {v.name: str(v.vr) for v in table.variables}
