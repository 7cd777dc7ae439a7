"""The van der Pol plant FMU, compiled and driven through FMPy."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

import plant_fmu
from _fmu_driver import Driver

VERSIONS = (2, 3)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", ["vanderpol", "duffing", "msd_noacc", "faulty"])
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
def test_acceleration_is_valid_right_after_setting_u(unzipped, version):
    d = Driver(unzipped["vanderpol", version]).initialize()
    d.set(u=150.0)
    (a,) = d.get("a")
    assert a == 2.0 * 150.0 / 1.0  # e*u/m at rest
    d.free()
