"""The ``newton`` solver: damped Newton on the KKT system ``grad Psi = 0``.

A backtracking line search on ``||grad Psi||``; the unknowns are re-ordered per
grid point (``u_j, lambda_j, x_{j+2}``) so that the Hessian is banded with
:data:`~fpt_controller.problem.BANDWIDTH` sub- and super-diagonals, and solved
by a banded LU with partial pivoting: the cost per iteration is linear in
``G``.  The numpy reference below runs any model (with
:func:`scipy.linalg.solve_banded`); the compiled core
(``fptc_solve``, :mod:`fpt_controller.core`) covers the model family
(:class:`~fpt_controller.models.AffineModel`, and
:class:`~fpt_controller.models.VanDerPol`).

Control bounds (:attr:`HorizonProblem.u_min`, ``u_max``): when one is finite
the solver runs a semismooth (projected, active-set) Newton method on the
*natural residual* ``r`` of the bounded KKT conditions
(:meth:`HorizonProblem.natural_residual`): ``grad Psi`` with the u rows
replaced by ``u_j - clip(u_j - g_uj, u_min, u_max)``.  At each iteration the
controls whose ``u_j - g_uj`` falls outside the box are held: their rows of
the KKT matrix become identity rows, so their step is ``-r_uj`` (onto the
bound, 0 once there), and the rest is a Newton step on the remaining rows;
the line-search iterate is projected onto the box and the line search and the
convergence test use ``||r||``.  Chosen over an interior-point method or a
barrier because it keeps everything else of the unbounded solver (the banded
factorisation, the line search, the regularisation shifts, polishing, the
round-off floor) and, near a solution with the active set settled, it is
Newton's method on the reduced problem (quadratic convergence); with a
barrier the plans would only approach the bounds.  Without finite bounds the
code path and the results are those of the unbounded solver, bit for bit.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, field

import numpy as np

from ..problem import BANDWIDTH, _finite
from .base import HorizonResult, HorizonSolver, _solve_in_core, _use_core, make_result

__all__ = ["NewtonOptions", "NewtonSolver"]


@dataclass(frozen=True)
class NewtonOptions:
    """Settings of the ``newton`` solver (damped Newton on ``grad Psi = 0``).

    Attributes
    ----------
    tol : float
        Converged when ``||grad Psi|| <= tol`` (2-norm).  With control bounds
        every ``||grad Psi||`` here (and :attr:`HorizonResult.grad_norm`,
        the messages) is that of the natural residual
        (:meth:`HorizonProblem.natural_residual`), which equals
        ``grad Psi`` when no bound is active.
    max_iter : int
        Iterations at most (Newton and position-polishing steps both count).
    armijo : float
        Sufficient decrease: accept step ``t`` when
        ``||g(X + t d)||^2 <= (1 - 2 armijo t) ||g(X)||^2``.
    min_step : float
        Smallest line-search step before falling back.
    regularization : tuple of float
        Shifts ``delta`` tried in turn (``H + delta diag(+1 primal, -1 dual)``)
        when the KKT matrix is singular or the Newton step fails.
    divergence_factor : float
        Stop as "diverged" when ``||grad Psi||`` exceeds this factor times its
        initial value.  The line search accepts only finite steps that reduce
        ``||grad Psi||``, so this never acts; it is kept so that the options of
        both solvers read alike (scenario files do not offer it).
    polish : bool
        When progress stalls below :meth:`HorizonProblem.gradient_floor`, try
        a Newton step in the positions alone (``H_xx dx = -g_x``): near a
        solution with large multipliers the residual sits in the position
        rows, as the multipliers cannot move by less than their float64
        spacing while the positions can (by ulps).  Accepted only if it
        reduces ``||grad Psi||`` by half and keeps every dynamics residual
        below ``max(its previous value, polish_residual_cap)``.
    polish_residual_cap : float
        See ``polish`` (m).
    roundoff_floor : bool
        When progress stalls (a step reduces ``||grad Psi||`` by less than half,
        or no step reduces it) while ``||grad Psi||`` is below
        :meth:`HorizonProblem.gradient_floor` (what float64 can resolve, about
        ``eps |lambda|`` per row), stop with status "converged" and say so in
        the message, instead of grinding on.  Large multipliers (``|lambda|``
        ~ 1e7 on long horizons) make a ``tol`` of 1e-9 unreachable.
    """

    tol: float = field(default=1e-9, metadata={
        "doc": "Converged once ||grad Psi|| (2-norm; with control bounds, of the natural "
               "residual) <= tol.",
        "legacy": "horizon.newton_tol"})
    max_iter: int = field(default=100, metadata={
        "doc": "Iterations at most (Newton and position-polishing steps both count), >= 0."})
    armijo: float = field(default=1e-4, metadata={
        "doc": "Sufficient-decrease constant in (0, 0.5) of the backtracking line search "
               "on ||grad Psi||^2."})
    min_step: float = field(default=1e-10, metadata={
        "doc": "Smallest line-search step, as a fraction in (0, 1) of the Newton step, "
               "before the next regularisation is tried."})
    regularization: tuple = field(default=(1e-10, 1e-8, 1e-6, 1e-4, 1e-2, 1.0), metadata={
        "doc": "Shifts delta > 0 tried in turn, H + delta diag(+1 primal, -1 dual), when the "
               "KKT matrix is singular or the Newton step fails.",
        "scenario": False})
    divergence_factor: float = field(default=1e6, metadata={
        "doc": "Stop as 'diverged' once ||grad Psi|| exceeds this factor (> 1) times its "
               "initial value. It cannot act here: the line search accepts only steps that "
               "reduce ||grad Psi||; kept so that both solvers' options read alike.",
        "scenario": False})
    polish: bool = field(default=True, metadata={
        "doc": "When progress stalls below the round-off floor of ||grad Psi||, try a Newton "
               "step in the positions alone."})
    polish_residual_cap: float = field(default=1e-10, metadata={
        "doc": "Largest dynamics residual |c_j| (m) a polishing step may leave, unless it "
               "was larger before."})
    roundoff_floor: bool = field(default=True, metadata={
        "doc": "When progress stalls below the round-off floor of ||grad Psi||, stop as "
               "'converged' (the message says so) instead of grinding on."})

    def __post_init__(self) -> None:
        if _finite("tol", self.tol) < 0.0:
            raise ValueError(f"tol must be >= 0, got {self.tol!r}")
        if isinstance(self.max_iter, bool) or int(self.max_iter) != self.max_iter or self.max_iter < 0:
            raise ValueError(f"max_iter must be an integer >= 0, got {self.max_iter!r}")
        object.__setattr__(self, "max_iter", int(self.max_iter))
        if not 0.0 < _finite("armijo", self.armijo) < 0.5:
            raise ValueError(f"armijo must be in (0, 0.5), got {self.armijo!r}")
        if not 0.0 < _finite("min_step", self.min_step) < 1.0:
            raise ValueError(f"min_step must be in (0, 1), got {self.min_step!r}")
        reg = tuple(_finite("regularization", r) for r in self.regularization)
        if any(r <= 0.0 for r in reg):
            raise ValueError("regularization shifts must be > 0")
        object.__setattr__(self, "regularization", reg)
        if _finite("divergence_factor", self.divergence_factor) <= 1.0:
            raise ValueError(f"divergence_factor must be > 1, got {self.divergence_factor!r}")
        if _finite("polish_residual_cap", self.polish_residual_cap) < 0.0:
            raise ValueError(f"polish_residual_cap must be >= 0, got {self.polish_residual_cap!r}")


class NewtonSolver(HorizonSolver):
    """Damped Newton on ``grad Psi = 0`` with a banded KKT factorisation; semismooth
    Newton on the natural residual when the problem has control bounds."""

    name = "newton"
    Options = NewtonOptions
    summary = "damped Newton on the KKT system grad Psi = 0 (banded, O(G) per iteration)"
    respects_limits = True

    @property
    def history_length(self) -> int:
        return self.options.max_iter + 1

    def _solve_impl(self, problem, x1, x2, x_nom, X0, eigenvalues, backend) -> HorizonResult:
        if _use_core(problem, backend, self):
            return _solve_in_core(self, problem, x1, x2, x_nom, X0, eigenvalues)
        from scipy.linalg import solve_banded

        options = self.options

        perm = problem.band_permutation()
        n, m = problem.n_unknowns, problem.m
        sign = np.empty(n)                    # +1 for primal, -1 for dual unknowns (banded order)
        sign[perm[:2 * m]] = 1.0
        sign[perm[2 * m:]] = -1.0
        bounded = problem.bounded
        rows = perm[m:2 * m]                  # the u rows in the banded order
        X = np.array(X0, dtype=float)
        g = problem.gradient(X, x1, x2, x_nom)
        if bounded:
            g = problem.natural_residual(X, x1, x2, x_nom, g)[0]
        gn = float(np.linalg.norm(g))
        history = [gn]
        eig = [X.copy()] if eigenvalues else None
        if not math.isfinite(gn):
            return make_result(problem, X, x1, x2, x_nom, history, eig, "diverged",
                                "non-finite gradient at the start", self.name, "numpy")
        limit = options.divergence_factor * max(gn, 1e-300)
        status, message = "max_iter", f"||grad Psi|| > {options.tol:g} after {options.max_iter} iterations"
        while len(history) <= options.max_iter:      # every pass accepts a step or stops
            k = len(history) - 1
            if gn <= options.tol:
                status, message = "converged", f"||grad Psi|| <= {options.tol:g} after {k} iterations"
                break
            ab = problem.hessian_banded(X, x1, x2, x_nom)
            if bounded:                       # held controls: identity rows, step -r
                g, active = problem.natural_residual(X, x1, x2, x_nom)
                held = rows[active]
                _hold_rows(ab, held)
            gp = np.empty(n)
            gp[perm] = g
            accepted = False
            for delta in (0.0,) + options.regularization:
                abr = ab
                if delta:
                    abr = ab.copy()
                    abr[BANDWIDTH] += delta * sign
                    if bounded:
                        abr[BANDWIDTH, held] = 1.0
                try:
                    with np.errstate(all="ignore"):
                        dp = solve_banded((BANDWIDTH, BANDWIDTH), abr, -gp, check_finite=False)
                except (np.linalg.LinAlgError, ValueError):
                    continue
                if not np.all(np.isfinite(dp)):
                    continue
                d = dp[perm]
                t = 1.0
                while t >= options.min_step:
                    Xt = X + t * d
                    if bounded:
                        Xt[m:2 * m] = problem.clip_controls(Xt[m:2 * m])
                    with np.errstate(all="ignore"):
                        gt = problem.gradient(Xt, x1, x2, x_nom)
                        if bounded:
                            gt = problem.natural_residual(Xt, x1, x2, x_nom, gt)[0]
                        gtn = float(np.linalg.norm(gt))
                    if math.isfinite(gtn) and gtn * gtn <= (1.0 - 2.0 * options.armijo * t) * gn * gn:
                        accepted = True
                        break
                    t *= 0.5
                if accepted:
                    break
            slow = True
            if accepted:
                slow = gtn > 0.5 * gn
                X, g, gn = Xt, gt, gtn
                history.append(gn)
                if eig is not None:
                    eig.append(X.copy())
                if gn > limit:
                    status, message = "diverged", f"||grad Psi|| grew to {gn:.3g}"
                    break
                if not slow or gn <= options.tol or len(history) > options.max_iter:
                    continue
            # stalled: no step, or a step that gained less than half.  Polish the
            # positions alone (the multipliers sit on their float64 grid; the
            # position rows can still be fixed by moving x by a few ulps).
            if options.polish and gn <= problem.gradient_floor(X, x1, x2, x_nom):
                Xp, gpol, gpn = _polish_positions(problem, X, g, gn, x1, x2, x_nom,
                                                  options.polish_residual_cap)
                if gpn < 0.5 * gn:
                    X, g, gn = Xp, gpol, gpn
                    history.append(gn)
                    if eig is not None:
                        eig.append(X.copy())
                    continue
            floor = problem.gradient_floor(X, x1, x2, x_nom)
            if options.roundoff_floor and gn <= floor:
                status, message = "converged", (f"stalled at the round-off floor: ||grad Psi|| = "
                                                f"{gn:.3g} <= {floor:.3g} (tol {options.tol:g} not reachable)")
                break
            if not accepted:
                status, message = "singular", (f"no Newton or regularised step reduces ||grad Psi|| "
                                               f"(= {gn:.3g}) at iteration {k + 1}")
                break
        else:
            if gn <= options.tol:
                status, message = "converged", f"||grad Psi|| <= {options.tol:g} after {options.max_iter} iterations"
        return make_result(problem, X, x1, x2, x_nom, history, eig, status, message, self.name, "numpy")

    def core_refusal(self) -> str:
        from ..core import LAYOUT

        most = LAYOUT.constants["MAX_SHIFTS"]
        if len(self.options.regularization) > most:
            return f"more than {most} regularization shifts"
        return ""

    def _make_core(self):
        from .. import core

        o = self.options
        s = core.Solver(kind=core.code("solver", self.name))
        nt = s.newton
        nt.tol, nt.armijo, nt.min_step = float(o.tol), float(o.armijo), float(o.min_step)
        nt.divergence_factor = float(o.divergence_factor)
        nt.polish_cap = float(o.polish_residual_cap)
        nt.shifts[:len(o.regularization)] = o.regularization
        nt.n_shifts = len(o.regularization)
        nt.max_iter, nt.polish, nt.roundoff_floor = o.max_iter, bool(o.polish), \
            bool(o.roundoff_floor)
        return s

    def core_message(self, code, k, hist, problem, X, x1, x2, x_nom) -> str:
        from .. import core

        options = self.options
        status = core.STATUS_NAMES[code]
        if status == "floor":
            work = np.empty(problem.m)
            struct = core.problem_struct(problem)   # held: the call reads it
            floor = core.library().fptc_floor(
                ctypes.addressof(struct), problem.G, x1, x2, core.address(x_nom),
                core.address(X), core.address(work))
            return (f"stalled at the round-off floor: ||grad Psi|| = {hist[k]:.3g} <= "
                    f"{floor:.3g} (tol {options.tol:g} not reachable)")
        if status == "converged":
            return f"||grad Psi|| <= {options.tol:g} after {k} iterations"
        if status == "max_iter":
            return f"||grad Psi|| > {options.tol:g} after {options.max_iter} iterations"
        if status == "singular":
            return (f"no Newton or regularised step reduces ||grad Psi|| (= {hist[k]:.3g}) "
                    f"at iteration {k + 1}")
        if k == 0:
            return "non-finite gradient at the start"
        return f"||grad Psi|| grew to {hist[k]:.3g}"


def _polish_positions(problem, X, g, gn, x1, x2, x_nom, cap):
    """One Newton step on the position rows in the positions alone.

    Solves ``H_xx dx = -g_x`` (tridiagonal for eq. 10a) and returns
    ``(X + dx, gradient, norm)`` if that reduces ``||grad Psi||`` while the
    largest dynamics residual stays below ``max(its old value, cap)``; else
    ``(X, g, gn)``.  Near a solution with large multipliers the residual sits
    in the position rows: the multipliers cannot move by less than their
    float64 spacing (``eps |lambda|``), while the positions can move by ulps;
    the price is a dynamics residual of order ``|dx|``.
    """
    from scipy.linalg import solve_banded

    m = problem.m
    r, c, v = problem.hessian_entries(X, x1, x2, x_nom)
    keep = (r < m) & (c < m)
    ab = np.zeros((3, m))
    np.add.at(ab, (1 + r[keep] - c[keep], c[keep]), v[keep])
    try:
        with np.errstate(all="ignore"):
            dx = solve_banded((1, 1), ab, -g[:m], check_finite=False)
    except (np.linalg.LinAlgError, ValueError):
        return X, g, gn
    if not np.all(np.isfinite(dx)):
        return X, g, gn
    Xp = X.copy()
    Xp[:m] += dx
    with np.errstate(all="ignore"):
        gp = problem.gradient(Xp, x1, x2, x_nom)
        if problem.bounded:
            gp = problem.natural_residual(Xp, x1, x2, x_nom, gp)[0]
        gpn = float(np.linalg.norm(gp))
    c_old = float(np.max(np.abs(g[2 * m:])))
    c_new = float(np.max(np.abs(gp[2 * m:])))
    if math.isfinite(gpn) and gpn < gn and c_new <= max(c_old, cap):
        return Xp, gp, gpn
    return X, g, gn


def _hold_rows(ab, rows):
    """Replace ``rows`` of the banded matrix ``ab`` (scipy band storage, see
    :meth:`HorizonProblem.hessian_banded`) by identity rows."""
    n = ab.shape[1]
    for p in rows.tolist():
        q = np.arange(max(0, p - BANDWIDTH), min(n, p + BANDWIDTH + 1))
        ab[BANDWIDTH + p - q, q] = 0.0
        ab[BANDWIDTH, p] = 1.0
