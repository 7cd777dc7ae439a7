"""The receding-horizon problem of eq. (10a): unknowns, cost, derivatives, starts.

Problem
-------
On a horizon of ``G >= 3`` grid points ``t_1 .. t_G`` (step ``dt``) the first two
positions ``x_1, x_2`` are given (initial conditions) and the unknowns are

    X = (x_3, ..., x_G,  u_1, ..., u_{G-2},  lambda_1, ..., lambda_{G-2})

i.e. ``X[0:m]`` free positions, ``X[m:2m]`` controls, ``X[2m:3m]`` Lagrange
multipliers with ``m = G - 2`` (``n_unknowns = 3 m``; 24 for the paper's
``G = 10``).  This is the paper's block layout and the public one
(:meth:`HorizonProblem.pack` / :meth:`HorizonProblem.unpack`).

Dynamics constraints (central second difference, velocity by the forward
difference, as the paper suggests below eq. (10a)), ``j = 1 .. m``:

    c_j = x_{j+2} - 2 x_{j+1} + x_j - dt^2 f(x_j, (x_{j+1} - x_j)/dt, u_j)

Auxiliary function, eq. (10a), with separate exponents (reading choice) and
an optional terminal weight ``w_T`` (eq. (1)'s ``F``, here an extra weight on
the last point's tracking term):

    Psi = sum_{j=3..G} w_j |(xN_j - x_j)/A_x|^alpha_x
          + B_u sum_{j=1..m} |u_j/A_u|^alpha_u
          + sum_{j=1..m} lambda_j c_j ,        w_j = 1 (+ w_T for j = G)

Sign convention (docs/method.md, reading choice 1): ``+ lambda_j c_j``; so
``dPsi/dlambda_j = c_j`` and at a solution ``grad Psi = 0`` (eqs. 3-6).

Gradient and Hessian (``J`` in the paper) are in closed form; the Hessian is
symmetric, so ``J^T = J``.  Note the zero curvature of ``|e|^alpha`` at
``e = 0`` for ``alpha > 2``: the Hessian is exactly singular there.  For
``1 < alpha < 2`` the true curvature at ``e = 0`` is infinite; it is reported as
0 there.

The solvers (:mod:`fpt_controller.solvers`) take a :class:`HorizonProblem`;
:func:`initial_guess` and :func:`warm_start` give their starting unknowns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .models import MODEL_METHODS, _finite, model_derivatives

__all__ = ["HorizonProblem", "BANDWIDTH", "initial_guess", "warm_start"]

#: Number of sub-/super-diagonals of the Hessian in the per-grid-point order.
BANDWIDTH = 5


@dataclass(frozen=True)
class HorizonProblem:
    """Eq. (10a) on one horizon.

    Attributes
    ----------
    model : SecondOrderModel
        The model in the constraints (the paper: the ``approx`` preset).
    G : int
        Grid points per horizon, >= 3 (paper: 10).
    dt : float
        Grid step (s), > 0 (paper: 1e-3).
    a_x : float
        Tracking tolerance ``A_x`` (m), > 0 (paper: 0.5).
    alpha_x : float
        Tracking exponent, > 1 (paper: 6.1).
    a_u : float
        Control tolerance ``A_u`` (N), > 0 (paper: 100).
    alpha_u : float
        Control exponent, > 1 (paper: 8).
    b_u : float
        Control weight ``B_u``, >= 0 (paper: 100).
    terminal_weight : float
        Extra weight ``w_T >= 0`` on the tracking term of the last point
        (paper: 0, no terminal cost).
    u_min, u_max : float
        Bounds on the planned controls, ``u_min <= u_j <= u_max`` (N); infinite
        (the default) for none.  Solvers with ``respects_limits`` (``newton``)
        keep their plans within them; the others ignore them.  The starts
        (:func:`initial_guess`, :func:`warm_start`) lie within them.
    """

    model: Any
    G: int = 10
    dt: float = 1e-3
    a_x: float = 0.5
    alpha_x: float = 6.1
    a_u: float = 100.0
    alpha_u: float = 8.0
    b_u: float = 100.0
    terminal_weight: float = 0.0
    u_min: float = -math.inf
    u_max: float = math.inf

    def __post_init__(self) -> None:
        if isinstance(self.G, bool) or not isinstance(self.G, (int, np.integer)) or self.G < 3:
            raise ValueError(f"G must be an integer >= 3, got {self.G!r}")
        object.__setattr__(self, "G", int(self.G))
        for name in ("dt", "a_x", "alpha_x", "a_u", "alpha_u", "b_u", "terminal_weight"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        if self.dt <= 0.0:
            raise ValueError(f"dt must be > 0, got {self.dt!r}")
        for name in ("a_x", "a_u"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("alpha_x", "alpha_u"):
            if getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be > 1, got {getattr(self, name)!r}")
        for name in ("b_u", "terminal_weight"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("u_min", "u_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or math.isnan(value):
                raise ValueError(f"{name} must be a number (N), got {value!r}")
            object.__setattr__(self, name, float(value))
        if not self.u_min < self.u_max:
            raise ValueError(f"the control bounds must satisfy u_min < u_max, "
                             f"got {self.u_min!r}, {self.u_max!r}")
        missing = [n for n in MODEL_METHODS if not callable(getattr(self.model, n, None))]
        if missing:
            raise ValueError(f"model lacks {', '.join(missing)} (see SecondOrderModel)")

    @property
    def bounded(self) -> bool:
        """Whether a control bound is finite."""
        return self.u_min > -math.inf or self.u_max < math.inf

    def clip_controls(self, u) -> np.ndarray:
        """``u`` clipped to ``[u_min, u_max]`` (a float copy; unchanged without bounds)."""
        u = np.array(u, dtype=float)
        return np.minimum(np.maximum(u, self.u_min), self.u_max) if self.bounded else u

    # ----------------------------------------------------------------- layout
    @property
    def m(self) -> int:
        """Number of constraints (= controls = multipliers = free positions), ``G - 2``."""
        return self.G - 2

    @property
    def n_unknowns(self) -> int:
        """Length of ``X``: ``3 (G - 2)``."""
        return 3 * (self.G - 2)

    def pack(self, x_free, u, lambda_) -> np.ndarray:
        """``X`` from ``x_3..x_G`` (m), ``u_1..u_{G-2}`` (N), ``lambda_1..lambda_{G-2}``."""
        m = self.m
        parts = [np.asarray(p, dtype=float).ravel() for p in (x_free, u, lambda_)]
        for name, p in zip(("x_free", "u", "lambda_"), parts):
            if p.size != m:
                raise ValueError(f"{name} must have G-2 = {m} entries, got {p.size}")
        return np.concatenate(parts)

    def unpack(self, X) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_free, u, lambda_)`` views of ``X`` (see :meth:`pack`)."""
        X = self._check_X(X)
        m = self.m
        return X[:m], X[m:2 * m], X[2 * m:]

    def positions(self, X, x1: float, x2: float) -> np.ndarray:
        """All ``G`` positions ``x_1 .. x_G``."""
        X = self._check_X(X)
        return np.concatenate(([float(x1), float(x2)], X[:self.m]))

    def band_permutation(self) -> np.ndarray:
        """``perm`` with ``perm[i]`` = position of ``X[i]`` in the banded order.

        Banded order: for ``j = 1..m`` the triple ``(u_j, lambda_j, x_{j+2})``.
        """
        m = self.m
        j = np.arange(m)
        perm = np.empty(3 * m, dtype=np.intp)
        perm[:m] = 3 * j + 2
        perm[m:2 * m] = 3 * j
        perm[2 * m:] = 3 * j + 1
        return perm

    def _check_X(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.shape != (self.n_unknowns,):
            raise ValueError(f"X must have shape ({self.n_unknowns},), got {X.shape}")
        return X

    def _check_inputs(self, x1, x2, x_nom) -> tuple[float, float, np.ndarray]:
        x1 = _finite("x1", x1)
        x2 = _finite("x2", x2)
        x_nom = np.asarray(x_nom, dtype=float).ravel()
        if x_nom.size != self.G:
            raise ValueError(f"x_nom must have G = {self.G} entries, got {x_nom.size}")
        if not np.isfinite(x_nom).all():
            raise ValueError("x_nom must be finite (NaN or inf found)")
        return x1, x2, x_nom

    # ----------------------------------------------------------------- pieces
    def _weights(self) -> np.ndarray:
        w = np.ones(self.m)
        w[-1] += self.terminal_weight
        return w

    def _local(self, X, x1, x2):
        """Positions, controls, multipliers and the model's derivatives per constraint."""
        X = self._check_X(X)
        m = self.m
        xs = np.concatenate(([x1, x2], X[:m]))
        u, lam = X[m:2 * m], X[2 * m:]
        a, b = xs[:m], xs[1:m + 1]
        v = (b - a) / self.dt
        return xs, u, lam, model_derivatives(self.model, a, v, u)

    def residuals(self, X, x1: float, x2: float) -> np.ndarray:
        """Dynamics residuals ``c_1 .. c_{G-2}`` (m)."""
        X = self._check_X(X)
        m = self.m
        xs = np.concatenate(([float(x1), float(x2)], X[:m]))
        a, b, c = xs[:m], xs[1:m + 1], xs[2:]
        f = np.asarray(self.model.f(a, (b - a) / self.dt, X[m:2 * m]), dtype=float)
        return ((c - b) - (b - a)) - self.dt ** 2 * f

    def cost_terms(self, X, x_nom) -> tuple[float, float]:
        """``(tracking, control)`` terms of Psi (tracking includes the terminal weight)."""
        X = self._check_X(X)
        m = self.m
        x_nom = np.asarray(x_nom, dtype=float).ravel()
        e = np.abs((x_nom[2:] - X[:m]) / self.a_x)
        tracking = float(np.dot(self._weights(), e ** self.alpha_x))
        control = float(self.b_u * np.sum(np.abs(X[m:2 * m] / self.a_u) ** self.alpha_u))
        return tracking, control

    def psi(self, X, x1: float, x2: float, x_nom) -> float:
        """Psi of eq. (10a)."""
        x1, x2, x_nom = self._check_inputs(x1, x2, x_nom)
        tracking, control = self.cost_terms(X, x_nom)
        lam = self._check_X(X)[2 * self.m:]
        return tracking + control + float(np.dot(lam, self.residuals(X, x1, x2)))

    def gradient(self, X, x1: float, x2: float, x_nom) -> np.ndarray:
        """``grad Psi`` in the layout of ``X`` (eqs. 3, 5, 6 for this problem)."""
        x1, x2, x_nom = self._check_inputs(x1, x2, x_nom)
        m, dt = self.m, self.dt
        xs, u, lam, (f, fx, fxd, fu, *_rest) = self._local(X, x1, x2)
        e = (x_nom[2:] - xs[2:]) / self.a_x
        # x-rows: tracking + lambda_k dc_k/dx_k + lambda_{k-1} dc_{k-1}/dx_k + lambda_{k-2};
        # the O(lambda) part 1, -2, 1 is summed as a second difference of lambda
        # (exact for neighbouring values), which keeps the round-off of the
        # gradient at eps * |result| rather than eps * |lambda|.
        gx = np.zeros(self.G)
        gx[:m] += lam * (-dt * dt * fx + dt * fxd)
        gx[1:m + 1] += lam * (-dt * fxd)
        gx[2:] += -self._weights() * self.alpha_x / self.a_x * np.sign(e) * np.abs(e) ** (self.alpha_x - 1.0)
        L = np.concatenate((lam, [0.0, 0.0]))
        gx[2:] += (L[2:] - L[1:-1]) - (L[1:-1] - L[:-2])
        s = u / self.a_u
        gu = self.b_u * self.alpha_u / self.a_u * np.sign(s) * np.abs(s) ** (self.alpha_u - 1.0) - lam * dt * dt * fu
        c = ((xs[2:] - xs[1:m + 1]) - (xs[1:m + 1] - xs[:m])) - dt * dt * f
        return np.concatenate((gx[2:], gu, c))

    def natural_residual(self, X, x1: float, x2: float, x_nom, g=None):
        """The KKT residual with the control bounds: ``(r, active)``.

        ``r`` is ``grad Psi`` (``g`` if given, computed at ``X`` otherwise) with
        the u rows replaced by the natural residual
        ``u_j - clip(u_j - g_uj, u_min, u_max)``: that is ``u_j - u_min`` (or
        ``u_j - u_max``) where ``u_j - g_uj`` falls below (above) the box,
        ``active[j]`` True, and ``g_uj`` itself otherwise.  ``r = 0`` is the
        first-order (KKT) condition of eq. (10a) with the bounds; without
        bounds ``r = grad Psi``.
        """
        X = self._check_X(X)
        r = np.array(self.gradient(X, x1, x2, x_nom) if g is None else g, dtype=float)
        m = self.m
        u, gu = X[m:2 * m], r[m:2 * m]
        v = u - gu
        low, high = v < self.u_min, v > self.u_max
        r[m:2 * m] = np.where(low, u - self.u_min, np.where(high, u - self.u_max, gu))
        return r, low | high

    def held_controls(self, X, g) -> np.ndarray:
        """Which controls a bound holds: ``u_j`` on ``u_min`` with ``g_uj > 0``, or on
        ``u_max`` with ``g_uj < 0`` (``g`` is ``grad Psi`` at ``X``), so that lowering
        Psi would take it out of the box.  All False without bounds."""
        X = self._check_X(X)
        m = self.m
        u, gu = X[m:2 * m], np.asarray(g, dtype=float)[m:2 * m]
        if not self.bounded:
            return np.zeros(m, dtype=bool)
        return ((u <= self.u_min) & (gu > 0.0)) | ((u >= self.u_max) & (gu < 0.0))

    def projected_gradient(self, X, x1: float, x2: float, x_nom, g=None) -> np.ndarray:
        """``grad Psi`` (``g`` if given) with the rows of the held controls
        (:meth:`held_controls`) set to 0: the KKT residual with the control bounds for a
        point whose controls lie in the box, in the units of ``grad Psi`` (without
        bounds, ``grad Psi`` itself).  Unlike :meth:`natural_residual` it compares no
        control with a gradient."""
        X = self._check_X(X)
        r = np.array(self.gradient(X, x1, x2, x_nom) if g is None else g, dtype=float)
        m = self.m
        r[m:2 * m][self.held_controls(X, r)] = 0.0
        return r

    def multipliers(self, X, x1: float, x2: float, x_nom) -> np.ndarray:
        """The multipliers that make the position rows of ``grad Psi`` vanish at the
        positions and controls of ``X`` (eq. 3 solved for ``lambda``, the adjoint of the
        dynamics): row ``x_{k+2}`` holds ``lambda_k`` with coefficient 1, so

            lambda_k = -(t_k + lambda_{k+1} dc_{k+1}/dx_{k+2} + lambda_{k+2} dc_{k+2}/dx_{k+2})

        from ``k = G - 2`` down, ``t_k`` the tracking term of the row (1/m)."""
        x1, x2, x_nom = self._check_inputs(x1, x2, x_nom)
        X = self._check_X(X)
        m, dt = self.m, self.dt
        xs, u, _lam, (f, fx, fxd, *_rest) = self._local(X, x1, x2)
        e = (x_nom[2:] - xs[2:]) / self.a_x
        t = (-self._weights() * self.alpha_x / self.a_x * np.sign(e)
             * np.abs(e) ** (self.alpha_x - 1.0)).tolist()
        ca = ((1.0 - dt * dt * fx) + dt * fxd).tolist()      # dc_j/dx_j
        cb = (-2.0 - dt * fxd).tolist()                       # dc_j/dx_{j+1}
        lam = [0.0] * (m + 2)
        for k in range(m - 1, -1, -1):
            acc = t[k]
            if k + 1 < m:
                acc += lam[k + 1] * cb[k + 1]
            if k + 2 < m:
                acc += lam[k + 2] * ca[k + 2]
            lam[k] = -acc
        return np.array(lam[:m])

    def linearised_positions(self, X, x1: float, x2: float, du) -> np.ndarray:
        """The change of the free positions ``x_3..x_G`` (m) the dynamics, linearised at
        ``X``, give a change ``du`` (N) of the controls: ``dc_j = 0`` forward in ``j``."""
        X = self._check_X(X)
        dt = self.dt
        _xs, _u, _lam, (f, fx, fxd, fu, *_rest) = self._local(X, float(x1), float(x2))
        ca = ((1.0 - dt * dt * fx) + dt * fxd).tolist()
        cb = (-2.0 - dt * fxd).tolist()
        cu = (-dt * dt * fu).tolist()
        d = [0.0, 0.0]
        for j, s in enumerate(np.asarray(du, dtype=float).tolist()):
            d.append(-((ca[j] * d[j] + cb[j] * d[j + 1]) + cu[j] * s))
        return np.array(d[2:])

    def gradient_floor(self, X, x1: float, x2: float, x_nom) -> float:
        """Estimate of the round-off floor of ``||grad Psi||`` at ``X``.

        ``eps`` times the 2-norm of the per-row sums of the absolute values of
        the terms of each gradient row: below this, a computed gradient (and
        the spacing of representable ``X`` around a solution) cannot resolve
        the residual.
        """
        x1, x2, x_nom = self._check_inputs(x1, x2, x_nom)
        m, dt = self.m, self.dt
        xs, u, lam, (f, fx, fxd, fu, *_rest) = self._local(X, x1, x2)
        e = np.abs((x_nom[2:] - xs[2:]) / self.a_x)
        s = np.abs(u / self.a_u)
        rx = np.zeros(self.G)
        rx[:m] += np.abs(lam * (1.0 - dt * dt * fx + dt * fxd))
        rx[1:m + 1] += np.abs(lam * (2.0 + dt * fxd))
        rx[2:] += np.abs(lam) + self._weights() * self.alpha_x / self.a_x * e ** (self.alpha_x - 1.0)
        ru = self.b_u * self.alpha_u / self.a_u * s ** (self.alpha_u - 1.0) + np.abs(lam * dt * dt * fu)
        rc = np.abs(xs[2:]) + 2.0 * np.abs(xs[1:m + 1]) + np.abs(xs[:m]) + dt * dt * np.abs(f)
        return float(np.finfo(float).eps * np.sqrt(np.sum(rx[2:] ** 2) + np.sum(ru ** 2) + np.sum(rc ** 2)))

    def hessian_entries(self, X, x1: float, x2: float, x_nom):
        """The Hessian as triplets ``(rows, cols, values)`` in the layout of ``X``.

        Both triangles are listed; duplicate positions are to be summed.
        """
        x1, x2, x_nom = self._check_inputs(x1, x2, x_nom)
        m, dt = self.m, self.dt
        xs, u, lam, (f, fx, fxd, fu, fxx, fxxd, fxu, fxdxd, fxdu, fuu) = self._local(X, x1, x2)
        j = np.arange(m)
        xa = j - 2          # X index of x_j      (xs index j), -1/-2: fixed
        xb = j - 1          # X index of x_{j+1}
        xc = j              # X index of x_{j+2}
        iu = m + j
        il = 2 * m + j
        # curvature of the cost terms
        e = np.abs((x_nom[2:] - xs[2:]) / self.a_x)
        s = np.abs(u / self.a_u)
        with np.errstate(divide="ignore"):
            hx = self._weights() * self.alpha_x * (self.alpha_x - 1.0) / self.a_x ** 2 * np.where(
                e > 0.0, e ** (self.alpha_x - 2.0), 1.0 if self.alpha_x == 2.0 else 0.0)
            hu = self.b_u * self.alpha_u * (self.alpha_u - 1.0) / self.a_u ** 2 * np.where(
                s > 0.0, s ** (self.alpha_u - 2.0), 1.0 if self.alpha_u == 2.0 else 0.0)
        # first and second partials of c_j with respect to (x_j, x_{j+1}, u_j)
        ca = 1.0 - dt * dt * fx + dt * fxd
        cb = -2.0 - dt * fxd
        cu = -dt * dt * fu
        caa = -dt * dt * fxx + 2.0 * dt * fxxd - fxdxd
        cab = -dt * fxxd + fxdxd
        cbb = -fxdxd
        cau = -dt * dt * fxu + dt * fxdu
        cbu = -dt * fxdu
        cuu = -dt * dt * fuu
        rows, cols, vals = [xc, iu], [xc, iu], [hx, hu]

        def add(r, c, v, sym=True):
            rows.append(r); cols.append(c); vals.append(v)
            if sym:
                rows.append(c); cols.append(r); vals.append(v)

        add(xa, xa, lam * caa, sym=False)
        add(xa, xb, lam * cab)
        add(xb, xb, lam * cbb, sym=False)
        add(xa, iu, lam * cau)
        add(xb, iu, lam * cbu)
        add(iu, iu, lam * cuu, sym=False)
        add(il, xa, ca)
        add(il, xb, cb)
        add(il, xc, np.ones(m))
        add(il, iu, cu)
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        v = np.concatenate(vals)
        keep = (r >= 0) & (c >= 0)
        return r[keep], c[keep], v[keep]

    def hessian(self, X, x1: float, x2: float, x_nom) -> np.ndarray:
        """The Hessian ``J`` of Psi (dense, symmetric, layout of ``X``)."""
        r, c, v = self.hessian_entries(X, x1, x2, x_nom)
        n = self.n_unknowns
        H = np.zeros((n, n))
        np.add.at(H, (r, c), v)
        return H

    def hessian_banded(self, X, x1: float, x2: float, x_nom) -> np.ndarray:
        """The Hessian in the per-grid-point order, LAPACK/scipy band storage.

        Returns ``ab`` of shape ``(11, n)`` with ``ab[5 + i - j, j] = H'[i, j]``
        where ``H'`` is the Hessian permuted by :meth:`band_permutation`
        (the layout :func:`scipy.linalg.solve_banded` takes with ``(5, 5)``).
        """
        r, c, v = self.hessian_entries(X, x1, x2, x_nom)
        perm = self.band_permutation()
        p, q = perm[r], perm[c]
        ab = np.zeros((2 * BANDWIDTH + 1, self.n_unknowns))
        np.add.at(ab, (BANDWIDTH + p - q, q), v)
        return ab

    def propagate(self, x1: float, x2: float, u) -> np.ndarray:
        """Free positions ``x_3..x_G`` of the discrete model under ``u`` (so ``c = 0``)."""
        u = np.asarray(u, dtype=float).ravel()
        if u.size != self.m:
            raise ValueError(f"u must have G-2 = {self.m} entries, got {u.size}")
        dt, f = self.dt, self.model.f
        dt2 = dt * dt
        xs = [float(x1), float(x2)]           # plain floats: much faster than numpy scalars
        for j, uj in enumerate(u.tolist()):
            a, b = xs[j], xs[j + 1]
            xs.append((b + (b - a)) + dt2 * float(f(a, (b - a) / dt, uj)))
        return np.array(xs[2:])



def initial_guess(problem: HorizonProblem, x1: float, x2: float, x_nom=None) -> np.ndarray:
    """Cold start: ``u = lambda = 0`` (``u`` clipped to the bounds), positions by the model's discrete dynamics."""
    x1, x2 = _finite("x1", x1), _finite("x2", x2)
    u = problem.clip_controls(np.zeros(problem.m))
    return problem.pack(problem.propagate(x1, x2, u), u, np.zeros(problem.m))


def _shifted(values: np.ndarray, shift: int, m: int) -> np.ndarray:
    values = np.asarray(values, dtype=float).ravel()
    if values.size == 0:
        return np.zeros(m)
    idx = np.clip(np.arange(m) + shift, 0, values.size - 1)
    return values[idx]


def warm_start(problem: HorizonProblem, previous: Any, x1: float, x2: float,
               shift: int = 0) -> np.ndarray:
    """Warm-start unknowns from the previous horizon's solution.

    ``u`` and ``lambda`` are taken from ``previous`` shifted left by ``shift``
    grid steps (entry ``j`` of the new horizon is entry ``j + shift`` of the
    previous one, the last value held beyond its end; ``shift = 0`` reuses them
    as they are, docs/method.md reading choice 3).  The free positions are propagated
    from ``(x1, x2)`` by the model's discrete dynamics with those ``u``, so all
    constraint residuals are zero at the start; with control bounds the ``u``
    are clipped to them first.  ``previous`` (a
    :class:`~fpt_controller.solvers.HorizonResult`, or anything with its ``u`` and
    ``lambda_``) may come from a horizon of a different ``G``.
    """
    x1, x2 = _finite("x1", x1), _finite("x2", x2)
    if isinstance(shift, bool) or int(shift) != shift or shift < 0:
        raise ValueError(f"shift must be an integer >= 0, got {shift!r}")
    m = problem.m
    u = _shifted(previous.u, int(shift), m)
    lam = _shifted(previous.lambda_, int(shift), m)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(lam))):
        u, lam = np.zeros(m), np.zeros(m)
    if problem.bounded:
        u = problem.clip_controls(u)
    return problem.pack(problem.propagate(x1, x2, u), u, lam)
