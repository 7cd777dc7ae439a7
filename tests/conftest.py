"""Shared fixtures: the plant and test-model FMUs, built once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

import plant_fmu

MODELS_DIR = Path(__file__).resolve().parent / "models"
TEST_MODELS = ("duffing", "msd_noacc", "faulty")


@pytest.fixture(scope="session")
def fmu_build_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fmus")


@pytest.fixture(scope="session")
def fmu_paths(fmu_build_dir) -> dict[tuple[str, int], Path]:
    """(model name, FMI version) -> compiled .fmu, for the plant and the test models."""
    paths = {}
    for version in (2, 3):
        paths["vanderpol", version] = plant_fmu.build(version, fmu_build_dir)
        for name in TEST_MODELS:
            paths[name, version] = plant_fmu.build_model(MODELS_DIR / name, version, fmu_build_dir)
    return paths


@pytest.fixture(scope="session")
def unzipped(fmu_paths):
    """(model name, FMI version) -> extracted FMU with its model description."""
    from _fmu_driver import Unzipped

    return {key: Unzipped(path) for key, path in fmu_paths.items()}


# --- the master's tests (cosim) ----------------------------------------------------------

@pytest.fixture(scope="session")
def build_fmu(fmu_paths):
    """``build_fmu(name, fmi_version)``: the compiled FMU of the van der Pol plant
    ("vanderpol") or of a test model under tests/models/ (real FMUs, no stand-ins)."""

    def build(name: str = "vanderpol", fmi_version: int = 2) -> Path:
        return Path(fmu_paths[name, fmi_version])

    return build


@pytest.fixture(scope="session", params=[2, 3], ids=["fmi2", "fmi3"])
def fmi_version(request):
    return request.param


@pytest.fixture(scope="session")
def vdp_fmu(build_fmu, fmi_version):
    return build_fmu("vanderpol", fmi_version)
