"""The nominal trajectory."""

import math

import numpy as np
import pytest

from fpt_controller import SHAPES, NominalTrajectory, generator_trajectory, preset, shape_trajectory


def test_generator_trajectory_matches_fine_integration():
    gen = preset("generator")
    coarse = generator_trajectory(gen, 300.0, 1e-3, 2000)
    fine = generator_trajectory(gen, 300.0, 1e-4, 20000, substeps=1)
    assert coarse.shape == (2001,)
    np.testing.assert_allclose(coarse, fine[::10], rtol=0, atol=1e-9)
    # starts at rest with the acceleration F/m of the generator
    assert coarse[0] == 0.0
    np.testing.assert_allclose(coarse[1], 0.5 * 100.0 * 1e-6, rtol=1e-3)


def test_generator_settles_near_the_static_equilibrium():
    x = generator_trajectory(preset("generator"), 300.0, 1e-3, 20000)
    # 140 x + 0.6 x^3 = 300 at the equilibrium (damped: x^2 > d there)
    xe = np.roots([0.6, 0.0, 140.0, -300.0])
    xe = float(np.real(xe[np.isreal(xe)][0]))
    assert abs(x[-1] - xe) < 0.05


def test_window_holds_the_last_value():
    nom = NominalTrajectory(np.arange(5.0), 0.1)
    np.testing.assert_array_equal(nom.window(1, 3), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(nom.window(3, 4), [3.0, 4.0, 4.0, 4.0])
    np.testing.assert_allclose(nom.time, [0.0, 0.1, 0.2, 0.3, 0.4])


def test_from_time_series_interpolates_onto_the_grid():
    t = np.array([0.0, 0.5, 1.0])
    x = np.array([0.0, 1.0, 0.0])
    nom = NominalTrajectory.from_time_series(t, x, dt=0.25)
    np.testing.assert_allclose(nom.positions, [0.0, 0.5, 1.0, 0.5, 0.0])


def test_from_model_is_the_generator_trajectory():
    nom = NominalTrajectory.from_model(preset("generator"), 300.0, 1e-3, 0.5)
    np.testing.assert_array_equal(nom.positions, generator_trajectory(preset("generator"), 300.0, 1e-3, 500))


@pytest.mark.parametrize("kwargs, name", [
    (dict(dt=0.0), "dt"), (dict(dt=-1e-3), "dt"), (dict(dt=float("nan")), "dt"),
    (dict(force=float("nan")), "force"), (dict(n_steps=-1), "n_steps"),
])
def test_generator_bad_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        generator_trajectory(preset("generator"), **kwargs)


def test_nominal_rejects_nan_and_bad_dt():
    with pytest.raises(ValueError, match="positions"):
        NominalTrajectory(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="dt"):
        NominalTrajectory(np.zeros(3), dt=0.0)
    with pytest.raises(ValueError, match="increasing"):
        NominalTrajectory.from_time_series([0.0, 0.0], [1.0, 2.0])


# --- shapes -------------------------------------------------------------------------------

DT = 1e-3
TINY = 1e-8   # a smoothing so short that the smoothed shape is the shape to 1e-6


def _at(x, t):
    """The sample of ``x`` (grid DT) at time ``t``."""
    return x[int(round(t / DT))]


def test_step_values():
    x = shape_trajectory("step", 1001, DT, amplitude=0.3, offset=-0.1, start=0.2, smoothing=TINY)
    assert x[0] == -0.1 and _at(x, 0.199) == -0.1          # before the start
    assert _at(x, 0.2) == -0.1                               # at rest at the start itself
    assert _at(x, 0.201) == pytest.approx(0.2, abs=1e-12)    # after
    assert x[-1] == pytest.approx(0.2, abs=1e-12)


def test_ramp_values():
    x = shape_trajectory("ramp", 1001, DT, amplitude=2.0, offset=1.0, start=0.1, period=0.4,
                         smoothing=TINY)
    assert _at(x, 0.05) == 1.0 and _at(x, 0.1) == pytest.approx(1.0, abs=1e-6)
    assert _at(x, 0.2) == pytest.approx(1.5, abs=1e-6)       # a quarter of the way up
    assert _at(x, 0.5) == pytest.approx(3.0, abs=1e-6)       # the ramp's end
    assert _at(x, 0.8) == pytest.approx(3.0, abs=1e-12)      # holding
    # smoothed by T: the ramp lags by 2 T once the transient has died out
    T = 0.02
    y = shape_trajectory("ramp", 1001, DT, amplitude=2.0, offset=1.0, start=0.1, period=0.4,
                         smoothing=T)
    assert _at(y, 0.4) == pytest.approx(1.0 + 2.0 * (0.3 - 2 * T) / 0.4, abs=1e-6)
    assert _at(y, 1.0) == pytest.approx(3.0, abs=1e-6)


def test_sine_values():
    x = shape_trajectory("sine", 2001, DT, amplitude=0.5, offset=0.2, start=0.3, period=0.8,
                         smoothing=0.0)
    assert _at(x, 0.1) == 0.2 and _at(x, 0.3) == pytest.approx(0.2, abs=1e-15)
    assert _at(x, 0.5) == pytest.approx(0.7, abs=1e-12)      # a quarter period: the crest
    assert _at(x, 0.9) == pytest.approx(-0.3, abs=1e-12)     # three quarters: the trough
    assert _at(x, 1.1) == pytest.approx(0.2, abs=1e-12)      # one period
    np.testing.assert_allclose(x[1100:], x[300:1201], atol=1e-12)  # periodic
    # smoothed: the steady state is the sine scaled by 1/(1 + (w T)^2), delayed by 2 atan(w T)/w
    T, w = 0.05, 2 * np.pi / 0.8
    y = shape_trajectory("sine", 2001, DT, amplitude=0.5, offset=0.2, start=0.3, period=0.8,
                         smoothing=T)
    t = DT * np.arange(2001)
    steady = 0.2 + 0.5 / (1 + (w * T) ** 2) * np.sin(w * (t - 0.3) - 2 * np.arctan(w * T))
    np.testing.assert_allclose(y[1500:], steady[1500:], atol=1e-6)


def test_filter_step_response_is_the_closed_form():
    """A unit step at start: 1 - (1 + t/T) exp(-t/T), started at rest; also for a
    start between grid points (the filter acts on the continuous shape)."""
    T = 0.05
    for start in (0.1, 0.1234567):
        x = shape_trajectory("step", 1001, DT, amplitude=1.0, start=start, smoothing=T)
        tau = np.maximum(DT * np.arange(1001) - start, 0.0)
        np.testing.assert_allclose(x, 1 - (1 + tau / T) * np.exp(-tau / T), rtol=0, atol=1e-6)


def _rk4_filter(r, T, t_end, h):
    """T^2 x'' + 2 T x' + x = r(t, m) from rest at 0, fixed-step RK4 of step h;
    ``m`` is the step's midpoint (a shape switching on at a step's boundary)."""
    def f(t, m, x, v):
        return v, (r(t, m) - x - 2 * T * v) / (T * T)
    x, v, out = 0.0, 0.0, [0.0]
    for i in range(int(round(t_end / h))):
        t, m = i * h, (i + 0.5) * h
        k1 = f(t, m, x, v)
        k2 = f(t + h / 2, m, x + h / 2 * k1[0], v + h / 2 * k1[1])
        k3 = f(t + h / 2, m, x + h / 2 * k2[0], v + h / 2 * k2[1])
        k4 = f(t + h, m, x + h * k3[0], v + h * k3[1])
        x += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        out.append(x)
    return np.array(out)


def _shape(kind, A, P, start, n):
    """The unsmoothed shapes, written out independently (offset 0), a function of
    time ``t`` and of whether the shape is on (``m > start``)."""
    k = np.arange(1, n + 1)
    w, phi = 2 * np.pi * k / P, -np.pi * k * (k - 1) / n
    tt = np.linspace(0.0, P, 1_000_001)
    peak = np.abs(np.sin(np.outer(tt, w) + phi).sum(axis=1)).max()

    def r(t, m):
        if m < start:
            return 0.0
        if kind == "ramp":
            return A * min((t - start) / P, 1.0)
        if kind == "sine":
            return A * np.sin(w[0] * (t - start))
        return A * np.sin(w * (t - start) + phi).sum() / peak
    return r


@pytest.mark.parametrize("kind", ["ramp", "sine", "multisine"])
def test_filter_matches_an_integration_of_its_ode(kind):
    """The closed-form smoothing against RK4 on T^2 x'' + 2 T x' + x = r(t), the
    shape's kinks and jumps on RK4 step boundaries."""
    T, sub, n, A, P, start = 0.03, 20, 401, 0.7, 0.1, 0.05
    x = shape_trajectory(kind, n, DT, amplitude=A, period=P, start=start, smoothing=T,
                         harmonics=3)
    ref = _rk4_filter(_shape(kind, A, P, start, 3), T, (n - 1) * DT, DT / sub)[::sub]
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-6)


def test_smoothed_step_has_a_continuous_velocity_and_a_bounded_acceleration():
    A, T = 0.4, 0.05
    x = shape_trajectory("step", 1001, DT, amplitude=A, start=0.2, smoothing=T)
    v = np.diff(x) / DT
    a = np.diff(x, 2) / DT ** 2
    # continuous velocity: no jump larger than the acceleration bound allows
    assert np.abs(np.diff(v)).max() <= A / T ** 2 * DT * (1 + 1e-9)
    assert v[0] == 0.0                                      # at rest at the start
    # bounded acceleration, close to its bound A/T^2 just after the step
    assert np.abs(a).max() <= A / T ** 2
    assert np.abs(a).max() == pytest.approx(A / T ** 2, rel=0.05)
    # a sharper filter: the acceleration grows as 1/T^2 (the second difference averages
    # it over 2 dt, a little below the bound)
    y = shape_trajectory("step", 1001, DT, amplitude=A, start=0.2, smoothing=T / 2)
    assert np.abs(np.diff(y, 2)).max() / DT ** 2 == pytest.approx(4 * A / T ** 2, rel=0.1)


def test_smoothed_sine_starts_at_rest():
    T, w = 0.02, 2 * np.pi / 0.2
    x = shape_trajectory("sine", 501, DT, amplitude=1.0, period=0.2, smoothing=T)
    # from rest the response starts as w t^3 / (6 T^2)
    assert x[0] == 0.0 and x[1] == pytest.approx(w * DT ** 3 / (6 * T ** 2), rel=0.1)
    raw = shape_trajectory("sine", 501, DT, amplitude=1.0, period=0.2, smoothing=0.0)
    assert raw[1] == pytest.approx(np.sin(w * DT))  # unsmoothed: at full speed


def test_multisine_peak_is_the_amplitude():
    for h in (2, 5, 9):
        x = shape_trajectory("multisine", 10001, 1e-4, amplitude=-0.25, offset=1.0, period=1.0,
                             harmonics=h, smoothing=0.0)
        assert np.abs(x - 1.0).max() == pytest.approx(0.25, rel=1e-6)
    # one harmonic: the sine
    kw = dict(amplitude=0.3, offset=0.1, period=0.25, start=0.1, smoothing=0.01)
    np.testing.assert_allclose(shape_trajectory("multisine", 800, DT, harmonics=1, **kw),
                               shape_trajectory("sine", 800, DT, **kw), atol=1e-15)


def test_multisine_is_periodic_and_spans_its_harmonics():
    x = shape_trajectory("multisine", 2000, DT, amplitude=1.0, period=0.5, harmonics=4,
                         smoothing=0.0)
    np.testing.assert_allclose(x[500:1000], x[:500], atol=1e-12)
    spectrum = np.abs(np.fft.rfft(x[:500]))
    assert np.all(spectrum[1:5] > 0.1 * spectrum.max())
    assert np.all(spectrum[5:] < 1e-9 * spectrum.max()) and spectrum[0] < 1e-9 * spectrum.max()
    # Schroeder's phases: all four harmonics of equal amplitude
    np.testing.assert_allclose(spectrum[1:5], spectrum[1], rtol=1e-9)


def test_shapes_are_all_listed():
    assert SHAPES == ("step", "ramp", "sine", "multisine")
    for kind in SHAPES:
        x = shape_trajectory(kind, 50, DT, amplitude=0.1, offset=0.5, start=0.01)
        assert x.shape == (50,) and x[0] == 0.5


@pytest.mark.parametrize("kind, kwargs, name", [
    ("saw", {}, "kind"),
    ("sine", dict(n_points=0), "n_points"), ("sine", dict(n_points=2.5), "n_points"),
    ("sine", dict(dt=0.0), "dt"), ("sine", dict(dt=float("nan")), "dt"),
    ("sine", dict(amplitude=float("inf")), "amplitude"), ("sine", dict(amplitude="1"), "amplitude"),
    ("sine", dict(offset=float("nan")), "offset"),
    ("sine", dict(period=0.0), "period"), ("ramp", dict(period=-1.0), "period"),
    ("sine", dict(start=-0.1), "start"), ("step", dict(start=float("inf")), "start"),
    ("sine", dict(smoothing=-0.01), "smoothing"), ("sine", dict(smoothing=True), "smoothing"),
    ("step", dict(smoothing=0.0), "smoothing"), ("ramp", dict(smoothing=0.0), "smoothing"),
    ("multisine", dict(harmonics=0), "harmonics"), ("multisine", dict(harmonics=1.5), "harmonics"),
])
def test_shape_bad_parameters(kind, kwargs, name):
    args = dict(n_points=10, dt=DT) | kwargs
    n, dt = args.pop("n_points"), args.pop("dt")
    with pytest.raises(ValueError, match=f"^{name} "):
        shape_trajectory(kind, n, dt, **args)


@pytest.mark.parametrize("force, x0, v0, substeps", [(300.0, 0.0, 0.0, 4), (-120.0, 0.1, -0.3, 3),
                                                     (0.0, 1.0, 2.0, 1)])
def test_compiled_generator_gives_the_python_integration_bit_for_bit(monkeypatch, force, x0, v0,
                                                                     substeps):
    from fpt_controller import trajectory

    gen = preset("generator")
    compiled = generator_trajectory(gen, force, 1e-3, 1500, x0, v0, substeps=substeps)
    monkeypatch.setattr(trajectory, "_COMPILED_FROM", 10**9)
    python = generator_trajectory(gen, force, 1e-3, 1500, x0, v0, substeps=substeps)
    assert np.array_equal(compiled, python)
    assert compiled.shape == (1501,)


# --- nominals that start where the plant is (hold_position, join_trajectory) -------------

from fpt_controller import AffineModel, required_force  # noqa: E402
from fpt_controller.trajectory import (  # noqa: E402
    FORCE_SHARE, HOLD_SHARE, JOIN_TOLERANCE, NominalError, hold_force, hold_position,
    join_trajectory,
)

#: 16 Hz, damping ratio 0.05: 1 N holds it 1e-4 m off its rest position
STIFF = AffineModel({"x": -1e4, "v": -10.0}, {"1": 1.0}, x_range=(-0.6, 0.6))
#: rests at 0.04 m (a constant force of 2 N/kg on a 50 N/m spring)
OFFSET = AffineModel({"1": 2.0, "x": -50.0, "v": -2.0}, {"1": 1.0}, x_range=(-1.0, 1.0))
#: a weight: 9.81 N holds it anywhere
WEIGHT = AffineModel({"1": -9.81, "v": -1.0}, {"1": 1.0})
MOVING = AffineModel({"x": -50.0, "v": -2.0}, {"1": 1.0})
PENDULUM = AffineModel({"sin(x)": -19.62, "v": -0.4}, {"1": 8.0})
UNDAMPED = AffineModel({"x": -100.0}, {"1": 1.0})


@pytest.mark.parametrize("model, want, lo, hi, expected", [
    (STIFF, 0.5, -1.0, 1.0, 0.5e-4),      # the nearest x with |1e4 x| <= 0.5 N
    (STIFF, -0.5, -1.0, 1.0, -0.5e-4),
    (STIFF, 1e-5, -1.0, 1.0, 1e-5),       # held where it is: unchanged
    (STIFF, 0.5, 0.0, 2.0, 1.5e-4),       # |1e4 x - 1| <= 0.5
    (OFFSET, 0.3, -1.0, 1.0, 0.05),       # 50 x - 2 = 0.5
    (OFFSET, -0.3, -1.0, 1.0, 0.03),      # 50 x - 2 = -0.5
    (WEIGHT, 0.7, 0.0, 20.0, 0.7),
])
def test_hold_position_is_the_nearest_with_half_the_force_range(model, want, lo, hi, expected):
    x = hold_position(model, want, lo, hi)
    assert x == pytest.approx(expected, rel=1e-9, abs=1e-15)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    assert abs(float(hold_force(model, np.array([x]))[0]) - centre) <= HOLD_SHARE * half * (1 + 1e-9)


def test_hold_position_refuses_with_the_range_that_would():
    with pytest.raises(NominalError, match="cannot hold the plant") as caught:
        hold_position(WEIGHT, 0.0, -1.0, 1.0)
    lo, hi = caught.value.u_range
    assert (lo, hi) == pytest.approx((-19.62, 19.62), rel=1e-6)
    assert hold_position(WEIGHT, 0.0, lo, hi) == 0.0


DT = 1e-3


def _sine(centre, amplitude, n=3001):
    return centre + shape_trajectory("sine", n, DT, amplitude=amplitude, period=1.0, start=0.1,
                                     smoothing=0.05)


@pytest.mark.parametrize("model, x0, v0, lo, hi, centre, amplitude, n", [
    (MOVING, 0.1, 1.0, -4.0, 4.0, 0.02, 0.005, 3001),          # off equilibrium and moving
    (PENDULUM, 0.3, -1.0, -0.5, 0.5, 0.0, 0.05, 3001),
    (STIFF, 0.5, 0.0, -1.0, 1.0, 0.5e-4, 2e-6, 5001),          # 16 Hz, 0.5 m from rest, 1 N
    (STIFF, 0.02, 3.0, -math.inf, math.inf, 0.0, 0.01, 2001),  # no limits
])
def test_a_joined_nominal_starts_at_the_plant_and_joins_the_shape(model, x0, v0, lo, hi, centre,
                                                                   amplitude, n):
    ref = _sine(centre, amplitude, n)
    x = join_trajectory(model, ref, DT, x0, v0, lo, hi, time_constant=0.1)
    assert x[0] == x0
    # the first step starts with the plant's velocity: x_1 = x0 + v0 dt + O(dt^2)
    reach = max(abs(float(model.f(x0, v0, u))) for u in (lo, hi) if math.isfinite(u)) \
        if math.isfinite(hi) else 1e3
    assert abs(x[1] - x0 - v0 * DT) <= reach * DT * DT
    tail = x.size // 10
    assert np.max(np.abs(x[-tail:] - ref[-tail:])) <= JOIN_TOLERANCE * np.ptp(ref)


def test_a_joined_nominal_needs_no_more_than_its_share_of_the_force():
    """The motion of a slow plant from a moving start, differentiated as the
    horizon's constraints do: within FORCE_SHARE of the range (2 % for the
    differences' error)."""
    x = join_trajectory(MOVING, _sine(0.02, 0.005), DT, 0.1, 1.0, -4.0, 4.0, time_constant=0.1)
    need = required_force(MOVING, x, DT)
    assert np.max(np.abs(need)) <= FORCE_SHARE * 4.0 * 1.02
    assert np.max(np.abs(need)) >= FORCE_SHARE * 4.0 * 0.98     # it does saturate at first


def test_a_join_the_range_cannot_make_is_refused_with_one_that_would():
    ref = _sine(0.0, 1e-3, n=2001)
    with pytest.raises(NominalError, match="does not join") as caught:
        join_trajectory(UNDAMPED, ref, DT, 0.5, 0.0, -1.0, 1.0, time_constant=0.1)
    lo, hi = caught.value.u_range
    assert hi > 1.0 and lo == -hi
    x = join_trajectory(UNDAMPED, ref, DT, 0.5, 0.0, lo, hi, time_constant=0.1)
    assert abs(x[-1] - ref[-1]) <= JOIN_TOLERANCE * np.ptp(ref)


@pytest.mark.parametrize("kwargs, name", [
    ({"time_constant": 0.0}, "time_constant"),
    ({"time_constant": 0.1, "u_lo": 1.0}, "force range"),
])
def test_join_bad_parameters(kwargs, name):
    args = {"u_lo": -1.0, "u_hi": 1.0, **kwargs}
    with pytest.raises(ValueError, match=name):
        join_trajectory(MOVING, _sine(0.0, 0.01, 100), DT, 0.0, 0.0, args["u_lo"], args["u_hi"],
                        time_constant=args["time_constant"])
