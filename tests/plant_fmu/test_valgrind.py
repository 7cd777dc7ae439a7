"""valgrind memcheck over one full life cycle of the real plant binaries.

A small C driver (tests/valgrind/fmu_cycle.c), compiled against the FMU's own
generated header, dlopens the shared library from the built .fmu and runs instantiate / initialise / 100 steps / get, set and
serialise the FMU state / rejected calls / reset / terminate / free, for
Co-Simulation and Model Exchange. A second driver (tests/valgrind/fmu_faults.c)
runs the fault paths of the ``faulty`` test model with the call sequences
FMUPlant makes after Error, Discard and Fatal; a third
(tests/valgrind/controller_cycle.c) the exported controller FMU (a discrete
model) in a closed loop, its FMU state, its refused calls and a diverging
horizon. memcheck must report no errors
and no definite, indirect or possible leaks (instances abandoned after Fatal
are never freed, by design, and stay reachable).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from plant_fmu.build import find_compiler, fmi_header_dir

DRIVER = Path(__file__).resolve().parents[1] / "valgrind" / "fmu_cycle.c"
FAULTS_DRIVER = DRIVER.with_name("fmu_faults.c")
CONTROLLER_DRIVER = DRIVER.with_name("controller_cycle.c")


def _valgrind() -> str:
    exe = shutil.which("valgrind")
    if exe is None:
        message = "valgrind is not installed (apt-get install valgrind); .ci/run installs it"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return exe


def _memcheck(fmu: Path, name: str, driver: Path, tmp_path: Path) -> str:
    """memcheck's report of ``driver`` run on the FMU's binary (asserted clean)."""
    valgrind = _valgrind()
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(tmp_path / "u")
    lib = next((tmp_path / "u" / "binaries").rglob(f"{name}.so"))
    exe = tmp_path / driver.stem
    subprocess.run(
        [*find_compiler(), "-g", "-O0", "-std=c99", "-Wall", "-Wextra", "-Werror",
         "-I", str(tmp_path / "u" / "sources"), "-I", str(fmi_header_dir()),
         str(driver), "-o", str(exe), "-ldl", "-lm"],
        check=True,
    )
    proc = subprocess.run(
        [valgrind, "--tool=memcheck", "--leak-check=full", "--track-origins=yes",
         "--show-leak-kinds=definite,indirect,possible",
         "--errors-for-leak-kinds=definite,indirect,possible", "--error-exitcode=99",
         str(exe), str(lib)],
        capture_output=True, text=True, timeout=300,
    )
    report = proc.stderr
    assert proc.returncode == 0, report[-4000:]
    assert "ERROR SUMMARY: 0 errors" in report
    assert "definitely lost: 0 bytes" in report or "All heap blocks were freed" in report
    return report


@pytest.mark.parametrize("version", [2, 3])
def test_lifecycle_is_clean_under_memcheck(fmu_paths, tmp_path, version):
    report = _memcheck(fmu_paths["vanderpol", version], "vanderpol", DRIVER, tmp_path)
    # the driver did reach the rejected calls (their messages went to the logger)
    assert "unknown value reference 999" in report and "not finite" in report


@pytest.mark.parametrize("version", [2, 3])
def test_fault_paths_are_clean_under_memcheck(fmu_paths, tmp_path, version):
    report = _memcheck(fmu_paths["faulty", version], "faulty", FAULTS_DRIVER, tmp_path)
    # every injected fault was reached (its message went to the logger)
    for word in ("fail_init is set", "time >= error_at", "time >= discard_at",
                 "fatal_init is set", "time >= fatal_at"):
        assert word in report, word
    assert "2 instances abandoned after Fatal" in report
    assert "possibly lost: 0 bytes" in report or "All heap blocks were freed" in report


@pytest.mark.parametrize("version", [2, 3])
def test_the_controller_fmu_is_clean_under_memcheck(tmp_path, version):
    from cosim.export.controller import export_controller
    from cosim.scenario import load_scenario

    fmu = export_controller(load_scenario(None, ["timing.t_end=0.2"]), tmp_path / "c.fmu",
                            version, build_dir=tmp_path / "build")
    report = _memcheck(fmu, "fpt_controller", CONTROLLER_DRIVER, tmp_path)
    assert "0 failures" in report
    assert "is not the controller's sample time" in report      # the refused step
    assert "the horizon solve diverged at t = 0 s" in report     # the refused read
    assert "offers Co-Simulation only" in report
