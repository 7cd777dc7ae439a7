"""The robustness cases expand to sweeps: every case, adaptivity on and off, each
case changing only what it names (the runs themselves: test_cases.py)."""

import math

import pytest

from cosim.reproduction import robustness
from cosim.reproduction.cases import wellposed_overrides


def test_cases_change_one_thing_each():
    full = robustness.cases(2.0)
    names = [c.name for c in full]
    assert len(names) == len(set(names))
    assert full[0].name == "nominal" and full[0].changes == {}
    model = [c for c in full if c.name.startswith("model ")]
    assert len(model) == 6 * len(robustness.MODEL_SCALES)       # m, k, b, d, c, e
    for c in model:
        ((key, value),) = c.changes.items()
        p, f = c.name.split()[1], float(c.name.split()[-1])
        assert key == f"models.approx.{p}"
        assert math.isclose(value, robustness._model_fields()[key] * f)
    step = next(c for c in full if c.name.startswith("step"))
    assert step.changes["disturbance.force_step_time"] == 0.4    # 20 % of 2 s
    assert len(robustness.cases(0.4, quick=True)) < len(full)


def test_sweeps_hold_every_case_with_and_without_adaptivity():
    sweeps = robustness.make_sweeps({**wellposed_overrides(80), "timing.t_end": 0.4}, 0.4)
    assert [name for name, _, _ in sweeps] == ["perturbations", "limits"]
    seen = []
    for name, sweep, names in sweeps:
        assert len(sweep.runs) == 2 * len(names)
        n = len(names)
        for run in sweep.runs:
            adaptive = run.overrides["tracker.adaptive"]
            assert adaptive == (run.index // n == 0)     # the order case_rows reads
            case = next(c for c in robustness.cases(0.4) if c.name == names[run.index % n])
            for key, value in case.changes.items():
                assert run.overrides[key] == value
            # limits only in the limits sweep: a finite "no limit" does not exist
            assert ("limits.u_max" in run.overrides) == (name == "limits")
        seen += names
        assert sweep.base.horizon.solver == "newton"
    assert sorted(seen) == sorted(c.name for c in robustness.cases(0.4))


def test_case_rows_name_each_summary_row():
    names = ["nominal", "noise 0.001"]
    summary = [{"index": i, "status": "ok", "rms_track_err": 0.1 * i, "rms_nominal_err": 1.0,
                "peak_force": "n/a"} for i in (3, 0, 2, 1)]
    rows = robustness.case_rows(summary, names)
    assert [(r["case"], r["adaptive"]) for r in rows] == [
        ("nominal", True), ("noise 0.001", True), ("nominal", False), ("noise 0.001", False)]
    assert math.isclose(rows[3]["rms_track_err"], 0.3)
    assert math.isnan(rows[0]["peak_force"])


def test_robustness_runs_on_a_dask_cluster_as_on_the_local_pool(tmp_path):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    base = {**wellposed_overrides(40), "timing.t_end": 0.03, "output.progress": "off",
            "output.plots": False}
    local = robustness.run_robustness(tmp_path / "local", base, 0.03, quick=True, workers=1)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        dask = robustness.run_robustness(tmp_path / "dask", base, 0.03, quick=True,
                                         scheduler=cluster.scheduler_address)
    assert len(local) == len(dask) == 2 * len(robustness.cases(0.03, quick=True))
    for a, b in zip(local, dask):
        assert (a["case"], a["adaptive"], a["status"]) == (b["case"], b["adaptive"], "ok")
        for key in ("rms_track_err", "rms_nominal_err", "peak_force"):
            assert a[key] == b[key], (a["case"], key)
