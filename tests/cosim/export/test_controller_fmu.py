"""fpt-cosim export-controller: the controller FMU (FMI 2.0 and 3.0), built by the
project's build step and loaded through FMPy, against fpt-cosim run."""

import math

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from _fmu_driver import Driver, Unzipped
from cosim.cli import main
from cosim.export.controller import export_controller
from cosim.master import run
from cosim.scenario import load_scenario
from fpt_controller import VanDerPol, preset

SHORT = ["timing.t_end=0.5", "output.progress=off", "output.plots=false", "master.loop=compiled"]
AFFINE = ('models.approx={f = {x = -266.6666666666667, v = 0.08, "x^2*v" = -1.3333333333333333, '
          '"x^3" = -0.6666666666666666, "tanh(v/eps)" = -0.5}, g = {"1" = 1.3333333333333333, '
          'x = 0.01}, x_range = [-3.0, 3.0]}')
LIMITS = ["limits.u_min=-150", "limits.u_max=250", "limits.du_max=30000"]


class OwnModel(VanDerPol):
    """A model of one's own ("module:Class"), outside the family the FMU runs."""

    def __init__(self):
        import dataclasses

        super().__init__(**dataclasses.asdict(preset("approx")))


def _export(tmp_path, version, *overrides):
    s = load_scenario(None, [*SHORT, *overrides])
    return export_controller(s, tmp_path / f"controller{version}.fmu", version,
                             build_dir=tmp_path / "build", force=True)


def closed_loop(controller, plant, n, dt=1e-3, use_a=True, parameters=None, x_ref=None):
    """The controller FMU and a plant FMU in a plain FMPy loop: at t_k set x, v
    into the controller, get u, set it into the plant, read the plant's a and set
    it into the controller, step both. Returns the positions x_0 .. x_n and the
    forces."""
    slaves = []
    for path in (controller, plant):
        md = read_model_description(str(path))
        cls = FMU2Slave if md.fmiVersion == "2.0" else FMU3Slave
        fmu = cls(guid=md.guid, unzipDirectory=extract(str(path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=md.modelName)
        fmu.instantiate()
        if md.fmiVersion == "2.0":
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
        else:
            fmu.enterInitializationMode(startTime=0.0)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        get, set_ = (fmu.getReal, fmu.setReal) if md.fmiVersion == "2.0" else \
            (fmu.getFloat64, fmu.setFloat64)
        slaves.append((fmu, vr, get, set_))
    (c, cvr, cget, cset), (p, pvr, pget, pset) = slaves
    c.setBoolean([cvr["use_a"], cvr["external_nominal"]], [use_a, x_ref is not None])
    if x_ref is not None:
        cset([cvr["x_ref"]], [x_ref])
    for name, value in (parameters or {}).items():
        cset([cvr[name]], [value])
    c.exitInitializationMode()
    p.exitInitializationMode()
    xs, us = [], []
    for k in range(n):
        t = k * dt
        x, v = pget([pvr["x"], pvr["v"]])
        cset([cvr["x"], cvr["v"]], [x, v])
        u, = cget([cvr["u"]])
        pset([pvr["u"]], [u])
        cset([cvr["a"]], pget([pvr["a"]]))
        c.doStep(t, dt)
        p.doStep(t, dt)
        xs.append(x)
        us.append(u)
    xs.append(pget([pvr["x"]])[0])
    for fmu, *_ in slaves:
        fmu.terminate()
        fmu.freeInstance()
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("version", [2, 3])
def test_the_fmu_is_valid_and_loads(tmp_path, version):
    path = _export(tmp_path, version)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.modelExchange is None and md.coSimulation is not None
    assert float(md.defaultExperiment.stepSize) == 1e-3
    names = {v.name: v for v in md.modelVariables}
    assert {n: names[n].causality for n in ("x", "v", "a", "x_ref", "u", "x_opt")} == {
        "x": "input", "v": "input", "a": "input", "x_ref": "input", "u": "output",
        "x_opt": "output"}
    # u depends on x, v, x_ref, not on a (no algebraic loop with the plant's a)
    u = next(o for o in md.outputs if o.variable.name == "u")
    assert sorted(d.name for d in u.dependencies) == ["v", "x", "x_ref"]
    drv = Driver(Unzipped(path)).initialize(x=0.0, v=0.0)
    assert math.isfinite(drv.get("u")[0])
    drv.free()


@pytest.mark.parametrize("version", [2, 3])
def test_closed_loop_equals_fpt_cosim_run(tmp_path, version, build_fmu):
    """The paper's scenario (0.5 s): the plant FMU and the controller FMU in a plain
    FMPy loop move as in fpt-cosim run (the compiled loop), step by step."""
    plant = build_fmu("vanderpol", version)
    ref = run(load_scenario(None, [*SHORT, f"plant.fmu={plant}"]))
    assert ref.ok and ref.loop == "compiled"
    x, u = closed_loop(_export(tmp_path, version, f"plant.fmu={plant}"), plant, 500)
    dx = np.max(np.abs(x[:500] - ref.steps["x"]))
    print(f"FMI {version}: max |x_fmu - x_run| = {dx:.3g} m, "
          f"max |u_fmu - u_run| = {np.max(np.abs(u - ref.steps['u'])):.3g} N")
    assert dx <= 1e-9
    np.testing.assert_allclose(u, ref.steps["u"], rtol=1e-9, atol=1e-9)


def test_closed_loop_of_a_family_model_with_limits(tmp_path, build_fmu):
    """A model of the family (state-dependent g, a tanh term), force and rate limits
    that act, adaptivity on: the same closed loop as fpt-cosim run."""
    plant = build_fmu("vanderpol", 2)
    overrides = [f"plant.fmu={plant}", AFFINE, *LIMITS]
    ref = run(load_scenario(None, [*SHORT, *overrides]))
    assert ref.ok and ref.loop == "compiled" and np.sum(ref.steps["saturated"]) > 0
    x, u = closed_loop(_export(tmp_path, 2, *overrides), plant, 500)
    dx = np.max(np.abs(x[:500] - ref.steps["x"]))
    print(f"family model, limits: max |x_fmu - x_run| = {dx:.3g} m")
    assert dx <= 1e-9
    assert np.min(u) >= -150.0 and np.max(u) <= 250.0


@pytest.mark.parametrize("solver, version", [("newton", 2), ("newton", 3), ("projected", 2)])
def test_closed_loop_with_a_newton_solver(tmp_path, solver, version, build_fmu):
    """horizon.solver = newton or projected, with force limits (their plans inside them),
    re-planned from the measured state: the same closed loop as fpt-cosim run; the FMU's
    tol parameter reaches the solver."""
    plant = build_fmu("vanderpol", version)
    overrides = [f"plant.fmu={plant}", f"horizon.solver={solver}", "horizon.start=measured",
                 "limits.u_min=-15", "limits.u_max=15", "limits.du_max=200"]
    ref = run(load_scenario(None, [*SHORT, *overrides]))
    assert ref.ok and ref.loop == "compiled" and np.sum(ref.steps["saturated"]) > 0
    fmu = _export(tmp_path, version, *overrides)
    x, u = closed_loop(fmu, plant, 500)
    dx = np.max(np.abs(x[:500] - ref.steps["x"]))
    print(f"{solver}, FMI {version}: max |x_fmu - x_run| = {dx:.3g} m, "
          f"max |u_fmu - u_run| = {np.max(np.abs(u - ref.steps['u'])):.3g} N")
    assert dx <= 1e-9
    np.testing.assert_allclose(u, ref.steps["u"], rtol=1e-9, atol=1e-9)
    _x, loose = closed_loop(fmu, plant, 50, parameters={"tol": 1e10})   # one step a plan
    assert not np.allclose(loose, u[:50], rtol=1e-6, atol=1e-6)


def test_a_solver_without_c_is_refused(tmp_path, capsys, toy):
    out = tmp_path / "c.fmu"
    assert main(["export-controller", "--out", str(out), "--set", "horizon.solver=toy"]) == 2
    err = capsys.readouterr().err
    assert "the solver 'toy' has no compiled path" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_use_a_false_equals_a_run_without_a(tmp_path, build_fmu):
    """use_a = false: the controller estimates the realised acceleration from v, as the
    master does for a plant mapped without a."""
    plant = build_fmu("vanderpol", 3)
    overrides = [f"plant.fmu={plant}", 'plant.map={u="u",x="x",v="v",a=""}']
    ref = run(load_scenario(None, [*SHORT, *overrides]))
    assert ref.ok and ref.loop == "compiled"
    x, _ = closed_loop(_export(tmp_path, 3, *overrides), plant, 500, use_a=False)
    dx = np.max(np.abs(x[:500] - ref.steps["x"]))
    print(f"use_a = false: max |x_fmu - x_run| = {dx:.3g} m")
    assert dx <= 1e-9
    with_a, _ = closed_loop(_export(tmp_path, 3, *overrides), plant, 500, use_a=True)
    assert np.max(np.abs(with_a - x)) > 1e-9      # the flag changes the adaptation


def test_an_external_nominal_is_held_over_the_horizon(tmp_path, build_fmu):
    """external_nominal: x_ref held over every horizon is the nominal; with a nominal
    that is constant anyway the closed loop is the one of the nominal compiled in."""
    plant = build_fmu("vanderpol", 2)
    path = _export(tmp_path, 2, 'nominal.shape="step"', "nominal.offset=0.2",
                   "nominal.start=10.0", "timing.t_end=0.3")
    inside, _ = closed_loop(path, plant, 300)
    outside, _ = closed_loop(path, plant, 300, x_ref=0.2)
    np.testing.assert_array_equal(outside, inside)
    assert inside[-1] > 0.05                         # it does move towards 0.2
    elsewhere, _ = closed_loop(path, plant, 300, x_ref=-0.2)
    assert elsewhere[-1] < -0.05


def test_past_the_nominal_the_last_point_is_held(tmp_path, build_fmu):
    plant = build_fmu("vanderpol", 2)
    path = _export(tmp_path, 2, "timing.t_end=0.05")
    x, u = closed_loop(path, plant, 50 + 10 + 40)           # n_steps + G points, and beyond
    assert np.all(np.isfinite(u))


def _diverging(tmp_path, version):
    return _export(tmp_path, version, "fpt.a_opt=-50", "timing.t_end=0.05")


@pytest.mark.parametrize("version", [2, 3])
def test_a_diverged_horizon_is_an_error_with_the_masters_words(tmp_path, version):
    ref = run(load_scenario(None, [*SHORT, "fpt.a_opt=-50", "timing.t_end=0.05"]))
    assert ref.status == "controller_diverged"
    drv = Driver(Unzipped(_diverging(tmp_path, version))).initialize()
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException):
        for k in range(50):
            drv.set(x=0.0, v=0.0)
            drv.get("u")
            drv.step(1e-3)
    print(ref.message)
    assert any(ref.message in m for m in drv.log.messages), drv.log.messages
    drv.raw.reset()                                  # reset recovers the instance
    drv.initialize(a_opt=-1e-2)
    drv.set(x=0.0, v=0.0)
    assert math.isfinite(drv.get("u")[0])
    drv.free()


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_states_hold_the_controllers_memory(tmp_path, version, build_fmu):
    """A serialised FMU state taken mid-run, restored later, repeats the same forces."""
    plant_path = build_fmu("vanderpol", version)
    x, _ = closed_loop(_export(tmp_path, version), plant_path, 40)   # a plausible path
    drv = Driver(Unzipped(_export(tmp_path, version))).initialize()

    def forces(k0, k1):
        out = []
        for k in range(k0, k1):
            drv.set(x=x[k], v=(x[k + 1] - x[k]) / 1e-3, a=1.0)
            out.append(drv.get("u", "x_opt")[0])
            drv.step(1e-3, k * 1e-3)
        return out

    forces(0, 13)                                    # mid-plan: a re-plan every 8 steps
    saved = drv.state_bytes()
    first = forces(13, 30)
    drv.restore(saved)
    assert forces(13, 30) == first
    drv.free()


def test_a_step_of_another_size_is_refused(tmp_path):
    drv = Driver(Unzipped(_export(tmp_path, 2))).initialize(x=0.0, v=0.0)
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException):
        drv.step(2e-3)
    assert any("is not the controller's sample time dt = 0.001" in m
               for m in drv.log.messages), drv.log.messages
    drv.free()


@pytest.mark.parametrize("args, words", [
    (["--config", "no/such/scenario.toml"], "no/such/scenario.toml"),
    (["--set", "fpt.no_such_key=1"], "no_such_key"),
    (["--set", f"models.approx={__name__}:OwnModel"], "not a VanDerPol or AffineModel"),
])
def test_bad_input_is_one_message_and_exit_2(tmp_path, capsys, args, words):
    out = tmp_path / "c.fmu"
    assert main(["export-controller", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_the_command_writes_the_fmu(tmp_path, capsys):
    out = tmp_path / "sub" / "controller.fmu"
    assert main(["export-controller", "--out", str(out), "--fmi", "3", "--set",
                 "timing.t_end=0.1"]) == 0
    assert read_model_description(str(out)).fmiVersion == "3.0"
    assert str(out) in capsys.readouterr().out


def test_fmpy_compile_rebuilds_the_controller(tmp_path, build_fmu):
    """The sources in the FMU are complete: `fmpy compile` (CMake) rebuilds a binary
    that drives the plant as the built one does."""
    import shutil
    import subprocess
    import sys
    import zipfile

    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed, and `fmpy compile` needs it (pip install cmake)")
    plant = build_fmu("vanderpol", 2)
    built = _export(tmp_path, 2, "timing.t_end=0.1")
    bare = tmp_path / "bare.fmu"
    with zipfile.ZipFile(built) as zin, zipfile.ZipFile(bare, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item))
    proc = subprocess.run([sys.executable, "-m", "fmpy", "compile", str(bare)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert validate_fmu(str(bare)) == []
    a, _ = closed_loop(built, plant, 100)
    b, _ = closed_loop(bare, plant, 100)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)


def test_a_plant_that_fails_to_start_is_one_message(tmp_path, capsys, build_fmu):
    faulty = build_fmu("faulty", 2)
    out = tmp_path / "c.fmu"
    assert main(["export-controller", "--out", str(out), "--set", f"plant.fmu={faulty}",
                 "--set", "plant.parameters={fail_init=true}"]) == 2
    err = capsys.readouterr().err
    assert "initial state" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_the_build_cache_keeps_the_most_recently_used_controllers(tmp_path, monkeypatch):
    """Each scenario builds its own FMU; the cache keeps CACHED_CONTROLLERS of them,
    the last used (a reused build counts as used), and every exported file stays whole."""
    from cosim.export import controller

    monkeypatch.setattr(controller, "CACHED_CONTROLLERS", 2)
    cache = tmp_path / "build"
    order = (-1e-2, -1e-3, -1e-2, -1e-4)          # the third export reuses the first build
    outs = [export_controller(load_scenario(None, [f"fpt.a_opt={a}", "timing.t_end=0.05"]),
                              tmp_path / f"c{i}.fmu", 2, build_dir=cache)
            for i, a in enumerate(order)]

    def a_opt(path):
        return float(next(v.start for v in read_model_description(str(path)).modelVariables
                          if v.name == "a_opt"))

    assert [a_opt(p) for p in outs] == list(order)
    assert sorted(a_opt(p) for p in cache.glob("*.fmu")) == [-1e-2, -1e-4]
