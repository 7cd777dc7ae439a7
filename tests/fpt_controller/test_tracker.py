"""The fixed-point adaptive tracker (section 4) on an in-process exact plant.

Measured with the reference q_opt = 0.3 + 0.5 sin(2 t) over 5 s, plant
(exact preset) at rest at 0, approx model in the tracker, Lambda = 2,
A_dc = -0.5: with adaptivity the tracking error falls from 0.42 m (first
0.5 s) to 0.004 m (last 0.5 s), and rms(realised - desired acceleration) is
0.08 m/s^2 against rms(deformed - desired) 11.6 m/s^2; without adaptivity the
loop is unstable (|x| passes 1e3 m before 1 s).
"""

import math

import numpy as np
import pytest

from conftest import RK4Plant
from fpt_controller import PAPER_PHI, AdaptiveTracker, fpt_step, preset

DT = 1e-3


def reference(t):
    return 0.3 + 0.5 * math.sin(2 * t), math.cos(2 * t), -2.0 * math.sin(2 * t)


def run(tracker, t_end=5.0):
    """Closed loop; returns arrays t, error, qdd_des, realised acceleration, r (stops on blow-up)."""
    plant = RK4Plant(preset("exact"))
    rows = []
    f_prev = None
    for n in range(int(round(t_end / DT))):
        t = n * DT
        q_opt, qd_opt, qdd_opt = reference(t)
        u = tracker.step(t, plant.x, plant.v, q_opt, qd_opt, qdd_opt, f_prev)
        f_prev = plant.acceleration(u)          # the FMU's `a` output right after setting u
        rows.append((t, q_opt - plant.x, tracker.xdd_des, f_prev, tracker.r))
        if not plant.step(u, DT):
            break
    return np.array(rows).T


@pytest.fixture(scope="module")
def adaptive_run():
    return run(AdaptiveTracker(preset("approx")))


@pytest.mark.parametrize("deformation", ["fpt", "tanh"])
def test_adaptive_tracking_error_decays(deformation):
    t, err, *_ = run(AdaptiveTracker(preset("approx"), deformation=deformation))
    assert t[-1] == pytest.approx(5.0 - DT)
    early = np.abs(err[t < 0.5]).max()
    late = np.abs(err[t > 4.5]).max()
    assert late < 0.01 and late < 0.05 * early          # measured 0.42 -> 0.004


def test_without_adaptivity_the_loop_does_not_track(adaptive_run):
    t, err, *_ = run(AdaptiveTracker(preset("approx"), enabled=False))
    # approx-model inverse dynamics alone destabilise the exact plant (Fig. 4's claim, stronger)
    assert t[-1] < 4.0 or np.abs(err[-500:]).max() > 1.0
    assert np.abs(err).max() > 100 * np.abs(adaptive_run[1][-500:]).max()


def test_realised_acceleration_follows_the_desired_one_not_the_deformed(adaptive_run):
    t, err, qdd_des, realised, r = adaptive_run
    after = t > 1.0
    realised_gap = np.sqrt(np.mean((realised - qdd_des)[after] ** 2))
    deformed_gap = np.sqrt(np.mean((r - qdd_des)[after] ** 2))
    assert realised_gap < 0.05 * deformed_gap           # measured 0.08 vs 11.6 m/s^2


def test_one_deformation_step_is_eq_8a_in_one_dimension():
    approx = preset("approx")
    tr = AdaptiveTracker(approx, lambda_=2.0, a_dc=-0.5)
    u0 = tr.step(0.0, 0.1, 0.2, 0.3, 0.4, 1.5, None)
    qdd_des0 = 1.5 + 4.0 * 0.2 + 4.0 * 0.2
    assert tr.xdd_des == pytest.approx(qdd_des0) and tr.r == tr.xdd_des      # first step: no deformation
    assert u0 == pytest.approx(approx.inverse(0.1, 0.2, qdd_des0))
    r0 = tr.r
    tr.step(1e-3, 0.1, 0.2, 0.3, 0.4, 1.0, 2.5)
    qdd_des1 = 1.0 + 1.6
    assert tr.r == pytest.approx(r0 + (-0.5 / 2) * (2.5 - qdd_des1), rel=1e-14)
    assert tr.r == fpt_step(r0, 2.5 - qdd_des1, -0.5)
    assert tr.u == pytest.approx(approx.inverse(0.1, 0.2, tr.r))


def test_tanh_deformation_formula():
    tr = AdaptiveTracker(preset("approx"), deformation="tanh", tanh_k=1e4, tanh_b=-1.0, tanh_a=2.5e-5)
    tr.step(0.0, 0.0, 0.0, 0.0, 0.0, 3.0, None)
    tr.step(1e-3, 0.0, 0.0, 0.0, 0.0, 3.0, 7.0)
    assert tr.r == pytest.approx((3.0 + 1e4) * (1.0 - math.tanh(2.5e-5 * 4.0)) - 1e4, rel=1e-12)


def test_switch_on_time():
    tr = AdaptiveTracker(preset("approx"), t_on=8e-3)
    f = None
    for n in range(12):
        t = n * DT
        tr.step(t, 0.0, 0.0, 0.1, 0.0, 0.0, f)
        if t < 8e-3:
            assert tr.r == tr.xdd_des
        f = tr.xdd_des + 1.0               # a plant that always overshoots by 1 m/s^2
    assert tr.r == pytest.approx(tr.xdd_des - 0.25 * 4, rel=1e-12)  # deformation accumulates from t_on
    tr.reset()
    assert math.isnan(tr.r) and math.isnan(tr.xdd_des)


def test_plain_floats_in_float_out():
    tr = AdaptiveTracker(preset("approx"))
    u = tr.step(0.0, 0.1, 0.2, 0.3, 0.4, 0.5, None)
    u = tr.step(1e-3, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7)
    assert type(u) is float and type(tr.r) is float


NAN = float("nan")


@pytest.mark.parametrize("kwargs, name", [
    ({"lambda_": 0.0}, "lambda_"), ({"lambda_": -1.0}, "lambda_"), ({"lambda_": NAN}, "lambda_"),
    ({"a_dc": NAN}, "a_dc"), ({"a_dc": float("inf")}, "a_dc"), ({"t_on": NAN}, "t_on"),
    ({"deformation": "bogus"}, "deformation"), ({"xi_star": 0.3, "phi": PAPER_PHI}, "xi_star"),
    ({"tanh_k": 0.0}, "tanh_k"), ({"tanh_b": 0.0}, "tanh_b"), ({"tanh_b": 2.0}, "tanh_b"),
    ({"tanh_a": NAN}, "tanh_a"),
])
def test_bad_parameters_raise_naming_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        AdaptiveTracker(preset("approx"), **kwargs)


def test_model_needs_inverse_dynamics():
    with pytest.raises(ValueError, match="inverse"):
        AdaptiveTracker(object())


def test_phi_is_derived_from_xi_star():
    tr = AdaptiveTracker(preset("approx"), xi_star=0.8)
    assert tr.phi.fixed_point == pytest.approx(0.8) and tr.phi.slope == 0.5
    assert AdaptiveTracker(preset("approx")).phi == PAPER_PHI


def _infeasible_then_feasible(t):
    """The sine above for 1.5 s (it needs up to about 40 N), then a hold at 0.05 m (4 N)."""
    return reference(t) if t < 1.5 else (0.05, 0.0, 0.0)


def _limited_run(tracker, t_end=3.0):
    plant = RK4Plant(preset("exact"))
    rows, xdd_prev = [], None
    for n in range(int(round(t_end / DT))):
        t = n * DT
        u = tracker.step(t, plant.x, plant.v, *_infeasible_then_feasible(t), xdd_prev)
        xdd_prev = plant.acceleration(u)
        rows.append((t, u, tracker.saturated, tracker.r, plant.x, plant.v))
        assert plant.step(u, DT)
    return np.array(rows).T


class _ClipOnly(AdaptiveTracker):
    """The same limits without anti-windup: the force is clipped, r is not."""

    def _saturate(self, t, x, xd, u, r):
        self.saturated = not self.u_min <= u <= self.u_max
        return min(max(u, self.u_min), self.u_max), r


def test_force_limits_hold_and_the_deformation_does_not_wind_up():
    approx = preset("approx")
    t, u, sat, r, x, v = _limited_run(AdaptiveTracker(approx, u_min=-15.0, u_max=15.0))
    assert np.abs(u).max() == 15.0 and np.all(np.abs(u[sat > 0]) == 15.0)
    assert sat[t < 1.5].sum() > 100                       # the sine needs more than 15 N
    # while clipped, r is what the model can do with the clipped force
    achievable = np.maximum(np.abs(approx.f(x, v, 15.0)), np.abs(approx.f(x, v, -15.0)))
    assert np.all(np.abs(r[sat > 0]) <= achievable[sat > 0] + 1e-9)
    assert not sat[t >= 1.5].any()                        # feasible again: never clipped
    # without the back-calculation r winds up and the force stays at the limit
    # after the nominal has become feasible
    t2, _, sat2, r2, *_ = _limited_run(_ClipOnly(approx, u_min=-15.0, u_max=15.0))
    assert sat2[t2 >= 1.5].any() and np.abs(r2).max() > 10 * np.abs(r).max()


def test_rate_limit_and_bad_limits():
    tr = AdaptiveTracker(preset("approx"), du_max=1000.0)    # at most 1 N per 1 ms step
    t, u, sat, *_ = _limited_run(tr, t_end=0.5)
    assert np.abs(np.diff(u)).max() <= 1.0 + 1e-12 and sat.any()
    for kwargs in ({"u_min": 1.0, "u_max": 1.0}, {"du_max": 0.0}, {"u_max": math.nan}):
        with pytest.raises(ValueError):
            AdaptiveTracker(preset("approx"), **kwargs)
