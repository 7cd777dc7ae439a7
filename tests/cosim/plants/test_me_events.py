"""Model Exchange in FMUPlant with the compiled DOPRI5 integrator: state, time
and step events of the bouncing-ball FMU (tests/models/bouncing_ball, built
from its C sources, loaded through FMPy) against the analytic bounce times,
and the built-in van der Pol FMU's Model Exchange results against its
Co-Simulation results."""

import math

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.plants import FMUPlant

BALL_MAP = {"u": "F", "x": "h", "v": "v", "a": "a"}
G, E, H0 = 9.81, 0.8, 1.0
DT = 1e-3


def bounce_times(release: float, n: int) -> list[float]:
    """Floor contacts of the ball dropped from H0 at rest at t = release (F = 0)."""
    t, w = release + math.sqrt(2 * H0 / G), math.sqrt(2 * G * H0)
    times = [t]
    for _ in range(n - 1):
        w *= E
        t += 2 * w / G
        times.append(t)
    return times


def ball(build_fmu, fmi_version, **params):
    p = FMUPlant(build_fmu("bouncing_ball", fmi_version), BALL_MAP,
                 {"g": G, "e": E, "h0": H0, **params})
    p.reset(0.0)
    return p


def drive(p, t_end, force=lambda t: 0.0, t0=0.0):
    for k in range(round((t_end - t0) / DT)):
        t = t0 + k * DT
        p.set_input(force(t))
        p.step(t, DT)


def integer_outputs(p, names):
    vrs = [v.valueReference for v in p.md.modelVariables if v.name in names]
    get = p._fmu.getInt32 if p.fmi3 else p._fmu.getInteger
    return get(vrs)


def test_bounces_are_located_to_1e_6_s_of_the_analytic_times(build_fmu, fmi_version):
    p = ball(build_fmu, fmi_version, release=0.25)
    try:
        drive(p, 0.2)
        assert p.outputs()[:2] == (H0, 0.0)  # held until the time event
        drive(p, 3.0, t0=0.2)
        expected = bounce_times(0.25, 5)
        state = [t for t, kind in p.me_events if kind == "state"]
        assert len(state) == 5  # the sixth falls after 3 s
        np.testing.assert_allclose(state, expected, rtol=0, atol=1e-6)
        assert [t for t, kind in p.me_events if kind == "time"] == [0.25]
        assert integer_outputs(p, ["bounces"]) == [5]
        # after the last bounce the flight is a parabola from the floor
        w = math.sqrt(2 * G * H0) * E ** 5
        tau = 3.0 - expected[-1]
        h, v, a = p.outputs()
        assert abs(h - (w * tau - G * tau ** 2 / 2)) < 1e-6
        assert abs(v - (w - G * tau)) < 1e-6
        assert a == pytest.approx(-G)
    finally:
        p.close()


def test_apexes_are_step_events_at_the_end_of_the_step_that_passes_them(build_fmu,
                                                                         fmi_version):
    p = ball(build_fmu, fmi_version)
    try:
        drive(p, 2.0)
        bounces = bounce_times(0.0, 4)
        apexes = [t + math.sqrt(2 * G * H0) * E ** (k + 1) / G for k, t in enumerate(bounces)]
        apexes = [t for t in apexes if t < 2.0]
        steps = [t for t, kind in p.me_events if kind == "step"]
        assert len(steps) == len(apexes) == 3
        for t_event, t_apex in zip(steps, apexes):
            assert t_apex < t_event <= t_apex + DT + 1e-12
        assert integer_outputs(p, ["apexes", "bounces"]) == [3, 3]
    finally:
        p.close()


def test_a_ball_at_rest_lifts_off_when_the_input_moves_the_indicator(build_fmu, fmi_version):
    # restitution 0.01: the rebound (0.044 m/s) is below v_min, so the ball rests;
    # a force of twice its weight from t = 1 s lifts it with net acceleration g
    p = ball(build_fmu, fmi_version, e=0.01)
    try:
        drive(p, 1.5, force=lambda t: 0.0 if t < 1.0 - DT / 2 else 2 * G)
        state = [t for t, kind in p.me_events if kind == "state"]
        assert len(state) == 2
        assert abs(state[0] - bounce_times(0.0, 1)[0]) < 1e-6
        assert state[1] == pytest.approx(1.0, abs=1e-12)  # at the step where F was set
        h, v, _ = p.outputs()
        assert abs(h - G * 0.5 ** 2 / 2) < 1e-8 and abs(v - G * 0.5) < 1e-8
    finally:
        p.close()


def test_reset_restarts_the_events(build_fmu, fmi_version):
    p = ball(build_fmu, fmi_version, release=0.1)
    try:
        drive(p, 0.8)
        first = list(p.me_events)
        p.reset(0.0)
        assert p.me_events == []
        drive(p, 0.8)
        assert p.me_events == first and len(first) == 2
    finally:
        p.close()


def test_a_chattering_model_stops_with_one_message_near_its_zeno_time(build_fmu, fmi_version):
    # without a slowest rebound the bounces accumulate at
    # t_inf = t1 + 2 e w1 / (g (1 - e)); the run stops there instead of hanging
    from cosim.plants import FMUError

    e = 0.5
    p = ball(build_fmu, fmi_version, e=e, v_min=0.0)
    t_inf = bounce_times(0.0, 1)[0] + 2 * e * math.sqrt(2 * G * H0) / (G * (1 - e))
    try:
        with pytest.raises(FMUError, match="more than 1000 events between") as ei:
            drive(p, 2.0)
        assert ei.value.status == "fmu_error"
        assert p.me_events[-1][0] == pytest.approx(t_inf, abs=1e-6)
    finally:
        p.close()


def test_fmpy_cvode_sees_the_same_bounces(build_fmu, fmi_version):
    # the FMU's events on their own, through FMPy's simulate_fmu (CVode)
    from fmpy import simulate_fmu

    r = simulate_fmu(str(build_fmu("bouncing_ball", fmi_version)), stop_time=2.0,
                     output_interval=DT, output=["bounces"], relative_tolerance=1e-8)
    jumps = r["time"][1:][np.diff(r["bounces"]) > 0]
    expected = bounce_times(0.0, 3)
    assert len(jumps) == 3
    # simulate_fmu records a row at each event, before and after it
    np.testing.assert_allclose(jumps, expected, rtol=0, atol=1e-6)


def test_an_fmu_with_events_offers_model_exchange_only(build_fmu, fmi_version):
    f = build_fmu("bouncing_ball", fmi_version)
    with pytest.raises(UserError, match="no Co-Simulation interface"):
        FMUPlant(f, BALL_MAP, interface="cs")
    p = FMUPlant(f, BALL_MAP, me_solver="rk4")
    try:
        with pytest.raises(UserError, match="event indicator"):
            p.reset(0.0)
    finally:
        p.close()


def test_bad_me_settings_are_refused(vdp_fmu):
    with pytest.raises(UserError, match="unknown Model Exchange solver 'euler'"):
        FMUPlant(vdp_fmu, interface="me", me_solver="euler")
    with pytest.raises(UserError, match="tolerances must be > 0"):
        FMUPlant(vdp_fmu, interface="me", me_rtol=0.0)


@pytest.mark.parametrize("rtol, atol", [(1e-8, 1e-10), (1e-5, 1e-7)])
def test_model_exchange_agrees_with_co_simulation(vdp_fmu, rtol, atol):
    # the Co-Simulation plant is within 1e-9 of a tight reference (docs/plant.md);
    # Model Exchange is allowed the integrator's local tolerance at the largest
    # state, rtol * max|y| + atol, over the whole run
    cs = FMUPlant(vdp_fmu, interface="cs")
    me = FMUPlant(vdp_fmu, interface="me", me_rtol=rtol, me_atol=atol)
    try:
        out = {cs: [], me: []}
        for p in (cs, me):
            p.reset(0.0)
            for k in range(2000):
                p.set_input(200.0 + 100.0 * math.sin(20 * k * DT))
                p.step(k * DT, DT)
                out[p].append(p.outputs())
        ref, got = np.array(out[cs]), np.array(out[me])
        for i in range(3):  # x, v, a
            bound = rtol * np.abs(ref[:, i]).max() + atol
            assert np.abs(got[:, i] - ref[:, i]).max() <= bound
        assert me.me_events == []
    finally:
        cs.close()
        me.close()
