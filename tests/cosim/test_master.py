"""The master loop end to end, against the real compiled FMUs.

Measured on this machine (0.2 s of the paper scenario, FMU or ModelPlant, both
FMI versions giving the same numbers): with adaptivity on max |x - x_opt| =
6.7e-3 m (rms 2.5e-3 m); with it off max |x - x_opt| = 2.3 m (rms 0.98 m), the
plant running away from the plan. The tests assert < 0.01 m and > 0.5 m.
FMUPlant and ModelPlant trajectories agree to 1e-15 m (same RK4 scheme and
sub-step); the tests allow 1e-9 m.
"""

import json

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.master import run
from cosim.plants import FMUPlant, ModelPlant
from cosim.scenario import load_scenario

SHORT = ["timing.t_end=0.2", "output.progress=off"]


#: A van der Pol model named for a user FMU (the paper's default model is refused for
#: one, docs/identify.md): faulty's own, a stand-in for the others, whose control is not
#: what these tests check.
NAMED = "models.approx=exact"


def scenario(*overrides):
    return load_scenario(None, SHORT + list(overrides))


@pytest.fixture(scope="module")
def model_runs():
    return {ad: run(scenario("plant.kind=model", f"tracker.adaptive={ad}"))
            for ad in ("true", "false")}


def test_tracks_with_adaptivity_and_not_without(vdp_fmu, tmp_path, model_runs):
    on = run(scenario(f"plant.fmu={vdp_fmu}"), out_dir=tmp_path / "on")
    off = run(scenario(f"plant.fmu={vdp_fmu}", "tracker.adaptive=false"), out_dir=tmp_path / "off")
    assert on.status == off.status == "ok"
    assert on.summary["n_steps"] == 200 and on.summary["n_horizons"] == 25
    assert on.summary["max_track_err"] < 0.01
    assert off.summary["max_track_err"] > 0.5
    # the plan itself does not depend on the plant (chained horizons): same in both runs
    np.testing.assert_array_equal(on.steps["x_opt"], off.steps["x_opt"])
    # FMUPlant and ModelPlant: the same trajectories (same RK4 scheme and sub-step)
    for ad, r in (("true", on), ("false", off)):
        ref = model_runs[ad]
        for col in ("x", "xd", "x_opt"):
            np.testing.assert_allclose(r.steps[col], ref.steps[col], rtol=0, atol=1e-9)
    meta = json.loads((tmp_path / "on" / "run.json").read_text())
    assert meta["fmu"]["guid"] and meta["fmu"]["path"].endswith(".fmu")


def test_integer_clock_and_replan_rhythm():
    r = run(scenario("plant.kind=model", "timing.t_end=0.05", "horizon.replan_every=3"))
    t = r.steps["time"]
    np.testing.assert_array_equal(t, np.arange(50) * 1e-3)
    assert r.summary["n_horizons"] == 17  # ceil(50 / 3)
    np.testing.assert_array_equal(r.steps["horizon"], np.arange(50) // 3)
    np.testing.assert_allclose(r.horizons["t_start"], np.arange(17) * 3e-3)


def test_chained_plan_continues_the_previous_one():
    r = run(scenario("plant.kind=model", "timing.t_end=0.05"))
    xp = r.detail["x_plan"]
    # x_1, x_2 of each horizon are the previous plan's points at the new start
    np.testing.assert_array_equal(xp[1:, 0], xp[:-1, 8])
    np.testing.assert_array_equal(xp[1:, 1], xp[:-1, 9])


def test_measured_start_uses_the_plant_state():
    r = run(scenario("plant.kind=model", "timing.t_end=0.05", "horizon.start=measured"))
    xp, x, xd = r.detail["x_plan"], r.steps["x"], r.steps["xd"]
    np.testing.assert_allclose(xp[1:, 0], x[8::8][: len(xp) - 1])
    np.testing.assert_allclose(xp[1:, 1], (x + 1e-3 * xd)[8::8][: len(xp) - 1])


def test_replan_every_step_and_generator_fmu(vdp_fmu, fmi_version):
    r = run(scenario(f"plant.fmu={vdp_fmu}", "horizon.replan_every=1", "timing.t_end=0.03",
                     "nominal.generator=fmu", f"plant.fmi_version={fmi_version}"))
    ref = run(scenario("plant.kind=model", "horizon.replan_every=1", "timing.t_end=0.03"))
    assert r.status == "ok" and r.summary["n_horizons"] == 30
    # the generator FMU (RK4, 10 sub-steps) and the in-process generator (RK4, 4 sub-steps)
    np.testing.assert_allclose(r.steps["x_nom"], ref.steps["x_nom"], rtol=1e-9, atol=1e-12)


def test_model_exchange_interface(vdp_fmu, model_runs):
    r = run(scenario(f"plant.fmu={vdp_fmu}", "plant.interface=me", "plant.me_solver=rk4",
                     "plant.me_substeps=10"))
    assert r.status == "ok" and r.fmu["interface"] == "me"
    np.testing.assert_allclose(r.steps["x"], model_runs["true"].steps["x"], rtol=0, atol=1e-9)


def test_model_exchange_with_the_event_locating_integrator(vdp_fmu, model_runs):
    # the controlled run end to end on the ME interface with "dopri5": the plant's
    # trajectory stays within the local tolerance, rtol * max|x|, of the RK4 plant's
    r = run(scenario(f"plant.fmu={vdp_fmu}", "plant.interface=me", "plant.me_solver=dopri5",
                     "plant.me_rtol=1e-8", "plant.me_atol=1e-10"))
    ref = model_runs["true"]
    assert r.status == "ok" and r.fmu["interface"] == "me"
    assert r.summary["n_steps"] == ref.summary["n_steps"]
    scale = np.abs(ref.steps["x"]).max()
    np.testing.assert_allclose(r.steps["x"], ref.steps["x"], rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(r.steps["u"], ref.steps["u"], rtol=1e-6, atol=1e-6)


def test_swap_in_duffing_by_map_only(build_fmu, fmi_version, tmp_path):
    f = build_fmu("duffing", fmi_version)
    r = run(scenario(f"plant.fmu={f}", 'plant.map={u="F",x="pos",v="vel",a="acc"}', NAMED),
            out_dir=tmp_path)
    assert r.status == "ok" and r.summary["n_steps"] == 200
    assert r.fmu["mapping"] == {"u": "F", "x": "pos", "v": "vel", "a": "acc"}
    assert np.isfinite(r.steps["x"]).all() and np.abs(r.steps["x"]).max() > 0
    assert json.loads((tmp_path / "run.json").read_text())["fmu"]["model_name"] == "duffing"


def test_no_acceleration_output_uses_the_estimate(build_fmu, fmi_version):
    f = build_fmu("msd_noacc", fmi_version)
    r = run(scenario(f"plant.fmu={f}", 'plant.map={u="force_in",x="y",v="ydot"}', NAMED))
    assert r.status == "ok" and "a" not in r.fmu["mapping"]
    xd, xdd = r.steps["xd"], r.steps["xdd"]
    # xdd at step k is the mean acceleration of that step: (v_{k+1} - v_k) / dt
    np.testing.assert_allclose(xdd[:-1], np.diff(xd) / 1e-3, rtol=1e-9, atol=1e-9)
    assert np.abs(xdd).max() > 0


def test_given_plant_is_reset_not_closed():
    from fpt_controller import preset

    p = ModelPlant(preset("exact"))
    a = run(scenario("timing.t_end=0.02"), plant=p)
    b = run(scenario("timing.t_end=0.02"), plant=p)
    np.testing.assert_array_equal(a.steps["x"], b.steps["x"])


# --- failures: status, message, partial results ---------------------------------------------

def _meta(d):
    return json.loads((d / "run.json").read_text())


def test_fmu_fails_to_initialise(build_fmu, fmi_version, tmp_path):
    f = build_fmu("faulty", fmi_version)
    r = run(scenario(f"plant.fmu={f}", "plant.parameters={fail_init=true}"), out_dir=tmp_path)
    assert r.status == "fmu_init_failed" and r.exit_code != 0
    assert "failed to initialise" in r.message and "fail_init" in r.message
    m = _meta(tmp_path)
    assert m["status"] == "fmu_init_failed" and m["message"] == r.message
    assert m["summary"]["n_steps"] == 0 and (tmp_path / "steps.csv").is_file()


@pytest.mark.parametrize("param, status, word", [("error_at", "fmu_error", "Error"),
                                                  ("discard_at", "fmu_discard", "Discard")])
def test_fmu_error_or_discard_mid_run(build_fmu, fmi_version, tmp_path, param, status, word):
    f = build_fmu("faulty", fmi_version)
    r = run(scenario(f"plant.fmu={f}", f"plant.parameters={{{param}=0.05}}", NAMED),
            out_dir=tmp_path)
    assert r.status == status and f"returned {word} at t = 0.05 s" in r.message
    m = _meta(tmp_path)
    assert m["status"] == status and m["summary"]["n_steps"] == 50
    steps = np.loadtxt(tmp_path / "steps.csv", delimiter=",", skiprows=1)
    assert steps.shape[0] == 50 and np.isfinite(steps[:, :12]).all()


def test_controller_diverges(tmp_path):
    # |A_opt| far beyond the stability limit of the fixed-step iteration
    r = run(scenario("plant.kind=model", "fpt.a_opt=-1e3"), out_dir=tmp_path)
    assert r.status == "controller_diverged" and "diverged" in r.message
    assert _meta(tmp_path)["status"] == "controller_diverged"
    assert r.exit_code != 0


def test_plant_runaway_is_reported(tmp_path):
    # a deformation gain of the wrong sign drives the force, then the plant, to overflow
    r = run(scenario("plant.kind=model", "tracker.a_dc=5", "timing.t_end=0.5"), out_dir=tmp_path)
    assert r.status in ("plant_diverged", "controller_diverged")
    assert "not finite" in r.message
    m = _meta(tmp_path)
    assert m["status"] == r.status and 0 < m["summary"]["n_steps"] < 500


def test_a_setup_error_raises_and_changes_nothing_on_disk(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        run(scenario(f"plant.fmu={tmp_path / 'nope.fmu'}"), out_dir=tmp_path / "out")
    assert not (tmp_path / "out").exists()
    earlier = tmp_path / "earlier"
    run(scenario("plant.kind=model", "timing.t_end=0.02"), out_dir=earlier)
    before = {f.name: f.read_bytes() for f in earlier.iterdir()}
    with pytest.raises(UserError, match="does not exist"):
        run(scenario(f"plant.fmu={tmp_path / 'nope.fmu'}"), out_dir=earlier)
    assert {f.name: f.read_bytes() for f in earlier.iterdir()} == before


def test_fmu_plant_reused_across_runs(vdp_fmu):
    params = {"m": 1.0, "k": 100.0, "b": 1.2, "d": 1.0, "c": 0.5, "e": 2.0}
    with FMUPlant(vdp_fmu, parameters=params) as p:
        a = run(scenario("timing.t_end=0.05"), plant=p)
        b = run(scenario("timing.t_end=0.05"), plant=p)
    assert a.status == b.status == "ok" and a.fmu["guid"] == b.fmu["guid"]
    np.testing.assert_array_equal(a.steps["x"], b.steps["x"])


class _NaNAccelerationPlant(ModelPlant):
    """The in-process plant, but its acceleration reading turns NaN after 20 ms
    (a broken sensor): the adaptive deformation then produces a NaN force."""

    def __init__(self):
        from fpt_controller import preset

        super().__init__(preset("exact"))
        self.inputs = []

    def set_input(self, u):
        self.inputs.append(u)
        super().set_input(u)

    def outputs(self):
        x, v, a = super().outputs()
        return x, v, (float("nan") if len(self.inputs) > 20 else a)


def test_nan_force_stops_before_reaching_the_plant(tmp_path):
    p = _NaNAccelerationPlant()
    r = run(scenario("timing.t_end=0.1"), plant=p, out_dir=tmp_path)
    assert r.status == "controller_diverged" and "not finite" in r.message
    assert np.isfinite(p.inputs).all()  # the NaN force was never set
    m = _meta(tmp_path)
    assert m["status"] == "controller_diverged" and m["summary"]["n_steps"] == 22
    assert np.isnan(r.steps["u"][-1]) and np.isfinite(r.steps["u"][:-1]).all()


def test_nominal_from_a_time_series(tmp_path):
    f = tmp_path / "nominal.csv"
    t = np.linspace(0.0, 0.04, 5)
    f.write_text("time,ref\n" + "".join(f"{a},{0.5 * a}\n" for a in t))
    r = run(scenario("plant.kind=model", "timing.t_end=0.06", f"nominal.file={f}",
                     "nominal.column=ref"))
    assert r.status == "ok"
    expect = np.minimum(np.arange(60) * 1e-3, 0.04) * 0.5  # interpolated, then held
    np.testing.assert_allclose(r.steps["x_nom"], expect, atol=1e-15)
    with pytest.raises(UserError, match="no column 'x'"):
        run(scenario("plant.kind=model", f"nominal.file={f}"))


def test_the_run_starts_from_where_the_plant_is(tmp_path):
    """A plant that starts away from plant.x0: the first plan and the generated
    nominal start at its state after initialisation, not at plant.x0."""
    from cosim.plants import ModelPlant
    from fpt_controller import preset

    s = scenario("plant.kind=model", "timing.t_end=0.05", "horizon.solver=newton")
    plant = ModelPlant(preset("exact"), x0=0.4, v0=-1.0)
    r = run(s, plant=plant, out_dir=tmp_path)
    assert r.ok
    assert r.steps["x_nom"][0] == 0.4 and r.steps["x_opt"][0] == 0.4
    assert r.steps["x_opt"][1] == pytest.approx(0.4 - 1e-3, abs=1e-12)
    # the plan starts where the plant is: no 0.4 m gap for the tracker to close
    assert np.abs(r.steps["x"] - r.steps["x_opt"]).max() < 0.01


def test_progress_bar_only_on_a_terminal_unless_asked(monkeypatch):
    import sys

    from cosim.master import ProgressBar, _progress

    s = load_scenario(None)                                            # output.progress "auto"
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert _progress(None, s) is None                                  # "auto" into a log
    assert isinstance(_progress(True, s), ProgressBar)                 # asked for
    assert _progress(None, load_scenario(None, ["output.progress=off"])) is None
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert isinstance(_progress(None, s), ProgressBar)


def test_warnings_during_a_run_are_recorded_not_printed(tmp_path, capsys):
    """numpy's overflow warnings of a diverging run (or any other) go to the run's
    diagnostics and run.json, once each, not to the console."""
    import json
    import warnings

    from cosim.plants import ModelPlant
    from fpt_controller import preset

    class Noisy:
        def __init__(self, model):
            self.model = model

        def __getattr__(self, name):
            return getattr(self.model, name)

        def f(self, x, xd, u):
            warnings.warn("the plant model is noisy", RuntimeWarning)
            return self.model.f(x, xd, u)

    with pytest.warns(RuntimeWarning):          # building the plant evaluates f once
        plant = ModelPlant(Noisy(preset("exact")))
    r = run(scenario("plant.kind=model", "timing.t_end=0.02"), plant=plant, out_dir=tmp_path,
            progress=False)
    assert r.ok and len(r.diagnostics) == 1
    assert r.diagnostics[0].startswith("RuntimeWarning: the plant model is noisy")
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["diagnostics"] == r.diagnostics and meta["units"]["u"] == "N"
    assert "noisy" not in capsys.readouterr().err


def test_a_step_the_fmu_does_not_declare_is_reported():
    from cosim.master import _step_notes

    cs = {"interface": "cs", "default_step": 1e-3, "variable_step": False}
    assert _step_notes(cs, 1e-3) == [] and _step_notes(cs, 2e-3) == []   # a multiple
    assert "not a multiple of the FMU's default step 0.001 s" in _step_notes(cs, 1.5e-3)[0]
    assert _step_notes({**cs, "variable_step": True}, 1.5e-3) == []
    assert _step_notes({**cs, "interface": "me"}, 1.5e-3) == []
    assert _step_notes({"interface": "cs", "default_step": None}, 1.5e-3) == []


# --- [disturbance]: measurement noise and a force the controller does not see -----------------

def _replay(u, force, t_end_steps):
    """The exact plant driven by the given forces (ModelPlant, the master's RK4):
    its positions before each step."""
    from fpt_controller import preset

    p = ModelPlant(preset("exact"))
    p.reset(0.0)
    xs = []
    for k in range(t_end_steps):
        xs.append(p.outputs()[0])
        p.set_input(u[k] + force[k])
        p.step(k * 1e-3, 1e-3)
    return np.array(xs)


@pytest.mark.parametrize("plant", ["model", "fmu"])
def test_force_disturbance_reaches_the_plant_not_the_controller(plant, vdp_fmu):
    where = "plant.kind=model" if plant == "model" else f"plant.fmu={vdp_fmu}"
    sets = (where, "timing.t_end=0.1", "disturbance.force_step=40.0",
            "disturbance.force_step_time=0.03", "disturbance.force_sine=25.0",
            "disturbance.force_sine_hz=30.0")
    r = run(scenario(*sets))
    clean = run(scenario(where, "timing.t_end=0.1"))
    assert r.status == clean.status == "ok"
    t = r.steps["time"]
    force = 40.0 * (t >= 0.03 - 1e-12) + 25.0 * np.sin(2 * np.pi * 30.0 * t)
    # the recorded u is the controller's; the plant moved under u + the disturbance
    np.testing.assert_allclose(r.steps["x"], _replay(r.steps["u"], force, t.size), atol=1e-9)
    assert not np.allclose(r.steps["x"], _replay(r.steps["u"], 0 * force, t.size), atol=1e-6)
    # before the step, with the sine only, the runs differ; the force did change the run
    assert np.max(np.abs(r.steps["u"] - clean.steps["u"])) > 1.0


@pytest.mark.parametrize("plant", ["model", "fmu"])
def test_measurement_noise_reaches_the_controller_not_the_plant(plant, vdp_fmu):
    where = "plant.kind=model" if plant == "model" else f"plant.fmu={vdp_fmu}"
    sets = (where, "timing.t_end=0.05", "horizon.start=measured", "disturbance.noise_x=1e-3",
            "disturbance.noise_v=1e-3", "disturbance.seed=7")
    a, b = run(scenario(*sets)), run(scenario(*sets))
    clean = run(scenario(where, "timing.t_end=0.05", "horizon.start=measured"))
    np.testing.assert_array_equal(a.steps["u"], b.steps["u"])        # seeded: reproducible
    # the recorded x is the plant's own, driven by the recorded u without noise
    zero = np.zeros(a.steps["u"].size)
    np.testing.assert_allclose(a.steps["x"], _replay(a.steps["u"], zero, zero.size), atol=1e-9)
    # the plans start from the noisy measurement: x_1 of each plan is x + noise, not x
    noise = 1e-3 * np.random.default_rng(7).standard_normal((2, zero.size))[0]
    starts = np.arange(0, zero.size, 8)
    np.testing.assert_allclose(a.horizons["t_start"], starts * 1e-3)
    x_plan0 = a.detail["x_plan"][:, 0]
    np.testing.assert_allclose(x_plan0, a.steps["x"][starts] + noise[starts], atol=1e-12)
    assert np.max(np.abs(a.steps["u"] - clean.steps["u"])) > 0.0
