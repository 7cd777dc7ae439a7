"""The van der Pol plant FMU, compiled and driven through FMPy.

Every test here runs the real shared library built by plant_fmu.build()
(session fixture in conftest.py), for FMI 2.0 and FMI 3.0.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from _fmu_driver import Driver, run_cs
from _vdp_reference import EXACT, acceleration, reference
from plant_fmu import PARAMETER_SETS, VANDERPOL_DIR
from plant_fmu.modeltable import load_table

VERSIONS = (2, 3)
DT = 1e-3
N = 5000  # 5 s at 1 ms
T = np.arange(N) * DT

#: Accuracy of the Co-Simulation interface (RK4, default max_substep) at 1 ms.
CS_TOL = 1e-9
#: Accuracy of Model Exchange through FMPy's CVode (rtol 1e-10): looser, as
#: CVode's error control is relative and local, not a fixed-step method.
ME_TOL = 1e-6

FORCES = {
    "u=0 (free, from x0=1)": (np.zeros(N), 1.0),
    "u=300": (np.full(N, 300.0), 0.0),
    "u=100 sin(20t)": (100.0 * np.sin(20.0 * T), 0.0),
}


@pytest.fixture(scope="session")
def references():
    """Reference x, v for each forcing case, computed once."""
    return {name: reference(u, DT, x0=x0) for name, (u, x0) in FORCES.items()}


@pytest.fixture(scope="session")
def cs_runs(unzipped):
    """(case, version) -> outputs (x, v, a) of a 5 s Co-Simulation run."""
    runs = {}
    for version in VERSIONS:
        for name, (u, x0) in FORCES.items():
            d = Driver(unzipped["vanderpol", version]).initialize(x0=x0)
            runs[name, version] = run_cs(d, u, DT)
            d.free()
    return runs


# -- FMPy's own tools -------------------------------------------------------


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", ["vanderpol", "duffing", "msd_noacc", "faulty", "msd_int"])
def test_fmpy_validation_is_clean(fmu_paths, model, version):
    assert validate_fmu(str(fmu_paths[model, version])) == []


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
def test_fmpy_simulate_runs(fmu_paths, version, fmi_type):
    result = simulate_fmu(
        str(fmu_paths["vanderpol", version]),
        fmi_type=fmi_type,
        stop_time=1.0,
        output_interval=1e-3,
        start_values={"u": 300.0},
    )
    assert result["time"][-1] == pytest.approx(1.0)
    assert np.all(np.isfinite(result["x"])) and abs(result["x"][-1]) > 0.1


@pytest.mark.parametrize("version", VERSIONS)
def test_model_description_declares_the_contract(unzipped, version):
    md = unzipped["vanderpol", version].md
    variables = {v.name: v for v in md.modelVariables}
    for name, value in PARAMETER_SETS["exact"].items():
        var = variables[name]
        assert (var.causality, var.variability) == ("parameter", "tunable")
        assert float(var.start) == value
    units = {"m": "kg", "k": "N/m", "u": "N", "x": "m", "v": "m/s", "a": "m/s2", "x0": "m", "v0": "m/s"}
    for name, unit in units.items():
        assert variables[name].unit == unit
    assert variables["u"].causality == "input"
    assert [o.variable.name for o in md.outputs] == ["x", "v", "a"]
    assert [v.variable.name for v in md.derivatives] == ["der(x)", "der(v)"]
    assert variables["max_substep"].causality == "parameter"
    assert float(md.defaultExperiment.stopTime) == 5.0
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.modelExchange is not None


# -- accuracy ---------------------------------------------------------------


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", list(FORCES))
def test_cosimulation_matches_tight_reference(cs_runs, references, case, version):
    out = cs_runs[case, version]
    x_ref, v_ref = references[case]
    np.testing.assert_allclose(out[:, 0], x_ref, rtol=0, atol=CS_TOL)
    np.testing.assert_allclose(out[:, 1], v_ref, rtol=0, atol=CS_TOL)
    assert np.abs(x_ref).max() > 0.1  # the case is not trivially at rest


@pytest.mark.parametrize("case", list(FORCES))
def test_acceleration_output_is_eq9_at_the_current_state_and_input(cs_runs, case):
    out = cs_runs[case, 2]
    u, _ = FORCES[case]
    # a at t_i is f(x_i, v_i, u) with u the force most recently set (u_{i-1}
    # after step i; u_0 in row 0).
    u_now = np.concatenate([[u[0]], u])
    np.testing.assert_allclose(out[:, 2], acceleration(out[:, 0], out[:, 1], u_now), rtol=1e-13, atol=1e-10)


@pytest.mark.parametrize("case", list(FORCES))
def test_fmi2_and_fmi3_give_identical_results(cs_runs, case):
    np.testing.assert_array_equal(cs_runs[case, 2], cs_runs[case, 3])


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", ["u=0 (free, from x0=1)", "u=300"])
def test_model_exchange_through_cvode_matches(fmu_paths, references, case, version):
    u, x0 = FORCES[case]
    result = simulate_fmu(
        str(fmu_paths["vanderpol", version]),
        fmi_type="ModelExchange",
        solver="CVode",
        relative_tolerance=1e-10,
        stop_time=5.0,
        output_interval=DT,
        start_values={"u": float(u[0]), "x0": x0},
    )
    x_ref, v_ref = references[case]
    assert len(result) == N + 1
    np.testing.assert_allclose(result["x"], x_ref, rtol=0, atol=ME_TOL)
    np.testing.assert_allclose(result["v"], v_ref, rtol=0, atol=ME_TOL * 10)


def test_finer_substep_converges_and_coarse_is_worse(unzipped):
    """max_substep is honoured: a 1 ms sub-step is measurably less exact."""
    u = np.full(1000, 300.0)
    x_ref, _ = reference(u, DT)
    errors = {}
    for h in (1e-3, 1e-4):
        d = Driver(unzipped["vanderpol", 2]).initialize(max_substep=h)
        errors[h] = np.abs(run_cs(d, u, DT)[:, 0] - x_ref).max()
        d.free()
    assert errors[1e-4] < 1e-11 < 1e-10 < errors[1e-3]


# -- parameters -------------------------------------------------------------


@pytest.mark.parametrize("version", VERSIONS)
def test_changing_mass_between_steps_changes_the_dynamics(unzipped, version):
    u = np.full(1000, 300.0)
    heavy = dict(EXACT, m=3.0)
    x_ref, v_ref = reference(u, DT, params_at={500: heavy})
    x_unchanged, _ = reference(u, DT)
    d = Driver(unzipped["vanderpol", version]).initialize()
    first = run_cs(d, u[:500], DT)
    d.set(m=3.0)
    rest = np.empty((500, 3))
    for i in range(500):
        d.set(u=u[500 + i])
        d.step(DT)
        rest[i] = d.get("x", "v", "a")
    d.free()
    x = np.concatenate([first[:, 0], rest[:, 0]])
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=CS_TOL)
    assert np.abs(x - x_unchanged).max() > 1e-2
    np.testing.assert_allclose(rest[:, 2], acceleration(rest[:, 0], rest[:, 1], 300.0, heavy), rtol=1e-12)


def test_parameter_sets_are_table_1():
    assert PARAMETER_SETS == {
        "exact": {"m": 1.0, "k": 100.0, "b": 1.2, "d": 1.0, "c": 0.5, "e": 2.0},
        "approx": {"m": 2.0, "k": 130.0, "b": 1.5, "d": 1.3, "c": 0.8, "e": 1.5},
        "generator": {"m": 3.0, "k": 140.0, "b": 2.0, "d": 3.0, "c": 0.6, "e": 1.0},
    }
    # the table of variables names the file, and its "exact" set gives the start values
    table = load_table(VANDERPOL_DIR)
    assert table.parameter_sets_file == VANDERPOL_DIR / "table1.toml"
    assert table.parameter_sets == PARAMETER_SETS
    assert {n: table.by_name(n).start for n in PARAMETER_SETS["exact"]} == PARAMETER_SETS["exact"]
    rows = tomllib.loads((VANDERPOL_DIR / "variables.toml").read_text())["variable"]
    assert not [r["name"] for r in rows if r["name"] in PARAMETER_SETS["exact"] and "start" in r]


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("preset", sorted(PARAMETER_SETS))
def test_presets_set_by_name_give_their_dynamics(unzipped, version, preset):
    params = PARAMETER_SETS[preset]
    u = np.full(300, 300.0)
    d = Driver(unzipped["vanderpol", version]).initialize(**params)
    assert d.get(*params) == list(params.values())
    out = run_cs(d, u, DT)
    d.free()
    x_ref, _ = reference(u, DT, params=params)
    np.testing.assert_allclose(out[:, 0], x_ref, rtol=0, atol=CS_TOL)


# -- state: get/set, serialise, reset, independence ---------------------------


def _steps(d, n, u=300.0):
    out = np.empty((n, 3))
    for i in range(n):
        d.set(u=u + i)  # varying input, so a stale input would show
        d.step(DT)
        out[i] = d.get("x", "v", "a")
    return out


@pytest.mark.parametrize("version", VERSIONS)
def test_get_and_set_fmu_state_is_bit_identical(unzipped, version):
    d = Driver(unzipped["vanderpol", version]).initialize()
    _steps(d, 700)
    t1 = d.time
    state = d.raw.getFMUState() if version == 3 else d.raw.getFMUstate()
    first = _steps(d, 300)
    d.set(m=2.0)  # a parameter change after t1 must be rolled back too
    (d.raw.setFMUState if version == 3 else d.raw.setFMUstate)(state)
    d.time = t1
    again = _steps(d, 300)
    (d.raw.freeFMUState if version == 3 else d.raw.freeFMUstate)(state)
    d.free()
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize("version", VERSIONS)
def test_serialised_state_restores_bit_identically_in_another_instance(unzipped, version):
    fmu = unzipped["vanderpol", version]
    a = Driver(fmu).initialize()
    _steps(a, 400)
    t1 = a.time
    blob = a.state_bytes()
    first = _steps(a, 200)
    b = Driver(fmu).initialize()
    b.restore(blob)
    b.time = t1
    again = _steps(b, 200)
    a.free()
    b.free()
    assert isinstance(blob, bytes) and len(blob) > 0
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize("version", VERSIONS)
def test_reset_gives_a_fresh_instance(unzipped, version):
    d = Driver(unzipped["vanderpol", version]).initialize(x0=0.3)
    fresh = _steps(d, 200)
    d.raw.reset()
    d.time = 0.0
    d.initialize(x0=0.3)
    again = _steps(d, 200)
    d.free()
    np.testing.assert_array_equal(fresh, again)


@pytest.mark.parametrize("version", VERSIONS)
def test_two_instances_in_one_process_are_independent(unzipped, version):
    fmu = unzipped["vanderpol", version]
    solo = {}
    for u in (300.0, -100.0):
        d = Driver(fmu).initialize()
        solo[u] = _steps(d, 300, u)
        d.free()
    a, b = Driver(fmu).initialize(), Driver(fmu).initialize(m=1.0)
    out_a, out_b = np.empty((300, 3)), np.empty((300, 3))
    for i in range(300):
        a.set(u=300.0 + i)
        b.set(u=-100.0 + i)
        a.step(DT)
        b.step(DT)
        out_a[i], out_b[i] = a.get("x", "v", "a"), b.get("x", "v", "a")
    a.free()
    b.free()
    np.testing.assert_array_equal(out_a, solo[300.0])
    np.testing.assert_array_equal(out_b, solo[-100.0])


@pytest.mark.parametrize("version", VERSIONS)
def test_start_values_x0_v0_set_the_initial_state(unzipped, version):
    d = Driver(unzipped["vanderpol", version]).initialize(x0=0.25, v0=-1.5)
    x, v, a = d.get("x", "v", "a")
    d.free()
    assert (x, v) == (0.25, -1.5)
    assert a == acceleration(0.25, -1.5, 0.0)
