"""Variables beyond scalar Float64, through real compiled test models: the FMI 3.0
model typed3 (tests/models/typed3: roles on array elements, Float32 and integer
variables, start values of every type, and its description-only variant with
clocks) and msd_int (an FMI 2.0 Integer / FMI 3.0 Int32 force with min and max)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from cosim.cli import main
from cosim.errors import UserError
from cosim.plants import FMUError, FMUPlant

DT = 1e-3


def _trajectory(plant: FMUPlant, u: float, n: int) -> np.ndarray:
    """``(x, v, a)`` after each of ``n`` steps of constant force ``u``."""
    plant.reset(0.0)
    out = []
    for k in range(n):
        plant.set_input(u)
        plant.step(k * DT, DT)
        out.append(plant.outputs())
    return np.array(out)


def _run(fmu, mapping, u=50.0, n=200, parameters=None) -> np.ndarray:
    """:func:`_trajectory` of a new FMUPlant of ``fmu``."""
    with FMUPlant(fmu, mapping, parameters) as p:
        return _trajectory(p, u, n)


def test_the_test_fmus_pass_fmpy_validation(typed3_fmu, clocked3_fmu):
    assert validate_fmu(str(typed3_fmu)) == []
    assert validate_fmu(str(clocked3_fmu)) == []


# --- roles on array elements ----------------------------------------------------------

def test_an_array_element_is_read_by_its_1_based_index(typed3_fmu):
    """pos[i] = gains[i] * x with gains = 1 2 3: pos[1] is the position itself,
    and it matches FMPy's own simulation of the FMU."""
    first = _run(typed3_fmu, {"u": "F", "x": "pos[1]", "v": "vel32", "a": "acc"})
    third = _run(typed3_fmu, {"u": "F", "x": "pos[3]", "v": "vel32", "a": "acc"})
    assert abs(first[-1, 0]) > 0.1
    np.testing.assert_allclose(third[:, 0], 3 * first[:, 0], rtol=1e-12)
    ref = simulate_fmu(str(typed3_fmu), stop_time=200 * DT, step_size=DT, output_interval=DT,
                       start_values={"F": 50.0}, output=["pos"])
    np.testing.assert_allclose(first[:, 0], ref["pos"][1:201, 0], rtol=1e-12, atol=1e-15)


def test_an_element_of_a_2d_array_is_numbered_row_by_row(typed3_fmu):
    """table[i, j] = i * gains[j] * x: table[2,3] is 2 * 3 = 6 times pos[1]."""
    first = _run(typed3_fmu, {"u": "F", "x": "pos[1]"})
    cell = _run(typed3_fmu, {"u": "F", "x": "table[2,3]"})
    row1 = _run(typed3_fmu, {"u": "F", "x": "table[1, 2]"})
    np.testing.assert_allclose(cell[:, 0], 6 * first[:, 0], rtol=1e-12)
    np.testing.assert_allclose(row1[:, 0], 2 * first[:, 0], rtol=1e-12)


def test_the_force_on_an_array_element_keeps_the_other_elements(typed3_fmu):
    """The FMU sums the forces F and Fv[1], Fv[2]: with Fv = [5, 0] as start
    values and u on Fv[2], it feels 5 + u; acc = force at rest (m = 1)."""
    with FMUPlant(typed3_fmu, {"u": "Fv[2]", "x": "pos[1]", "a": "acc"},
                  {"Fv": [5.0, 0.0]}) as p:
        p.reset(0.0)
        for u in (10.0, -3.0):
            p.set_input(u)
            assert p.outputs()[2] == 5.0 + u
        assert p._fmu.getFloat64([24], nValues=2) == [5.0, -3.0]
    elements = _run(typed3_fmu, {"u": "Fv[1]", "x": "pos[1]"}, u=30.0)
    scalar = _run(typed3_fmu, {"u": "F", "x": "pos[1]"}, u=30.0)
    np.testing.assert_array_equal(elements, scalar)


@pytest.mark.parametrize("name, needle", [
    ("pos", r"'pos' is an array of shape \(3,\); map one element, e.g. x=pos\[1\]"),
    ("table", r"'table' is an array of shape \(2, 3\); map one element, e.g. x=table\[1,1\]"),
    ("table[3,1]", r"no such element of 'table', an array of shape \(2, 3\)"),
    ("table[1]", r"no such element of 'table'"),
    ("pos[4]", r"no such element of 'pos', an array of shape \(3,\)"),
    ("pos[0]", r"no such element of 'pos'"),
    ("pos[1,1]", r"no such element of 'pos'"),
    ("acc[1]", r"'acc' is a scalar, not an array"),
    ("nothing[1]", r"the FMU has no variable 'nothing\[1\]'"),
])
def test_a_whole_array_or_a_wrong_element_is_refused_at_setup(typed3_fmu, name, needle):
    with pytest.raises(UserError, match=needle) as exc:
        FMUPlant(typed3_fmu, {"u": "F", "x": name})
    assert "pos[1] [output, m]" in str(exc.value)  # the candidates name the elements


def test_a_whole_array_mapping_ends_the_run_before_the_first_step(typed3_fmu, tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "--plant", str(typed3_fmu), "--map", "u=F,x=pos", "--t-end", "0.05",
               "--no-plots", "--out", str(out), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "array of shape (3,)" in err and "Traceback" not in err
    assert not out.exists()        # refused in the setup: nothing written


# --- Float32 and integer variables ----------------------------------------------------

def test_float32_roles_follow_the_float64_ones(typed3_fmu):
    f64 = _run(typed3_fmu, {"u": "F", "x": "pos[1]", "v": "vel32", "a": "acc"}, u=40.0)
    f32 = _run(typed3_fmu, {"u": "F32", "x": "pos32", "v": "vel32", "a": "acc"}, u=40.0)
    np.testing.assert_allclose(f32[:, 0], f64[:, 0], rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(f32[:, 1], f64[:, 1])  # vel32 is read the same way
    # 40.3 is not a Float32: what the FMU gets is the nearest one
    with FMUPlant(typed3_fmu, {"u": "F32", "x": "pos32", "a": "acc"}) as p:
        p.reset(0.0)
        p.set_input(40.3)
        assert p.outputs()[2] == float(np.float32(40.3)) != 40.3


@pytest.mark.parametrize("name, u, applied", [
    ("F_int", 10.4, 10.0), ("F_int", -10.6, -11.0), ("F_int", 2.5, 2.0), ("F_int", 3.5, 4.0),
    ("F_int", 1e12, 2.0 ** 31 - 1), ("F8", 500.0, 127.0), ("F8", -1e3, -128.0),
    ("F8", float("inf"), 127.0), ("F8", 99.5, 100.0),
])
def test_a_force_on_an_integer_input_is_rounded_and_clipped(typed3_fmu, name, u, applied):
    """acc = (F - c v - k x) / m with m = 1 at rest: the force the FMU got."""
    with FMUPlant(typed3_fmu, {"u": name, "x": "pos[1]", "a": "acc"}) as p:
        p.reset(0.0)
        p.set_input(u)
        assert p.outputs()[2] == applied


@pytest.mark.parametrize("u, applied", [(10.4, 10), (2.5, 2), (-7.5, -8), (1000.0, 100),
                                        (-1e9, -100)])
def test_an_integer_force_is_clipped_to_the_variables_min_max(build_fmu, fmi_version, u, applied):
    """msd_int's F_act is an FMI 2.0 Integer / FMI 3.0 Int32 with min -100, max 100;
    s_ddot = F_act / m at rest, m = 0.5."""
    with FMUPlant(build_fmu("msd_int", fmi_version), {"u": "F_act", "x": "s", "v": "s_dot",
                                                      "a": "s_ddot"}) as p:
        p.reset(0.0)
        p.set_input(u)
        assert p.outputs()[2] == 2 * applied


@pytest.mark.parametrize("interface", ["cs", "me"])
def test_an_integer_force_moves_the_plant_as_the_rounded_real_one(build_fmu, fmi_version,
                                                                   interface):
    mapping = {"u": "F_act", "x": "s", "v": "s_dot", "a": "s_ddot"}
    runs = []
    for model, u in (("msd_int", 12.3), ("msd", 12.0)):
        with FMUPlant(build_fmu(model, fmi_version), mapping, interface=interface) as p:
            runs.append(_trajectory(p, u, 200))
    assert abs(runs[0][-1, 0]) > 0.1
    np.testing.assert_array_equal(runs[0], runs[1])


def test_an_integer_input_drives_the_run_as_the_rounded_float_one(typed3_fmu):
    ints = _run(typed3_fmu, {"u": "F_int", "x": "pos[1]", "v": "vel32", "a": "acc"}, u=49.7)
    floats = _run(typed3_fmu, {"u": "F", "x": "pos[1]", "v": "vel32", "a": "acc"}, u=50.0)
    np.testing.assert_array_equal(ints, floats)


def test_a_nan_force_on_an_integer_input_is_an_fmu_error(typed3_fmu):
    with FMUPlant(typed3_fmu, {"u": "F_int", "x": "pos[1]"}) as p:
        p.reset(0.0)
        with pytest.raises(FMUError, match="not a number"):
            p.set_input(float("nan"))


def test_a_typed_mapping_runs_the_controller(typed3_fmu, tmp_path):
    out = tmp_path / "run"
    rc = main(["run", "--plant", str(typed3_fmu), "--map", "u=F_int,x=pos[1],v=vel32,a=acc",
               "--set", 'models.approx={ f = { x = -100.0, v = -2.0 }, g = { "1" = 1.0 } }',
               "--set", "nominal.shape=sine", "--set", "nominal.amplitude=0.05",
               "--set", "nominal.period=0.5", "--solver", "newton", "--start", "measured",
               "--t-end", "0.3", "--no-plots", "--out", str(out), "--quiet"])
    assert rc == 0
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "ok"
    assert info["fmu"]["mapping"] == {"u": "F_int", "x": "pos[1]", "v": "vel32", "a": "acc"}
    # an element has its array's unit (pos: declared type Position, m); F_int has none
    assert info["fmu"]["units"] == {"u": "", "x": "m", "v": "m/s", "a": "m/s2"}
    assert info["units"]["x"] == "m" and info["units"]["u"] == "N"
    steps = np.genfromtxt(out / "steps.csv", delimiter=",", names=True)
    assert len(steps) == 300 and np.ptp(steps["x"]) > 0.01


# --- start values (--param) -----------------------------------------------------------

def test_parameters_of_every_settable_type(typed3_fmu):
    """k (Float32), gains (Float64 array), steps (Int32), label (String): the
    static deflection under F is F / k, and pos[i] = gains[i] x."""
    params = {"k": 400.0, "gains": [1, 2, 5], "steps": 20, "label": "a label", "c": 40.0}
    with FMUPlant(typed3_fmu, {"u": "F", "x": "pos[3]", "a": "acc"}, params) as p:
        x = _trajectory(p, 100.0, 2000)[-1, 0]
        assert p._fmu.getString([8]) == ["a label"]
        assert p._fmu.getInt32([6]) == [20]
    assert x == pytest.approx(5 * 100.0 / 400.0, rel=1e-4)


def test_a_boolean_parameter(typed3_fmu):
    frozen = _run(typed3_fmu, {"u": "F", "x": "pos[1]"}, parameters={"frozen": True})
    assert np.all(frozen[:, 0] == 0.0)


def test_parameters_on_the_command_line(typed3_fmu, tmp_path):
    out = tmp_path / "run"
    rc = main(["run", "--plant", str(typed3_fmu), "--map", "u=F,x=pos[2],v=vel32,a=acc",
               "--param", "gains=[1.0, 1.0, 1.0]", "--param", "k=150", "--param", "steps=5",
               "--param", "frozen=false", "--param", 'label="run"',
               "--set", "nominal.shape=sine", "--set", "nominal.amplitude=0.05",
               "--set", "models.approx=exact",      # a model named: no identification first
               "--t-end", "0.1", "--no-plots", "--out", str(out), "--quiet"])
    assert rc == 0


@pytest.mark.parametrize("params, needle", [
    ({"n": 2}, "'n' is a structural parameter (it sets the size of gains, pos, table)"),
    ({"gains": [1.0, 2.0]}, "'gains' is an array of shape (3,): give all 3 values"),
    ({"gains": 1.0}, "'gains' is an array of shape (3,)"),
    ({"k": [1.0]}, "'k' is a scalar, got a list of 1 values"),
    ({"steps": 2.5}, "'steps' is of type Int32, got 2.5 (an integer)"),
    ({"F8": 300}, "'F8' is of type Int8, whose values are -128..127; got 300"),
    ({"k": True}, "'k' is of type Float32, got True"),
    ({"frozen": 1}, "'frozen' is of type Boolean, got 1 (true or false)"),
    ({"label": 3}, "'label' is of type String, got 3 (a quoted string)"),
    ({"m": float("inf")}, "'m' must be finite"),
    ({"pos": 1.0}, "'pos' (output, continuous) cannot be set"),
    ({"time": 1.0}, "'time' (independent, continuous) cannot be set"),
])
def test_a_parameter_that_cannot_be_set_is_refused_at_setup(typed3_fmu, params, needle):
    with pytest.raises(UserError) as exc:
        FMUPlant(typed3_fmu, {"u": "F", "x": "pos[1]"}, params)
    assert needle in str(exc.value)
    assert "settable: m, k, c, gains, steps, frozen, label, F, F32, F_int, F8, Fv" in \
        str(exc.value)


def test_a_structural_parameter_on_the_command_line(typed3_fmu, tmp_path, capsys):
    rc = main(["run", "--plant", str(typed3_fmu), "--map", "u=F,x=pos[1]", "--param", "n=2",
               "--t-end", "0.05", "--no-plots", "--out", str(tmp_path / "run"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "'n' is a structural parameter" in err and "Traceback" not in err


# --- inspect --------------------------------------------------------------------------

def _inspect(fmu, capsys) -> str:
    assert main(["inspect", str(fmu)]) == 0
    return capsys.readouterr().out


def _row(out: str, name: str) -> list[str]:
    return next(line.split() for line in out.splitlines() if line.split()[:1] == [name])


def test_inspect_shows_shapes_structural_parameters_and_units(typed3_fmu, capsys):
    out = _inspect(typed3_fmu, capsys)
    assert _row(out, "pos")[:6] == ["pos", "output", "continuous", "Float64", "[n=3]", "m"]
    assert _row(out, "gains")[:5] == ["gains", "parameter", "fixed", "Float64", "[n=3]"]
    assert _row(out, "k")[:5] == ["k", "parameter", "fixed", "Float32", "N/m"]
    assert _row(out, "table")[:6] == ["table", "output", "continuous", "Float64", "[2,n=3]", "m"]
    assert _row(out, "Fv")[:7] == ["Fv", "input", "continuous", "Float64", "[2]", "N", "0"]
    assert "  n = 3 (UInt64; sets the size of gains, pos, table)" in out
    assert "  N = kg.m.s-2 (display units: kN)" in out
    assert "  N.s/m = kg.s-1" in out
    assert "inputs for the force u:       F, Fv[1], Fv[2], F32, F_int, F8" in out
    assert ("outputs for x, v, a:          pos[1], pos[2], pos[3], table[1,1], table[1,2], "
            "table[1,3], ..., table[2,3], vel32, acc, pos32") in out
    assert "clocks" not in out


def test_inspect_suggests_an_element_of_an_array_and_the_suggestion_runs(typed3_fmu, capsys):
    out = _inspect(typed3_fmu, capsys)
    line = next(x for x in out.splitlines() if x.startswith("suggested mapping"))
    suggestion = line.split("--map ")[1]
    assert suggestion == "u=F,x=pos[1],v=vel32,a=acc"   # vel32: m/s, the unit of pos per second
    mapping = dict(item.split("=") for item in suggestion.split(","))
    with FMUPlant(typed3_fmu, mapping) as p:
        traj = _trajectory(p, 50.0, 20)
    assert np.all(np.isfinite(traj)) and traj[-1, 0] > 0


def test_inspect_describes_clocks_without_loading_a_binary(clocked3_fmu, capsys):
    """clocked3 has no binary at all: inspect reads only its model description."""
    out = _inspect(clocked3_fmu, capsys)
    assert _row(out, "tick")[:4] == ["tick", "output", "discrete", "Clock"]
    assert "  tick (output, interval constant; updates sampled)" in out
    assert "  trigger (input, interval triggered; updates counter)" in out
    # clocked variables are not offered for the roles, and are refused when mapped
    assert "sampled" not in out.split("outputs for x, v, a:")[1].splitlines()[0]
    assert "counter" not in out.split("inputs for the force u:")[1].splitlines()[0]
    assert "F_int" in out.split("inputs for the force u:")[1].splitlines()[0]
    with pytest.raises(UserError, match="'sampled' changes only when its clock tick ticks"):
        FMUPlant(clocked3_fmu, {"u": "F", "x": "sampled"})
