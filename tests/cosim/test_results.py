"""The recorder and the run folder: columns, round trips, partial runs."""

import json
import math

import fmpy.util
import numpy as np
import pandas as pd
import pytest

from cosim.master import run
from cosim.results import HORIZON_COLUMNS, STEP_COLUMNS, Recorder, load_run, write_run
from cosim.scenario import load_scenario

CONTRACT_STEPS = ["time", "x_nom", "x_opt", "xd_opt", "xdd_opt", "x", "xd", "xdd", "xdd_des",
                  "r", "u", "controller_time"]
CONTRACT_SUMMARY = [
    "rms_track_err", "max_track_err", "rms_plan_err", "max_plan_err", "rms_nominal_err",
    "peak_force", "peak_planned_u", "peak_lambda", "grad_norm_first_h1", "grad_norm_last_h1",
    "grad_norm_first_median", "grad_norm_last_median", "residual_max", "eig_min_min",
    "eig_max_max", "solve_time_median", "controller_time_median", "controller_time_p99",
    "controller_time_max", "deadline_misses", "real_time_factor", "wall_time", "n_steps",
    "n_horizons"]


@pytest.fixture(scope="module")
def model_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    s = load_scenario(None, ["plant.kind=model", "timing.t_end=0.1", "horizon.eigenvalues=true"])
    return run(s, out_dir=out, progress=False), out


def test_columns_are_the_contract(model_run):
    assert list(STEP_COLUMNS[:len(CONTRACT_STEPS)]) == CONTRACT_STEPS
    result, out = model_run
    header = (out / "steps.csv").read_text().splitlines()[0].split(",")
    assert header[:len(CONTRACT_STEPS)] == CONTRACT_STEPS
    assert (out / "horizons.csv").read_text().splitlines()[0].split(",") == list(HORIZON_COLUMNS)


def test_steps_csv_round_trips_through_fmpy_and_pandas(model_run):
    result, out = model_run
    traj = fmpy.util.read_csv(out / "steps.csv")
    df = pd.read_csv(out / "steps.csv")
    assert traj.dtype.names[0] == "time" and list(df.columns) == list(STEP_COLUMNS)
    assert len(traj) == len(df) == result.summary["n_steps"] == 100
    for c in STEP_COLUMNS:
        np.testing.assert_array_equal(traj[c], result.steps[c])  # %.17g: exact
        np.testing.assert_array_equal(df[c].to_numpy(), result.steps[c])
    np.testing.assert_allclose(np.diff(df["time"]), 1e-3, rtol=1e-9)
    assert df["time"].iloc[0] == 0.0 and df["time"].iloc[-1] == pytest.approx(0.099, abs=1e-15)


def test_horizons_csv_is_read_by_fmpy_and_pandas_with_the_status_as_its_code(model_run):
    from fpt_controller import STATUSES

    result, out = model_run
    traj = fmpy.util.read_csv(out / "horizons.csv")
    df = pd.read_csv(out / "horizons.csv")
    assert list(traj.dtype.names) == list(df.columns) == list(HORIZON_COLUMNS)
    legend = json.loads((out / "run.json").read_text())["horizon_status_codes"]
    assert legend == {str(i): name for i, name in enumerate(STATUSES)}
    names = [legend[str(int(c))] for c in traj["status"]]
    assert names == [legend[str(c)] for c in df["status"]] == list(result.horizons["status"])
    for c in HORIZON_COLUMNS:
        if c != "status":
            np.testing.assert_array_equal(traj[c], result.horizons[c])
            np.testing.assert_array_equal(df[c].to_numpy(), result.horizons[c])


def test_a_status_outside_the_registry_takes_the_next_code(tmp_path):
    from fpt_controller import STATUSES
    from cosim.results import status_codes

    codes = status_codes(["max_iter", "stalled", "converged", "stalled"])
    assert codes == {**{name: i for i, name in enumerate(STATUSES)}, "stalled": len(STATUSES)}


def test_a_folder_with_status_names_still_reads(model_run, tmp_path):
    """horizons.csv as folders written before the status was a code hold it."""
    import shutil

    result, out = model_run
    old = tmp_path / "old"
    shutil.copytree(out, old)
    meta = json.loads((old / "run.json").read_text())
    legend = meta.pop("horizon_status_codes")
    (old / "run.json").write_text(json.dumps(meta))
    header, *rows = (old / "horizons.csv").read_text().splitlines()
    i = header.split(",").index("status")
    rows = [",".join(legend[c] if j == i else c for j, c in enumerate(r.split(",")))
            for r in rows]
    (old / "horizons.csv").write_text("\n".join([header, *rows]) + "\n")
    assert "max_iter" in (old / "horizons.csv").read_text()
    assert list(load_run(old).horizons["status"]) == list(result.horizons["status"])


def test_load_run_and_meta(model_run):
    result, out = model_run
    data = load_run(out)
    assert set(CONTRACT_SUMMARY) <= set(data.summary)
    meta = json.loads((out / "run.json").read_text())
    assert {"scenario", "status", "message", "fmu", "versions", "summary"} <= set(meta)
    assert meta["status"] == "ok" and meta["scenario"]["timing"]["t_end"] == 0.1
    assert {"path", "guid", "fmi_version"} <= set(meta["fmu"])
    assert data.horizons["status"].dtype.kind == "U"
    n_h = result.summary["n_horizons"]
    assert n_h == 13 and data.horizons["index"].tolist() == list(range(n_h))
    assert data.detail["u"].shape == (n_h, 8) and data.detail["lambda_"].shape == (n_h, 8)
    assert data.detail["x_plan"].shape == (n_h, 10)
    assert data.detail["grad_norm"].shape == (n_h, 101)
    assert np.isfinite(data.horizons["eig_min"]).all()  # asked for
    assert np.isfinite(data.detail["eig_max"][:, :100]).all()
    np.testing.assert_array_equal(data.steps["x"], result.steps["x"])
    assert (out / "scenario.toml").is_file()
    assert load_scenario(out / "scenario.toml") == result.scenario


def test_partial_recorder_writes_only_recorded_rows(tmp_path):
    rec = Recorder(n_steps=10, n_horizons=2, G=10, history_length=6)
    for k in range(3):
        rec.step(tuple(float(k) for _ in STEP_COLUMNS))
    write_run(tmp_path, rec, {"status": "interrupted", "summary": {}})
    data = load_run(tmp_path)
    assert data.steps["time"].tolist() == [0.0, 1.0, 2.0]
    assert data.horizons["index"].size == 0 and data.detail["u"].shape == (0, 8)
    # nothing recorded at all still gives readable files
    write_run(tmp_path / "empty", Recorder(5, 1, 10, 6), {"status": "setup_error"})
    empty = load_run(tmp_path / "empty")
    assert empty.steps["time"].size == 0 and list(empty.steps) == list(STEP_COLUMNS)
    assert len(pd.read_csv(tmp_path / "empty" / "steps.csv")) == 0


def test_nan_survives(tmp_path):
    rec = Recorder(2, 1, 10, 6)
    rec.step(tuple(math.nan if c == "xdd" else 0.0 for c in STEP_COLUMNS))
    write_run(tmp_path, rec, {"summary": {"x": math.nan}})
    assert math.isnan(load_run(tmp_path).steps["xdd"][0])
    assert math.isnan(pd.read_csv(tmp_path / "steps.csv")["xdd"][0])


def test_run_json_is_strict_json_with_null_for_unavailable_values(tmp_path):
    s = load_scenario(None, ["plant.kind=model", "timing.t_end=0.02"])  # no eigenvalues
    result = run(s, out_dir=tmp_path, progress=False)
    assert math.isnan(result.summary["eig_min_min"])

    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    meta = json.loads((tmp_path / "run.json").read_text(), parse_constant=refuse)
    assert meta["summary"]["eig_min_min"] is None
    assert math.isnan(load_run(tmp_path).summary["eig_min_min"])  # NaN again when read back


def test_write_meta_writes_strict_json_also_for_the_sweep_workers_failures(tmp_path):
    from pathlib import Path

    from cosim.results import write_meta
    from cosim.scenario import PAPER_SCENARIO, scenario_to_dict
    from cosim.sweep.worker import RunTask, _write_failure_meta

    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    path = write_meta(tmp_path, {"summary": {"a": math.nan, "b": -math.inf, "c": np.float64(2.5)},
                                 "fmu": {"path": Path("/x/plant.fmu")}})
    meta = json.loads(path.read_text(), parse_constant=refuse)
    assert meta == {"summary": {"a": None, "b": None, "c": 2.5}, "fmu": {"path": "/x/plant.fmu"}}
    task = RunTask("r0", 0, {}, PAPER_SCENARIO, None, fmu_source="plant.fmu")
    _write_failure_meta(tmp_path, task, "error", "RuntimeError: boom")
    meta = json.loads((tmp_path / "run.json").read_text(), parse_constant=refuse)
    assert meta["status"] == "error" and meta["message"] == "RuntimeError: boom"
    # strict JSON: the scenario's infinite force limits (no limit) are null too
    from cosim.results import _strict
    assert meta["scenario"] == json.loads(json.dumps(_strict(scenario_to_dict(PAPER_SCENARIO))))
    assert meta["scenario"]["limits"]["u_max"] is None
    assert meta["fmu"] == {"path": "plant.fmu"} and meta["summary"] == {}


def test_the_marker_a_run_writes_first_says_running_on_one_line_until_the_end(tmp_path):
    """run.json says "running" (with the scenario, strict JSON, on one line) while
    the run goes; the run's end replaces it with the indented final one."""
    from cosim.results import RUNNING
    from cosim.scenario import scenario_to_dict

    s = load_scenario(None, ["plant.kind=model", "timing.t_end=0.05"])
    seen = []

    def during(k, n):  # the progress callback runs inside the loop
        seen.append((tmp_path / "run.json").read_text())

    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    result = run(s, out_dir=tmp_path, progress=during)
    assert seen and len(seen[0].splitlines()) == 1
    marker = json.loads(seen[0], parse_constant=refuse)
    assert marker["status"] == RUNNING and marker["message"] == "started"
    assert marker["scenario"] == json.loads(json.dumps(scenario_to_dict(s)).replace(
        "-Infinity", "null").replace("Infinity", "null"))
    final = (tmp_path / "run.json").read_text()
    assert result.status == "ok" and json.loads(final)["status"] == "ok"
    assert len(final.splitlines()) > 1 and final.startswith('{\n  "scenario"')
    assert load_run(tmp_path).meta["status"] == "ok"


def test_steps_csv_has_the_text_np_savetxt_writes(tmp_path):
    """The block-wise formatter writes what np.savetxt(fmt="%.17g") writes, to
    the byte, for every kind of float (and more rows than one block)."""
    import io

    from cosim.results import _CSV_BLOCK, _write_columns

    rng = np.random.default_rng(3)
    n = 2 * _CSV_BLOCK + 7
    special = [math.nan, math.inf, -math.inf, -0.0, 0.0, 5e-324, 1.7976931348623157e308,
               1.0, 300.0, 0.1, 1 / 3]
    cols = {"time": np.arange(n) * 1e-3, "x": rng.standard_normal(n) * 10.0 ** rng.integers(
        -300, 300, n), "u": np.resize(np.array(special), n), "horizon": np.arange(n) // 8}
    ours = io.StringIO()
    _write_columns(ours, cols)
    ref = io.StringIO()
    ref.write("time,x,u,horizon\n")
    np.savetxt(ref, np.column_stack([cols[c] for c in cols]), delimiter=",", fmt="%.17g")
    assert ours.getvalue() == ref.getvalue()
    empty = io.StringIO()
    _write_columns(empty, {c: v[:0] for c, v in cols.items()})
    assert empty.getvalue() == "time,x,u,horizon\n"


def test_horizons_csv_cells_are_repr_of_floats_and_integers(model_run):
    """horizons.csv as the cell-by-cell rule says: status as its code, index and
    iterations as integers, every other cell repr(float)."""
    from cosim.results import status_codes

    result, out = model_run
    hz = result.horizons
    codes = status_codes()
    lines = (out / "horizons.csv").read_text().splitlines()
    assert lines[0] == ",".join(HORIZON_COLUMNS) and len(lines) == len(hz["status"]) + 1
    for i, line in enumerate(lines[1:]):
        expected = []
        for c in HORIZON_COLUMNS:
            v = hz[c][i]
            if c == "status":
                expected.append(str(codes[v]))
            elif c in ("index", "iterations"):
                expected.append(str(int(v)) if np.isfinite(v) else "nan")
            else:
                expected.append(repr(float(v)))
        assert line == ",".join(expected)


def test_a_run_longer_than_the_buffers_streams_them_and_reads_back(tmp_path, monkeypatch):
    """Buffers of 50 steps and 3 horizons: the folder equals the one of a run
    held in memory, CSV files, npz and run.mat; load_run reads it back."""
    import cosim.results as results
    from scipy.io import loadmat

    s = load_scenario(None, ["plant.kind=model", "timing.t_end=0.4", "horizon.eigenvalues=true",
                             "output.format=both"])
    held = run(s, out_dir=tmp_path / "held", progress=False)
    monkeypatch.setattr(results, "STEP_ROWS", 50)
    monkeypatch.setattr(results, "HORIZON_ROWS", 3)
    streamed = run(s, out_dir=tmp_path / "streamed", progress=False)
    a, b = load_run(tmp_path / "held"), load_run(tmp_path / "streamed")
    for c in STEP_COLUMNS:
        if c != "controller_time":
            np.testing.assert_array_equal(a.steps[c], b.steps[c], err_msg=c)
            np.testing.assert_array_equal(streamed.steps[c], b.steps[c], err_msg=c)
    for c in HORIZON_COLUMNS:
        if c != "solve_time":
            np.testing.assert_array_equal(a.horizons[c], b.horizons[c], err_msg=c)
    for key in a.detail:
        np.testing.assert_array_equal(a.detail[key], b.detail[key], err_msg=key)
    ma = loadmat(tmp_path / "held" / "run.mat", simplify_cells=True)
    mb = loadmat(tmp_path / "streamed" / "run.mat", simplify_cells=True)
    assert sorted(ma) == sorted(mb) and ma["units"] == mb["units"]
    assert list(ma["status"]) == list(mb["status"])
    np.testing.assert_array_equal(ma["x"], mb["x"])
    assert held.summary["n_horizons"] == streamed.summary["n_horizons"] == 50
    assert not (tmp_path / "streamed" / ".spool").exists()


def test_the_recorder_streams_into_a_spool_without_a_folder(monkeypatch):
    """A long run without a run folder keeps its rows in a temporary spool,
    removed when the run ends; its arrays stay readable (memory-mapped)."""
    import cosim.results as results

    monkeypatch.setattr(results, "STEP_ROWS", 16)
    s = load_scenario(None, ["plant.kind=model", "timing.t_end=0.1"])
    r = run(s, progress=False)
    assert isinstance(r.steps["x"], np.memmap) and r.steps["x"].shape == (100,)
    assert np.isfinite(r.steps["x"]).all() and r.summary["n_steps"] == 100


def test_a_file_array_reads_the_rows_it_was_given(tmp_path):
    from cosim.results import FileArray

    with open(tmp_path / "f", "w+b") as f:
        f.truncate(8 * 30)
        a = FileArray(f.fileno(), tmp_path / "f", 8 * 6, (4, 3))
        rows = np.arange(12.0).reshape(4, 3)
        a.write(1, rows[1:3])
        a.write(0, rows[:1])
        np.testing.assert_array_equal(a[0:3], rows[:3])
        np.testing.assert_array_equal(a.head(2)[0:10], rows[:2])
        np.testing.assert_array_equal(a.memmap()[:3], rows[:3])
        with pytest.raises(TypeError):
            a[::2]
