"""Identification without an FMU (fpt_controller.identify): the equation from
positions alone, the choice of terms, the probe and the excitation it designs.

The plants here are simulated by RK4 (4 sub-steps of a 1 ms step, the force
held over the step, as an FMU's Co-Simulation step does) and measured at 1 ms,
positions only, with and without white noise on the positions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpt_controller import TERMS, AffineModel
from fpt_controller.identify import (
    FORCE_VISIBILITY, IdentificationError, Record, choose_width, design_excitation, excitation,
    fit_affine, fit_probe, fit_records, free_run, initial_velocity, noise_level, nrmse,
    select_terms, weak_rows,
)
from fpt_controller.models import term_matrix

DT = 1e-3
#: Noise on the positions, as a share of each experiment's position range.
NOISE = 1e-3
#: The identified coefficients are within this of the true ones (relative).
COEF_TOL = 0.01


def simulate(acc, x0: float, v0: float, u: np.ndarray, substeps: int = 4):
    """Positions and velocities of ``xdd = acc(x, v, u)`` from ``(x0, v0)``, RK4."""
    n = u.size
    x, v = np.empty(n + 1), np.empty(n + 1)
    x[0], v[0] = xs, vs = x0, v0
    h = DT / substeps
    for k in range(n):
        uk = float(u[k])
        for _ in range(substeps):
            a1 = acc(xs, vs, uk)
            x2, v2 = xs + 0.5 * h * vs, vs + 0.5 * h * a1
            a2 = acc(x2, v2, uk)
            x3, v3 = xs + 0.5 * h * v2, vs + 0.5 * h * a2
            a3 = acc(x3, v3, uk)
            x4, v4 = xs + h * v3, vs + h * a3
            a4 = acc(x4, v4, uk)
            xs += h / 6.0 * (vs + 2.0 * v2 + 2.0 * v3 + v4)
            vs += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        x[k + 1], v[k + 1] = xs, vs
    return x, v


def identify(acc, x0, v0, u_range, noise=0.0, seconds=4.0, seed=0):
    """Probe, design, three experiments from their settling time on, the fit."""
    rng = np.random.default_rng(seed)

    def measure(u):
        x, _ = simulate(acc, x0, v0, u)
        return Record(x + noise * np.ptp(x) * rng.standard_normal(x.size), u)

    probe = fit_probe(measure(excitation(2000, DT, *u_range, seed=99, f_hi=20.0, hold=0.25)), DT)
    design = design_excitation(probe, u_range, x0, v0, DT)
    settle = int(math.ceil(design.settle / DT))
    records = [measure(excitation(settle + int(seconds / DT), DT, *u_range, seed=i, level=level,
                                  f_lo=design.f_lo, f_hi=design.f_hi, hold=design.hold))
               .after(settle) for i, level in enumerate((1.0, 0.5, 0.8))]
    return fit_records(records, DT)[0]


#: name -> (acceleration, x0, v0, force range, true f, true g, noise)
PLANTS = {
    "slow, 0.1 Hz": (lambda x, v, u: -0.4 * x - 0.2 * v + 0.5 * u, 0.0, 0.0, (-1.0, 1.0),
                     {"x": -0.4, "v": -0.2}, {"1": 0.5}, NOISE),
    "pendulum, 0.7 Hz": (lambda x, v, u: -19.62 * math.sin(x) - 0.4 * v + 8.0 * u, 0.0, 0.0,
                         (-0.5, 0.5), {"sin(x)": -19.62, "v": -0.4}, {"1": 8.0}, NOISE),
    "inertia": (lambda x, v, u: -0.5 * v + 500.0 * u, 0.0, 0.0, (-0.01, 0.01), {"v": -0.5},
                {"1": 500.0}, NOISE),
    "stiff, 16 Hz, from 0.5 m": (lambda x, v, u: -1e4 * x - 10.0 * v + u, 0.5, 0.0, (-1.0, 1.0),
                                 {"x": -1e4, "v": -10.0}, {"1": 1.0}, 0.0),
    "20 Hz": (lambda x, v, u: -15791.4 * x - 25.0 * v + 2.0 * u, 0.0, 0.0, (-100.0, 100.0),
              {"x": -15791.4, "v": -25.0}, {"1": 2.0}, NOISE),
    "van der Pol, eq. (9)": (lambda x, v, u: -100 * x + 1.2 * v - 1.2 * x * x * v - 0.5 * x ** 3
                             + 2.0 * u, 0.0, 0.0, (-400.0, 400.0),
                             {"x": -100.0, "v": 1.2, "x^2*v": -1.2, "x^3": -0.5}, {"1": 2.0},
                             NOISE),
    # about an offset: "1" and "x" are needed together, "1" rather than "cos x"
    "spring under a weight": (lambda x, v, u: -2.0 - 40.0 * x - v + u, -0.05, 0.0, (-1.0, 1.0),
                              {"1": -2.0, "x": -40.0, "v": -1.0}, {"1": 1.0}, 1e-4),
    # the data demand both x and sin x
    "x and sin x": (lambda x, v, u: -20.0 * x + 15.0 * math.sin(x) - 0.5 * v + 5.0 * u, 0.0, 0.0,
                    (-8.0, 8.0), {"x": -20.0, "sin(x)": 15.0, "v": -0.5}, {"1": 5.0}, NOISE),
    "gain depending on x": (lambda x, v, u: -30.0 * x - 0.5 * v + (2.0 + 0.8 * x) * u, 0.0, 0.0,
                            (-10.0, 10.0), {"x": -30.0, "v": -0.5}, {"1": 2.0, "x": 0.8}, NOISE),
    # viscous and Coulomb friction: v and tanh(v/eps) both
    "Coulomb friction": (lambda x, v, u: -30.0 * x - 0.5 * v - math.tanh(v / 0.01) + 4.0 * u, 0.0,
                         0.0, (-3.0, 3.0), {"x": -30.0, "v": -0.5, "tanh(v/eps)": -1.0},
                         {"1": 4.0}, 0.0),
}


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_the_true_terms_from_positions_alone(name):
    """Exactly the true terms, each coefficient within 1 %, from positions at 1 ms
    (with noise of 0.1 % of the position range where the entry says so)."""
    acc, x0, v0, u_range, f, g, noise = PLANTS[name]
    model = identify(acc, x0, v0, u_range, noise)
    assert set(model.f_terms) == set(f) and set(model.g_terms) == set(g), (model.f_terms,
                                                                             model.g_terms)
    for got, want in ((model.f_terms, f), (model.g_terms, g)):
        for term, c in want.items():
            assert got[term] == pytest.approx(c, rel=COEF_TOL), term


@pytest.mark.parametrize("m, tol", [(24, 2e-5), (40, 1e-6), (300, 1e-9)])
def test_the_weak_form_holds_exactly_for_a_linear_plant_at_any_width(m, tol):
    """int phi xdd = int phi'' x and int phi v = -int phi' x: for a plant linear in
    the data the rows hold with the true coefficients to the trapezoidal rule's
    accuracy (``tol`` of the target, falling with the width as (1/m)^6), whatever
    the motion."""
    u = excitation(3000, DT, -5.0, 5.0, seed=4)
    x, _ = simulate(lambda x, v, u: -80.0 * x - 1.6 * v + 2.0 * u, 0.01, -0.3, u)
    y, theta = weak_rows(Record(x, u), DT, m, ("x", "v"), ("1",))
    assert np.max(np.abs(theta @ [-80.0, -1.6, 2.0] - y)) <= tol * np.max(np.abs(y))


def test_the_width_follows_the_motion():
    """Half-width WIDTH_FACTOR / f99: a 16 Hz motion gets about 40 ms, a slow one
    the longest allowed (an eighth of the record)."""
    t = DT * np.arange(8000)
    fast = 1e-3 * np.sin(2 * np.pi * 16.0 * t)
    slow = np.sin(2 * np.pi * 0.2 * t)
    assert 30 <= choose_width([fast], DT) <= 60
    assert choose_width([slow], DT) == 1000


def test_the_noise_level_of_the_positions():
    t = DT * np.arange(5000)
    x = np.sin(2 * np.pi * 0.5 * t)
    assert noise_level(x) < 1e-9
    noisy = x + 1e-4 * np.random.default_rng(1).standard_normal(x.size)
    assert noise_level(noisy) == pytest.approx(1e-4, rel=0.1)


def test_select_terms_chooses_between_collinear_columns():
    """Two columns that differ by 1e-3 of their size and explain the target alike:
    one is kept, the simpler (lower complexity); a column the target needs as
    well is kept; an irrelevant one is not."""
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal((2, 2000))
    twin = a + 1e-3 * rng.standard_normal(2000)
    noise = rng.standard_normal(2000)
    theta = np.column_stack([twin, a, b, noise])
    y = 3.0 * a - 2.0 * b + 1e-3 * rng.standard_normal(2000)
    sel = select_terms(theta, y, complexity=[0.9, 0.1, 0.1, 0.1])
    assert sel.columns == (1, 2)
    np.testing.assert_allclose(sel.coef[[1, 2]], [3.0, -2.0], rtol=1e-3)


def test_pointwise_fit_of_measured_accelerations_is_exact():
    """With v and a measured (the FMU's outputs), the equation is sampled at each
    step: the pendulum's terms to round-off, its range declared around the data."""
    true = AffineModel({"v": -0.4, "sin(x)": -23.5}, {"1": 20.0})
    u = excitation(4000, DT, -0.5, 0.5, seed=1)
    x, v = simulate(true.f, 0.0, 0.0, u)
    a = np.asarray(true.f(x[:-1], v[:-1], u))
    model = fit_affine(x[:-1], v[:-1], a, u)
    assert set(model.f_terms) == {"v", "sin(x)"} and set(model.g_terms) == {"1"}
    assert model.f_terms["sin(x)"] == pytest.approx(-23.5, rel=1e-9)
    assert model.x_range[0] < x.min() and model.x_range[1] > x.max()
    assert nrmse(x, free_run(model, 0.0, 0.0, u, DT)) < 1e-9


def test_a_fit_without_a_usable_force_term_is_refused():
    """No force term is chosen, or g changes sign in the data's range."""
    rng = np.random.default_rng(0)
    x, v, u = rng.uniform(-1, 1, (3, 500))
    with pytest.raises(IdentificationError, match="no force term"):
        fit_affine(x, v, -10.0 * x - v, u)
    with pytest.raises(IdentificationError, match="g vanishes or changes sign"):
        fit_affine(x, v, -10.0 * x + x * u, u)


def test_the_probe_gives_gain_frequency_and_damping():
    """The linear model of a 2 s broadband probe of the stiff spring from 0.5 m."""
    u = excitation(2000, DT, -1.0, 1.0, seed=99, f_hi=20.0, hold=0.25)
    x, _ = simulate(lambda x, v, u: -1e4 * x - 10.0 * v + u, 0.5, 0.0, u)
    probe = fit_probe(Record(x, u), DT)
    assert probe.natural_frequency == pytest.approx(100.0, rel=1e-4)
    assert probe.damping_ratio == pytest.approx(0.05, rel=1e-3)
    assert probe.b == pytest.approx(1.0, rel=0.01)
    assert probe.decays


def test_the_excitation_waits_for_the_free_motion_and_spans_the_resonance():
    """Stiff spring from 0.5 m with 1 N: 5000 m/s^2 of free motion against 1 m/s^2
    of force, decaying as exp(-5 t): fitted from ln(5000 FORCE_VISIBILITY / 1) / 5 s
    on (the last peak above it, so up to half a period, 31 ms, earlier); the band
    around 15.9 Hz."""
    from fpt_controller.identify import Probe

    probe = Probe(0.0, -1e4, -10.0, 1.0)
    d = design_excitation(probe, (-1.0, 1.0), 0.5, 0.0, DT)
    envelope = math.log(5000.0 * FORCE_VISIBILITY / 1.0) / 5.0
    assert envelope - 0.5 * 2 * math.pi / 100.0 <= d.settle <= envelope
    assert d.f_lo < 100 / (2 * math.pi) < d.f_hi
    at_rest = design_excitation(probe, (-1.0, 1.0), 0.0, 0.0, DT)
    assert at_rest.settle == 0.0


def test_a_force_too_weak_against_free_motion_that_does_not_decay_is_refused():
    """Undamped: the free motion never dies down; the range that would make the
    force's effect FORCE_VISIBILITY of it is named, and is enough."""
    from fpt_controller.identify import Probe

    probe = Probe(0.0, -1e4, 0.0, 1.0)
    with pytest.raises(IdentificationError, match="does not die down") as caught:
        design_excitation(probe, (-1.0, 1.0), 0.5, 0.0, DT)
    lo, hi = caught.value.u_range
    assert hi == pytest.approx(5000.0 * FORCE_VISIBILITY, rel=1e-3) and lo == -hi
    assert design_excitation(probe, (lo * 1.001, hi * 1.001), 0.5, 0.0, DT).settle == 0.0


def test_a_plant_faster_than_the_steps_is_refused():
    """A first-order plant's linear fit, or a resonance above 50 Hz at 1 ms."""
    from fpt_controller.identify import Probe

    with pytest.raises(IdentificationError, match="first order"):
        design_excitation(Probe(0.0, -(2 * math.pi * 200.0) ** 2, -10.0, 1.0), (-1, 1), 0, 0, DT)


def test_the_initial_velocity_is_fitted_to_the_first_positions():
    model = AffineModel({"x": -50.0, "v": -2.0}, {"1": 1.0})
    u = excitation(400, DT, -1.0, 1.0, seed=3)
    x = free_run(model, 0.1, 1.0, u, DT)
    assert initial_velocity(model, x, u, DT, 0.0, 200) == pytest.approx(1.0, rel=1e-9)


def test_excitation_is_seeded_and_within_the_range():
    u = excitation(3000, DT, -2.0, 5.0, seed=3, level=0.8)
    assert np.array_equal(u, excitation(3000, DT, -2.0, 5.0, seed=3, level=0.8))
    assert not np.array_equal(u, excitation(3000, DT, -2.0, 5.0, seed=4, level=0.8))
    assert u.min() >= 1.5 - 0.8 * 3.5 - 1e-12 and u.max() <= 1.5 + 0.8 * 3.5 + 1e-12
    with pytest.raises(ValueError):
        excitation(10, DT, 1.0, 1.0)


def test_term_matrix_matches_the_model():
    x, v = np.linspace(-1, 1, 7), np.linspace(2, -2, 7)
    m = AffineModel({t: float(i + 1) for i, t in enumerate(TERMS)}, {"1": 1.0})
    np.testing.assert_allclose(term_matrix(TERMS, x, v) @ np.arange(1, 14), m.f(x, v, 0.0),
                               rtol=1e-13)
    with pytest.raises(ValueError, match="unknown term 'x\\^4'"):
        term_matrix(["x^4"], x, v)
