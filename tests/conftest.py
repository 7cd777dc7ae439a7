"""Shared fixtures of the master's tests: the real compiled FMUs, built once per session.

The FMUs come from ``plant_fmu.build`` (the van der Pol plant) and
``plant_fmu.build_model`` (the test models in ``tests/models/``), cached by the
build step; nothing here stands in for an FMU.
"""

from pathlib import Path

import pytest

MODELS = Path(__file__).resolve().parent / "models"


@pytest.fixture(scope="session")
def build_fmu():
    """``build_fmu(name, fmi_version)``: the path of a built FMU ("vanderpol" or a
    test model under tests/models/)."""
    import plant_fmu

    cache = {}

    def build(name: str = "vanderpol", fmi_version: int = 2) -> Path:
        key = (name, fmi_version)
        if key not in cache:
            if name == "vanderpol":
                cache[key] = Path(plant_fmu.build(fmi_version))
            else:
                cache[key] = Path(plant_fmu.build_model(MODELS / name, fmi_version))
        return cache[key]

    return build


@pytest.fixture(scope="session", params=[2, 3], ids=["fmi2", "fmi3"])
def fmi_version(request):
    return request.param


@pytest.fixture(scope="session")
def vdp_fmu(build_fmu, fmi_version):
    return build_fmu("vanderpol", fmi_version)
