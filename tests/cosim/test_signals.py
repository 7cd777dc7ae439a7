"""The signal table in a plant's own units (cosim.signals.plant_units)."""

from cosim.signals import UNITS, plant_units


def test_without_plant_units_the_table_stands():
    assert plant_units(None) == UNITS
    assert plant_units({"u": "", "x": ""}) == UNITS


def test_each_column_takes_the_unit_of_its_role():
    units = plant_units({"u": "N.m", "x": "rad", "v": "rad/s"})
    assert units["x"] == units["x_opt"] == units["residual_max"] == "rad"
    assert units["xd"] == units["xd_opt"] == "rad/s"
    assert units["xdd"] == units["xdd_des"] == "rad/s^2"   # no unit of its own: x per s^2
    assert units["u"] == units["u_max_abs"] == "N.m"
    assert units["time"] == "s" and units["horizon"] == "1" and units["status"] == "1"
