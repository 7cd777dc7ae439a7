"""Recording FMU variables besides the roles (output.variables, --output-variables)
into outputs.csv, and run.mat (output.format, --format), on real compiled test
FMUs: the recorded values against FMPy's own simulation of the same FMU with the
same input, array elements of typed3, names refused before the run, and run.mat
read back by scipy.io.loadmat against the CSV files."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from fmpy import simulate_fmu

from cosim.cli import main
from cosim.errors import UserError
from cosim.master import run
from cosim.results import _unique, load_run, mat_name
from cosim.scenario import load_scenario
from cosim.signals import HORIZON_COLUMNS, STEP_COLUMNS

DT = 1e-3
#: The feedthrough model (tests/models/feedthrough) driven through its state z;
#: y = z + D F_in (direct feedthrough) and the locals are recorded.
FEEDTHROUGH = ['plant.map={u="F_in",x="z",v="z_dot",a="z_ddot"}',
               'models.approx={ f = { x = -40.0, v = -2.0 }, g = { "1" = 0.6667 } }',
               "nominal.shape=sine", "nominal.amplitude=0.05", "nominal.period=0.2",
               "horizon.solver=newton", "horizon.start=measured", "timing.t_end=0.2",
               "output.progress=off"]
RECORDED = ["y", "der(z_dot)", "z_ddot", "k"]


def _columns(path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="", encoding="utf-8") as f:
        header = next(csv.reader(f))
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


@pytest.mark.parametrize("version", [2, 3])
def test_recorded_variables_match_fmpy_with_the_same_input(version, build_fmu, tmp_path):
    fmu = build_fmu("feedthrough", version)
    s = load_scenario(None, [f"plant.fmu={fmu}", *FEEDTHROUGH,
                             f"output.variables={json.dumps(RECORDED)}"])
    r = run(s, out_dir=tmp_path)
    assert r.ok and r.loop == "python"
    header, table = _columns(tmp_path / "outputs.csv")
    assert header == ["time", *RECORDED]
    steps = np.genfromtxt(tmp_path / "steps.csv", delimiter=",", names=True)
    n = len(steps)
    assert n == 200 and table.shape == (n, 1 + len(RECORDED))
    np.testing.assert_array_equal(table[:, 0], steps["time"])
    u = steps["u"]
    assert np.ptp(u) > 0.5 and np.ptp(table[:, 1]) > 0.01
    # FMPy's simulation of the same FMU, fed the recorded force as its input signal
    signal = np.array(list(zip(steps["time"], u)), dtype=[("time", float), ("F_in", float)])
    ref = simulate_fmu(str(fmu), start_time=0.0, stop_time=n * DT, step_size=DT,
                       output_interval=DT, input=signal, output=["z", *RECORDED])
    assert len(ref) == n + 1
    np.testing.assert_allclose(ref["z"][:n], steps["x"], rtol=1e-12, atol=1e-15)
    for name in RECORDED:
        np.testing.assert_allclose(table[1:, 1 + RECORDED.index(name)], ref[name][1:n],
                                   rtol=1e-12, atol=1e-15, err_msg=name)
    # y's feedthrough shows: at t_k it carries the force of the step to t_k
    D = 0.01
    np.testing.assert_allclose(table[1:, 1], steps["x"][1:] + D * u[:-1], rtol=1e-9, atol=1e-12)
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["outputs"] == {"file": "outputs.csv",
                               "units": {"y": "m", "der(z_dot)": "m/s2", "z_ddot": "m/s2",
                                         "k": "N/m"}}
    data = load_run(tmp_path)
    assert list(data.outputs) == ["time", *RECORDED]
    np.testing.assert_array_equal(data.outputs["y"], table[:, 1])
    np.testing.assert_array_equal(r.outputs["y"], table[:, 1])


def test_array_elements_and_float32_variables_are_recorded(typed3_fmu, tmp_path):
    """typed3: pos[i] = gains[i] x and table[i,j] = i gains[j] x with gains 1 2 3,
    so pos[2] is 2 x and table[2,3] is 6 x; a name with a comma is quoted in the
    CSV header and read back whole."""
    out = tmp_path / "run"
    rc = main(["run", "--plant", str(typed3_fmu), "--map", "u=F,x=pos[1],v=vel32,a=acc",
               "--set", 'models.approx={ f = { x = -100.0, v = -2.0 }, g = { "1" = 1.0 } }',
               "--set", "nominal.shape=sine", "--set", "nominal.amplitude=0.05",
               "--set", "nominal.period=0.2", "--solver", "newton", "--start", "measured",
               "--t-end", "0.1", "--no-plots",
               "--output-variables", "pos[2], table[2,3],pos32", "--out", str(out), "--quiet"])
    assert rc == 0
    data = load_run(out)
    assert list(data.outputs) == ["time", "pos[2]", "table[2,3]", "pos32"]
    x = data.steps["x"]
    assert np.ptp(x) > 5e-4
    np.testing.assert_allclose(data.outputs["pos[2]"], 2 * x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(data.outputs["table[2,3]"], 6 * x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(data.outputs["pos32"], x, rtol=1e-6, atol=1e-9)  # Float32
    assert data.meta["outputs"]["units"]["pos[2]"] == "m"


@pytest.mark.parametrize("names, needle", [
    ("yy,z", "'yy': the FMU has no variable 'yy' (near names: y)"),
    ("zdot", "near names: z_dot"),
    ("y,y", "'y' named more than once"),
    ("y[2]", "'y[2]': 'y' is a scalar, not an array"),
])
def test_a_name_the_fmu_lacks_is_refused_before_the_run(names, needle, build_fmu, tmp_path,
                                                        capsys):
    out = tmp_path / "run"
    rc = main(["run", "--plant", str(build_fmu("feedthrough", 2)), "--map",
               "u=F_in,x=z,v=z_dot,a=z_ddot", "--t-end", "0.01", "--no-plots",
               "--output-variables", names, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and "Traceback" not in err
    assert err.count("\n") == 1
    assert not out.exists()      # refused in the setup: nothing is written


def test_an_array_element_out_of_range_is_refused(typed3_fmu):
    with pytest.raises(UserError, match=r"no such element of 'pos', an array of shape \(3,\)"):
        run(load_scenario(None, [f"plant.fmu={typed3_fmu}", 'plant.map={u="F",x="pos[1]"}',
                                 'output.variables=["pos[4]"]', "timing.t_end=0.01"]))


def test_a_model_plant_is_refused(tmp_path):
    with pytest.raises(UserError, match=r"output.variables records variables of an FMU, which "
                       r"this run's plant \(ModelPlant\) does not offer"):
        run(load_scenario(None, ["plant.kind=model", 'output.variables=["k"]',
                                 "timing.t_end=0.01"]), out_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []        # refused in the setup: nothing written


def test_an_isolated_plant_records_the_same_values(build_fmu, tmp_path):
    """plant.isolate: the values come back from the child process with each step."""
    fmu = build_fmu("feedthrough", 2)
    base = [f"plant.fmu={fmu}", *FEEDTHROUGH, "timing.t_end=0.05",
            f"output.variables={json.dumps(RECORDED)}"]
    here = run(load_scenario(None, base), out_dir=tmp_path / "here")
    there = run(load_scenario(None, base + ["plant.isolate=true"]), out_dir=tmp_path / "there")
    assert here.ok and there.ok and there.fmu["isolated"]
    assert list(there.outputs) == ["time", *RECORDED]
    for name in RECORDED:
        np.testing.assert_array_equal(there.outputs[name], here.outputs[name], err_msg=name)
    assert np.ptp(there.outputs["y"]) > 0
    with pytest.raises(UserError, match="the FMU has no variable 'yy'"):
        run(load_scenario(None, base[:-1] + ['output.variables=["yy"]', "plant.isolate=true"]))


def test_run_mat_holds_the_columns_of_the_csv_files(build_fmu, tmp_path):
    from scipy.io import loadmat

    fmu = build_fmu("feedthrough", 2)
    s = load_scenario(None, [f"plant.fmu={fmu}", *FEEDTHROUGH, "timing.t_end=0.05",
                             'output.variables=["y", "der(z_dot)"]', "output.format=both"])
    assert run(s, out_dir=tmp_path).ok
    data = load_run(tmp_path)
    mat = loadmat(tmp_path / "run.mat", simplify_cells=True)
    for c in STEP_COLUMNS:
        np.testing.assert_array_equal(np.atleast_1d(mat[c]), data.steps[c], err_msg=c)
    for c in HORIZON_COLUMNS:
        if c == "status":
            assert list(mat[c]) == list(data.horizons[c])
        else:
            np.testing.assert_array_equal(np.atleast_1d(mat[c]), data.horizons[c], err_msg=c)
    assert mat["units"]["x"] == "m" and mat["units"]["u"] == "N" and mat["units"]["time"] == "s"
    assert list(mat["output_names"]) == ["y", "der(z_dot)"]
    assert sorted(mat["outputs"]) == ["der_z_dot_", "y"]
    np.testing.assert_array_equal(mat["outputs"]["der_z_dot_"], data.outputs["der(z_dot)"])
    np.testing.assert_array_equal(mat["outputs"]["y"], data.outputs["y"])
    assert mat["output_units"] == {"y": "m", "der_z_dot_": "m/s2"}


def test_format_csv_writes_no_mat_and_removes_an_old_one(tmp_path):
    base = ["plant.kind=model", "timing.t_end=0.01", "output.progress=off"]
    run(load_scenario(None, base + ["output.format=mat"]), out_dir=tmp_path)
    assert (tmp_path / "run.mat").is_file() and not (tmp_path / "outputs.csv").exists()
    run(load_scenario(None, base), out_dir=tmp_path)
    assert not (tmp_path / "run.mat").exists() and (tmp_path / "steps.csv").is_file()


def test_format_mat_writes_run_mat_in_place_of_the_csv_files_and_reads_back(build_fmu,
                                                                            tmp_path):
    """"both" writes the CSV files and run.mat; load_run of the same folder with the
    CSV files gone reads run.mat and gives the same columns. "mat" writes no CSV
    file (and removes those of an earlier run), and plot draws from run.mat."""
    both = tmp_path / "both"
    args = ["run", "--plant", str(build_fmu("feedthrough", 2)), "--no-plots", "--quiet",
            "--output-variables", "y,der(z_dot)"]
    scenario = [a for a in FEEDTHROUGH if not a.startswith("output.")]
    sets = [x for s in scenario for x in ("--set", s)]
    assert main(args + sets + ["--format", "both", "--out", str(both)]) == 0
    from_csv = load_run(both)
    for name in ("steps.csv", "horizons.csv", "outputs.csv"):
        (both / name).unlink()
    from_mat = load_run(both)
    for c in STEP_COLUMNS:
        np.testing.assert_array_equal(from_mat.steps[c], from_csv.steps[c], err_msg=c)
    for c in HORIZON_COLUMNS:
        np.testing.assert_array_equal(from_mat.horizons[c], from_csv.horizons[c], err_msg=c)
    assert list(from_mat.outputs) == list(from_csv.outputs) == ["time", "y", "der(z_dot)"]
    for c in from_csv.outputs:
        np.testing.assert_array_equal(from_mat.outputs[c], from_csv.outputs[c], err_msg=c)

    mat = tmp_path / "mat"
    assert main(args + sets + ["--format", "csv", "--out", str(mat)]) == 0
    assert main(args + sets + ["--format", "mat", "--out", str(mat)]) == 0
    assert sorted(p.name for p in mat.iterdir() if p.suffix in (".csv", ".mat")) == ["run.mat"]
    assert len(load_run(mat).steps["time"]) == len(from_csv.steps["time"])
    assert main(["plot", str(mat)]) == 0
    assert (mat / "fig2_trajectories.png").is_file()


@pytest.mark.parametrize("name, field", [("pos[2]", "pos_2_"), ("der(z)", "der_z_"),
                                         ("a.b", "a_b"), ("2x", "v2x"), ("_x", "v_x")])
def test_mat_names(name, field):
    assert mat_name(name) == field


def test_a_run_that_fails_keeps_the_rows_recorded_so_far(build_fmu, tmp_path, capsys):
    """faulty's doStep returns Error at t = 0.02 s: outputs.csv has a row for
    every row of steps.csv, as far as the run got."""
    out = tmp_path / "run"
    rc = main(["run", "--plant", str(build_fmu("faulty", 2)), "--param", "error_at=0.02",
               "--set", "models.approx=exact",      # faulty is eq. (9), Table 1 exact
               "--t-end", "0.05", "--no-plots", "--output-variables", "a,der(x)",
               "--format", "mat", "--out", str(out), "--quiet"])
    assert rc == 3 and "Traceback" not in capsys.readouterr().err
    data = load_run(out)
    assert data.meta["status"] == "fmu_error"
    n = len(data.steps["time"])
    assert 0 < n < 50 and len(data.outputs["a"]) == n
    np.testing.assert_array_equal(data.outputs["time"], data.steps["time"])
    np.testing.assert_array_equal(data.outputs["der(x)"][1:], data.steps["xd"][1:])
    from scipy.io import loadmat

    assert loadmat(out / "run.mat", simplify_cells=True)["outputs"]["der_x_"].size == n


def test_mat_field_names_are_unique_and_at_most_63_characters():
    long = "x" * 70
    assert _unique(["a_b", "a_b", "a_b", long, long]) == \
        ["a_b", "a_b_2", "a_b_3", "x" * 63, "x" * 61 + "_2"]


def test_a_mapped_role_the_fmu_lacks_names_the_near_names_too(build_fmu):
    """plant.map and output.variables share one lookup."""
    from cosim.plants import FMUPlant

    with pytest.raises(UserError, match=r"x=zz: the FMU has no variable 'zz' \(near names: z"):
        FMUPlant(build_fmu("feedthrough", 2), {"u": "F_in", "x": "zz"})
