"""Discrete-time models of plant_fmu ([model] kind = "discrete"): the variable
table's checks, and the test model accumulator built and driven through FMPy
(FMI 2.0 and 3.0): Co-Simulation only, direct feedthrough, doStep committing
the memory, FMU states holding it, a read the model refuses."""

import shutil

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from _fmu_driver import Driver
from conftest import MODELS_DIR
from plant_fmu.modeltable import TableError, load_table, model_description_xml

ACC = MODELS_DIR / "accumulator"


def _copy(tmp_path, edit=None, drop=()):
    folder = tmp_path / "accumulator"
    shutil.copytree(ACC, folder)
    for name in drop:
        (folder / name).unlink()
    if edit:
        path = folder / "variables.toml"
        path.write_text(edit(path.read_text()))
    return folder


@pytest.mark.parametrize("edit, drop, words", [
    (lambda t: t.replace('kind = "discrete"', 'kind = "sampled"'), (), "kind must be one of"),
    (None, ("model_memory.h",), "model_memory.h"),
    (lambda t: t + '\n[[variable]]\nname = "q"\nvr = 40\nstate = true\ninitial = "calculated"\n'
     '\n[[variable]]\nname = "der(q)"\nvr = 41\nderivative = "q"\ninitial = "calculated"\n',
     (), "no continuous states"),
    (lambda t: t.replace("dependencies = []", 'dependencies = ["gain"]'), (), "not inputs"),
    (lambda t: t.replace('description = "rate"', 'description = "rate"\ndependencies = ["w"]'),
     (), "belongs to an output"),
])
def test_the_table_checks_a_discrete_model(tmp_path, edit, drop, words):
    with pytest.raises(TableError, match=words):
        load_table(_copy(tmp_path, edit, drop))


def test_the_model_descriptions_offer_co_simulation_and_dependencies():
    table = load_table(ACC)
    assert table.discrete and "max_substep" not in {v.name for v in table.variables}
    for version in (2, 3):
        xml = model_description_xml(table, version, "{x}")
        assert "<ModelExchange" not in xml
        assert 'canHandleVariableCommunicationStepSize="false"' in xml
    assert '<Unknown index="5" dependencies="4"/>' in model_description_xml(table, 2, "{x}")
    assert '<Unknown index="6" dependencies=""/>' in model_description_xml(table, 2, "{x}")
    assert '<Output valueReference="30" dependencies="20"/>' in model_description_xml(table, 3, "{x}")


@pytest.fixture(params=[2, 3])
def acc(request, unzipped):
    return unzipped["accumulator", request.param]


def test_valid_and_co_simulation_only(acc, fmu_paths):
    assert validate_fmu(str(acc.path)) == []
    assert read_model_description(str(acc.path)).modelExchange is None
    with pytest.raises(Exception):
        Driver(acc, kind="me")


def test_feedthrough_steps_and_fmu_states(acc):
    drv = Driver(acc).initialize(w=2.0)
    assert drv.get("y") == [1.0]                     # gain * w, before any step
    drv.set(w=4.0)
    assert drv.get("y") == [2.0]                     # the input acts at once
    drv.step(0.1)                                    # sum += 4 * 0.1
    assert drv.get("y")[0] == pytest.approx(0.4 + 2.0, abs=1e-15)
    saved = drv.state_bytes()
    drv.step(0.1)
    drv.step(0.1)
    assert drv.get("y")[0] == pytest.approx(1.2 + 2.0, abs=1e-15)
    drv.restore(saved)                               # the memory comes back with the state
    assert drv.get("y")[0] == pytest.approx(0.4 + 2.0, abs=1e-15)
    drv.free()


def test_a_read_the_model_refuses_fails_with_its_message(acc):
    drv = Driver(acc).initialize(w=1.0)
    drv.set(w=1000.0)
    with pytest.raises(FMICallException):
        drv.get("y")
    assert any("accumulator: |y| is beyond limit" in m for m in drv.log.messages)
    with pytest.raises(FMICallException):
        drv.step(0.1)                                # the instance is in the error state
    drv.free()
