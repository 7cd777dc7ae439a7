"""FMUPlant follows the FMI 2.0 / 3.0 state machines after errors: the calls it
makes to the test model ``faulty`` (tests/models/faulty) are recorded through
``fmi_trace`` and compared with the sequences the standards allow."""

from __future__ import annotations

import os

import pytest

from cosim.plants import fmu as plant_mod
from cosim.plants import FMUError, FMUPlant

# the calls that move an instance between states (value access left out)
LIFECYCLE = ("Instantiate", "SetupExperiment", "EnterInitializationMode",
             "ExitInitializationMode", "EnterContinuousTimeMode", "DoStep", "Terminate",
             "FreeInstance", "Reset", "freeLibrary")


def _short(name: str) -> str:
    for p in ("fmi2", "fmi3"):
        if name.startswith(p):
            name = name[len(p):]
    return name


class Trace:
    def __init__(self):
        self.calls: list[tuple[str, object]] = []

    def __call__(self, name, result):
        self.calls.append((_short(name), result))

    def lifecycle(self, collapse_steps: bool = True) -> list[str]:
        out = []
        for name, _ in self.calls:
            if name.startswith("Instantiate"):
                name = "Instantiate"
            if name not in LIFECYCLE:
                continue
            if collapse_steps and name == "DoStep" and out and out[-1] == "DoStep*":
                continue
            out.append("DoStep*" if name == "DoStep" and collapse_steps else name)
        return out

    def after(self, status: int) -> list[str]:
        """Every call after the first that returned ``status``."""
        for i, (_, res) in enumerate(self.calls):
            if isinstance(res, int) and res == status:
                return [n for n, _ in self.calls[i + 1:]]
        raise AssertionError(f"no call returned status {status}: {self.calls}")


def _plant(build_fmu, fmi_version, interface="cs", **params):
    trace = Trace()
    p = FMUPlant(build_fmu("faulty", fmi_version), parameters=params,
                 interface=interface, fmi_trace=trace)
    return p, trace


def _run(p, n=50, dt=1e-3):
    p.reset(0.0)
    for k in range(n):
        p.set_input(0.1)
        p.step(k * dt, dt)


def _init(fmi_version):
    return (["Instantiate"] + (["SetupExperiment"] if fmi_version == 2 else [])
            + ["EnterInitializationMode", "ExitInitializationMode"])


@pytest.mark.parametrize("interface", ["cs", "me"])
def test_normal_run_terminates_then_frees(build_fmu, fmi_version, interface):
    p, trace = _plant(build_fmu, fmi_version, interface)
    _run(p, 20)
    assert p.fmi_state == (plant_mod.STEP if interface == "cs" else plant_mod.CONTINUOUS)
    unzipdir = p.unzipdir
    p.close()
    p.close()  # a second close makes no call
    steps = ["DoStep*"] if interface == "cs" else ["EnterContinuousTimeMode"]
    assert trace.lifecycle() == _init(fmi_version) + steps + ["Terminate", "FreeInstance",
                                                              "freeLibrary"]
    assert p.fmi_state == plant_mod.FREED
    assert not os.path.exists(unzipdir)


def test_closed_without_reset_only_unloads(build_fmu, fmi_version):
    p, trace = _plant(build_fmu, fmi_version)
    p.close()
    assert trace.lifecycle() == ["freeLibrary"]


@pytest.mark.parametrize("param,status,word,code", [
    ("fail_init", "Error", "fmu_init_failed", 3),
    ("fatal_init", "Fatal", "fmu_init_failed", 4),
])
def test_failed_initialisation_is_never_terminated(build_fmu, fmi_version, param, status,
                                                   word, code):
    p, trace = _plant(build_fmu, fmi_version, **{param: True})
    with pytest.raises(FMUError) as ei:
        p.reset(0.0)
    assert ei.value.status == word
    assert f"ExitInitializationMode returned {status}" in str(ei.value)
    unzipdir = p.unzipdir
    p.close()
    assert not os.path.exists(unzipdir)
    if code == 4:
        # after Fatal: no call at all, not even FreeInstance, and no unloading
        assert trace.after(4) == []
        assert trace.lifecycle() == _init(fmi_version)
        assert p.fmi_state == plant_mod.FATAL
    else:
        assert trace.after(3) == ["FreeInstance", "freeLibrary"]
        assert trace.lifecycle() == _init(fmi_version) + ["FreeInstance", "freeLibrary"]
        assert p.fmi_state == plant_mod.FREED


@pytest.mark.parametrize("param,code,word", [
    ("error_at", 3, "fmu_error"),
    ("fatal_at", 4, "fmu_fatal"),
])
def test_error_or_fatal_mid_run(build_fmu, fmi_version, param, code, word):
    p, trace = _plant(build_fmu, fmi_version, **{param: 0.02})
    with pytest.raises(FMUError) as ei:
        _run(p)
    assert ei.value.status == word
    p.close()
    assert trace.lifecycle() == _init(fmi_version) + ["DoStep*"] + (
        ["FreeInstance", "freeLibrary"] if code == 3 else [])
    assert trace.after(code) == (["FreeInstance", "freeLibrary"] if code == 3 else [])
    assert p.fmi_state == (plant_mod.FREED if code == 3 else plant_mod.FATAL)


def test_discard_mid_run_terminates(build_fmu, fmi_version):
    p, trace = _plant(build_fmu, fmi_version, discard_at=0.02)
    with pytest.raises(FMUError) as ei:
        _run(p)
    assert ei.value.status == "fmu_discard"
    # FMI 2.0: the slave is in stepFailed; FMI 3.0: it stays in step mode
    assert p.fmi_state == (plant_mod.STEP_FAILED if fmi_version == 2 else plant_mod.STEP)
    p.close()
    # FMI 2.0 CS: asked whether the slave ended the simulation (it did not)
    asked = ["GetBooleanStatus"] if fmi_version == 2 else []
    assert trace.after(2) == asked + ["Terminate", "FreeInstance", "freeLibrary"]
    assert dict(trace.calls)["Terminate"] == 0
    if fmi_version == 2:
        assert dict(trace.calls)["GetBooleanStatus"] == 0
    assert trace.lifecycle() == _init(fmi_version) + ["DoStep*", "Terminate", "FreeInstance",
                                                      "freeLibrary"]


def test_error_then_reset_runs_again(build_fmu, fmi_version):
    """Reset is the other call FMI allows after Error."""
    p, trace = _plant(build_fmu, fmi_version, error_at=0.02)
    with pytest.raises(FMUError):
        _run(p)
    assert p.fmi_state == plant_mod.ERROR
    p.reset(0.0)
    assert p.fmi_state == plant_mod.STEP
    p.close()
    assert trace.lifecycle() == _init(fmi_version) + ["DoStep*", "Reset"] + \
        _init(fmi_version)[1:] + ["Terminate", "FreeInstance", "freeLibrary"]


def test_fatal_refuses_reset(build_fmu, fmi_version):
    p, trace = _plant(build_fmu, fmi_version, fatal_at=0.0)
    with pytest.raises(FMUError):
        _run(p)
    n = len(trace.calls)
    with pytest.raises(FMUError) as ei:
        p.reset(0.0)
    assert ei.value.status == "fmu_fatal"
    p.close()
    assert len(trace.calls) == n


def test_me_error_mid_run_only_frees(build_fmu, fmi_version):
    p, trace = _plant(build_fmu, fmi_version, "me", error_at=0.01)
    with pytest.raises(FMUError) as ei:
        _run(p)
    assert ei.value.status == "fmu_error"
    p.close()
    assert trace.after(3) == ["FreeInstance", "freeLibrary"]


def test_fmi2_discard_of_a_slave_that_terminated_is_fmu_terminated(build_fmu):
    """fmi2GetBooleanStatus(fmi2Terminated) = true after a discarded step: the
    slave ended the simulation. The faulty model answers false, so its answer
    is turned to true here, after the real call."""
    p, trace = _plant(build_fmu, 2, discard_at=0.02)
    query = p._fn["fmi2GetBooleanStatus"]
    kinds = []

    def says_terminated(c, kind, value):
        kinds.append(kind)
        st = query(c, kind, value)
        value._obj.value = 1
        return st

    p._fn["fmi2GetBooleanStatus"] = says_terminated
    with pytest.raises(FMUError) as ei:
        _run(p)
    assert kinds == [3]  # fmi2Terminated
    assert ei.value.status == "fmu_terminated"
    assert "fmi2DoStep returned Discard at t = 0.02 s; fmi2GetBooleanStatus(fmi2Terminated) " \
           "says the FMU ended the simulation" in str(ei.value)
    assert p.fmi_state == plant_mod.STEP_FAILED
    p.close()
    assert trace.after(2)[-3:] == ["Terminate", "FreeInstance", "freeLibrary"]


def test_fatal_stops_every_live_instance_of_the_fmu(build_fmu, fmi_version):
    """FMI 2.0: after Fatal no instance of that FMU may be called; one loaded
    afterwards has a fresh library and runs."""
    a, trace_a = _plant(build_fmu, fmi_version, fatal_at=0.02)
    b, trace_b = _plant(build_fmu, fmi_version)
    _run(b, 5)
    with pytest.raises(FMUError) as ei:
        _run(a)
    assert ei.value.status == "fmu_fatal"
    assert a.fmi_state == b.fmi_state == plant_mod.FATAL
    n = len(trace_b.calls)
    with pytest.raises(FMUError, match="another instance of this FMU returned Fatal") as eb:
        b.reset(0.0)
    assert eb.value.status == "fmu_fatal"
    a.close()
    b.close()
    assert len(trace_b.calls) == n and trace_a.after(4) == []  # no call, not even Free
    c, trace_c = _plant(build_fmu, fmi_version)
    _run(c, 5)
    c.close()
    assert trace_c.lifecycle()[-3:] == ["Terminate", "FreeInstance", "freeLibrary"]
