"""The compiled master loop (cosim.compiled_loop) against the Python loop, on the real
compiled FMUs: the same run folder bit for bit (every column but the timing
columns controller_time and solve_time), the same status, message and partial
rows when the run fails, and the choice between the two loops."""

import csv
import dataclasses
import json

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.master import run
from cosim.scenario import load_scenario
from fpt_controller import VanDerPol, preset

SHORT = ["timing.t_end=0.2", "output.progress=off"]
TIMING = ("controller_time", "solve_time")
LIMITS = ("limits.u_min=-150", "limits.u_max=250", "limits.du_max=30000")


def _rows(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(rows[0]) if c not in TIMING]
    return [[r[i] for i in keep] for r in rows]


def both(tmp_path, *overrides):
    """The runs of the Python and of the compiled loop with ``overrides``."""
    out = {}
    for loop in ("python", "compiled"):
        s = load_scenario(None, SHORT + list(overrides) + [f"master.loop={loop}"])
        out[loop] = run(s, out_dir=tmp_path / loop)
    assert out["python"].loop == "python" and out["compiled"].loop == "compiled"
    return out["python"], out["compiled"]


def assert_same_folder(tmp_path):
    """steps.csv and horizons.csv equal as text but for the timing columns, the
    detail arrays equal, run.json's status and message equal."""
    a, b = tmp_path / "python", tmp_path / "compiled"
    for name in ("steps.csv", "horizons.csv"):
        ra, rb = _rows(a / name), _rows(b / name)
        assert len(ra) == len(rb) and ra == rb, name
    da, db = np.load(a / "horizons_detail.npz"), np.load(b / "horizons_detail.npz")
    assert sorted(da.files) == sorted(db.files)
    for key in da.files:
        np.testing.assert_array_equal(da[key], db[key], err_msg=key)
    ma, mb = (json.loads((d / "run.json").read_text()) for d in (a, b))
    assert (ma["status"], ma["message"]) == (mb["status"], mb["message"])
    assert ma["master"]["loop"] == "python" and mb["master"]["loop"] == "compiled"


class OwnModel(VanDerPol):
    """A model of one's own ("module:Class"): the paper's approx set, in a class the
    compiled loop does not know."""

    def __init__(self):
        super().__init__(**dataclasses.asdict(preset("approx")))


CASES = {
    "fpt": (),
    "fpt-not-adaptive": ("tracker.adaptive=false",),
    "fpt-limits-tanh": LIMITS + ("tracker.deformation=tanh",),
    "newton-limits": ("horizon.solver=newton", "limits.u_min=-15", "limits.u_max=15",
                      "limits.du_max=200"),
    "newton-not-adaptive-measured": ("horizon.solver=newton", "tracker.adaptive=false",
                                     "horizon.start=measured", "horizon.replan_every=3",
                                     "horizon.warm_shift=2"),
    "estimated-velocity-and-acceleration": ('plant.map={u="u",x="x",v="",a=""}',),
    "projected-limits-measured": ("horizon.solver=projected", "limits.u_min=-15",
                                  "limits.u_max=15", "limits.du_max=200",
                                  "horizon.start=measured"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_same_run_in_both_loops(case, vdp_fmu, fmi_version, tmp_path):
    a, b = both(tmp_path, f"plant.fmu={vdp_fmu}", *CASES[case])
    assert a.status == b.status == "ok" and b.summary["n_steps"] == 200
    assert_same_folder(tmp_path)
    if "limits" in case:                     # the limits acted
        assert b.summary["saturated_steps"] > 0


def test_an_affine_model_of_the_family(tmp_path, build_fmu, fmi_version):
    f = build_fmu("duffing", fmi_version)
    model = '{f={x=-100.0,v=-0.4,"x^3"=-5.0},g={"1"=2.0}}'
    a, b = both(tmp_path, f"plant.fmu={f}", 'plant.map={u="F",x="pos",v="vel",a="acc"}',
                f"models.approx={model}")
    assert a.status == b.status == "ok"
    assert_same_folder(tmp_path)


@pytest.mark.parametrize("param, status", [("error_at", "fmu_error"), ("discard_at", "fmu_discard"),
                                           ("fatal_at", "fmu_fatal")])
def test_a_failing_fmu_fails_the_same_way(param, status, build_fmu, fmi_version, tmp_path):
    f = build_fmu("faulty", fmi_version)
    a, b = both(tmp_path, f"plant.fmu={f}", f"plant.parameters={{{param}=0.05}}",
                "models.approx=exact")      # faulty is eq. (9) with Table 1's exact parameters
    assert a.status == b.status == status and a.message == b.message
    assert "at t = 0.05 s" in b.message and b.summary["n_steps"] == 50
    assert_same_folder(tmp_path)


def test_a_diverging_horizon_is_reported_the_same_way(vdp_fmu, tmp_path):
    a, b = both(tmp_path, f"plant.fmu={vdp_fmu}", "fpt.a_opt=-0.5", "fpt.divergence_factor=1.5")
    assert a.status == b.status == "controller_diverged" and a.message == b.message
    assert b.summary["n_horizons"] == 1 and b.horizons["status"][0] == "diverged"
    assert_same_folder(tmp_path)


@pytest.mark.parametrize("step_rows", [None, 300])
def test_the_progress_callback_sees_the_same_steps(vdp_fmu, step_rows, monkeypatch):
    """Every 256 steps in both loops, also when full buffers end chunks between."""
    import cosim.results as results

    if step_rows:
        monkeypatch.setattr(results, "STEP_ROWS", step_rows)
    calls = {}
    for loop in ("python", "compiled"):
        seen = calls[loop] = []
        s = load_scenario(None, [f"plant.fmu={vdp_fmu}", "timing.t_end=1.1", f"master.loop={loop}"])
        run(s, progress=lambda k, n, seen=seen: seen.append((k, n)))
    assert calls["python"] == calls["compiled"] == [(0, 1100), (256, 1100), (512, 1100),
                                                    (768, 1100), (1024, 1100), (1100, 1100)]


def test_an_interrupt_between_chunks_keeps_what_was_recorded(vdp_fmu, tmp_path):
    """Ctrl-C reaches the compiled loop between two chunks, as here from the
    progress callback: the same status, message and rows as the Python loop."""
    def stop(k, n):
        if k >= 256:
            raise KeyboardInterrupt

    out = {}
    for loop in ("python", "compiled"):
        s = load_scenario(None, [f"plant.fmu={vdp_fmu}", "timing.t_end=0.6", f"master.loop={loop}"])
        out[loop] = run(s, progress=stop, out_dir=tmp_path / loop)
    a, b = out["python"], out["compiled"]
    assert a.status == b.status == "interrupted" and a.message == b.message
    assert b.summary["n_steps"] == 257
    assert_same_folder(tmp_path)


def test_auto_takes_the_compiled_loop_where_it_can(vdp_fmu, tmp_path):
    r = run(load_scenario(None, SHORT + [f"plant.fmu={vdp_fmu}"]), out_dir=tmp_path)
    assert r.ok and r.loop == "compiled" and r.loop_note == ""
    assert json.loads((tmp_path / "run.json").read_text())["master"] == {"loop": "compiled",
                                                                          "note": ""}


@pytest.mark.parametrize("overrides, why", [
    (("plant.kind=model",), "not an FMUPlant"),
    (("plant.interface=me",), "Model Exchange"),
    (("horizon.eigenvalues=true",), "eigenvalues"),
    ((f"models.approx={__name__}:OwnModel",), "not a VanDerPol or AffineModel"),
    (("disturbance.noise_x=1e-4",), "perturbs the loop"),
    (("disturbance.force_step=5",), "perturbs the loop"),
    (('output.variables=["k"]',), "output.variables records FMU variables"),
    (("master.realtime=50",), "master.realtime paces the steps"),
])
def test_auto_falls_back_to_the_python_loop_and_compiled_refuses(overrides, why, vdp_fmu,
                                                                  tmp_path):
    base = SHORT + ["timing.t_end=0.02", f"plant.fmu={vdp_fmu}", *overrides]
    r = run(load_scenario(None, base))
    assert r.ok and r.loop == "python" and why in r.loop_note
    with pytest.raises(UserError, match=f"master.loop = compiled, but .*{why}"):
        run(load_scenario(None, base + ["master.loop=compiled"]), out_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []      # a setup error writes nothing


def test_a_registered_solver_runs_in_the_python_loop(toy, vdp_fmu):
    r = run(load_scenario(None, SHORT + ["timing.t_end=0.02", f"plant.fmu={vdp_fmu}",
                                         "horizon.solver=toy"]))
    assert r.loop == "python" and "'toy' has no compiled path" in r.loop_note


def test_ctrl_c_stops_the_compiled_loop_within_a_chunk(vdp_fmu, tmp_path):
    """A real SIGINT, sent once the loop runs: the run ends "interrupted" with every
    step recorded so far on disk."""
    import os
    import signal
    import threading

    timer = []

    def start(k, n):
        if not timer:
            timer.append(threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)))
            timer[0].start()

    s = load_scenario(None, [f"plant.fmu={vdp_fmu}", "timing.t_end=30", "horizon.replan_every=1"])
    r = run(s, progress=start, out_dir=tmp_path)
    timer[0].join()
    assert r.loop == "compiled" and r.status == "interrupted"
    assert 0 < r.summary["n_steps"] < 30000
    assert len(_rows(tmp_path / "steps.csv")) == r.summary["n_steps"] + 1
    assert f"after {r.summary['n_steps']} steps" in r.message


def test_the_loop_flag_of_the_command_line(vdp_fmu, tmp_path):
    from cosim.cli import main

    for loop in ("python", "compiled"):
        code = main(["run", "--plant", str(vdp_fmu), "--t-end", "0.02", "--loop", loop,
                     "--no-plots", "--quiet", "--out", str(tmp_path / loop)])
        assert code == 0
        assert json.loads((tmp_path / loop / "run.json").read_text())["master"]["loop"] == loop
    code = main(["run", "--model-plant", "--t-end", "0.02", "--loop", "compiled", "--no-plots",
                 "--quiet", "--out", str(tmp_path / "refused")])
    assert code == 2


def test_an_integer_force_runs_in_the_python_loop(build_fmu, fmi_version, tmp_path):
    """msd_int's force is an FMI 2.0 Integer / FMI 3.0 Int32: set through the plant's
    typed accessors, in the Python loop."""
    f = build_fmu("msd_int", fmi_version)
    base = SHORT + ["timing.t_end=0.02", f"plant.fmu={f}", "plant.probe=false",
                    "models.approx=exact",  # a model named: the paper's default is refused
                    'plant.map={u="F_act",x="s",v="s_dot",a="s_ddot"}']
    r = run(load_scenario(None, base))
    assert r.ok and r.loop == "python" and "scalar Float64" in r.loop_note
    with pytest.raises(UserError, match="master.loop = compiled, but .*scalar Float64"):
        run(load_scenario(None, base + ["master.loop=compiled"]), out_dir=tmp_path)


#: Buffers far smaller than the runs: many flushes, at boundaries that fall
#: anywhere in a chunk of the compiled loop and inside a horizon.
SMALL_BUFFERS = {"STEP_ROWS": 97, "HORIZON_ROWS": 5}


@pytest.mark.parametrize("case", ["fpt", "newton-limits", "failing"])
def test_streamed_rows_are_the_rows_held_in_memory(case, vdp_fmu, build_fmu, tmp_path,
                                                   monkeypatch):
    """A run whose rows go out in many chunks (to the CSV files and the spool)
    writes the folder a run held in memory writes, in both loops, and its
    result's arrays (memory-mapped from the spool) are the same."""
    import cosim.results as results

    extra = {"fpt": (f"plant.fmu={vdp_fmu}", "timing.t_end=0.6"),
             "newton-limits": (f"plant.fmu={vdp_fmu}", "timing.t_end=0.6", *CASES[
                 "newton-limits"]),
             "failing": (f"plant.fmu={build_fmu('faulty', 2)}", "timing.t_end=0.6",
                         "plant.parameters={error_at=0.333}",
                         "models.approx=exact")}[case]   # named: the paper's default is refused
    held = both(tmp_path / "held", *extra)
    for name, rows in SMALL_BUFFERS.items():
        monkeypatch.setattr(results, name, rows)
    streamed = both(tmp_path / "streamed", *extra)
    for loop, a, b in zip(("python", "compiled"), held, streamed):
        assert (a.status, a.message) == (b.status, b.message)
        assert isinstance(b.steps["x"], np.memmap)        # from the spool
        for c in a.steps:
            if c != "controller_time":
                np.testing.assert_array_equal(a.steps[c], b.steps[c], err_msg=c)
        for c in a.detail:
            np.testing.assert_array_equal(a.detail[c], b.detail[c], err_msg=c)
        assert list(a.horizons["status"]) == list(b.horizons["status"])
        for name in ("steps.csv", "horizons.csv"):
            assert _rows(tmp_path / "held" / loop / name) == \
                _rows(tmp_path / "streamed" / loop / name), (loop, name)
        da = np.load(tmp_path / "held" / loop / "horizons_detail.npz")
        db = np.load(tmp_path / "streamed" / loop / "horizons_detail.npz")
        for key in da.files:
            np.testing.assert_array_equal(da[key], db[key], err_msg=key)
        assert not (tmp_path / "streamed" / loop / ".spool").exists()
    assert_same_folder(tmp_path / "streamed")
