"""The nominal trajectory ``x^N`` the controller should follow.

Either the paper's construction (the ``generator`` model driven by a constant
force, integrated on the control grid), a smoothed standard shape in the
plant's own units (:func:`shape_trajectory`) or any user-supplied time series
of positions, interpolated onto the grid.

A shape starts at rest. A plant that starts elsewhere, or moving, gets a
nominal that starts where it is: :func:`hold_position` centres the shape
where the controller's model holds the plant at rest with at most
:data:`HOLD_SHARE` of the force range, and :func:`join_trajectory` is the
model's own motion from the plant's initial state onto the shape under a
bounded force. Either refuses (:class:`NominalError`) with the force range
that would do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .models import VanDerPol, rk4

__all__ = ["generator_trajectory", "shape_trajectory", "SHAPES", "NominalTrajectory",
           "required_force", "hold_force", "hold_position", "join_trajectory", "NominalError",
           "HOLD_SHARE", "FORCE_SHARE", "JOIN_TOLERANCE"]

#: From this many steps on, a :class:`VanDerPol` generator is integrated by the compiled
#: core (:func:`fpt_controller.core.vdp_positions`; the same positions, bit for bit).
_COMPILED_FROM = 100

#: The kinds of :func:`shape_trajectory`.
SHAPES = ("step", "ramp", "sine", "multisine")

#: A centre of the nominal is a position the model holds at rest with a force
#: within this share of the force range's half-width about its centre (the
#: middle half of the range).
HOLD_SHARE = 0.5
#: A generated nominal uses at most this share of the force range's half-width
#: about its centre; the rest is left to the tracker's feedback.
FORCE_SHARE = 0.55
#: A joining nominal has joined its shape when, over its last tenth, it stays
#: within this share of the shape's range (max - min) of it.
JOIN_TOLERANCE = 0.01


class NominalError(ValueError):
    """A nominal that the force range cannot give; ``u_range`` is one that would
    (None when none can be named)."""

    def __init__(self, message: str, u_range: tuple[float, float] | None = None) -> None:
        super().__init__(message)
        self.u_range = u_range


def _check_dt(dt: float) -> float:
    if not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    return float(dt)


def generator_trajectory(
    model,
    force: float = 300.0,
    dt: float = 1e-3,
    n_steps: int = 5000,
    x0: float = 0.0,
    v0: float = 0.0,
    substeps: int = 4,
) -> np.ndarray:
    """Positions of ``model`` driven by a constant ``force``, at ``t_i = i dt``.

    Integrated with the classical 4th-order Runge-Kutta method, ``substeps``
    sub-steps per grid interval (with the paper's presets the result agrees
    with a much finer integration to about 1e-12 m).

    Parameters
    ----------
    model : SecondOrderModel
        Needs only ``f(x, xd, u)``.
    force : float
        Constant input ``u`` (N); 300 N in the paper.
    dt : float
        Grid step (s), > 0.
    n_steps : int
        Number of steps; ``n_steps + 1`` positions are returned.
    x0, v0 : float
        Initial position (m) and velocity (m/s).

    Returns
    -------
    ndarray, shape (n_steps + 1,)
    """
    dt = _check_dt(dt)
    for name, value in (("force", force), ("x0", x0), ("v0", v0)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"n_steps must be an integer >= 0, got {n_steps!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    n_steps, substeps = int(n_steps), int(substeps)
    f = model.f
    h = dt / substeps
    x, v, u = float(x0), float(v0), float(force)
    if type(model) is VanDerPol and n_steps >= _COMPILED_FROM:
        from . import core

        if core.ready():
            return core.vdp_positions(n_steps + 1, x, v, u, h, substeps, model.params)
    out = np.empty(n_steps + 1)
    out[0] = x
    for i in range(n_steps):
        x, v = rk4(f, x, v, u, h, substeps)
        out[i + 1] = x
    return out


def _finite(name: str, value, minimum: float | None = None, strict: bool = False,
            unit: str = "") -> float:
    """``value`` as a float, checked finite (and ``> minimum`` or ``>= minimum``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number{unit}, got {value!r}")
    value = float(value)
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {minimum:g}{unit}, "
                         f"got {value!r}")
    return value


def _count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value \
            or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _schroeder_phases(n: int) -> np.ndarray:
    """Schroeder's phases ``phi_k = -pi k (k - 1) / n``, k = 1..n (a low crest factor
    for equal amplitudes)."""
    k = np.arange(1, n + 1)
    return -np.pi * k * (k - 1) / n


def _multisine_peak(omega: np.ndarray, phi: np.ndarray, period: float) -> float:
    """``max |sum_k sin(omega_k t + phi_k)|`` over one period: the largest sample
    of a fine grid, refined by Newton steps on the derivative."""
    t = np.linspace(0.0, period, 64 * omega.size + 1)
    s = np.sin(np.outer(t, omega) + phi).sum(axis=1)
    tm = float(t[np.argmax(np.abs(s))])
    for _ in range(8):
        d1 = float(np.sum(omega * np.cos(omega * tm + phi)))
        d2 = float(-np.sum(omega ** 2 * np.sin(omega * tm + phi)))
        if d2 == 0.0:
            break
        tm -= d1 / d2
    return max(float(np.abs(s).max()), abs(float(np.sum(np.sin(omega * tm + phi)))))


def _sine_response(omega: float, tau: np.ndarray, T: float) -> np.ndarray:
    """Complex response of ``1/(T s + 1)^2``, at rest at ``tau = 0``, to the input
    ``exp(j omega tau)`` switched on at ``tau = 0`` (``tau >= 0``): the steady
    state ``H exp(j omega tau)``, ``H = 1/(1 + j omega T)^2``, plus the transient
    ``-H (1 + (j omega + 1/T) tau) exp(-tau/T)`` that starts it at rest."""
    H = 1.0 / (1.0 + 1j * omega * T) ** 2
    return H * (np.exp(1j * omega * tau) - (1.0 + (1j * omega + 1.0 / T) * tau) * np.exp(-tau / T))


def _step_response(tau: np.ndarray, T: float) -> np.ndarray:
    """``1 - (1 + tau/T) exp(-tau/T)`` for ``tau >= 0``, 0 before."""
    x = np.maximum(tau, 0.0) / T
    return -np.expm1(-x) - x * np.exp(-x)


def _ramp_response(tau: np.ndarray, T: float) -> np.ndarray:
    """The integral of :func:`_step_response`: ``tau - 2T + (tau + 2T) exp(-tau/T)``
    for ``tau >= 0``, 0 before."""
    tau = np.maximum(tau, 0.0)
    x = tau / T
    return tau * (1.0 + np.exp(-x)) + 2.0 * T * np.expm1(-x)


def shape_trajectory(kind: str, n_points: int, dt: float, *, amplitude: float = 1.0,
                     offset: float = 0.0, period: float = 1.0, start: float = 0.0,
                     smoothing: float = 0.05, harmonics: int = 5) -> np.ndarray:
    """A standard shape in the plant's own units, smoothed, at ``t_i = i dt``.

    Times are relative to the first point (a run's ``t0``). Before ``start``
    every shape is ``offset``; from ``t = start`` on, with ``tau = t - start``:

    * ``"step"``: ``offset + amplitude``;
    * ``"ramp"``: ``offset + amplitude * min(tau / period, 1)`` (rising by
      ``amplitude`` over ``period`` seconds, then holding);
    * ``"sine"``: ``offset + amplitude * sin(2 pi tau / period)``;
    * ``"multisine"``: ``offset + amplitude * m(tau) / max|m|`` with
      ``m(tau) = sum_{k=1..harmonics} sin(2 pi k tau / period + phi_k)``,
      Schroeder's phases ``phi_k = -pi k (k - 1) / harmonics``; the peak
      ``max|m|`` over a period is found to machine precision, so the peak of
      the unsmoothed shape is ``|amplitude|`` (``harmonics = 1`` is the sine).

    The shape ``r(t)`` is then smoothed by the critically damped second-order
    low-pass ``H(s) = 1 / (T s + 1)^2``, ``T = smoothing`` (s), i.e.
    ``T^2 x'' + 2 T x' + x = r``, started at rest at ``offset`` (``x = offset``,
    ``x' = 0`` at the first point). The filter is applied to the continuous
    shape in closed form, not to its samples, so the result is exact on any
    grid: a step of height ``A`` at ``start`` becomes
    ``offset + A (1 - (1 + tau/T) exp(-tau/T))`` (velocity continuous,
    acceleration at most ``|A| / T^2``, reached just after the step); the ramp
    is the difference of two responses to ``amplitude/period`` times a unit
    ramp, ``tau - 2T + (tau + 2T) exp(-tau/T)``; each sine is the filter's
    steady state plus the transient that starts it at rest. The smoothed shape
    lags the shape by about ``2 T`` and a sine's amplitude is scaled by
    ``1 / (1 + (2 pi T / period)^2)``.

    ``smoothing = 0`` means no filter: the shape's samples as they are. It is
    refused for ``"step"`` and ``"ramp"`` (their acceleration would be
    infinite); a sine or multisine starting after the first point then still
    has a velocity jump at ``start``.

    Parameters
    ----------
    kind : str
        One of :data:`SHAPES`.
    n_points : int
        Number of grid points (>= 1).
    dt : float
        Grid step (s), > 0.
    amplitude, offset : float
        In the plant's units (m, rad, ...); finite.
    period : float
        Ramp rise time or (fundamental) sine period (s), > 0.
    start : float
        Start of the shape (s) after the first point, >= 0.
    smoothing : float
        The filter's time constant ``T`` (s), >= 0.
    harmonics : int
        Number of sines of a multisine, >= 1.

    Returns
    -------
    ndarray, shape (n_points,)
    """
    if kind not in SHAPES:
        raise ValueError(f"kind must be one of {', '.join(map(repr, SHAPES))}, got {kind!r}")
    n_points = _count("n_points", n_points, 1)
    dt = _check_dt(dt)
    amplitude = _finite("amplitude", amplitude)
    offset = _finite("offset", offset)
    period = _finite("period", period, 0.0, strict=True, unit=" (s)")
    start = _finite("start", start, 0.0, unit=" (s)")
    T = _finite("smoothing", smoothing, 0.0, unit=" (s)")
    harmonics = _count("harmonics", harmonics, 1)
    if T == 0.0 and kind in ("step", "ramp"):
        raise ValueError(f"smoothing must be > 0 (s) for a {kind}: unsmoothed, its "
                         "acceleration is infinite")
    tau = dt * np.arange(n_points) - start
    tau[np.abs(tau) <= 1e-9 * dt] = 0.0        # a start on the grid: the step is there
    on = tau >= 0.0
    if kind == "step":
        shape = _step_response(tau, T)
    elif kind == "ramp":
        shape = (_ramp_response(tau, T) - _ramp_response(tau - period, T)) / period
    else:
        n = 1 if kind == "sine" else harmonics
        omega = 2.0 * np.pi * np.arange(1, n + 1) / period
        phi = _schroeder_phases(n)
        peak = 1.0 if n == 1 else _multisine_peak(omega, phi, period)
        ton = tau[on]
        shape = np.zeros(n_points)
        for w, p in zip(omega, phi):
            if T == 0.0:
                shape[on] += np.sin(w * ton + p)
            else:
                shape[on] += (np.exp(1j * p) * _sine_response(w, ton, T)).imag
        shape /= peak
    return offset + amplitude * shape


@dataclass(frozen=True, eq=False)
class NominalTrajectory:
    """Nominal positions on a uniform grid ``t_i = t0 + i dt``.

    Attributes
    ----------
    positions : ndarray, shape (n,)
        ``x^N`` at the grid points (m); at least one point, all finite.
    dt : float
        Grid step (s).
    t0 : float
        Time of the first grid point (s).
    """

    positions: np.ndarray
    dt: float = 1e-3
    t0: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", _check_dt(self.dt))
        if not math.isfinite(self.t0):
            raise ValueError(f"t0 must be finite, got {self.t0!r}")
        pos = np.array(self.positions, dtype=float).ravel()
        if pos.size == 0:
            raise ValueError("positions must hold at least one value")
        if not np.all(np.isfinite(pos)):
            raise ValueError("positions must be finite (NaN or inf found)")
        pos.setflags(write=False)
        object.__setattr__(self, "positions", pos)

    @classmethod
    def from_model(cls, model, force: float = 300.0, dt: float = 1e-3, t_end: float = 5.0,
                   x0: float = 0.0, v0: float = 0.0) -> "NominalTrajectory":
        """The paper's nominal: ``model`` under constant ``force`` from ``(x0, v0)``."""
        dt = _check_dt(dt)
        n = int(round(t_end / dt))
        return cls(generator_trajectory(model, force, dt, n, x0, v0), dt)

    @classmethod
    def from_time_series(cls, t, x, dt: float = 1e-3, t_end: float | None = None) -> "NominalTrajectory":
        """Interpolate the samples ``x(t)`` linearly onto the grid ``t[0] + i dt``.

        Values beyond the last sample hold the last value.  ``t`` must be
        strictly increasing.
        """
        dt = _check_dt(dt)
        t = np.asarray(t, dtype=float).ravel()
        x = np.asarray(x, dtype=float).ravel()
        if t.size == 0 or t.shape != x.shape:
            raise ValueError("t and x must be non-empty and of equal length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
            raise ValueError("t and x must be finite (NaN or inf found)")
        if np.any(np.diff(t) <= 0):
            raise ValueError("t must be strictly increasing")
        t_last = t[-1] if t_end is None else float(t_end)
        n = int(math.floor((t_last - t[0]) / dt + 1e-9)) + 1
        grid = t[0] + dt * np.arange(max(n, 1))
        return cls(np.interp(grid, t, x), dt, float(t[0]))

    def __len__(self) -> int:
        return self.positions.size

    @property
    def time(self) -> np.ndarray:
        """Grid times (s)."""
        return self.t0 + self.dt * np.arange(self.positions.size)

    def at(self, i: int) -> float:
        """``x^N`` at grid index ``i`` (held at the last value beyond the end)."""
        return float(self.positions[min(max(int(i), 0), self.positions.size - 1)])

    def window(self, i: int, G: int) -> np.ndarray:
        """``G`` positions at grid indices ``i .. i+G-1``, holding the last value."""
        if int(G) != G or G < 1:
            raise ValueError(f"G must be an integer >= 1, got {G!r}")
        idx = np.clip(np.arange(int(i), int(i) + int(G)), 0, self.positions.size - 1)
        return self.positions[idx].copy()


def required_force(model, positions, dt: float) -> np.ndarray:
    """The force ``model`` needs to follow ``positions`` (N), one per grid point
    but the last two: ``u_i = inverse(x_i, (x_{i+1} - x_i)/dt,
    (x_{i+2} - 2 x_{i+1} + x_i)/dt^2)``, the discretisation of the horizon's
    constraints ``c_i = 0`` (docs/method.md, reading choice 5). A feasibility estimate of a nominal before a run: it ignores the
    tracker's feedback and the plans' deviation from the nominal.
    """
    dt = _check_dt(dt)
    x = np.asarray(positions, dtype=float).ravel()
    if x.size < 3:
        return np.zeros(0)
    v = (x[1:-1] - x[:-2]) / dt
    a = (x[2:] - 2.0 * x[1:-1] + x[:-2]) / (dt * dt)
    return np.asarray(model.inverse(x[:-2], v, a), dtype=float)



def _force_range(u_lo: float, u_hi: float) -> tuple[float, float]:
    u_lo, u_hi = float(u_lo), float(u_hi)
    if not u_lo < u_hi or math.isnan(u_lo) or math.isnan(u_hi):
        raise ValueError(f"the force range must have lo < hi, got ({u_lo}, {u_hi})")
    return u_lo, u_hi


def hold_force(model, x) -> np.ndarray:
    """The force that holds ``model`` at rest at the positions ``x``:
    ``inverse(x, 0, 0)``, i.e. ``-f(x, 0)/g(x, 0)`` for an affine model."""
    x = np.asarray(x, dtype=float)
    return np.asarray(model.inverse(x, np.zeros_like(x), np.zeros_like(x)), dtype=float)


def _hold_span(model, x_want: float) -> tuple[float, float]:
    span = getattr(model, "x_range", None)
    if span is not None:
        return min(span[0], x_want), max(span[1], x_want)
    reach = max(1.0, abs(x_want))
    return x_want - reach, x_want + reach


def hold_position(model, x_want: float, u_lo: float, u_hi: float,
                  share: float = HOLD_SHARE, points: int = 4001) -> float:
    """The position nearest ``x_want`` where ``model`` is held at rest by a force
    within ``share`` of the range's half-width about its centre
    (:func:`hold_force`), searched over the model's ``x_range`` (with
    ``x_want``; ``x_want +- max(1, |x_want|)`` without one) on ``points``
    positions and refined by bisection to the boundary of the holding set.

    Raises :class:`NominalError`, with the range about the same centre that
    would hold the model where it is easiest, when no position there can be held.
    """
    lo, hi = _force_range(u_lo, u_hi)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    if not math.isfinite(half):
        return float(x_want)
    allowed = share * half

    def excess(x):
        with np.errstate(all="ignore"):
            return np.abs(hold_force(model, x) - centre) - allowed

    if excess(np.array([x_want]))[0] <= 0.0:
        return float(x_want)
    grid = np.linspace(*_hold_span(model, x_want), points)
    ex = excess(grid)
    ex = np.where(np.isfinite(ex), ex, np.inf)
    inside = grid[ex <= 0.0]
    if inside.size == 0:        # the holding set may be narrower than the grid: refine its minima
        inside = _refined_minima(excess, grid, ex)
    if inside.size == 0:
        k = int(np.argmin(ex))
        if not math.isfinite(ex[k]):
            raise NominalError(f"the model gives no finite holding force near x = {x_want:.6g}")
        need = (ex[k] + allowed) / share * (1.0 + 1e-9)      # rounded up: the boundary holds
        raise NominalError(
            f"the force range [{lo:g}, {hi:g}] cannot hold the plant at rest with at most "
            f"{share:.0%} of its half-width anywhere in [{grid[0]:.4g}, {grid[-1]:.4g}] (by the "
            f"controller's model: holding it needs at least {ex[k] + allowed:.4g} from the "
            f"centre {centre:g}, at x = {grid[k]:.4g})", (centre - need, centre + need))
    inside, outside = float(inside[np.argmin(np.abs(inside - x_want))]), float(x_want)
    for _ in range(60):
        mid = 0.5 * (inside + outside)
        if excess(np.array([mid]))[0] <= 0.0:
            inside = mid
        else:
            outside = mid
    return inside


def _golden_minimum(fun, a: float, b: float, iterations: int = 80) -> float:
    """The minimum of a unimodal ``fun`` on ``[a, b]`` by golden-section search."""
    ratio = 0.5 * (math.sqrt(5.0) - 1.0)
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = fun(c), fun(d)
    for _ in range(iterations):
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = fun(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = fun(d)
    return c if fc <= fd else d


#: Local minima of the holding force's excess that :func:`hold_position` refines.
MAX_REFINED = 8


def _refined_minima(excess, grid: np.ndarray, ex: np.ndarray) -> np.ndarray:
    """Positions with ``excess <= 0`` found by minimising ``excess`` between the
    neighbours of each of the :data:`MAX_REFINED` lowest strict local minima of
    its grid values ``ex``."""
    found = []
    left = np.r_[np.inf, ex[:-1]]
    right = np.r_[ex[1:], np.inf]
    minima = np.nonzero((ex <= left) & (ex <= right) & ((ex < left) | (ex < right))
                        & np.isfinite(ex))[0]
    for k in minima[np.argsort(ex[minima])][:MAX_REFINED]:
        z = _golden_minimum(lambda q: float(excess(np.array([q]))[0]),
                            grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)])
        if excess(np.array([z]))[0] <= 0.0:
            found.append(z)
    return np.array(found)


def _join(model, r: np.ndarray, dt: float, x0: float, v0: float, clip: tuple[float, float],
          time_constant: float, substeps: int) -> np.ndarray:
    """The model's positions from ``(x0, v0)`` under the law of
    :func:`join_trajectory`, the force held over each step and clipped to ``clip``."""
    w = 1.0 / time_constant
    kp, kd = w * w, 2.0 * w
    h = dt / substeps
    rd = np.gradient(r, dt) if r.size > 1 else np.zeros_like(r)
    rdd = np.gradient(rd, dt) if r.size > 1 else np.zeros_like(r)
    # the reference at the middle of each step: the force that carries the model
    # along it, held over the step, is second-order accurate there
    mid_rdd = 0.5 * (rdd[1:] + rdd[:-1])
    mid_r = 0.5 * (r[1:] + r[:-1]) - dt * dt / 8.0 * mid_rdd
    feedforward = np.asarray(model.inverse(mid_r, np.diff(r) / dt, mid_rdd), dtype=float)
    drift = np.asarray(model.f(r[:-1], rd[:-1], np.zeros(r.size - 1)), dtype=float)
    out = np.empty(r.size)
    x, v = float(x0), float(v0)
    f, f_u = model.f, model.f_u
    lo, hi = clip
    for k in range(r.size):
        out[k] = x
        if k == r.size - 1:
            break
        correction = kp * (r[k] - x) + kd * (rd[k] - v) + drift[k] - float(f(x, v, 0.0))
        u = float(feedforward[k]) + correction / float(f_u(x, v, 0.0))
        u = min(max(u, lo), hi) if math.isfinite(u) else min(max(0.0, lo), hi)
        x, v = rk4(f, x, v, u, h, substeps)
        if not (math.isfinite(x) and math.isfinite(v)):
            out[k + 1:] = np.nan
            break
    return out


def _joined(positions: np.ndarray, r: np.ndarray, x0: float) -> bool:
    tail = max(1, positions.size // 10)
    scale = float(np.ptp(r)) or abs(x0 - float(r[0])) or 1.0
    err = np.abs(positions[-tail:] - r[-tail:])
    return bool(np.all(np.isfinite(err)) and np.max(err) <= JOIN_TOLERANCE * scale)


def join_trajectory(model, reference, dt: float, x0: float, v0: float, u_lo: float, u_hi: float,
                    *, time_constant: float, share: float = FORCE_SHARE,
                    substeps: int = 2) -> np.ndarray:
    """A nominal that starts at the plant's position ``x0`` and velocity ``v0``
    and joins ``reference`` (positions ``r`` at ``t_i = i dt``): the motion of
    ``model`` (RK4, ``substeps`` per step) under the tracking law

        u_i = inverse(r, r', r'') at the middle of step i
              + (f(r_i, r'_i, 0) - f(x_i, v_i, 0) + 2 (r'_i - v_i) / T
                 + (r_i - x_i) / T^2) / g(x_i, v_i),

    ``g = f_u``, ``T = time_constant`` (s): the force that carries the model
    along the reference (at the step's middle, so that held over the step it
    is right to second order, also on a stiff plant) plus a critically damped
    approach of time constant ``T`` where the force allows, held over each
    step and clipped to ``share`` of the range's half-width about its centre.
    So the nominal is a motion the model can make within the force range; once
    joined it is the reference, up to the law's discretisation. ``r'``,
    ``r''``: central differences of ``reference``.

    Raises :class:`NominalError` when it has not joined the reference (within
    :data:`JOIN_TOLERANCE` of its range over the last tenth), with a range
    about the same centre that would (the half-width doubled until it joins,
    at most 4096 times), or none.
    """
    dt = _check_dt(dt)
    T = _finite("time_constant", time_constant, 0.0, strict=True, unit=" (s)")
    lo, hi = _force_range(u_lo, u_hi)
    r = np.asarray(reference, dtype=float).ravel()
    half = 0.5 * (hi - lo)
    centre = 0.5 * (lo + hi) if math.isfinite(half) else 0.0

    def attempt(scale: float) -> np.ndarray:
        reach = share * half * scale
        clip = (centre - reach, centre + reach) if math.isfinite(reach) else (-math.inf, math.inf)
        return _join(model, r, dt, float(x0), float(v0), clip, T, substeps)

    positions = attempt(1.0)
    if _joined(positions, r, x0):
        return positions
    t_total = dt * (r.size - 1)
    scale = 2.0
    while math.isfinite(half) and scale <= 4096.0:
        if _joined(attempt(scale), r, x0):
            wider = (centre - scale * half, centre + scale * half)
            raise NominalError(
                f"from x = {x0:.6g}, v = {v0:.6g} the plant does not join the nominal's shape "
                f"within {t_total:g} s with {share:.0%} of the force range [{lo:g}, {hi:g}] (by "
                f"the controller's model); the range [{wider[0]:.4g}, {wider[1]:.4g}] would",
                wider)
        scale *= 2.0
    wider = "even with a force range 4096 times wider" if math.isfinite(half) else \
        "even without force limits"
    raise NominalError(
        f"from x = {x0:.6g}, v = {v0:.6g} the plant does not join the nominal's shape within "
        f"{t_total:g} s (by the controller's model), {wider}: a longer run or a shorter join "
        "time constant may")
