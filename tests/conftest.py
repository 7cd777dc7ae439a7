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
