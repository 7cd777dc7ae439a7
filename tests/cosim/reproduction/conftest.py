"""One quick reproduction shared by the report tests of this folder."""

from pathlib import Path

import pytest

from cosim.cli import main


@pytest.fixture(scope="session")
def repro(tmp_path_factory) -> Path:
    """One quick reproduction into a temporary folder, through the CLI, against the
    plant FMU the master builds (or finds in its cache) as in real use."""
    out = tmp_path_factory.mktemp("repro") / "out"
    assert main(["reproduce", "--quick", "--out", str(out), "--jobs", "2"]) == 0
    return out
