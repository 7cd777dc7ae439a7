"""SSP archives of the closed loop: ``export-ssp`` writes one (validated and read
back by FMPy's ``fmpy.ssp``), ``run --ssp`` runs its plant with our master, and
a bad archive is refused with one message before any step. The controller FMU
in these archives is the test model ``pd_controller`` (a real compiled FMU with
the controller's role names); the archive runs in fmpy.ssp and in libcosim."""

from __future__ import annotations

import json
import math
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.errors import UserError
from cosim.master import plant_arguments
from cosim.scenario import PAPER_SCENARIO
from cosim.export.ssp import SSD_NAME, read_ssp

T_END = "0.3"


@pytest.fixture(scope="module")
def controller_fmu(build_fmu):
    return build_fmu("pd_controller", 2)


def _export(tmp_path: Path, controller: Path, *extra: str, name: str = "loop.ssp") -> Path:
    out = tmp_path / name
    assert main(["export-ssp", "--out", str(out), "--controller", str(controller),
                 "--set", f"timing.t_end={T_END}", *extra]) == 0
    return out


@pytest.fixture(scope="module")
def paper_ssp(tmp_path_factory, controller_fmu) -> Path:
    return _export(tmp_path_factory.mktemp("ssp"), controller_fmu)


def test_the_ssd_validates_and_reads_back_as_written(paper_ssp, controller_fmu):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(paper_ssp))  # validates against the SSP 1.0 schema
    comps = {c.name: c for c in ssd.system.elements}
    assert {n: c.source for n, c in comps.items()} == {
        "plant": "resources/plant.fmu", "controller": "resources/controller.fmu"}
    conns = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
             for c in ssd.system.connections}
    assert conns == {("plant", "x", "controller", "x"), ("plant", "v", "controller", "v"),
                     ("plant", "a", "controller", "a"), ("controller", "u", "plant", "u")}
    assert {c.name: c.kind for c in comps["plant"].connectors} == {
        "u": "input", "x": "output", "v": "output", "a": "output"}
    assert {c.name: c.kind for c in comps["controller"].connectors} == {
        "u": "output", "x": "input", "v": "input", "a": "input"}  # pd_controller: no more
    (binding,) = comps["plant"].parameterBindings
    (pset,) = binding.parameterValues
    _, expected, _ = plant_arguments(PAPER_SCENARIO)
    assert {p.name: float(p.value) for p in pset.parameters} == expected
    assert {p.name: p.unit for p in pset.parameters}["k"] == "N/m"
    assert {u.name: (u.kg, u.m, u.s) for u in ssd.units}["N"] == (1, 1, -2)
    with zipfile.ZipFile(paper_ssp) as z:
        assert z.read("resources/controller.fmu") == controller_fmu.read_bytes()
        import plant_fmu

        assert z.read("resources/plant.fmu") == Path(plant_fmu.build(2)).read_bytes()
        xml = z.read(SSD_NAME).decode()
    assert 'unit="m/s2"' in xml  # the connectors carry their units


def test_read_ssp_gives_the_plant_mapping_parameters_and_experiment(paper_ssp):
    system = read_ssp(paper_ssp)
    assert system.mapping == {"x": "x", "v": "v", "a": "a", "u": "u"}
    assert system.parameters == plant_arguments(PAPER_SCENARIO)[1]
    assert (system.start, system.stop, system.step) == (0.0, float(T_END), 1e-3)
    with zipfile.ZipFile(paper_ssp) as z:
        assert system.fmu.read_bytes() == z.read(system.source)


def test_a_user_plant_with_its_own_names_and_no_acceleration(tmp_path, build_fmu,
                                                              controller_fmu):
    from fmpy.ssp.ssd import read_ssd

    plant = build_fmu("msd_noacc", 2)
    ssp = _export(tmp_path, controller_fmu, "--plant", str(plant),
                  "--map", "u=force_in,x=y,v=ydot", "--param", "k=150")
    conns = {(c.startConnector, c.endConnector) for c in read_ssd(str(ssp)).system.connections}
    assert conns == {("u", "force_in"), ("y", "x"), ("ydot", "v")}
    system = read_ssp(ssp)
    assert system.mapping == {"x": "y", "v": "ydot", "u": "force_in"}
    assert system.parameters == {"k": 150.0}


def _steps(folder: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(folder / "steps.csv", delimiter=",", names=True)
    return {n: data[n] for n in data.dtype.names if n not in ("controller_time", "lateness")}


def test_run_ssp_is_run_with_the_same_plant_bit_for_bit(tmp_path, paper_ssp):
    common = ["--t-end", T_END, "--no-plots", "--quiet"]
    assert main(["run", "--out", str(tmp_path / "run"), *common]) == 0
    assert main(["run", "--ssp", str(paper_ssp), "--out", str(tmp_path / "ssp"), *common]) == 0
    a, b = _steps(tmp_path / "run"), _steps(tmp_path / "ssp")
    assert a.keys() == b.keys() and len(a["time"]) == round(float(T_END) / 1e-3)
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    meta = json.loads((tmp_path / "ssp" / "run.json").read_text())
    assert meta["scenario"]["plant"]["ssp"] == str(paper_ssp.resolve())
    assert meta["fmu"]["ssp"] == str(paper_ssp.resolve())


def test_map_and_param_given_with_the_ssp_override_it(paper_ssp):
    from cosim.scenario import apply_overrides

    s = apply_overrides(PAPER_SCENARIO, {"plant.ssp": str(paper_ssp), "plant.map.a": "",
                                         "plant.parameters.k": 120.0})
    mapping, params, _ = plant_arguments(s)
    assert mapping == {"x": "x", "v": "v", "a": "", "u": "u"}
    assert params["k"] == 120.0 and params["m"] == 1.0


def test_plant_fmu_and_ssp_together_are_refused(paper_ssp, build_fmu):
    from cosim.scenario import apply_overrides

    with pytest.raises(UserError, match="'plant.fmu' and 'plant.ssp' both name a plant"):
        apply_overrides(PAPER_SCENARIO, {"plant.ssp": str(paper_ssp),
                                         "plant.fmu": str(build_fmu("vanderpol", 2))})


# --- bad archives ----------------------------------------------------------------------

def _rewrite(src: Path, dst: Path, edit=None, drop: str | None = None) -> Path:
    """A copy of the SSP ``src`` with its SSD passed through ``edit`` and without
    the member ``drop``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if item.filename == drop:
                continue
            data = zin.read(item)
            if item.filename == SSD_NAME and edit is not None:
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def _without_connector(xml: str, component: str, name: str) -> str:
    start = xml.index(f'<ssd:Component name="{component}"')
    m = re.compile(rf'\s*<ssd:Connector name="{name}" kind="\w+">.*?</ssd:Connector>',
                   re.S).search(xml, start)
    return xml[:m.start()] + xml[m.end():]


BAD = {
    "missing": (lambda src, dst: dst, "does not exist"),
    "not_a_zip": (lambda src, dst: (dst.write_text("not an archive"), dst)[1],
                  "is not an SSP archive (not a zip file)"),
    "no_ssd": (lambda src, dst: _rewrite(src, dst, drop=SSD_NAME), f"has no {SSD_NAME}"),
    "invalid_ssd": (lambda src, dst: _rewrite(src, dst, lambda x: x.replace(
        'version="1.0" generationTool', 'generationTool')), f"{SSD_NAME} cannot be read"),
    "no_controller": (lambda src, dst: _rewrite(src, dst, lambda x: x.replace(
        '"controller"', '"ctl"')), "has no component 'controller' (components: plant, ctl)"),
    "no_plant": (lambda src, dst: _rewrite(src, dst, lambda x: re.sub(
        r'\s*<ssd:Connection startElement="controller"[^>]*/>', "", x)),
        "has no plant component"),
    "unknown_variable": (lambda src, dst: _rewrite(src, dst, lambda x: x.replace(
        'startConnector="v" endElement', 'startConnector="speed" endElement')),
        "controller.v is connected to plant.speed, which is not a variable of the plant FMU"),
    "unknown_parameter": (lambda src, dst: _rewrite(src, dst, lambda x: x.replace(
        '<ssv:Parameter name="k">', '<ssv:Parameter name="stiffness">')),
        "sets 'stiffness', not variables of the plant FMU"),
    "controller_connector_missing": (lambda src, dst: _rewrite(
        src, dst, lambda x: _without_connector(x, "controller", "x")),
        "the component 'controller' has no connector 'x'"),
    "plant_not_in_archive": (lambda src, dst: _rewrite(src, dst, drop="resources/plant.fmu"),
                             "has the source 'resources/plant.fmu', which is not in the archive"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_ssp_is_one_message_exit_2_before_any_step(tmp_path, paper_ssp, capsys, case):
    make, message = BAD[case]
    bad = make(paper_ssp, tmp_path / f"{case}.ssp")
    out = tmp_path / "out"
    rc = main(["run", "--ssp", str(bad), "--out", str(out), "--no-plots", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.startswith("fpt-cosim: error: ") and len(err.splitlines()) == 1, err
    assert message in err and "Traceback" not in err
    assert not out.exists()        # refused in the setup: nothing written


def test_export_refuses_an_array_element_as_a_role(tmp_path, typed3_fmu, controller_fmu,
                                                  capsys):
    rc = main(["export-ssp", "--out", str(tmp_path / "x.ssp"), "--controller",
               str(controller_fmu), "--plant", str(typed3_fmu), "--map", "u=F,x=pos[1],v=vel32"])
    err = capsys.readouterr().err
    assert rc == 2 and "'pos[1]', an element of an array" in err and "scalar variables only" in err
    assert not (tmp_path / "x.ssp").exists()


def test_export_refuses_a_controller_without_the_roles(tmp_path, build_fmu, capsys):
    not_a_controller = build_fmu("vanderpol", 2)
    rc = main(["export-ssp", "--out", str(tmp_path / "x.ssp"),
               "--controller", str(not_a_controller)])
    err = capsys.readouterr().err
    assert rc == 2 and "is not a controller FMU of these roles" in err
    assert not (tmp_path / "x.ssp").exists()


# --- the archive in other FMI masters ----------------------------------------------------

def _equilibrium(e: float, kp: float = 2000.0, x_ref: float = 0.5, k: float = 100.0,
                 c: float = 0.5) -> float:
    """The position where the van der Pol plant (eq. 9, at rest) and the PD
    controller balance: e kp (x_ref - x) = k x + c x^3."""
    from scipy.optimize import brentq

    return brentq(lambda x: e * kp * (x_ref - x) - k * x - c * x ** 3, 0.0, x_ref)


@pytest.fixture(scope="module")
def pd_ssp(tmp_path_factory, controller_fmu) -> Path:
    """The van der Pol plant with the input gain e = 1 (not its start value 2),
    under the PD controller, for 1 s."""
    out = tmp_path_factory.mktemp("pd") / "pd.ssp"
    assert main(["export-ssp", "--out", str(out), "--controller", str(controller_fmu),
                 "--set", "timing.t_end=1.0", "--set", "models.plant.e=1.0"]) == 0
    return out


def _fmpy_ssp(path: Path):
    """fmpy.ssp's simulation of the archive, with the plant's parameter values of
    the SSD (simulate_ssp applies only those it is given, by component path)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    system = read_ssp(path)
    values = ParameterSet(parameters=[Parameter(name=f"{system.component}.{n}", type="Real",
                                                value=v)
                                      for n, v in system.parameters.items()])
    return simulate_ssp(str(path), start_time=system.start, stop_time=system.stop,
                        step_size=system.step, parameter_set=values)


def test_fmpy_ssp_runs_the_archive_with_its_parameters(pd_ssp):
    result = _fmpy_ssp(pd_ssp)
    x = result["plant.x"]
    assert len(x) == 1000
    assert x[-1] == pytest.approx(_equilibrium(e=1.0), abs=1e-6)
    assert abs(x[-1] - _equilibrium(e=2.0)) > 1e-2  # the start value e = 2 was replaced
    # every connector starts at 0: the plant's first step has u = 0, so x stays 0
    assert x[0] == 0.0 and result["controller.u"][0] == 1000.0


libcosim = pytest.importorskip("libcosimpy.CosimExecution", reason="libcosimpy not installed")


def _libcosim(path: Path, n_steps: int) -> dict[str, np.ndarray]:
    """libcosim's run of the SSP ``path`` (its fixed-step algorithm, the base step
    of the archive's OSP annotation): the plant's x and u after every step."""
    from fmpy import read_model_description
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.FATAL)
    refs = {v.name: v.valueReference for v in read_model_description(
        str(read_ssp(path).fmu)).modelVariables}
    ex = libcosim.CosimExecution.from_ssp_file(str(path))
    plant = ex.slave_index_from_instance_name("plant")
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 10)
    ex.add_observer(observer)
    for name in ("x", "u"):
        observer.start_time_series(plant, refs[name], CosimVariableType.REAL)
    assert ex.step(n_steps)
    out = {}
    for name in ("x", "u"):
        times, steps, values = observer.time_series_real_samples(plant, refs[name], 1, n_steps)
        out[name] = np.array(values)
        out["time"] = np.array(times) * 1e-9
    return out


def test_libcosim_runs_the_archive_with_its_parameters(pd_ssp):
    result = _libcosim(pd_ssp, 1000)
    assert len(result["x"]) == 1000
    assert result["time"][-1] == pytest.approx(1.0)
    assert result["x"][-1] == pytest.approx(_equilibrium(e=1.0), abs=1e-6)
    assert not math.isclose(result["x"][-1], _equilibrium(e=2.0), abs_tol=1e-2)
    # Both step the FMUs side by side (Jacobi: each step's inputs are the outputs
    # of the step before). libcosim propagates the initial values before the
    # first step, so its plant starts with u = kp x_ref where fmpy.ssp's has 0:
    # the same trajectory, one step earlier.
    fmpy_x = _fmpy_ssp(pd_ssp)["plant.x"]
    assert np.allclose(result["x"][:-1], fmpy_x[1:], rtol=0, atol=1e-12)
    assert result["u"][0] == 1000.0


# --- the paper's closed loop: the controller FMU of cosim.export.controller ------------

@pytest.fixture(scope="module")
def paper_pair(tmp_path_factory):
    """The paper's scenario (5 s) exported with its controller FMU, and its run."""
    root = tmp_path_factory.mktemp("pair")
    ssp = root / "paper.ssp"
    assert main(["export-ssp", "--out", str(ssp)]) == 0
    assert main(["run", "--no-plots", "--quiet", "--out", str(root / "run")]) == 0
    return ssp, _steps(root / "run")


def _gauss_seidel(path: Path, n_steps: int) -> dict[str, np.ndarray]:
    """The archive's two FMUs stepped by FMPy in the order the controller FMU is
    made for: at each communication point the controller reads x, v and gives u,
    the plant is given u, the controller reads the plant's a (under that u), then
    both step. Returns the force of each step and the position after it."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    system = read_ssp(path)
    folder = Path(extract(str(path)))
    fmus = {}
    try:
        for name, fmu in (("plant", system.fmu), ("controller", folder / "resources" /
                                                  "controller.fmu")):
            md = read_model_description(str(fmu))
            slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                              modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=name)
            slave.instantiate()
            slave.setupExperiment(startTime=system.start)
            fmus[name] = slave, {v.name: v.valueReference for v in md.modelVariables}
        (plant, pv), (ctrl, cv) = fmus["plant"], fmus["controller"]
        plant.setReal([pv[k] for k in system.parameters], list(system.parameters.values()))
        for slave, _ in fmus.values():
            slave.enterInitializationMode()
            slave.exitInitializationMode()
        m = system.mapping
        x, v = plant.getReal([pv[m["x"]], pv[m["v"]]])
        us, xs = np.empty(n_steps), np.empty(n_steps)
        for k in range(n_steps):
            t = system.start + k * system.step
            ctrl.setReal([cv["x"], cv["v"]], [x, v])
            (u,) = ctrl.getReal([cv["u"]])
            plant.setReal([pv[m["u"]]], [u])
            ctrl.setReal([cv["a"]], plant.getReal([pv[m["a"]]]))
            ctrl.doStep(t, system.step)
            plant.doStep(t, system.step)
            x, v = plant.getReal([pv[m["x"]], pv[m["v"]]])
            us[k], xs[k] = u, x
    finally:
        for slave, _ in fmus.values():
            slave.terminate()
            slave.freeInstance()
    return {"u": us, "x": xs}


def test_the_pair_stepped_in_the_controllers_order_is_the_run_bit_for_bit(paper_pair):
    ssp, run = paper_pair
    pair = _gauss_seidel(ssp, len(run["time"]))
    assert np.array_equal(pair["u"], run["u"])
    assert np.array_equal(pair["x"][:-1], run["x"][1:])


def _errors(x_after: np.ndarray, run: dict[str, np.ndarray]) -> tuple[float, float]:
    """rms of the positions after each step against the nominal, and their max
    difference to the run's positions at the same times."""
    x = x_after[:-1]
    return (float(np.sqrt(np.mean((x - run["x_nom"][1:]) ** 2))),
            float(np.max(np.abs(x - run["x"][1:]))))


def test_fmpy_ssp_runs_the_paper_loop_close_to_the_run(paper_pair):
    """fmpy.ssp steps every component, then passes the outputs on (Jacobi): the
    controller computes each step's force from the position one step old and
    adapts to the plant's acceleration under the previous force. The plant
    still tracks the nominal as closely (measured: rms 0.1225 m against the
    run's 0.1302 m) and its path stays within 1.5 % of the range of the run's
    (max 0.053 m over 0..3.6 m); the tracking of the plan is 2.5 times looser
    (rms |x - x_opt| 0.030 m against 0.012 m)."""
    ssp, run = paper_pair
    result = _fmpy_ssp(ssp)
    rms_nominal, max_to_run = _errors(result["plant.x"], run)
    run_nominal = np.sqrt(np.mean((run["x"] - run["x_nom"]) ** 2))
    assert 0.8 * run_nominal < rms_nominal < 1.2 * run_nominal
    assert max_to_run < 0.03 * np.max(np.abs(run["x"]))
    track = np.sqrt(np.mean((result["plant.x"] - result["controller.x_opt"]) ** 2))
    run_track = np.sqrt(np.mean((run["x"] - run["x_opt"]) ** 2))
    assert run_track < track < 4 * run_track


def test_libcosim_runs_the_paper_loop_as_fmpy_ssp_does(paper_pair):
    """libcosim's fixed-step algorithm is Jacobi too: the same positions as
    fmpy.ssp (measured: to 2.4e-13 m; its propagation of the initial values
    changes only the first force, ~1e-14 N)."""
    ssp, run = paper_pair
    n = len(run["time"])
    result = _libcosim(ssp, n)
    assert len(result["x"]) == n
    assert np.allclose(result["x"], _fmpy_ssp(ssp)["plant.x"], rtol=0, atol=1e-9)
    _, max_to_run = _errors(result["x"], run)
    assert max_to_run < 0.03 * np.max(np.abs(run["x"]))


def test_a_sweep_over_the_plant_of_an_ssp(tmp_path, paper_ssp):
    """A sweep sends the SSP's plant FMU to its workers with the SSP's mapping and
    parameters, the swept values overriding them: k = 100 N/m (the archive's)
    gives `run --ssp`'s steps, k = 150 N/m others."""
    from cosim.results import load_run
    from cosim.sweep import load_sweep, run_sweep
    from cosim.sweep.store import read_summary

    spec = tmp_path / "sweep.toml"
    spec.write_text(f'[plant]\nssp = "{paper_ssp}"\n\n[timing]\nt_end = 0.1\n\n'
                    '[sweep.grid]\n"plant.parameters.k" = [100.0, 150.0]\n')
    sweep = load_sweep(spec)
    outcome = run_sweep(sweep, tmp_path / "sweep", workers=0, progress=False)
    assert outcome.ran == 2
    assert [r["status"] for r in read_summary(tmp_path / "sweep")] == ["ok", "ok"]
    assert main(["run", "--ssp", str(paper_ssp), "--t-end", "0.1", "--no-plots", "--quiet",
                 "--out", str(tmp_path / "single")]) == 0
    single = _steps(tmp_path / "single")
    runs = {}
    for run in sweep.runs:
        data = load_run(tmp_path / "sweep" / "runs" / run.run_id)
        runs[data.meta["scenario"]["plant"]["parameters"]["k"]] = data.steps
    for name in ("x", "u", "x_opt"):
        assert np.array_equal(runs[100.0][name], single[name]), name
    assert not np.array_equal(runs[150.0]["x"], single["x"])


def test_an_fmi3_archive_reads_back_and_runs_as_run_fmi3(tmp_path, build_fmu):
    from fmpy import read_model_description
    from fmpy.ssp.ssd import read_ssd

    ssp = _export(tmp_path, build_fmu("pd_controller", 3), "--fmi", "3")
    assert len(read_ssd(str(ssp)).system.connections) == 4  # validated on reading
    system = read_ssp(ssp)
    assert read_model_description(str(system.fmu)).fmiVersion == "3.0"
    common = ["--t-end", T_END, "--no-plots", "--quiet"]
    assert main(["run", "--fmi", "3", "--out", str(tmp_path / "run"), *common]) == 0
    assert main(["run", "--ssp", str(ssp), "--out", str(tmp_path / "ssp"), *common]) == 0
    a, b = _steps(tmp_path / "run"), _steps(tmp_path / "ssp")
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


def test_run_ssp_of_a_user_plant_is_run_with_its_plant_and_mapping(tmp_path, build_fmu,
                                                                    controller_fmu):
    """msd_noacc has no acceleration: the archive connects u, x, v only, and both
    runs estimate a the same way."""
    plant = build_fmu("msd_noacc", 2)
    flags = ["--map", "u=force_in,x=y,v=ydot", "--param", "k=150"]
    ssp = _export(tmp_path, controller_fmu, "--plant", str(plant), *flags)
    common = ["--t-end", T_END, "--no-plots", "--quiet", "--set", "nominal.shape=step",
              "--set", "nominal.amplitude=0.01",
              "--set", "models.approx=exact"]   # named: the paper's default is refused for it
    rc = main(["run", "--plant", str(plant), *flags, "--out", str(tmp_path / "run"), *common])
    assert main(["run", "--ssp", str(ssp), "--out", str(tmp_path / "ssp"), *common]) == rc
    a, b = _steps(tmp_path / "run"), _steps(tmp_path / "ssp")
    assert len(a["time"]) > 0
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
