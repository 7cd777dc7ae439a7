"""The ``fpt`` solver: the paper's iteration, eq. (8a), on ``h = P grad Psi``.

With ``P = J^T`` (the default) this is the paper's "modified problem"
``J^T grad Psi = 0``.  The numpy reference below runs any model, ``phi`` and
preconditioner; the compiled core (``fptc_solve``, :mod:`fpt_controller.core`) covers the
model family (:class:`~fpt_controller.models.AffineModel`, and
:class:`~fpt_controller.models.VanDerPol`) with a
:class:`~fpt_controller.fixed_point.LinearPhi` and a named preconditioner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..fixed_point import XI_STAR, LinearPhi, check_fixed_point, fpt_step
from ..problem import _finite
from .base import HorizonResult, HorizonSolver, _solve_in_core, _use_core, make_result

__all__ = ["FPTOptions", "FPTSolver"]

#: The named preconditioners (the ones the compiled core runs).
PRECONDITIONERS = ("jacobian_t", "identity")


@dataclass(frozen=True)
class FPTOptions:
    """Settings of the ``fpt`` solver (eq. 8a on ``h = P grad Psi``).

    Attributes
    ----------
    a_opt : float
        Adaptive parameter ``A`` of eq. (8a) (paper: -1e-2, and -1e-5 "too slow").
    iterations : int
        Number of iterations per horizon (paper: 100), >= 0.
    tol : float or None
        Early stop once ``||grad Psi|| <= tol`` (status "converged"); None runs
        all iterations (status "max_iter"), as the paper does.
    phi : callable or None
        Deformation function of eq. (8a); None (the default) derives the linear
        ``phi`` of slope 1/2 through ``xi_star``,
        ``LinearPhi.through(xi_star)`` (the paper's ``x/2 + 0.3`` for
        ``xi_star = 0.6``).  A given ``phi`` is checked to have the fixed point
        ``xi_star``.
    xi_star : float
        Fixed point of ``phi`` (paper: 0.6).
    preconditioner : str, ndarray or callable
        ``P`` in ``h = P grad Psi``: ``"jacobian_t"`` (``P = J^T``, the paper),
        ``"identity"`` (eq. 8a directly on ``grad Psi = 0``), or from Python
        only a fixed ``(n, n)`` matrix or a callable ``P(X, J) -> (n, n) matrix``.
    divergence_factor : float
        The iteration is stopped as "diverged" when ``||grad Psi||`` exceeds
        this factor times its initial value (or becomes non-finite), > 1.
    """

    a_opt: float = field(default=-1e-2, metadata={
        "doc": "Adaptive parameter A_opt of eq. (8a), the step scale of the iteration "
               "(paper: -1e-2; -1e-5 is 'too slow').",
        "legacy": "horizon.a_opt", "cli": "--a-opt", "symbol": "A_opt"})
    iterations: int = field(default=100, metadata={
        "doc": "Number of fixed point iterations per horizon, >= 0 (paper: 100).",
        "legacy": "horizon.iterations", "cli": "--iterations"})
    tol: float | None = field(default=None, metadata={
        "doc": "Stop early (status 'converged') once ||grad Psi|| <= tol; "
               "None runs every iteration (status 'max_iter'), as the paper does.",
        "legacy": "horizon.tol"})
    phi: Callable | None = field(default=None, metadata={
        "doc": "Deformation function phi of eq. (8a); None derives phi(x) = x/2 + xi*/2, "
               "the line of slope 1/2 through xi_star (the paper's x/2 + 0.3).",
        "scenario": False})
    xi_star: float = field(default=XI_STAR, metadata={
        "doc": "Attractive fixed point xi* of phi (paper: 0.6).",
        "legacy": "horizon.xi_star"})
    preconditioner: Any = field(default="jacobian_t", metadata={
        "doc": "P in h = P grad Psi: 'jacobian_t' (h = J^T grad Psi, the paper's) or "
               "'identity' (h = grad Psi); from Python also a matrix or a callable P(X, J).",
        "choices": PRECONDITIONERS, "scenario_type": str,
        "legacy": "horizon.preconditioner"})
    divergence_factor: float = field(default=100.0, metadata={
        "doc": "Stop as 'diverged' once ||grad Psi|| exceeds this factor (> 1) "
               "times its initial value."})

    def __post_init__(self) -> None:
        _finite("a_opt", self.a_opt)
        if isinstance(self.iterations, bool) or int(self.iterations) != self.iterations or self.iterations < 0:
            raise ValueError(f"iterations must be an integer >= 0, got {self.iterations!r}")
        object.__setattr__(self, "iterations", int(self.iterations))
        if self.tol is not None and (_finite("tol", self.tol) < 0.0):
            raise ValueError(f"tol must be >= 0, got {self.tol!r}")
        xi_star = _finite("xi_star", self.xi_star)
        if self.phi is None:
            object.__setattr__(self, "phi", LinearPhi.through(xi_star))
        elif not callable(self.phi):
            raise ValueError("phi must be callable")
        check_fixed_point(self.phi, xi_star)
        if _finite("divergence_factor", self.divergence_factor) <= 1.0:
            raise ValueError(f"divergence_factor must be > 1, got {self.divergence_factor!r}")
        p = self.preconditioner
        if isinstance(p, str):
            if p not in PRECONDITIONERS:
                raise ValueError(f"preconditioner must be 'jacobian_t', 'identity', a matrix or a callable, got {p!r}")
        elif not callable(p):
            arr = np.asarray(p, dtype=float)
            if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or not np.all(np.isfinite(arr)):
                raise ValueError("preconditioner matrix must be square and finite")


class FPTSolver(HorizonSolver):
    """The paper's fixed point iteration, eq. (8a), on ``h = P grad Psi``."""

    name = "fpt"
    Options = FPTOptions
    summary = "fixed point iteration of eq. (8a) on h = J^T grad Psi (the paper's)"
    title_options = ("a_opt",)

    @property
    def history_length(self) -> int:
        return self.options.iterations + 1

    def _solve_impl(self, problem, x1, x2, x_nom, X0, eigenvalues, backend) -> HorizonResult:
        options = self.options
        if _use_core(problem, backend, self):
            return _solve_in_core(self, problem, x1, x2, x_nom, X0, eigenvalues)
        X = np.array(X0, dtype=float)
        g = problem.gradient(X, x1, x2, x_nom)
        g0 = float(np.linalg.norm(g))
        history = [g0]
        eig = [X.copy()] if eigenvalues else None
        status, message = "max_iter", f"ran {options.iterations} iterations"
        pre = options.preconditioner
        if not math.isfinite(g0):
            return make_result(problem, X, x1, x2, x_nom, history, eig, "diverged",
                                "non-finite gradient at the start", self.name, "numpy")
        if options.tol is not None and g0 <= options.tol:
            return make_result(problem, X, x1, x2, x_nom, history, eig, "converged",
                                "converged at the start", self.name, "numpy")
        limit = options.divergence_factor * max(g0, 1e-300)
        for k in range(options.iterations):
            H = problem.hessian(X, x1, x2, x_nom)
            if isinstance(pre, str):
                h = H.T @ g if pre == "jacobian_t" else g
            elif callable(pre):
                h = np.asarray(pre(X, H), dtype=float) @ g
            else:
                h = np.asarray(pre, dtype=float) @ g
            with np.errstate(all="ignore"):
                X = fpt_step(X, h, options.a_opt, options.phi, options.xi_star)
                g = problem.gradient(X, x1, x2, x_nom)
                gn = float(np.linalg.norm(g))
            history.append(gn)
            if eig is not None:
                eig.append(X.copy())
            if not math.isfinite(gn):
                status, message = "diverged", f"non-finite ||grad Psi|| at iteration {k + 1}"
                break
            if gn > limit:
                status, message = "diverged", (f"||grad Psi|| grew from {g0:.3g} to {gn:.3g} "
                                               f"at iteration {k + 1}")
                break
            if options.tol is not None and gn <= options.tol:
                status, message = "converged", f"||grad Psi|| <= {options.tol:g} after {k + 1} iterations"
                break
        return make_result(problem, X, x1, x2, x_nom, history, eig, status, message,
                            self.name, "numpy")

    def core_refusal(self) -> str:
        options = self.options
        if not isinstance(options.phi, LinearPhi):
            return "the fpt solver's phi is not a LinearPhi"
        if not isinstance(options.preconditioner, str):
            return "the fpt solver's preconditioner is not a named one"
        return ""

    def _make_core(self):
        from .. import core

        o = self.options
        s = core.Solver(kind=core.code("solver", self.name))
        f = s.fpt
        f.a_opt, f.slope, f.offset, f.xi_star = (float(o.a_opt), o.phi.slope, o.phi.offset,
                                                 float(o.xi_star))
        f.tol = -1.0 if o.tol is None else float(o.tol)
        f.divergence_factor = float(o.divergence_factor)
        f.iterations = o.iterations
        f.preconditioner = core.code("preconditioner", o.preconditioner)
        return s

    def core_message(self, code, k, hist, problem, X, x1, x2, x_nom) -> str:
        from ..core import STATUS_NAMES

        status = STATUS_NAMES[code]
        if status == "max_iter":
            return f"ran {self.options.iterations} iterations"
        if status == "converged":
            return f"||grad Psi|| <= {self.options.tol:g} after {k} iterations"
        if k == 0:
            return "non-finite gradient at the start"
        return f"||grad Psi|| grew from {hist[0]:.3g} to {hist[k]:.3g} at iteration {k}"
