"""FMUPlant against the real compiled FMUs: loading, mapping, status codes, estimates.

Every bad-input case must end in one UserError whose message names the cause.
"""

from pathlib import Path

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.plants import FMUError, FMUPlant, ModelPlant, Plant, describe_fmu

from _fmu_files import malformed, not_a_zip, without_binaries, without_inputs, \
    zip_without_model_description


def test_protocol_and_steps(vdp_fmu):
    p = FMUPlant(vdp_fmu)
    try:
        assert isinstance(p, Plant)
        p.reset(0.0)
        assert p.outputs()[:2] == (0.0, 0.0)
        p.set_input(300.0)
        x, v, a = p.outputs()
        assert a == pytest.approx(2.0 * 300.0 / 1.0)  # e u / m at rest, read before doStep
        for k in range(100):
            p.set_input(300.0)
            p.step(k * 1e-3, 1e-3)
        x1 = p.outputs()[0]
        assert 0.1 < x1 < 3.0
        p.reset(0.0)  # reset restarts from the start values
        assert p.outputs()[:2] == (0.0, 0.0)
        assert p.fmu_info["guid"] and p.fmu_info["fmi_version"].startswith(("2", "3"))
    finally:
        p.close()


def test_parameters_by_name(vdp_fmu):
    p = FMUPlant(vdp_fmu, parameters={"x0": 0.25, "m": 2.0})
    try:
        p.reset(0.0)
        x, v, a = p.outputs()
        assert x == 0.25
        p.set_input(0.0)
        # a = (-k x - b (x^2 - d) v - c x^3) / m with the exact preset and m = 2
        assert p.outputs()[2] == pytest.approx((-100 * 0.25 - 0.5 * 0.25**3) / 2.0)
    finally:
        p.close()


def test_matches_model_plant_open_loop(vdp_fmu):
    from fpt_controller import preset

    p = FMUPlant(vdp_fmu)
    m = ModelPlant(preset("exact"))
    try:
        p.reset(0.0)
        for k in range(500):
            u = 300.0 * np.sin(20 * k * 1e-3)
            p.set_input(u)
            m.set_input(u)
            assert p.outputs()[2] == pytest.approx(m.outputs()[2], abs=1e-9)
            p.step(k * 1e-3, 1e-3)
            m.step(k * 1e-3, 1e-3)
        np.testing.assert_allclose(p.outputs()[:2], m.outputs()[:2], atol=1e-9)
    finally:
        p.close()


def test_nonexistent_path(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        FMUPlant(tmp_path / "nope.fmu")


def test_not_a_zip(tmp_path):
    with pytest.raises(UserError, match="not a zip archive"):
        FMUPlant(not_a_zip(tmp_path / "plain.fmu"))


def test_zip_without_model_description(tmp_path):
    with pytest.raises(UserError, match="no modelDescription.xml"):
        FMUPlant(zip_without_model_description(tmp_path / "other.fmu"))


def test_malformed_model_description(vdp_fmu, tmp_path):
    with pytest.raises(UserError, match="malformed modelDescription.xml"):
        FMUPlant(malformed(vdp_fmu, tmp_path / "bad.fmu"))


def test_no_binary_for_this_platform(vdp_fmu, tmp_path):
    with pytest.raises(UserError, match="no binary for this platform"):
        FMUPlant(without_binaries(vdp_fmu, tmp_path / "nobin.fmu"))


def test_mapping_to_missing_variable_lists_candidates(vdp_fmu):
    with pytest.raises(UserError) as exc:
        FMUPlant(vdp_fmu, mapping={"u": "F", "x": "pos"})
    msg = str(exc.value)
    assert "no variable 'F'" in msg and "no variable 'pos'" in msg
    assert "u [input" in msg and "x [output" in msg  # the candidates


def test_mapping_wrong_causality(vdp_fmu):
    with pytest.raises(UserError, match="causality 'parameter', not 'input'"):
        FMUPlant(vdp_fmu, mapping={"u": "m"})
    with pytest.raises(UserError, match="causality 'input', not 'output'"):
        FMUPlant(vdp_fmu, mapping={"x": "u"})


def test_mapping_wrong_type(build_fmu, fmi_version):
    with pytest.raises(UserError, match="'fail_init' is of type Boolean, not a floating-point number"):
        FMUPlant(build_fmu("faulty", fmi_version), mapping={"x": "fail_init"})


def test_no_numeric_input(vdp_fmu, tmp_path):
    with pytest.raises(UserError, match="no numeric input variable"):
        FMUPlant(without_inputs(vdp_fmu, tmp_path / "noinput.fmu"))


def test_unknown_parameter(vdp_fmu):
    with pytest.raises(UserError, match="'stiffness' is not a variable"):
        FMUPlant(vdp_fmu, parameters={"stiffness": 1.0})


def test_fails_to_initialise(build_fmu, fmi_version):
    p = FMUPlant(build_fmu("faulty", fmi_version), parameters={"fail_init": True})
    try:
        with pytest.raises(FMUError, match="failed to initialise") as exc:
            p.reset(0.0)
        assert exc.value.status == "fmu_init_failed"
    finally:
        p.close()


@pytest.mark.parametrize("param, status, word", [("error_at", "fmu_error", "Error"),
                                                  ("discard_at", "fmu_discard", "Discard")])
def test_error_and_discard_mid_run(build_fmu, fmi_version, param, status, word):
    p = FMUPlant(build_fmu("faulty", fmi_version), parameters={param: 0.02})
    try:
        p.reset(0.0)
        with pytest.raises(FMUError, match=f"returned {word}") as exc:
            for k in range(100):
                p.set_input(1.0)
                p.step(k * 1e-3, 1e-3)
        assert exc.value.status == status
        assert 19 <= k <= 21  # failed where the FMU was told to, not before or after
    finally:
        p.close()


def test_duffing_by_map(build_fmu, fmi_version):
    f = build_fmu("duffing", fmi_version)
    with pytest.raises(UserError, match="role u is not mapped"):
        FMUPlant(f)
    p = FMUPlant(f, mapping={"u": "F", "x": "pos", "v": "vel", "a": "acc"})
    try:
        p.reset(0.0)
        for k in range(50):
            p.set_input(10.0)
            p.step(k * 1e-3, 1e-3)
        assert np.isfinite(p.outputs()).all() and p.outputs()[0] > 0
    finally:
        p.close()


def test_estimated_acceleration(build_fmu, fmi_version):
    p = FMUPlant(build_fmu("msd_noacc", fmi_version), mapping={"u": "force_in", "x": "y",
                                                                "v": "ydot"})
    try:
        p.reset(0.0)
        prev_v = p.outputs()[1]
        for k in range(50):
            p.set_input(5.0)
            p.step(k * 1e-3, 1e-3)
            x, v, a = p.outputs()
            assert a == pytest.approx((v - prev_v) / 1e-3, rel=1e-12)  # the documented estimate
            prev_v = v
        assert a != 0.0
    finally:
        p.close()


def test_estimated_velocity_and_acceleration(vdp_fmu):
    """v and a mapped to "" are not read: both are estimated from positions."""
    est = FMUPlant(vdp_fmu, mapping={"v": "", "a": ""})
    ref = FMUPlant(vdp_fmu)
    try:
        est.reset(0.0)
        ref.reset(0.0)
        xs, vs = [0.0], [0.0]
        for k in range(200):
            for p in (est, ref):
                p.set_input(300.0)
                p.step(k * 1e-3, 1e-3)
            x, v, a = est.outputs()
            assert x == ref.outputs()[0]
            assert v == pytest.approx((x - xs[-1]) / 1e-3, rel=1e-12)
            assert a == pytest.approx((v - vs[-1]) / 1e-3, rel=1e-9, abs=1e-9)
            xs.append(x)
            vs.append(v)
        # backward differences lag the true velocity by about half a step
        assert abs(v - ref.outputs()[1]) < 0.01 * abs(ref.outputs()[1]) + 0.05
    finally:
        est.close()
        ref.close()


def test_describe_fmu(vdp_fmu):
    md, variables = describe_fmu(vdp_fmu)
    names = {v.name: v for v in variables}
    assert names["u"].causality == "input" and names["x"].causality == "output"
    assert names["u"].unit == "N"


def test_model_exchange_only_fmu_is_integrated_by_the_master(vdp_fmu, tmp_path):
    from _fmu_files import model_exchange_only

    from fpt_controller import preset

    f = model_exchange_only(vdp_fmu, tmp_path / "me.fmu")
    with pytest.raises(UserError, match="no Co-Simulation interface"):
        FMUPlant(f, interface="cs")
    p = FMUPlant(f, me_solver="rk4")  # auto: the only interface there is
    m = ModelPlant(preset("exact"))
    try:
        assert p.interface == "me"
        p.reset(0.0)
        for k in range(200):
            for q in (p, m):
                q.set_input(300.0)
                q.step(k * 1e-3, 1e-3)
        # 10 RK4 steps per 1 ms, as ModelPlant: the same to round-off
        np.testing.assert_allclose(p.outputs(), m.outputs(), rtol=1e-12, atol=1e-12)
    finally:
        p.close()


def test_model_plant_reset_starts_at_t0():
    from fpt_controller import preset

    plant = ModelPlant(preset("exact"), x0=0.2, v0=-0.1)
    plant.set_input(5.0)
    plant.step(0.0, 1e-3)
    plant.reset(2.5)
    assert plant.time == 2.5 and plant.outputs()[:2] == (0.2, -0.1)
    plant.set_input(5.0)
    plant.step(2.5, 1e-3)
    assert plant.time == pytest.approx(2.501, abs=1e-15)
    # a time-invariant model: the same step from t0 = 0 gives the same state
    again = ModelPlant(preset("exact"), x0=0.2, v0=-0.1)
    again.set_input(5.0)
    again.step(0.0, 1e-3)
    assert again.outputs() == plant.outputs()


def test_each_instance_keeps_its_own_fmu_log(build_fmu, fmi_version):
    """FMPy's native log proxy holds one logger per process; messages still reach
    the instance that sent them when another instance came and went meanwhile."""
    p = FMUPlant(build_fmu("faulty", fmi_version), parameters={"error_at": 0.005})
    try:
        p.reset(0.0)
        other = FMUPlant(build_fmu("faulty", fmi_version), instance_name="other")
        other.reset(0.0)
        other.close()
        with pytest.raises(FMUError, match=r"returned Error .*FMU log: \[Error\]"):
            for k in range(100):
                p.set_input(1.0)
                p.step(k * 1e-3, 1e-3)
        assert p.log and not other.log
    finally:
        p.close()


@pytest.mark.parametrize("entry", ["../escaped.txt", "resources/../../escaped.txt",
                                   "/tmp/escaped-absolute.txt"])
def test_an_archive_entry_outside_the_fmu_folder_is_refused_before_extraction(vdp_fmu, tmp_path,
                                                                              entry, capsys):
    from _fmu_files import with_entry

    from cosim.cli import main

    work = tmp_path / "work"
    work.mkdir()
    fmu = with_entry(vdp_fmu, work / "evil.fmu", entry)
    with pytest.raises(UserError, match="outside its folder"):
        FMUPlant(fmu, {"u": "u", "x": "x"}, unzipdir=work / "unzipped")
    assert main(["inspect", str(fmu)]) == 2 and "outside its folder" in capsys.readouterr().err
    assert not (tmp_path / "escaped.txt").exists() and not (work / "escaped.txt").exists()
    assert not Path("/tmp/escaped-absolute.txt").exists() and not (work / "unzipped").exists()
