"""The nominal in the plant's own units: a smoothed shape (nominal.shape) or a CSV
time series, chosen by cosim.master.make_nominal (file, else shape, else the
generator)."""

import csv
import math
import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.errors import UserError
from cosim.master import make_nominal, run
from cosim.plants import ModelPlant
from cosim.scenario import load_scenario, scenario_to_toml
from fpt_controller import generator_trajectory, preset, shape_trajectory

SINE = {"amplitude": 0.2, "offset": 0.05, "period": 0.04, "start": 0.01, "smoothing": 0.005}
SINE_SETS = ["nominal.shape=sine"] + [f"nominal.{k}={v}" for k, v in SINE.items()]
TIMING = ("controller_time", "solve_time")


def _columns(out, name="steps.csv"):
    with open(out / name, newline="") as f:
        rows = list(csv.reader(f))
    return {c: [r[i] for r in rows[1:]] for i, c in enumerate(rows[0]) if c not in TIMING}


def _cli(out, *sets, config=None):
    args = ["run", "--model-plant", "--no-plots", "--quiet", "--out", str(out)]
    if config is not None:
        args += ["--config", str(config)]
    for s in sets:
        args += ["--set", s]
    return main(args)


def test_a_shape_set_from_the_cli_is_the_nominal_and_its_scenario_reruns(tmp_path):
    out = tmp_path / "run"
    assert _cli(out, "timing.t_end=0.1", *SINE_SETS) == 0
    x_nom = np.array(_columns(out)["x_nom"], dtype=float)
    np.testing.assert_array_equal(x_nom, shape_trajectory("sine", 100, 1e-3, **SINE))
    # the resolved scenario: the shape's settings as set, and scenario.toml reruns it
    meta = json.loads((out / "run.json").read_text())
    assert meta["scenario"]["nominal"] == {**meta["scenario"]["nominal"], "shape": "sine", **SINE}
    again = load_scenario(out / "scenario.toml")
    assert scenario_to_toml(again) == (out / "scenario.toml").read_text()
    assert _cli(tmp_path / "again", config=out / "scenario.toml") == 0
    assert _columns(tmp_path / "again") == _columns(out)
    assert _columns(tmp_path / "again", "horizons.csv") == _columns(out, "horizons.csv")


def test_times_are_relative_to_t0():
    s = load_scenario(None, ["timing.t0=2.0", "timing.t_end=2.1", *SINE_SETS])
    nom = make_nominal(s, 120)
    assert nom.t0 == 2.0
    np.testing.assert_array_equal(nom.positions, shape_trajectory("sine", 120, 1e-3, **SINE))


def test_offset_from_the_plant():
    """With offset_from_plant the shape starts at the plant's position after
    initialisation (plus offset); without, at offset itself."""
    sets = ["timing.t_end=0.05", "output.progress=off", "nominal.shape=step",
            "nominal.amplitude=0.1", "nominal.offset=0.02", "nominal.start=0.01",
            "nominal.smoothing=0.01"]
    plant = ModelPlant(preset("exact"), x0=0.4)
    rel = run(load_scenario(None, sets + ["nominal.offset_from_plant=true"]), plant=plant)
    assert rel.steps["x_nom"][0] == pytest.approx(0.42, abs=1e-15)
    np.testing.assert_allclose(rel.steps["x_nom"],
                               0.4 + shape_trajectory("step", 50, 1e-3, amplitude=0.1, offset=0.02,
                                                      start=0.01, smoothing=0.01), atol=1e-15)
    absolute = run(load_scenario(None, sets), plant=plant)
    assert absolute.steps["x_nom"][0] == 0.02


def test_file_then_shape_then_generator(tmp_path):
    f = tmp_path / "nominal.csv"
    f.write_text("time,x\n0,0.3\n1,0.3\n")
    s = load_scenario(None, ["timing.t_end=0.05"])
    np.testing.assert_array_equal(make_nominal(s, 20).positions,
                                  generator_trajectory(preset("generator"), 300.0, 1e-3, 19))
    shaped = load_scenario(None, ["timing.t_end=0.05", *SINE_SETS])
    np.testing.assert_array_equal(make_nominal(shaped, 20).positions,
                                  shape_trajectory("sine", 20, 1e-3, **SINE))
    both = load_scenario(None, ["timing.t_end=0.05", *SINE_SETS, f"nominal.file={f}"])
    np.testing.assert_array_equal(make_nominal(both, 20).positions, np.full(20, 0.3))


@pytest.mark.parametrize("sets, key", [
    (["nominal.shape=square"], "nominal.shape"),
    (["nominal.shape=step", "nominal.smoothing=0"], "nominal.smoothing"),
    (["nominal.shape=ramp", "nominal.smoothing=0.0"], "nominal.smoothing"),
    (["nominal.shape=sine", "nominal.smoothing=-1"], "nominal.smoothing"),
    (["nominal.shape=ramp", "nominal.period=0"], "nominal.period"),
    (["nominal.shape=sine", "nominal.start=-0.5"], "nominal.start"),
    (["nominal.shape=multisine", "nominal.harmonics=0"], "nominal.harmonics"),
    (["nominal.shape=sine", "nominal.amplitude=inf"], "nominal.amplitude"),
    (["nominal.shape=sine", "nominal.harmonics=2.5"], "nominal.harmonics"),
])
def test_shape_settings_are_checked(sets, key):
    with pytest.raises(UserError, match=f"setting '{key}'"):
        load_scenario(None, sets)


def test_shape_settings_unused_without_a_shape_are_not_checked():
    s = load_scenario(None, ["nominal.smoothing=0", "nominal.shape=sine"])
    assert s.nominal.smoothing == 0.0          # unsmoothed sine: allowed
    assert load_scenario(None, ["nominal.period=0"]).nominal.period == 0.0


def test_csv_in_the_plants_units_shorter_than_the_run(tmp_path):
    """Angles in rad, a byte-order mark, 20 ms of samples for a 50 ms run: used as
    they are, interpolated, the last value held."""
    f = tmp_path / "angle.csv"
    f.write_bytes("time,phi\n0.0,0.0\n0.01,0.5\n0.02,0.25\n".encode("utf-8-sig"))
    s = load_scenario(None, ["timing.t_end=0.05", f"nominal.file={f}", "nominal.column=phi"])
    x = make_nominal(s, 60).positions
    t = 1e-3 * np.arange(60)
    np.testing.assert_allclose(x, np.interp(t, [0.0, 0.01, 0.02], [0.0, 0.5, 0.25]), atol=1e-15)
    assert x[10] == 0.5 and np.all(x[20:] == 0.25)


def test_a_mass_spring_damper_follows_a_step_in_metres(build_fmu, tmp_path):
    """msd (m = 0.5 kg, k = 40 N/m): a smoothed 5 cm step, the tracking cost scaled
    to the plant's centimetres (horizon.a_x), is followed within a few mm."""
    f = build_fmu("msd", 2)
    s = load_scenario(None, [f"plant.fmu={f}", 'plant.map={u="F_act",x="s",v="s_dot",a="s_ddot"}',
                             "horizon.solver=newton", "horizon.a_x=0.01", "timing.t_end=0.5",
                             "models.approx=exact",  # named: the paper's default is refused
                             "nominal.shape=step", "nominal.amplitude=0.05", "nominal.start=0.1",
                             "nominal.smoothing=0.05", "output.progress=off"])
    r = run(s, out_dir=tmp_path)
    assert r.ok
    assert r.steps["x_nom"][-1] == pytest.approx(0.05, abs=5e-4)    # 1 - 9 exp(-8) of the step
    assert r.summary["max_nominal_err"] < 0.01


def test_a_generated_nominal_is_made_once_per_process_for_the_same_inputs():
    """A sweep's runs that do not vary the generator share its nominal: the
    kept one equals a fresh integration bit for bit; other inputs, including a
    start at -0.0 instead of 0.0, make their own."""
    s = load_scenario(None, ["timing.t_end=0.3"])
    first = make_nominal(s, 310, 0.0, 0.0)
    fresh = generator_trajectory(preset("generator"), 300.0, 1e-3, 309, 0.0, 0.0)
    assert np.array_equal(first.positions, fresh) and not first.positions.flags.writeable
    again = make_nominal(load_scenario(None, ["timing.t_end=0.3"]), 310, 0.0, 0.0)
    assert again is first
    other = make_nominal(load_scenario(None, ["timing.t_end=0.3", "nominal.force=250"]), 310,
                         0.0, 0.0)
    assert other is not first and np.array_equal(
        other.positions, generator_trajectory(preset("generator"), 250.0, 1e-3, 309, 0.0, 0.0))
    negative_zero = make_nominal(s, 310, -0.0, 0.0)
    assert negative_zero is not first and str(negative_zero.positions[0]) == "-0.0"
    moved = make_nominal(s, 310, 0.01, 0.0)
    assert np.array_equal(moved.positions,
                          generator_trajectory(preset("generator"), 300.0, 1e-3, 309, 0.01, 0.0))


# --- a nominal that starts where the plant is (nominal.hold, nominal.join) ---------------

#: A mass-spring-damper (50 N/m, 2 N.s/m, 1 kg) as plant and model, starting 0.1 m
#: off its equilibrium (5 N hold it there) at 1 m/s.
MOVING = '{f = {x = -50.0, v = -2.0}, g = {"1" = 1.0}}'
MOVING_SETS = ["plant.kind=model", f"models.plant={MOVING}", f"models.approx={MOVING}",
               "plant.x0=0.1", "plant.v0=1.0", "nominal.shape=sine", "nominal.amplitude=0.002",
               "nominal.period=1", "nominal.start=0.1", "nominal.offset_from_plant=true",
               "limits.u_min=-4", "limits.u_max=4", "timing.t_end=2", "output.progress=off"]


def test_a_joined_nominal_starts_at_the_plants_state_and_is_held_where_the_force_allows():
    s = load_scenario(None, MOVING_SETS + ["nominal.hold=true", "nominal.join=0.1"])
    x = make_nominal(s, 2100, 0.1, 1.0).positions
    assert x[0] == 0.1
    assert (x[1] - x[0]) / 1e-3 == pytest.approx(1.0, abs=0.01)        # leaves at 1 m/s
    # the shape about the nearest position 2 N (half the range) hold: 50 x = 2
    shape = shape_trajectory("sine", 2100, 1e-3, amplitude=0.002, period=1.0, start=0.1,
                             smoothing=0.05)
    np.testing.assert_allclose(x[-200:], 0.04 + shape[-200:], atol=0.01 * np.ptp(shape))
    held = load_scenario(None, MOVING_SETS + ["nominal.hold=true"])
    np.testing.assert_allclose(make_nominal(held, 2100, 0.1, 1.0).positions, 0.04 + shape,
                               rtol=0, atol=1e-12)


def test_a_run_follows_the_joined_nominal():
    """The plant leaves its moving start on the nominal instead of jumping to a
    shape that starts at rest (RMS(x - x_nom) 38 times the shape's range without
    the join, measured on the moving_mass FMU)."""
    sets = MOVING_SETS + ["nominal.hold=true", "nominal.join=0.1", "horizon.solver=newton",
                          "horizon.a_x=0.001", "horizon.a_u=4", "horizon.start=measured"]
    r = run(load_scenario(None, sets))
    x, x_nom = r.steps["x"], r.steps["x_nom"]
    assert x_nom[0] == x[0] == 0.1
    assert math.sqrt(np.mean((x - x_nom) ** 2)) <= 0.05 * np.ptp(x_nom)


@pytest.mark.parametrize("sets, message", [
    (["nominal.hold=true"], "apply to a shape"),
    (["nominal.join=0.1"], "apply to a shape"),
    (["nominal.shape=sine", "nominal.join=-1"], "'nominal.join' must be >= 0"),
    (["nominal.shape=sine", "nominal.file=x.csv", "nominal.hold=true"], "apply to a shape"),
])
def test_hold_and_join_settings_are_checked(sets, message):
    with pytest.raises(UserError, match=message):
        load_scenario(None, sets)


@pytest.mark.parametrize("model, limits, message", [
    # a weight of 0.2 N on a damper: 0.2 N hold it anywhere
    ('{f = {"1" = -0.2, v = -2.0}, g = {"1" = 1.0}}', ["limits.u_min=-0.1", "limits.u_max=0.1",
     "nominal.hold=true"],
     r"cannot hold the plant.*--set limits.u_min=-0.4 --set limits.u_max=0.4"),
    (MOVING, ["limits.u_min=-0.5", "limits.u_max=0.5", "nominal.join=0.1"],
     r"does not join the nominal's shape within 2.099 s.*--set limits.u_min=-"),
])
def test_a_force_range_that_cannot_hold_or_join_is_refused_with_one_that_would(model, limits,
                                                                               message):
    sets = [s for s in MOVING_SETS if not s.startswith(("limits.", "models.approx"))]
    s = load_scenario(None, sets + [f"models.approx={model}"] + limits)
    with pytest.raises(UserError, match=message):
        make_nominal(s, 2100, 0.1, 1.0)
