"""The ``projected`` solver: projected Newton on the controls, the dynamics eliminated.

The dynamics constraints of eq. (10a) give each free position from the two
before it and one control (``c_j = 0`` solved for ``x_{j+2}``), and the
position rows of ``grad Psi = 0`` give each multiplier from the two after it
(:meth:`~fpt_controller.problem.HorizonProblem.multipliers`).  So every
control vector ``u`` in the box has exactly one plan ``x(u)`` that obeys the
dynamics and one ``lambda(u)``, and the horizon problem is the bounded
minimisation of the cost

    J(u) = sum_j w_j |(xN_j - x_j(u))/A_x|^alpha_x + B_u sum_j |u_j/A_u|^alpha_u,
    u_min <= u_j <= u_max,

whose gradient is the u rows of ``grad Psi`` at ``(x(u), u, lambda(u))``.  Each
iteration (:class:`ProjectedSolver`):

1. holds the controls a bound stops (on a bound, with the gradient pointing out
   of the box; :meth:`~fpt_controller.problem.HorizonProblem.held_controls`);
2. solves the banded KKT system of the newton solver, scaled to the units of
   the unknowns (``D J D``, ``D`` = ``A_x``, ``A_u``, ``1/A_x``), with the held
   rows made identity rows and the free positions' and controls' diagonal
   shifted by ``mu``: the Newton step of the reduced problem for ``mu = 0``, a
   Levenberg-Marquardt step in a trust region measured in units of ``A_x`` and
   ``A_u`` for ``mu > 0``; controls on a bound that the step pushes out of the
   box are held as well and the system solved again;
3. takes the step clipped to the box, with the positions propagated anew (the
   plan obeys the dynamics at every iterate), if the cost falls by more than
   ``accept`` times what the quadratic model predicts; ``mu`` falls after a
   taken step (Nielsen's rule) and rises after a failed one (then the system is
   solved again with the larger shift);
4. where a full step lowered the cost by more than the model predicted (the
   cost's high powers: near an optimum that is flat to high order, Newton's
   step covers only ``1/(alpha - 1)`` of the way), doubles the step while the
   cost keeps falling.

It stops ("converged") once a full step (``mu`` at most its first shift)
moves no planned position by more than ``tol A_x`` and no control by more than
``tol A_u``, or predicts a fall of the cost of less than ``tol`` times the
cost.  Every quantity it compares is either in the units of ``A_x`` and
``A_u`` or relative to the cost, so its steps and stopping do not depend on
the units of ``x`` and ``u``.  ``HorizonResult.grad_norm`` is the 2-norm of
:meth:`~fpt_controller.problem.HorizonProblem.projected_gradient` (``grad
Psi`` without bounds) after each iteration, and ``iterations`` counts the KKT
systems solved, steps taken or not.  The start's positions and multipliers
are not used: its controls, clipped to the box, are the first iterate.

The numpy code below is the reference; the compiled core (``solvers.c``) runs
the same steps for the model family.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..layout import LAYOUT
from ..problem import BANDWIDTH, _finite
from .base import HorizonResult, HorizonSolver, _solve_in_core, _use_core, make_result

__all__ = ["ProjectedOptions", "ProjectedSolver"]

#: Round-off of a computed cost per grid point, relative to the size of its terms
#: (:meth:`_Run.cost_floor`).
COST_ROUNDOFF = np.finfo(float).eps


@dataclass(frozen=True)
class ProjectedOptions:
    """Settings of the ``projected`` solver (see the module docstring).

    Attributes
    ----------
    tol : float
        Converged once a full Newton step moves no planned position by more than
        ``tol A_x`` and no control by more than ``tol A_u``, or predicts a fall of
        the cost of less than ``tol`` times the cost (>= 0).
    max_iter : int
        KKT systems solved at most, steps taken or not (>= 0).
    extrapolate : bool
        Double a full step while the cost keeps falling, where the step lowered the
        cost by more than its quadratic model predicted.
    max_doublings : int
        Doublings of one step at most (>= 0).
    accept : float
        A step is taken when the cost falls by more than this fraction of the fall the
        quadratic model predicts, in (0, 0.25).
    shift : float
        The first shift ``mu`` tried after a failed step, relative to the largest
        diagonal entry of the KKT matrix in units of ``A_x`` and ``A_u`` (> 0).
    """

    tol: float = field(default=1e-8, metadata={
        "doc": "Converged once a full Newton step moves no planned position by more than "
               "tol A_x and no control by more than tol A_u, or predicts a fall of the cost "
               "of less than tol times the cost."})
    max_iter: int = field(default=100, metadata={
        "doc": "KKT systems solved at most per horizon, steps taken or not, >= 0."})
    extrapolate: bool = field(default=True, metadata={
        "doc": "Double a full step while the cost keeps falling, where it lowered the cost "
               "by more than its quadratic model predicted (the cost's high powers)."})
    max_doublings: int = field(default=6, metadata={
        "doc": "Doublings of one step at most, >= 0.", "scenario": False})
    accept: float = field(default=1e-4, metadata={
        "doc": "A step is taken when the cost falls by more than this fraction of the "
               "predicted fall, in (0, 0.25).", "scenario": False})
    shift: float = field(default=1e-6, metadata={
        "doc": "First trust-region shift after a failed step, relative to the largest "
               "diagonal entry of the KKT matrix in units of A_x and A_u, > 0.",
        "scenario": False})

    def __post_init__(self) -> None:
        if _finite("tol", self.tol) < 0.0:
            raise ValueError(f"tol must be >= 0, got {self.tol!r}")
        for name in ("max_iter", "max_doublings"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not isinstance(self.extrapolate, (bool, np.bool_)):
            raise ValueError(f"extrapolate must be true or false, got {self.extrapolate!r}")
        object.__setattr__(self, "extrapolate", bool(self.extrapolate))
        if not 0.0 < _finite("accept", self.accept) < 0.25:
            raise ValueError(f"accept must be in (0, 0.25), got {self.accept!r}")
        if _finite("shift", self.shift) <= 0.0:
            raise ValueError(f"shift must be > 0, got {self.shift!r}")


#: Largest shift, relative to the diagonal's scale, before the solve is called singular.
MAX_SHIFT = LAYOUT.constants["PROJECTED_MAX_SHIFT"]
#: A full step is doubled where the cost fell by more than this times the predicted fall.
EXTRAPOLATE = LAYOUT.constants["PROJECTED_EXTRAPOLATE"]


class ProjectedSolver(HorizonSolver):
    """Projected Newton on the controls with the dynamics eliminated, in a trust
    region measured in units of ``A_x`` and ``A_u`` (module docstring)."""

    name = "projected"
    Options = ProjectedOptions
    summary = ("projected Newton on the controls, dynamics eliminated, trust region in "
               "units of A_x and A_u (keeps the force limits)")
    respects_limits = True

    @property
    def history_length(self) -> int:
        return self.options.max_iter + 1

    def _solve_impl(self, problem, x1, x2, x_nom, X0, eigenvalues, backend) -> HorizonResult:
        if _use_core(problem, backend, self):
            return _solve_in_core(self, problem, x1, x2, x_nom, X0, eigenvalues)
        run = _Run(problem, x1, x2, x_nom, self.options)
        status, message = run.solve(X0)
        point = run.point
        return make_result(problem, point.X, x1, x2, x_nom, run.history,
                           run.iterates if eigenvalues else None, status, message, self.name,
                           "numpy")

    def core_refusal(self) -> str:
        return ""                       # the core runs every option

    def _make_core(self):
        from .. import core

        o = self.options
        s = core.Solver(kind=core.code("solver", self.name))
        pr = s.projected
        pr.tol, pr.accept, pr.shift = float(o.tol), float(o.accept), float(o.shift)
        pr.max_iter, pr.max_doublings = o.max_iter, o.max_doublings
        pr.extrapolate = bool(o.extrapolate)
        return s

    def core_message(self, code, k, hist, problem, X, x1, x2, x_nom) -> str:
        from .. import core

        return _message(core.STATUS_NAMES[code], k, hist[k], self.options)


def _message(status: str, k: int, norm: float, options: ProjectedOptions) -> str:
    """The result's message for a solve that ended with ``status`` after ``k``
    iterations, ``norm`` the last projected gradient's norm."""
    if status == "converged":
        return f"the Newton step is within tol = {options.tol:g} after {k} iterations"
    if status == "floor":
        return (f"the Newton step changes the cost by less than its round-off after {k} "
                f"iterations (||grad Psi|| = {norm:.3g}; tol {options.tol:g} not reached)")
    if status == "max_iter":
        return f"the Newton step is not within tol = {options.tol:g} after {k} iterations"
    if status == "singular":
        return (f"no shifted Newton step lowers the cost (||grad Psi|| = {norm:.3g}) at "
                f"iteration {k}")
    return "non-finite cost or gradient at the start"


@dataclass(frozen=True)
class _Point:
    """An iterate: the controls, the plan they give and its multipliers, the cost."""

    X: np.ndarray
    """Unknowns (x(u), u, lambda(u)), the block layout."""
    cost: float
    """J(u): tracking plus control cost."""
    gradient: np.ndarray
    """grad Psi at X with the held controls' rows 0 (the projected gradient)."""
    held: np.ndarray
    """The controls a bound holds (bool, G - 2)."""


@dataclass(frozen=True)
class _Step:
    """A trial step from a point."""

    X: np.ndarray
    """The unknowns after the step (controls clipped to the box, positions propagated;
    multipliers not yet computed)."""
    cost: float
    predicted: float
    """The fall of the cost the quadratic model predicts."""
    clipped: bool
    """The box cut the step."""
    small: bool
    """No position moved by more than tol A_x and no control by more than tol A_u."""
    du: np.ndarray
    """The control step before clipping (N)."""


class _Run:
    """One solve of the numpy reference: the problem, its fixed data and the iterate."""

    def __init__(self, problem, x1, x2, x_nom, options: ProjectedOptions) -> None:
        self.p, self.x1, self.x2, self.x_nom, self.o = problem, x1, x2, x_nom, options
        m = problem.m
        self.perm = problem.band_permutation()
        self.u_rows = self.perm[m:2 * m]
        # the units of the unknowns in the banded order: A_x, A_u and 1 / A_x (the
        # multipliers), and the rows the trust region shifts (the primal ones)
        units, primal = np.empty(3 * m), np.empty(3 * m)
        units[self.perm] = np.r_[np.full(m, problem.a_x), np.full(m, problem.a_u),
                                 np.full(m, 1.0 / problem.a_x)]
        primal[self.perm] = np.r_[np.ones(2 * m), np.zeros(m)]
        self.units, self.primal = units, primal
        self.history: list[float] = []
        self.iterates: list[np.ndarray] = []
        self.point: _Point | None = None

    # ------------------------------------------------------------- points and steps
    def make_point(self, X) -> _Point:
        """The point of ``X``'s controls and positions: its multipliers, cost, gradient."""
        p = self.p
        m = p.m
        X = np.array(X, dtype=float)
        X[2 * m:] = p.multipliers(X, self.x1, self.x2, self.x_nom)
        tracking, control = p.cost_terms(X, self.x_nom)
        g = p.gradient(X, self.x1, self.x2, self.x_nom)
        held = p.held_controls(X, g)
        g[m:2 * m][held] = 0.0
        return _Point(X, tracking + control, g, held)

    def feasible(self, u) -> tuple[np.ndarray, float]:
        """``(X, J)`` of the controls ``u`` (in the box): positions propagated,
        multipliers 0."""
        p = self.p
        X = np.concatenate((p.propagate(self.x1, self.x2, u), u, np.zeros(p.m)))
        tracking, control = p.cost_terms(X, self.x_nom)
        return X, tracking + control

    def cost_floor(self, point: _Point) -> float:
        """What a computed cost cannot resolve near ``point``: ``eps G`` times the cost's
        terms and their changes under round-off of the positions and controls,
        ``|J| + sum_k |dJ/dx_k| (|x_k| + |xN_k|) + sum_j |dJ/du_j| |u_j|`` (the positions
        are propagated over the horizon, so their round-off grows along it)."""
        p = self.p
        m = p.m
        X = point.X
        e = (self.x_nom[2:] - X[:m]) / p.a_x
        s = X[m:2 * m] / p.a_u
        dx = p._weights() * p.alpha_x / p.a_x * np.abs(e) ** (p.alpha_x - 1.0)
        du = p.b_u * p.alpha_u / p.a_u * np.abs(s) ** (p.alpha_u - 1.0)
        size = (abs(point.cost) + float(np.dot(dx, np.abs(X[:m]) + np.abs(self.x_nom[2:])))
                + float(np.dot(du, np.abs(X[m:2 * m]))))
        return COST_ROUNDOFF * p.G * size

    def system(self, point: _Point, held) -> tuple[np.ndarray, np.ndarray, float]:
        """``(band, shift_diagonal, scale)``: the KKT matrix at ``point`` in units of A_x
        and A_u (``D H D``, ``D`` = :attr:`units`) in band storage, the rows of the
        ``held`` controls made identity rows; the diagonal the trust region shifts (1 on
        the free positions and controls) and the largest entry of the diagonal there."""
        p = self.p
        ab = p.hessian_banded(point.X, self.x1, self.x2, self.x_nom)
        n = ab.shape[1]
        D = self.units
        for o in range(-BANDWIDTH, BANDWIDTH + 1):      # row i = column j + o
            j = np.arange(max(0, -o), min(n, n - o))
            ab[BANDWIDTH + o, j] *= D[j + o] * D[j]
        held = self.u_rows[held]
        for q in held.tolist():
            cols = np.arange(max(0, q - BANDWIDTH), min(n, q + BANDWIDTH + 1))
            ab[BANDWIDTH + q - cols, cols] = 0.0
            ab[BANDWIDTH, q] = 1.0
        diag = self.primal.copy()
        diag[held] = 0.0
        scale = float(np.max(np.where(diag > 0.0, np.abs(ab[BANDWIDTH]), 0.0), initial=0.0))
        return ab, diag, scale if scale > 0.0 else 1.0

    def newton_step(self, gu, ab, diag, mu: float):
        """``(du, dx)`` of the system shifted by ``mu`` for the control gradient ``gu``
        (0 on the held controls), or None where it has no finite solution."""
        from scipy.linalg import solve_banded

        m = self.p.m
        abr = ab.copy()
        abr[BANDWIDTH] += mu * diag
        rhs = np.zeros(3 * m)
        rhs[self.u_rows] = -gu
        try:
            with np.errstate(all="ignore"):
                dp = self.units * solve_banded((BANDWIDTH, BANDWIDTH), abr, self.units * rhs,
                                               check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if not np.all(np.isfinite(dp)):
            return None
        d = dp[self.perm]
        return d[m:2 * m], d[:m]

    def pushed_out(self, point: _Point, held, du) -> np.ndarray:
        """The controls on a bound, not held, that the step ``du`` would push out of the
        box (they are held too, and the step solved again)."""
        p = self.p
        u = point.X[p.m:2 * p.m]
        if not p.bounded:
            return np.zeros(p.m, dtype=bool)
        return ~held & (((u <= p.u_min) & (du < 0.0)) | ((u >= p.u_max) & (du > 0.0)))

    def trial(self, point: _Point, gu, du, slope: float, dmd: float, mu: float) -> _Step:
        """The step ``du`` clipped to the box from ``point``, its cost and its predicted
        fall (for a clipped step, that of the quadratic model along the clipped step)."""
        p, o = self.p, self.o
        m = p.m
        u = point.X[m:2 * m]
        free = u + du
        ut = p.clip_controls(free)
        clipped = not np.array_equal(ut, free)
        with np.errstate(all="ignore"):
            Xt, cost = self.feasible(ut)
        s = ut - u
        if clipped:
            sx = p.linearised_positions(point.X, self.x1, self.x2, s)
            y = np.concatenate((sx, s, np.zeros(m)))
            r, c, v = p.hessian_entries(point.X, self.x1, self.x2, self.x_nom)
            predicted = -(float(np.dot(gu, s))
                          + 0.5 * float(np.sum((v * y[r]) * y[c])))
        else:
            predicted = -0.5 * slope + 0.5 * mu * dmd
        small = bool(np.all(np.abs(s) <= o.tol * p.a_u)
                     and np.all(np.abs(Xt[:m] - point.X[:m]) <= o.tol * p.a_x))
        return _Step(Xt, cost, predicted, clipped, small, du)

    def extrapolated(self, point: _Point, step: _Step) -> _Step:
        """``step`` doubled while the cost keeps falling (at most ``max_doublings``
        times, and no more once the box cuts it)."""
        p = self.p
        m = p.m
        u = point.X[m:2 * m]
        t = 1.0
        for _ in range(self.o.max_doublings):
            t *= 2.0
            free = u + t * step.du
            ut = p.clip_controls(free)
            with np.errstate(all="ignore"):
                Xc, cost = self.feasible(ut)
            if not cost < step.cost:
                break
            step = _Step(Xc, cost, step.predicted, step.clipped, step.small, step.du)
            if not np.array_equal(ut, free):
                break
        return step

    # ------------------------------------------------------------- the iteration
    def record(self, point: _Point) -> None:
        self.point = point
        self.history.append(float(np.linalg.norm(point.gradient)))
        self.iterates.append(point.X)

    def solve(self, X0) -> tuple[str, str]:
        """Iterate from ``X0``'s controls (clipped to the box); ``(status, message)``."""
        p, o = self.p, self.o
        m = p.m
        X = np.array(X0, dtype=float)
        X[m:2 * m] = p.clip_controls(X[m:2 * m])
        X[:m] = p.propagate(self.x1, self.x2, X[m:2 * m])
        with np.errstate(all="ignore"):
            self.record(self.make_point(X))
        if not (math.isfinite(self.point.cost) and math.isfinite(self.history[0])):
            return "diverged", _message("diverged", 0, self.history[0], o)
        rel, nu = 0.0, 2.0             # the shift relative to the diagonal's scale
        k = 0
        status = "max_iter"
        while k < o.max_iter:
            point = self.point
            if not np.any(point.gradient[m:2 * m]):
                status = "converged"
                break
            held = point.held.copy()
            gu = point.gradient[m:2 * m].copy()
            ab, diag, scale = self.system(point, held)
            floor = self.cost_floor(point)
            while k < o.max_iter:            # solves until a step is taken or the solve ends
                k += 1
                mu = rel * scale
                found = self.newton_step(gu, ab, diag, mu)
                outcome, rho = "rejected", 0.0
                full = rel <= o.shift          # a Newton step, or the least shifted one
                if found is not None:
                    du, dx = found
                    out = self.pushed_out(point, held, du)
                    if out.any():
                        held |= out
                        gu[out] = 0.0
                        ab, diag, scale = self.system(point, held)
                        self.record(point)
                        continue
                    slope = float(np.dot(gu, du))
                    if slope < 0.0:
                        dmd = float(np.sum((dx / p.a_x) ** 2) + np.sum((du / p.a_u) ** 2))
                        step = self.trial(point, gu, du, slope, dmd, mu)
                        outcome, rho = self.judge(point, step, full, floor)
                if outcome == "rejected":
                    rel, nu = max(rel * nu, o.shift), 2.0 * nu
                    self.record(point)
                    if not rel <= MAX_SHIFT:
                        return "singular", _message("singular", k, self.history[-1], o)
                    continue
                if outcome in ("converged", "floor"):
                    self.record(self.make_point(step.X) if step.cost <= point.cost + floor
                                else point)
                    # the round-off floor is reported as converged, its message says which
                    return "converged", _message(outcome, k, self.history[-1], o)
                if rho > EXTRAPOLATE and o.extrapolate and not step.clipped and full:
                    step = self.extrapolated(point, step)
                rel, nu = _shrunk(rel, rho, o.shift), 2.0
                self.record(self.make_point(step.X))
                break
        return status, _message(status, k, self.history[-1], o)

    def judge(self, point: _Point, step: _Step, full: bool, floor: float) -> tuple[str, float]:
        """``(outcome, rho)`` of ``step``: "converged" (a full Newton step within tol),
        "floor" (a step within tol in plant units whose predicted fall is below the
        cost's round-off), "taken" or "rejected"; ``rho`` the fall of the cost over the
        predicted one."""
        predicted = step.predicted
        if full and (step.small or (not step.clipped
                                         and predicted <= self.o.tol * abs(point.cost))):
            return "converged", 1.0
        if abs(predicted) <= floor:                 # the cost cannot judge the step
            if step.small:
                return "floor", 1.0
            return ("taken", 1.0) if step.cost <= point.cost + floor else ("rejected", 0.0)
        rho = (point.cost - step.cost) / predicted
        if math.isfinite(step.cost) and predicted > 0.0 and rho > self.o.accept:
            return "taken", rho
        return "rejected", 0.0


def _shrunk(rel: float, rho: float, smallest: float) -> float:
    """The relative shift after a taken step with ``rho`` (Nielsen's rule): times
    ``max(1/3, 1 - (2 rho - 1)^3)``, so a third after a well predicted step, more
    after a poorly predicted one; not below ``smallest`` (the first shift) once a
    shift was needed in this solve."""
    if rel == 0.0:
        return 0.0
    return max(rel * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), smallest)
