"""Identification of a model of the family :class:`~fpt_controller.models.AffineModel`
from recorded experiments (pure numpy/scipy: no FMU, no co-simulation).

A record (:class:`Record`) holds one experiment on the grid ``t_k = k dt``: the
positions ``x_0 .. x_n``, the forces ``u_0 .. u_{n-1}`` (``u_k`` held over
``[t_k, t_{k+1})``, as a Co-Simulation master sets it) and, where the plant
outputs them, the velocities and the accelerations.  Five pieces, used by
``fpt-cosim identify`` (:mod:`cosim.identify`):

Probe (:func:`fit_probe`, :class:`Probe`)
    A linear model ``xdd = c0 + c1 x + c2 v + b u`` fitted to a short first
    experiment: the plant's gain ``b``, natural frequency ``sqrt(-c1)``,
    damping ratio ``-c2 / (2 sqrt(-c1))`` and its free motion from the
    initial state.

Excitation (:func:`design_excitation`, :func:`excitation`)
    From the probe: the band of the multisine around the natural frequency,
    the hold time of the random steps, and the settling time, the time after
    which the free motion from the initial state has died down so far that
    the force's effect on the acceleration is at least :data:`FORCE_VISIBILITY`
    of it.  The data before it are not fitted.  A force too weak for that
    within :data:`MAX_SETTLE` s is refused with the range that would do
    (:class:`IdentificationError` with ``u_range``).

Equations from positions (:func:`weak_rows`)
    Without measured accelerations the equation is not differentiated but
    integrated against a smooth test function ``phi(t - t_j) = (1 - s^2)^p``,
    ``s = (t - t_j) / L``, ``p =`` :data:`KERNEL_POWER`, which vanishes with its
    first ``p - 1`` derivatives at ``s = +-1``.  Integrating by parts moves the
    derivatives onto ``phi``::

        int phi xdd dt = int phi'' x dt,      int phi v dt = -int phi' x dt,
        int phi x^k v dt = -int phi' x^(k+1)/(k+1) dt,

    so the acceleration and every term linear in ``v`` come from the positions
    alone, without differentiating the data: noise is averaged, not amplified,
    and for a model linear in the data the equation holds exactly whatever
    the width ``L``.  (Measured velocities are not used there: their
    derivative jumps where the held force does, which costs the trapezoidal
    rule its accuracy; the positions' second derivative jumps instead, which
    it does not.)  The force terms ``g_k(x, v) u`` are integrated interval
    by interval with ``u`` held over each step (the weights of ``phi`` on each
    interval integrated exactly by Gauss-Legendre quadrature).  Terms
    nonlinear in ``v`` (``v^2``, ``x v^2``, ``v^3``, ``tanh(v/eps)``) use the
    measured velocity or a Savitzky-Golay estimate.  The half-width ``L`` is
    chosen from the data (:func:`choose_width`): ``WIDTH_FACTOR / f99``, with
    ``f99`` the frequency below which :data:`SPECTRUM_SHARE` of the positions'
    variance lies (the spectrum's noise floor removed).  With measured
    velocities and accelerations the equation is sampled point by point
    instead (:func:`pointwise_rows`).

Model selection (:func:`select_terms`)
    Over the 13 terms of :data:`~fpt_controller.models.TERMS` for ``f`` and
    the same 13 times ``u`` for ``g``: every set of columns is scored by its
    cross-validated error (:data:`CV_FOLDS` contiguous folds, least squares
    on the others), no lower than :data:`ERROR_FLOOR`, times a small penalty
    for complex terms (:data:`PARSIMONY`); a beam search, backward
    elimination and forward selection (each with drops and swaps) score many
    sets, and the smallest set within :data:`MIN_GAIN` of the best score is
    the model.  So a term is kept only if the held-out data need it beyond
    that margin, and near-collinear alternatives (``x`` or ``sin x``, ``1``
    or ``cos x``, ``v`` or ``tanh(v/eps)``) are chosen between, not kept
    together, unless the data demand both.  A term that contributes less
    than the model's own validation error is dropped last.

Validation (:func:`nrmse`, :func:`free_run`)
    The NRMSE of the equation on held-back data, and that of the position
    when the fitted model is simulated (RK4, :func:`~fpt_controller.models.rk4`)
    from the recorded initial state with the recorded force.  NRMSE is the RMS
    error divided by the range (max - min) of the measured signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.signal import oaconvolve, savgol_coeffs, savgol_filter

from .models import TERMS, AffineModel, rk4, term_matrix

__all__ = ["Record", "excitation", "Probe", "fit_probe", "ExcitationDesign", "design_excitation",
           "choose_width", "noise_level", "velocity_half_width", "weak_rows", "pointwise_rows",
           "record_rows", "Selection", "select_terms", "fit_records", "fit_affine", "Fit", "nrmse",
           "free_run", "initial_velocity", "differentiate", "IdentificationError", "NoForceTerm",
           "KERNEL_POWER", "CV_FOLDS", "MIN_GAIN", "ERROR_FLOOR", "FORCE_VISIBILITY", "MAX_SETTLE",
           "WIDTH_FACTOR", "SPECTRUM_SHARE"]

#: Power ``p`` of the test function ``(1 - s^2)^p`` (its first ``p - 1``
#: derivatives vanish at the ends, so the two integrations by parts leave no
#: boundary terms and the trapezoidal rule is accurate to high order).
KERNEL_POWER = 6
#: The test function's half-width is this many periods of ``f99`` (see :func:`choose_width`).
WIDTH_FACTOR = 0.7
#: Share of the positions' variance below ``f99``.
SPECTRUM_SHARE = 0.99
#: Smallest half-width of the test function (samples): below it the trapezoidal
#: rule misses the test function's steep derivatives (the rows of a linear plant
#: hold to 1.5e-5 of the target at 24 samples, 2.4e-7 at 40, 4e-4 at 16, O(1) at 5).
MIN_HALF_WIDTH = 24
#: The noise a velocity estimate may carry, as a share of the velocity's RMS.
VELOCITY_NOISE = 0.01
#: Rows of the weak form per record (see :func:`weak_rows`).
ROWS_PER_RECORD = 1000
#: Number of contiguous folds of the cross-validation.
CV_FOLDS = 5
#: The model is the smallest set of terms whose score is within this share of the
#: best (a term is kept only if the held-out data need it beyond that).
MIN_GAIN = 0.05
#: A swap of two terms is made when it lowers the score by this share.
SWAP_GAIN = 1e-3
#: A set of terms is scored by its validation error times ``1 + PARSIMONY`` times
#: the sum of its terms' complexities (a term's place in TERMS over their
#: number): of near-collinear alternatives that explain the data alike, the
#: simpler one (``x`` before ``sin x``, ``1`` before ``cos x``, ``v`` before
#: ``tanh(v/eps)``) is kept.
PARSIMONY = 0.01
#: Validation errors below this share of the equation's RMS count alike (the
#: data's numerical accuracy: the weak form's quadrature, the FMU's integrator).
ERROR_FLOOR = 1e-6
#: Rows the selection works on at most (the final fit uses all of them).
MAX_SELECTION_ROWS = 1500
#: Sets of each size the beam search keeps, and the largest size it grows to.
BEAM_WIDTH = 8
MAX_TERMS = 10
#: The force's effect on the acceleration must reach this share of the free
#: motion's before the data are fitted (the settling time).
FORCE_VISIBILITY = 0.01
#: Longest settling time (s) an experiment may wait for the free motion to die down.
MAX_SETTLE = 60.0
#: The fastest natural frequency identified: this many steps of dt a period.
STEPS_PER_PERIOD_MIN = 20
#: The default band (Hz) and hold time (s) of the excitation, before a probe.
DEFAULT_BAND = (0.2, 8.0)
DEFAULT_HOLD = 0.5


class IdentificationError(ValueError):
    """The data do not give a usable model; ``u_range`` is a force range that
    would do, when one can be named."""

    def __init__(self, message: str, u_range: tuple[float, float] | None = None) -> None:
        super().__init__(message)
        self.u_range = u_range


class NoForceTerm(IdentificationError):
    """No term of ``g`` explains the data: the force does not measurably act
    on the acceleration, or not as the family's ``g(x, v) u``."""


@dataclass(frozen=True, eq=False)
class Record:
    """One experiment on the grid ``t_k = k dt``."""

    x: np.ndarray
    """Positions ``x_0 .. x_n`` (plant units), ``n + 1`` values."""
    u: np.ndarray
    """Forces ``u_0 .. u_{n-1}``, ``u_k`` held over ``[t_k, t_{k+1})``."""
    v: np.ndarray | None = None
    """Measured velocities ``v_0 .. v_n`` (None: not measured)."""
    a: np.ndarray | None = None
    """Measured accelerations ``a_0 .. a_{n-1}``, ``a_k`` right after ``u_k`` is set
    (None: not measured)."""

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=float).ravel()
        u = np.asarray(self.u, dtype=float).ravel()
        if x.size != u.size + 1 or u.size < 1:
            raise ValueError(f"a record needs n + 1 positions for n forces, got {x.size} and "
                             f"{u.size}")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)
        for name, size in (("v", x.size), ("a", u.size)):
            s = getattr(self, name)
            if s is not None:
                s = np.asarray(s, dtype=float).ravel()
                if s.size != size:
                    raise ValueError(f"{name} must hold {size} values, got {s.size}")
                object.__setattr__(self, name, s)
        for name in ("x", "u", "v", "a"):
            s = getattr(self, name)
            if s is not None and not np.all(np.isfinite(s)):
                raise ValueError(f"the record's {name} contains non-finite values")

    def after(self, k: int) -> "Record":
        """The record from step ``k`` on."""
        return Record(self.x[k:], self.u[k:], None if self.v is None else self.v[k:],
                      None if self.a is None else self.a[k:])


def _range(u_lo: float, u_hi: float) -> tuple[float, float]:
    u_lo, u_hi = float(u_lo), float(u_hi)
    if not (math.isfinite(u_lo) and math.isfinite(u_hi) and u_lo < u_hi):
        raise ValueError(f"the force range must be finite with lo < hi, got ({u_lo}, {u_hi})")
    return u_lo, u_hi


# --- excitation ---------------------------------------------------------------------------

def excitation(n: int, dt: float, u_lo: float, u_hi: float, *, seed: int = 0, level: float = 1.0,
               f_lo: float = DEFAULT_BAND[0], f_hi: float = DEFAULT_BAND[1], n_sines: int = 12,
               hold: float = DEFAULT_HOLD) -> np.ndarray:
    """``n`` force samples (one per step of ``dt`` s) within ``[u_lo, u_hi]``: a
    multisine of ``n_sines`` sines at log-spaced frequencies ``f_lo .. f_hi`` (Hz)
    with random phases plus random steps held ``hold`` s each, added with equal
    weight, scaled so that the peak deviation from the range's centre is
    ``level`` (in (0, 1]) times its half-width, and clipped to the range.  The
    multisine excites the dynamics over a band; the steps move the plant to
    different operating points.  The same seed gives the same signal."""
    u_lo, u_hi = _range(u_lo, u_hi)
    if not 0.0 < level <= 1.0:
        raise ValueError(f"level must be in (0, 1], got {level!r}")
    if not 0.0 < f_lo <= f_hi:
        raise ValueError(f"the band must have 0 < f_lo <= f_hi, got ({f_lo}, {f_hi})")
    rng = np.random.default_rng(seed)
    t = dt * np.arange(int(n))
    freqs = np.geomspace(f_lo, f_hi, n_sines)
    phases = rng.uniform(0.0, 2.0 * np.pi, n_sines)
    sines = np.sin(2.0 * np.pi * freqs[None, :] * t[:, None] + phases[None, :]).sum(axis=1)
    per_hold = max(1, int(round(hold / dt)))
    levels = rng.uniform(-1.0, 1.0, n // per_hold + 1)
    steps = np.repeat(levels, per_hold)[:n]
    s = sines / max(np.max(np.abs(sines)), 1e-300) + steps
    s = s / max(np.max(np.abs(s)), 1e-300)
    centre, half = 0.5 * (u_lo + u_hi), 0.5 * (u_hi - u_lo)
    return np.clip(centre + level * half * s, u_lo, u_hi)


# --- equations from the data --------------------------------------------------------------

#: Terms linear in v whose integral against phi moves onto the positions:
#: ``x^k v = d/dt P(x)``, the term -> ``P``.
_TOTAL_DERIVATIVES = {"v": lambda x: x, "x*v": lambda x: 0.5 * x * x,
                      "x^2*v": lambda x: x * x * x / 3.0}
_GAUSS = np.polynomial.legendre.leggauss(8)


def _test_function(m: int, dt: float) -> dict:
    """The test function of half-width ``m`` samples on its grid (``2m + 1`` points)
    and its derivatives (per second), each times ``dt`` (trapezoid weights: the
    ends are zero), and the weights of each of the ``2m`` intervals for a
    quantity interpolated linearly across it: ``alpha_i = int phi (1 - sigma)``,
    ``beta_i = int phi sigma`` over interval ``i`` (exact: Gauss-Legendre)."""
    p, L = KERNEL_POWER, m * dt
    s = np.arange(-m, m + 1) / m
    q = 1.0 - s * s
    phi = q ** p
    d1 = -2.0 * p * s * q ** (p - 1) / L
    d2 = (4.0 * p * (p - 1) * s * s * q ** (p - 2) - 2.0 * p * q ** (p - 1)) / (L * L)
    nodes, weights = _GAUSS
    sigma, w = 0.5 * (nodes + 1.0), 0.5 * weights
    ss = s[:-1, None] + sigma[None, :] / m
    inner = (1.0 - ss * ss) ** p
    alpha = dt * (inner * (1.0 - sigma) * w).sum(axis=1)
    beta = dt * (inner * sigma * w).sum(axis=1)
    return {"phi": dt * phi, "d1": dt * d1, "d2": dt * d2, "alpha": alpha, "beta": beta}


def _correlate(s: np.ndarray, w: np.ndarray, stride: int) -> np.ndarray:
    """``sum_i w_i s_{j+i}`` for every full window ``j``, every ``stride``-th."""
    return oaconvolve(s, w[::-1], mode="valid")[::stride]


def choose_width(xs, dt: float) -> int:
    """Half-width (samples) of the test function for positions ``xs`` (a sequence
    of arrays, one per experiment): ``WIDTH_FACTOR / f99`` s, ``f99`` the
    frequency below which :data:`SPECTRUM_SHARE` of the detrended positions'
    variance lies, after removing the spectrum's noise floor (the median power
    of the upper half of the band); at least :data:`MIN_HALF_WIDTH`, at most an
    eighth of the shortest experiment."""
    xs = [np.asarray(x, dtype=float).ravel() for x in xs]
    n_min = min(x.size for x in xs)
    power, freq = None, None
    for x in xs:
        x = x[:n_min]
        k = np.arange(n_min)
        detrended = x - np.polyval(np.polyfit(k, x, 1), k)
        p = np.abs(np.fft.rfft(detrended * np.hanning(n_min))) ** 2
        power = p if power is None else power + p
        freq = np.fft.rfftfreq(n_min, dt)
    upper = power[power.size // 2:]
    clean = np.maximum(power - (np.median(upper) if upper.size else 0.0), 0.0)
    clean[0] = 0.0
    cum = np.cumsum(clean)
    longest = max(MIN_HALF_WIDTH, n_min // 8)
    if cum[-1] <= 0.0:
        return longest
    f99 = float(freq[min(np.searchsorted(cum, SPECTRUM_SHARE * cum[-1]), freq.size - 1)])
    m = int(round(WIDTH_FACTOR / (max(f99, freq[1]) * dt)))
    return int(min(max(m, MIN_HALF_WIDTH), longest))


def noise_level(x) -> float:
    """An estimate of the standard deviation of white noise on the samples
    ``x``: the RMS of their residual from a cubic fit over 7 samples
    (Savitzky-Golay; a smooth signal leaves almost nothing at 1 ms), over
    ``sqrt(1 - h)``, ``h`` the fit's own weight of the sample."""
    x = np.asarray(x, dtype=float).ravel()
    if x.size < 7:
        return 0.0
    r = x - savgol_filter(x, 7, 3, mode="interp")
    return math.sqrt(float(np.mean(r[3:-3] ** 2)) / (1.0 - 1.0 / 3.0))


def velocity_half_width(x, dt: float, m: int) -> int:
    """Half-width (samples) of the Savitzky-Golay velocity that terms nonlinear
    in ``v`` use without a measured velocity: the narrowest (least biased) of
    2, 3, 4, 6, 8, ... up to the test function's ``m`` whose noise (from
    :func:`noise_level`) stays within :data:`VELOCITY_NOISE` of the velocity's RMS."""
    x = np.asarray(x, dtype=float).ravel()
    sigma = noise_level(x)
    wide = max(2, int(m))
    scale = 0.0
    if x.size > 2 * wide:
        smooth = savgol_filter(x, 2 * wide + 1, 3, deriv=1, delta=dt, mode="interp")
        scale = math.sqrt(float(np.mean(smooth ** 2)))
    w = 2
    while w < wide:
        gain = math.sqrt(float(np.sum(savgol_coeffs(2 * w + 1, 3, deriv=1, delta=dt) ** 2)))
        if sigma * gain <= VELOCITY_NOISE * scale:
            return w
        w = max(w + 1, int(w * 1.5))
    return wide


def _stride(n: int, m: int) -> int:
    """Every how many samples a row of the weak form is centred: about
    :data:`ROWS_PER_RECORD` rows per record (neighbouring rows share most of their
    window, but many rows keep the cross-validation's folds well determined)."""
    return max(1, (n - 2 * m) // ROWS_PER_RECORD)


def weak_rows(rec: Record, dt: float, m: int, f_terms=TERMS, g_terms=TERMS, eps: float = 0.01,
              stride: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The equation ``xdd = f + g u`` integrated against the test function of
    half-width ``m`` samples centred at every ``stride``-th grid point whose
    window lies inside the record (module docstring): the target
    ``int phi xdd`` and one column per term of ``f_terms`` then of
    ``g_terms`` (times ``u``)."""
    k = _test_function(m, dt)
    stride = _stride(rec.u.size, m) if stride is None else stride
    x, u = rec.x, rec.u
    if x.size < 2 * m + 2:
        raise ValueError(f"{x.size} samples are fewer than the test function's window "
                         f"({2 * m + 2})")
    v = rec.v
    if v is None:
        v = savgol_filter(x, 2 * velocity_half_width(x, dt, m) + 1, 3, deriv=1, delta=dt,
                          mode="interp")
    y = _correlate(x, k["d2"], stride)
    cols = []
    tf = term_matrix(tuple(f_terms), x, v, eps)
    for j, t in enumerate(f_terms):
        if t in _TOTAL_DERIVATIVES:
            cols.append(-_correlate(_TOTAL_DERIVATIVES[t](x), k["d1"], stride))
        else:
            cols.append(_correlate(tf[:, j], k["phi"], stride))
    tg = term_matrix(tuple(g_terms), x, v, eps)
    for j, _ in enumerate(g_terms):
        c = tg[:, j]
        cols.append(_correlate(u * c[:-1], k["alpha"], stride)
                    + _correlate(u * c[1:], k["beta"], stride))
    theta = np.column_stack(cols) if cols else np.zeros((y.size, 0))
    return y, theta


def pointwise_rows(rec: Record, f_terms=TERMS, g_terms=TERMS, eps: float = 0.01,
                   stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The equation sampled at each step: ``a_k = f(x_k, v_k) + g(x_k, v_k) u_k``
    (needs measured ``v`` and ``a``)."""
    if rec.v is None or rec.a is None:
        raise ValueError("pointwise rows need measured velocities and accelerations")
    x, v = rec.x[:-1:stride], rec.v[:-1:stride]
    u, a = rec.u[::stride], rec.a[::stride]
    tf = term_matrix(tuple(f_terms), x, v, eps)
    tg = term_matrix(tuple(g_terms), x, v, eps) * u[:, None]
    return a, np.hstack([tf, tg])


def differentiate(x, dt: float, window: int = 5, order: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration of the positions ``x`` sampled every ``dt`` s:
    Savitzky-Golay derivatives (polynomial ``order`` over ``2 window + 1``
    samples, ``mode="interp"``)."""
    x = np.asarray(x, dtype=float)
    w = 2 * max(int(window), 2) + 1
    if x.size < w:
        raise ValueError(f"{x.size} samples are fewer than the differentiation window ({w})")
    v = savgol_filter(x, w, order, deriv=1, delta=dt, mode="interp")
    a = savgol_filter(x, w, order, deriv=2, delta=dt, mode="interp")
    return v, a


# --- model selection ----------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Selection:
    """The terms chosen by :func:`select_terms` and their coefficients."""

    columns: tuple[int, ...]
    """Indices of the chosen columns, in the order of the matrix."""
    coef: np.ndarray
    """One coefficient per column of the matrix (zero for those not chosen)."""
    cv_error: float
    """Cross-validated RMS error of the chosen model over the target's RMS."""
    steps: tuple = ()
    """The search: ``(action, column, cv_error)`` per accepted move."""


class _Folds:
    """Contiguous folds of normalised rows for cross-validation, with each
    fold's Gram matrix ``theta_k^T theta_k`` and ``theta_k^T y_k`` kept, so
    that a fit on the other folds is a small solve (its residual on the fold
    is computed from the rows, not expanded from the Gram matrices)."""

    def __init__(self, theta: np.ndarray, y: np.ndarray, folds: int) -> None:
        n = y.size
        self.theta, self.y = theta, y
        self.bounds = [(k * n // folds, (k + 1) * n // folds) for k in range(folds)]
        self.gram = [theta[lo:hi].T @ theta[lo:hi] for lo, hi in self.bounds]
        self.moment = [theta[lo:hi].T @ y[lo:hi] for lo, hi in self.bounds]
        self.gram_all, self.moment_all = sum(self.gram), sum(self.moment)

    def error(self, cols) -> float:
        """RMS of the held-out residuals (least squares on the other folds,
        a ridge of 1e-13 of the Gram matrix's mean diagonal keeping collinear
        columns solvable), the target's RMS being 1."""
        y = self.y
        if not cols:
            return math.sqrt(float(np.mean(y * y)))
        cols = list(cols)
        idx = np.ix_(cols, cols)
        a = np.stack([(self.gram_all - g)[idx] for g in self.gram])
        b = np.stack([(self.moment_all - m)[cols] for m in self.moment])
        ridge = 1e-13 * np.trace(a, axis1=1, axis2=2) / len(cols)
        a = a + ridge[:, None, None] * np.eye(len(cols))
        c = np.linalg.solve(a, b[:, :, None])[:, :, 0]
        pred = self.theta[:, cols] @ c.T
        sse = 0.0
        for k, (lo, hi) in enumerate(self.bounds):
            r = y[lo:hi] - pred[lo:hi, k]
            sse += float(r @ r)
        return math.sqrt(sse / y.size)


def select_terms(theta, y, *, folds: int = CV_FOLDS, min_gain: float = MIN_GAIN,
                 floor: float = ERROR_FLOOR, complexity=None, names=None) -> Selection:
    """The simplest set of columns of ``theta`` that explains held-out ``y``
    (module docstring).  Each set is scored by its cross-validated error (no
    lower than ``floor``) times ``1 + PARSIMONY * sum(complexity)``, so of two
    sets that explain the data alike the one with the simpler columns wins
    (``complexity`` per column in [0, 1], default all 0).  Sets are scored by
    three searches: a beam (every set of one and two columns, then the
    :data:`BEAM_WIDTH` best of each size grown by every column, up to
    :data:`MAX_TERMS`), backward elimination from all columns (drop the
    cheapest while the score stays within ``min_gain`` of the best seen), and
    forward selection from none and from where elimination ended (add the best
    column when it lowers the score by ``min_gain``, then drop a column whose
    loss is within that and swap one for another that lowers the score by
    :data:`SWAP_GAIN`, until no move is left).  Forward selection misses terms
    that only help together (a constant with ``x`` about an offset),
    elimination can end on a group of near-collinear columns; the beam covers
    both.  The answer is the smallest set scored whose score is within
    ``min_gain`` of the best, less any column whose normalised coefficient is
    below that set's validation error.  Columns and target are scaled to unit
    RMS first; the selection uses at most :data:`MAX_SELECTION_ROWS` evenly
    spread rows, the final least squares all of them."""
    theta = np.asarray(theta, dtype=float)
    y = np.asarray(y, dtype=float).ravel()
    if theta.shape[0] != y.size or y.size < 2 * folds:
        raise ValueError(f"need a row of theta per target value and at least {2 * folds} rows, "
                         f"got {theta.shape} and {y.size}")
    col = np.sqrt(np.mean(theta * theta, axis=0))
    usable = col > 0.0
    scaled = np.where(usable, theta / np.where(usable, col, 1.0), 0.0)
    ys = math.sqrt(float(np.mean(y * y))) or 1.0
    yn = y / ys
    rows = np.arange(0, y.size, max(1, -(-y.size // MAX_SELECTION_ROWS)))
    search = _Search(scaled[rows], yn[rows], folds, floor,
                     np.zeros(theta.shape[1]) if complexity is None else np.asarray(complexity),
                     names or [str(j) for j in range(theta.shape[1])])
    candidates = [j for j in range(theta.shape[1]) if usable[j]]
    search.beam(candidates)
    for start in ([], search.eliminate(candidates, min_gain)):
        search.refine(start, candidates, min_gain)
    active = search.simplest(min_gain)
    while active:          # a term that contributes less than the model misses is noise
        c = scipy.linalg.lstsq(scaled[:, active], yn)[0]
        k = int(np.argmin(np.abs(c)))
        if abs(c[k]) >= max(search.error(active), floor):
            break
        search.steps.append(("below the error", search.names[active[k]], search.error(active)))
        active = active[:k] + active[k + 1:]
    coef = np.zeros(theta.shape[1])
    if active:
        cols = sorted(active)
        coef[cols] = scipy.linalg.lstsq(scaled[:, cols], yn)[0] * ys / col[cols]
    return Selection(tuple(sorted(active)), coef, search.error(active), tuple(search.steps))


class _Search:
    """The moves of :func:`select_terms` on normalised rows, with their scores cached."""

    def __init__(self, theta, y, folds, floor, complexity, names):
        self.folds, self.floor = _Folds(theta, y, folds), floor
        self.complexity, self.names = complexity, names
        self.steps: list = []
        self._errors: dict = {}

    def error(self, cols) -> float:
        key = frozenset(cols)
        if key not in self._errors:
            self._errors[key] = self.folds.error(sorted(key))
        return self._errors[key]

    def score(self, cols) -> float:
        return max(self.error(cols), self.floor) * (
            1.0 + PARSIMONY * float(sum(self.complexity[j] for j in cols)))

    def beam(self, candidates: list, width: int = BEAM_WIDTH, largest: int = MAX_TERMS) -> None:
        """Beam search: every set of one and of two columns, then the ``width``
        best-scored sets of each size, each grown by every column, up to
        ``largest`` columns (every set scored is kept)."""
        frontier = [frozenset()]
        for size in range(1, min(largest, len(candidates)) + 1):
            grown = {s | {c} for s in frontier for c in candidates if c not in s}
            ranked = sorted(grown, key=lambda s: (self.score(s), sorted(s)))
            # every single column and every pair: terms that only help together
            frontier = ranked if size < 2 else ranked[:width]
            if self.error(ranked[0]) <= self.floor:
                break

    def simplest(self, min_gain: float) -> list:
        """Of every set scored, the smallest whose score is within ``min_gain``
        of the best (the best-scored among those)."""
        scored = [(self.score(s), len(s), sorted(s)) for s in self._errors]
        best = min(scored)[0]
        fits = [t for t in scored if (1.0 - min_gain) * t[0] <= best]
        return min(fits, key=lambda t: (t[1], t[0]))[2]

    def eliminate(self, active: list, min_gain: float) -> list:
        """Backward elimination: drop the cheapest column while the score stays
        within ``min_gain`` of the best score seen."""
        active = list(active)
        best = self.score(active)
        while active:
            s, j = min((self.score([i for i in active if i != j]), j) for j in active)
            if (1.0 - min_gain) * s > best:
                break
            active.remove(j)
            best = min(best, s)
            self.steps.append(("eliminate", self.names[j], self.error(active)))
        return active

    def refine(self, active: list, candidates: list, min_gain: float) -> list:
        """Moves until none improves the score: after each added column (the
        one that lowers the score most, by ``min_gain`` at least), drops and
        swaps until neither applies."""
        active = list(active)
        seen = {frozenset(active)}
        while True:
            active = self._prune_and_swap(active, candidates, min_gain, seen)
            here = self.score(active)
            adds = [(self.score(active + [c]), c) for c in candidates if c not in active]
            if not adds:
                return active
            s, c = min(adds)
            if not s < (1.0 - min_gain) * here or frozenset(active + [c]) in seen:
                return active
            active = active + [c]
            seen.add(frozenset(active))
            self.steps.append(("add", self.names[c], self.error(active)))

    def _prune_and_swap(self, active: list, candidates: list, min_gain: float, seen: set) -> list:
        while True:
            here = self.score(active)
            drops = [(self.score([i for i in active if i != j]), j) for j in active]
            if drops:
                s, j = min(drops)
                smaller = [i for i in active if i != j]
                if (1.0 - min_gain) * s <= here and frozenset(smaller) not in seen:
                    active = smaller
                    seen.add(frozenset(active))
                    self.steps.append(("drop", self.names[j], self.error(active)))
                    continue
            swaps = [(self.score([c if i == j else i for i in active]), j, c)
                     for j in active for c in candidates if c not in active]
            if swaps:
                s, j, c = min(swaps)
                other = [c if i == j else i for i in active]
                if s < (1.0 - SWAP_GAIN) * here and frozenset(other) not in seen:
                    active = other
                    seen.add(frozenset(active))
                    self.steps.append(("swap", f"{self.names[j]} -> {self.names[c]}",
                                       self.error(active)))
                    continue
            return active


# --- the fit ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Fit:
    """A fitted model and how well it fits."""

    model: AffineModel
    """The identified model."""
    nrmse_a_fit: float
    """NRMSE of the equation (the acceleration, or its integral against the test
    function) on the fitted data."""
    nrmse_a_val: float = math.nan
    """The same on held-back data (NaN when there is none)."""
    nrmse_x_val: float = math.nan
    """NRMSE of the position in a free run of the model on held-back data (NaN when
    not computed)."""
    extra: dict = field(default_factory=dict)
    """Details: the test function's half-width, the selection's steps and error."""


def _names(f_terms, g_terms) -> list[str]:
    return [f"f {t}" for t in f_terms] + [f"g {t}*u" for t in g_terms]


def record_rows(records, dt: float, m: int | None, f_terms=TERMS, g_terms=TERMS,
                eps: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """The equation's rows of all ``records``, stacked: point by point for a
    record with measured ``v`` and ``a``, else integrated against the test
    function of half-width ``m`` (:func:`weak_rows`)."""
    ys, thetas = [], []
    for rec in records:
        if rec.v is not None and rec.a is not None:
            y, th = pointwise_rows(rec, f_terms, g_terms, eps)
        else:
            y, th = weak_rows(rec, dt, m, f_terms, g_terms, eps)
        ys.append(y)
        thetas.append(th)
    return np.concatenate(ys), np.vstack(thetas)


def _widen(s: np.ndarray, margin: float) -> tuple[float, float]:
    lo, hi = float(np.min(s)), float(np.max(s))
    pad = margin * (hi - lo) if hi > lo else max(abs(lo), 1e-6)
    return lo - pad, hi + pad


def fit_records(records, dt: float, *, terms=TERMS, eps: float = 0.01, margin: float = 0.1,
                name: str = "identified", units=None, width: int | None = None,
                span=None) -> tuple[AffineModel, dict]:
    """The :class:`AffineModel` chosen by :func:`select_terms` on the rows of
    ``records`` (:func:`record_rows`), and details (``width``, the half-width
    used, in samples; ``selection``).  ``x_range``/``v_range`` are the range of
    ``span`` (``(x, v)`` samples, default the records' own) widened by
    ``margin`` of its span on each side, so the model's own check that ``g``
    keeps one sign runs where the model is used.

    Raises :class:`IdentificationError` when no force term is chosen, or when
    the fitted ``g`` vanishes or changes sign over that range.
    """
    records = list(records)
    pointwise = all(r.v is not None and r.a is not None for r in records)
    if width is None and not pointwise:
        width = choose_width([r.x for r in records], dt)
    y, theta = record_rows(records, dt, width, terms, terms, eps)
    if not np.all(np.isfinite(theta)) or not np.all(np.isfinite(y)):
        raise ValueError("the samples give non-finite equations")
    rank = np.array([TERMS.index(t) / len(TERMS) for t in terms])
    sel = select_terms(theta, y, names=_names(terms, terms), complexity=np.r_[rank, rank])
    n = len(terms)
    f = {t: float(c) for t, c in zip(terms, sel.coef[:n]) if c != 0.0}
    g = {t: float(c) for t, c in zip(terms, sel.coef[n:]) if c != 0.0}
    details = {"width": width, "selection": sel, "rows": (y, theta)}
    if not g:
        raise NoForceTerm(
            "no force term explains the data: the force does not measurably act on the "
            f"acceleration (the model without it is within {MIN_GAIN:.0%} of the best); "
            "widen the force range")
    if span is None:
        span = (np.concatenate([r.x for r in records]),
                np.concatenate([r.v if r.v is not None else _velocity(r.x, dt, width)
                                for r in records]))
    try:
        model = AffineModel(f, g, x_range=_widen(span[0], margin), v_range=_widen(span[1], margin),
                            eps=eps, name=name, units=units)
    except ValueError as exc:
        raise IdentificationError(f"the fitted input gain is not usable: {exc}; g = {g}") from None
    return model, details


def _velocity(x, dt: float, width: int | None) -> np.ndarray:
    return differentiate(x, dt, velocity_half_width(x, dt, width or 16))[0]


def fit_affine(x, v, a, u, *, terms=TERMS, eps: float = 0.01, margin: float = 0.1,
               name: str = "identified", units=None) -> AffineModel:
    """The :class:`AffineModel` ``xdd = f(x, v) + g(x, v) u`` chosen for the
    samples ``(x_k, v_k, u_k) -> a_k`` (point by point; see :func:`fit_records`)."""
    x, v, a, u = (np.asarray(s, dtype=float).ravel() for s in (x, v, a, u))
    if not (x.size == v.size == a.size == u.size) or x.size < 2 * len(terms):
        raise ValueError(f"need equally long samples, at least {2 * len(terms)}; got "
                         f"{x.size}, {v.size}, {a.size}, {u.size}")
    if not all(np.all(np.isfinite(s)) for s in (x, v, a, u)):
        raise ValueError("the samples contain non-finite values")
    rec = Record(np.append(x, x[-1]), u, np.append(v, v[-1]), a)
    return fit_records([rec], 1.0, terms=terms, eps=eps, margin=margin, name=name, units=units,
                       span=(x, v))[0]


# --- the probe ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Probe:
    """The linear model ``xdd = c0 + c1 x + c2 v + b u`` of a short first experiment."""

    c0: float
    """Constant acceleration (plant units / s^2)."""
    c1: float
    """Stiffness over inertia (1/s^2); negative for a restoring spring."""
    c2: float
    """Damping over inertia (1/s); negative for a damped plant."""
    b: float
    """Gain: acceleration per unit of force."""

    @property
    def natural_frequency(self) -> float:
        """``sqrt(-c1)`` (rad/s); 0 without a restoring spring."""
        return math.sqrt(-self.c1) if self.c1 < 0.0 else 0.0

    @property
    def damping_ratio(self) -> float:
        """``-c2 / (2 sqrt(-c1))``; NaN without a restoring spring."""
        w = self.natural_frequency
        return -self.c2 / (2.0 * w) if w > 0.0 else math.nan

    @property
    def decays(self) -> bool:
        """Whether the free motion dies down: both poles of ``s^2 - c2 s - c1`` in
        the left half plane (``c1 < 0`` and ``c2 < 0``)."""
        return self.c1 < 0.0 and self.c2 < 0.0

    def free_acceleration(self, x0: float, v0: float, u: float, dt: float, n: int) -> np.ndarray:
        """``|xdd|`` of the model's free motion from ``(x0, v0)`` under the constant
        force ``u``, at ``t = k dt``, ``k = 0 .. n - 1`` (exact: matrix exponential)."""
        A = np.array([[0.0, 1.0], [self.c1, self.c2]])
        step = scipy.linalg.expm(np.block([[A, np.array([[0.0], [1.0]])],
                                           [np.zeros((1, 3))]]) * dt)
        z = np.array([x0, v0, self.c0 + self.b * u])
        out = np.empty(n)
        for k in range(n):
            out[k] = abs(self.c1 * z[0] + self.c2 * z[1] + z[2])
            z = step @ z
        return out


def fit_probe(rec: Record, dt: float) -> Probe:
    """The :class:`Probe` of one record (least squares on its equation's rows)."""
    width = None if rec.v is not None and rec.a is not None else choose_width([rec.x], dt)
    y, theta = record_rows([rec], dt, width, ("1", "x", "v"), ("1",))
    c = scipy.linalg.lstsq(theta, y)[0]
    return Probe(*(float(v) for v in c))


@dataclass(frozen=True)
class ExcitationDesign:
    """How the experiments excite the plant, from its :class:`Probe`."""

    f_lo: float
    """Lowest frequency of the multisine (Hz)."""
    f_hi: float
    """Highest frequency of the multisine (Hz)."""
    hold: float
    """Hold time of the random steps (s)."""
    settle: float
    """Time (s) from the start after which the force's effect stands out from the
    free motion; the data before it are not fitted."""
    force_effect: float
    """``|b|`` times the force range's half-width: the force's reach in acceleration."""
    free_motion: float
    """Largest ``|xdd|`` of the free motion from the initial state."""


def design_excitation(probe: Probe, u_range, x0: float, v0: float, dt: float) -> ExcitationDesign:
    """The band, hold time and settling time for a plant with this ``probe``,
    starting at ``(x0, v0)``: a multisine from a quarter to three times the
    natural frequency (the default band without a resonance above 0.05 Hz),
    steps held about a period (0.1 - 1 s), and a settling time after which
    the free motion's acceleration stays below ``1 / FORCE_VISIBILITY`` times
    the force's reach (a probe that does not decay is not extrapolated: then
    the free motion at the start must be below that).  :class:`IdentificationError`
    (with the force range that would do) when the free motion does not die down
    within :data:`MAX_SETTLE` s, or (naming no range) when the probe's resonance is
    beyond :data:`STEPS_PER_PERIOD_MIN` steps a period."""
    lo, hi = _range(*u_range)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    f_n = probe.natural_frequency / (2.0 * math.pi)
    fastest = 1.0 / (STEPS_PER_PERIOD_MIN * dt)
    if f_n > fastest:
        raise IdentificationError(
            f"the probe's linear model has a natural frequency of {f_n:.4g} Hz, beyond the "
            f"{fastest:g} Hz that steps of {dt:g} s resolve ({STEPS_PER_PERIOD_MIN} steps a "
            "period): the plant may be of first order (its position following the force through "
            "its velocity, or directly), or faster than the master's step; check --map x=")
    if f_n >= 0.05:
        top = min(3.0 * f_n, fastest)
        band = (min(max(0.02, 0.25 * f_n), top), top)
        hold = min(max(1.0 / f_n, 0.1), 1.0)
    else:
        band, hold = DEFAULT_BAND, DEFAULT_HOLD
    reach = abs(probe.b) * half
    # the free motion's envelope, sampled 20 times a period (at most every 10 ms)
    coarse = max(dt, min(1e-2, 1.0 / (STEPS_PER_PERIOD_MIN * f_n))) if f_n > 0 else 1e-2
    # a probe that does not decay (a nonlinear plant's linear fit may not) is not
    # extrapolated: only the free motion at the start counts
    n = int(MAX_SETTLE / coarse) + 1 if probe.decays else 1
    free = probe.free_acceleration(x0, v0, centre, coarse, n)
    tail = np.maximum.accumulate(free[::-1])[::-1]        # the largest |xdd| from t on
    ok = np.nonzero(tail * FORCE_VISIBILITY <= reach)[0]
    if ok.size == 0 or not reach > 0.0:
        late = float(tail[-1]) if reach > 0.0 else float(tail[0])
        need = late * FORCE_VISIBILITY / abs(probe.b) if probe.b != 0.0 else math.inf
        suggestion = (centre - need, centre + need) if math.isfinite(need) else None
        raise IdentificationError(
            f"the force range [{lo:g}, {hi:g}] reaches {reach:.3g} in acceleration against a "
            f"free motion of up to {float(tail[0]):.3g} (from x = {x0:.4g}, v = {v0:.4g}) that "
            f"does not die down to {1.0 / FORCE_VISIBILITY:.0f} times that within {MAX_SETTLE:g} s"
            + (f": a force range of at least [{suggestion[0]:.4g}, {suggestion[1]:.4g}] would "
               "make the force's effect visible" if suggestion else ""), suggestion)
    settle = float(ok[0] * coarse)
    return ExcitationDesign(float(band[0]), float(band[1]), float(hold), settle, float(reach),
                            float(tail[0]))


# --- validation ---------------------------------------------------------------------------

def nrmse(measured, predicted) -> float:
    """RMS of ``predicted - measured`` divided by the range of ``measured``."""
    m = np.asarray(measured, dtype=float).ravel()
    p = np.asarray(predicted, dtype=float).ravel()
    span = float(np.max(m) - np.min(m)) if m.size else 0.0
    err = math.sqrt(float(np.mean((p - m) ** 2))) if m.size else math.nan
    return err / span if span > 0.0 else (0.0 if err == 0.0 else math.inf)


def initial_velocity(model, x, u, dt: float, v0: float, steps: int, substeps: int = 2,
                     iterations: int = 2) -> float:
    """The initial velocity with which a free run of ``model`` (:func:`free_run`)
    best matches the positions ``x`` over the first ``steps`` steps: Gauss-Newton
    on that one number, from ``v0`` (for positions without measured velocities,
    whose estimate at the start of a record is the least accurate)."""
    x = np.asarray(x, dtype=float).ravel()
    u = np.asarray(u, dtype=float).ravel()
    steps = max(1, min(int(steps), u.size))
    target = x[1:steps + 1]
    delta = 1e-6 * max(1.0, abs(v0), float(np.ptp(target)) / (steps * dt))
    for _ in range(iterations):
        base = free_run(model, x[0], v0, u[:steps], dt, substeps)[1:]
        moved = free_run(model, x[0], v0 + delta, u[:steps], dt, substeps)[1:]
        jac = (moved - base) / delta
        if not (np.all(np.isfinite(jac)) and np.all(np.isfinite(base))) or not jac @ jac > 0.0:
            break
        v0 += float(jac @ (target - base)) / float(jac @ jac)
    return float(v0)


def free_run(model, x0: float, v0: float, u, dt: float, substeps: int = 2) -> np.ndarray:
    """Positions of ``model`` simulated from ``(x0, v0)`` with the force ``u[k]``
    held over step ``k`` (RK4, ``substeps`` per step): ``x[0] = x0``, ``x[k+1]``
    after step ``k``; stops (NaN after) if the state leaves the finite numbers."""
    u = np.asarray(u, dtype=float).ravel()
    out = np.full(u.size + 1, np.nan)
    x, v = float(x0), float(v0)
    out[0] = x
    h = dt / substeps
    f = model.f
    with np.errstate(all="ignore"):
        for k, uk in enumerate(u):
            x, v = rk4(f, x, v, float(uk), h, substeps)
            if not (math.isfinite(x) and math.isfinite(v)) or abs(x) > 1e12:
                break
            out[k + 1] = x
    return out
