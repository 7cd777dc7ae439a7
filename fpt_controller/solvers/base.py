"""What every horizon solver provides, and what they share.

A solver is a subclass of :class:`HorizonSolver` registered in
:data:`fpt_controller.solvers.SOLVERS` (see :func:`~fpt_controller.solvers.register_solver`);
it solves eq. (10a) on one horizon (:class:`~fpt_controller.problem.HorizonProblem`)
and returns a :class:`HorizonResult`.  The layout follows scipy's ``OdeSolver``:
the public :meth:`HorizonSolver.solve` checks the inputs and calls the
subclass's ``_solve_impl``.

Also here: :func:`make_result`, which builds a result from a numpy iterate,
and the plumbing shared by the solvers that run on the compiled core
(:func:`_use_core`, :func:`_solve_in_core`; :mod:`fpt_controller.core`).
The core runs every member of the model family
(:class:`~fpt_controller.models.AffineModel`, and :class:`~fpt_controller.models.VanDerPol`
through :meth:`~fpt_controller.models.VanDerPol.as_affine`); any other model
runs on the numpy reference.
"""

from __future__ import annotations

import ctypes
import math
import time
from dataclasses import dataclass
from typing import ClassVar, Mapping

import numpy as np

from .. import core
from ..layout import STATUSES as _CORE_STATUSES
from ..models import AffineModel, VanDerPol
from ..problem import HorizonProblem, initial_guess

__all__ = ["HorizonSolver", "HorizonResult", "STATUSES", "BACKENDS", "make_result"]

#: Possible values of :attr:`HorizonResult.status` (from the core's layout table).
STATUSES = _CORE_STATUSES
#: Values of the ``backend`` argument of :meth:`HorizonSolver.solve`: the compiled
#: core where it runs, the core, the numpy reference.
BACKENDS = ("auto", "c", "numpy")


def check_backend(backend) -> None:
    """Raise ``ValueError`` unless ``backend`` is one of :data:`BACKENDS`."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}, "
                         f"got {backend!r}")


class HorizonSolver:
    """Base class of the horizon solvers.

    A subclass provides

    ``name`` : str (class attribute)
        Its key in :data:`~fpt_controller.solvers.SOLVERS`, e.g. ``"fpt"``;
        also :attr:`HorizonResult.solver` of its results.
    ``Options`` : type (class attribute)
        Its settings: a frozen dataclass whose every field is declared with
        ``field(default=..., metadata={"doc": "..."})``, ``"doc"`` a
        one-sentence description with units where relevant.  Further keys the
        scenario layer reads: ``"scenario": False`` (the field cannot come from
        a TOML scenario file), ``"choices"`` (the allowed values of a str
        field), ``"scenario_type"`` (the type a scenario file gives when the
        annotation is wider), ``"legacy"`` (the key older scenario files used),
        ``"cli"`` (a dedicated command-line flag), ``"symbol"`` (how figure
        titles name it, e.g. ``"A_opt"``).
    ``summary`` : str (class attribute)
        One line describing the method, for CLI help and documentation tables.
    ``title_options`` : tuple of str (class attribute, default ``()``)
        Names of options worth showing in figure titles.
    ``respects_limits`` : bool (class attribute, default False)
        Whether its plans keep the controls within force limits; where not,
        only the applied force is clipped (by the tracker), and the run says so.
    :attr:`history_length` : property
        An upper bound of ``len(result.grad_norm)`` for the current options.
    ``_solve_impl(problem, x1, x2, x_nom, X0, eigenvalues, backend)``
        The solve proper, on checked inputs: ``x1, x2`` floats, ``x_nom`` a
        finite float array of ``G`` entries, ``X0`` a finite float array of
        ``problem.n_unknowns`` entries (a copy, free to use), ``eigenvalues`` a
        bool, ``backend`` one of :data:`BACKENDS`.  Returns a
        :class:`HorizonResult` whose ``status`` is one of :data:`STATUSES`;
        :func:`make_result` builds one from the final iterate, and
        :meth:`solve` sets its ``solve_time``.  A solver without compiled
        core may ignore ``backend`` (its results say ``backend="numpy"``);
        one with a compiled path dispatches with :func:`_use_core` and runs it
        through :func:`_solve_in_core`, defining :meth:`core_solver` (its options
        as the core's struct), :meth:`core_refusal` and :meth:`core_message`.

    and is registered with :func:`~fpt_controller.solvers.register_solver`.

    Parameters
    ----------
    options : Options, mapping or None
        None gives ``Options()``; a mapping is passed as keywords to
        ``Options``; an ``Options`` instance is used as it is.  Anything else,
        or a mapping with an unknown key, raises ``ValueError`` naming the
        solver.

    Attributes
    ----------
    options : Options
        The solver's settings (frozen).
    """

    name: ClassVar[str]
    Options: ClassVar[type]
    summary: ClassVar[str]
    title_options: ClassVar[tuple[str, ...]] = ()
    respects_limits: ClassVar[bool] = False

    def __init__(self, options=None) -> None:
        cls = self.Options
        if options is None:
            options = cls()
        elif isinstance(options, Mapping):
            try:
                options = cls(**options)
            except TypeError as exc:
                raise ValueError(f"options for solver {self.name!r}: {exc}") from None
        elif not isinstance(options, cls):
            raise ValueError(f"options for solver {self.name!r} must be {cls.__name__}, "
                             f"got {type(options).__name__}")
        self.options = options

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options!r})"

    @property
    def history_length(self) -> int:
        """An upper bound of ``len(result.grad_norm)`` under :attr:`options`."""
        raise NotImplementedError

    def solve(self, problem: HorizonProblem, x1: float, x2: float, x_nom, X0=None,
              eigenvalues: bool = False, backend: str = "auto") -> HorizonResult:
        """Solve eq. (10a) on one horizon.

        Parameters
        ----------
        problem : HorizonProblem
        x1, x2 : float
            The two fixed initial positions (m).
        x_nom : array_like, shape (G,)
            Nominal positions at the horizon's grid points 1..G (only 3..G used).
        X0 : array_like, shape (3 (G-2),), optional
            Starting unknowns; default :func:`~fpt_controller.problem.initial_guess`.
        eigenvalues : bool
            Record min/max eigenvalues of ``J^T J`` at every iterate (costly: a
            dense symmetric eigenvalue problem per iterate).
        backend : str
            "auto" (the compiled core where it runs), "c" or "numpy" (the reference).
        """
        check_backend(backend)
        x1, x2, x_nom = problem._check_inputs(x1, x2, x_nom)
        if X0 is None:
            X0 = initial_guess(problem, x1, x2, x_nom)
        else:
            X0 = np.array(X0, dtype=float).ravel()
            if X0.shape != (problem.n_unknowns,):
                raise ValueError(f"X0 must have {problem.n_unknowns} entries, got {X0.size}")
            if not np.isfinite(X0).all():
                raise ValueError("X0 must be finite (NaN or inf found)")
        t0 = time.perf_counter()
        result = self._solve_impl(problem, x1, x2, x_nom, X0, bool(eigenvalues), backend)
        object.__setattr__(result, "solve_time", time.perf_counter() - t0)
        return result

    def _solve_impl(self, problem: HorizonProblem, x1: float, x2: float, x_nom: np.ndarray,
                    X0: np.ndarray, eigenvalues: bool, backend: str) -> HorizonResult:
        """The solve on checked inputs (see the class docstring)."""
        raise NotImplementedError

    def core_solver(self):
        """These options as the compiled core's ``FptcSolver`` struct
        (:mod:`fpt_controller.core`), or None where the core cannot run them
        (then :meth:`core_refusal` says why); made once per options object by the
        subclass's ``_make_core()``."""
        cached = self.__dict__.get("_core")
        if cached is not None and cached[0] is self.options:
            return cached[1]
        if self.core_refusal():
            return None
        self.__dict__["_core"] = (self.options, self._make_core())
        return self.__dict__["_core"][1]

    def core_refusal(self) -> str:
        """Why :meth:`core_solver` is None ("" when it is not); a solver with a
        compiled path overrides it and defines ``_make_core()``."""
        return f"the solver {self.name!r} has no compiled path"

    def core_message(self, code: int, k: int, hist: np.ndarray, problem: HorizonProblem,
                     X: np.ndarray, x1: float, x2: float, x_nom: np.ndarray) -> str:
        """The result's message for a core solve that ended with status ``code`` after
        ``k`` iterations (``hist``: its ``||grad Psi||`` history, ``X`` its final iterate)."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class HorizonResult:
    """Outcome of one horizon solve.

    Attributes
    ----------
    x : ndarray, shape (G,)
        Planned positions ``x_1 .. x_G`` (m), including the given ``x_1, x_2``.
    u : ndarray, shape (G-2,)
        Planned controls (N).
    lambda_ : ndarray, shape (G-2,)
        Lagrange multipliers.
    X : ndarray, shape (3 (G-2),)
        The final unknown vector (layout of :class:`HorizonProblem`).
    psi, cost_tracking, cost_control : float
        Psi and its two cost terms at ``X``.
    residuals : ndarray, shape (G-2,)
        Dynamics residuals ``c_j`` (m) at ``X``.
    iterations : int
        Iterations performed (accepted steps; for ``newton`` also the
        position-polishing steps; for ``projected`` every KKT system solved,
        its step taken or not).
    grad_norm : ndarray, shape (iterations + 1,)
        ``||grad Psi||`` history, ``[0]`` initial, ``[-1]`` final.  For
        ``newton`` on a problem with finite bounds, the norm of the natural
        residual (:meth:`~fpt_controller.problem.HorizonProblem.natural_residual`);
        for ``projected``, that of the projected gradient
        (:meth:`~fpt_controller.problem.HorizonProblem.projected_gradient`).
    eig_min, eig_max : ndarray or None
        Min / max eigenvalue of ``J^T J`` at each iterate, aligned with
        ``grad_norm`` (length ``iterations + 1``), when requested.
    status : str
        "converged", "max_iter", "diverged" or "singular".
    message : str
        Human-readable reason for the status.
    solver : str
        Name of the solver.
    backend : str
        "c" (the compiled core) or "numpy".
    solve_time : float
        Wall time of the solve (s).
    """

    x: np.ndarray
    u: np.ndarray
    lambda_: np.ndarray
    X: np.ndarray
    psi: float
    cost_tracking: float
    cost_control: float
    residuals: np.ndarray
    iterations: int
    grad_norm: np.ndarray
    eig_min: np.ndarray | None
    eig_max: np.ndarray | None
    status: str
    message: str
    solver: str = ""
    backend: str = "numpy"
    solve_time: float = 0.0

    @property
    def success(self) -> bool:
        """Not diverged and everything finite."""
        return (self.status != "diverged" and bool(np.all(np.isfinite(self.X)))
                and math.isfinite(self.psi))

    @property
    def residual_max(self) -> float:
        """``max_j |c_j|`` (m)."""
        return float(np.max(np.abs(self.residuals))) if self.residuals.size else 0.0


def make_result(problem, X, x1, x2, x_nom, history, eig, status, message, solver, backend):
    X = np.array(X, dtype=float)
    m = problem.m
    with np.errstate(all="ignore"):
        res = problem.residuals(X, x1, x2)
        tracking, control = problem.cost_terms(X, x_nom)
        psi = tracking + control + float(np.dot(X[2 * m:], res))
    emin = emax = None
    if eig is not None:          # the iterates; eigenvalues at each of them
        ext = [_jtj_extremes(problem.hessian(Xi, x1, x2, x_nom)) for Xi in eig]
        emin = np.array([e[0] for e in ext], dtype=float)
        emax = np.array([e[1] for e in ext], dtype=float)
    return HorizonResult(
        x=problem.positions(X, x1, x2), u=X[m:2 * m].copy(), lambda_=X[2 * m:].copy(), X=X,
        psi=psi, cost_tracking=tracking, cost_control=control, residuals=res,
        iterations=len(history) - 1, grad_norm=np.asarray(history, dtype=float),
        eig_min=emin, eig_max=emax, status=status, message=message, solver=solver,
        backend=backend,
    )


def _jtj_extremes(H: np.ndarray) -> tuple[float, float]:
    """Min / max eigenvalue of ``J^T J`` (= squares of J's eigenvalues, J symmetric)."""
    if not np.all(np.isfinite(H)):
        return math.nan, math.nan
    w = np.linalg.eigvalsh(H) ** 2
    return float(w.min()), float(w.max())


# ------------------------------------------------------------------ the compiled core
def _use_core(problem: HorizonProblem, backend: str, solver: "HorizonSolver") -> bool:
    """Whether a solve runs on the compiled core (:mod:`fpt_controller.core`).

    The core covers the :class:`~fpt_controller.models.AffineModel` and
    :class:`~fpt_controller.models.VanDerPol` models (those classes exactly, not
    subclasses, which may redefine the model) and the options for which
    ``solver.core_solver()`` is not None: used with ``backend="auto"`` when that
    holds and the core can be built here, refused (``ValueError`` saying why)
    with ``backend="c"`` when it does not, never with ``backend="numpy"``.
    """
    if backend == "numpy":
        return False
    if type(problem.model) not in _CORE_MODELS:
        why = f"an AffineModel or VanDerPol model, got {type(problem.model).__name__}"
    elif solver.core_solver() is None:
        why = f"options the core runs ({solver.core_refusal()})"
    else:
        return backend == "c" or core.ready()
    if backend == "c":
        raise ValueError(f"backend='c' needs {why}")
    return False


#: The model classes the compiled core runs.
_CORE_MODELS = (AffineModel, VanDerPol)


def _solve_in_core(solver: HorizonSolver, problem: HorizonProblem, x1, x2, x_nom, X0,
                   eigenvalues: bool) -> HorizonResult:
    """Solve on the compiled core and turn its output into a :class:`HorizonResult`.

    The solve runs in the solver's :class:`_Frame` for this horizon length (the core's
    arguments set once); the arrays a result keeps are copies, new for every solve.
    With ``eigenvalues`` the core records every iterate and the eigenvalues of
    ``J^T J`` are those of the numpy Hessian at each (a dense symmetric eigenvalue
    problem per iterate, as on the numpy path)."""
    frame = _workspace(solver, problem.G, lambda: _Frame(solver, problem.G))
    frame.set_problem(problem)
    frame.X[:] = X0
    frame.xn[:] = x_nom
    xhist = frame.record(eigenvalues)
    frame.solve(x1, x2)
    out, m, G = frame.out, problem.m, problem.G
    k = out.iterations
    X, hist = frame.X.copy(), frame.hist[:k + 1].copy()
    message = solver.core_message(out.status, k, hist, problem, X, x1, x2, frame.xn)
    emin = emax = None
    if xhist is not None:
        ext = [_jtj_extremes(problem.hessian(Xi, x1, x2, x_nom)) for Xi in xhist[:k + 1]]
        emin = np.array([e[0] for e in ext], dtype=float)
        emax = np.array([e[1] for e in ext], dtype=float)
    x = np.empty(G)
    x[0] = x1
    x[1] = x2
    x[2:] = X[:m]
    return HorizonResult(
        x=x, u=X[m:2 * m].copy(), lambda_=X[2 * m:].copy(), X=X,
        psi=(out.tracking + out.control) + out.lambda_c, cost_tracking=out.tracking,
        cost_control=out.control, residuals=frame.res.copy(), iterations=k, grad_norm=hist,
        eig_min=emin, eig_max=emax, status=core.reported_status(out.status), message=message,
        solver=solver.name, backend="c",
    )


class _Frame:
    """A solver's solves on one horizon length in the core: one block of memory (the
    unknowns, the nominal window, the history, the residuals, the work space) and the
    ``FptcSolveCall`` struct pointing into it, so a solve passes the core one address
    and ``x1, x2``. The problem's struct is made when the problem changes (a master
    solves one problem over and over), the solver's comes from its options."""

    def __init__(self, solver: HorizonSolver, G: int) -> None:
        lib = core.library()
        m = G - 2
        sizes = {"X": 3 * m, "xn": G, "hist": solver.history_length, "res": m,
                 "work": lib.fptc_work_size(G)}
        block = np.empty(sum(sizes.values()))
        views, start = {}, 0
        for name, size in sizes.items():
            views[name] = block[start:start + size]
            start += size
        self.X, self.xn, self.hist, self.res = (views[k] for k in ("X", "xn", "hist", "res"))
        self.out = core.Solve()
        self.call = core.SolveCall(G=G, out=ctypes.addressof(self.out),
                                   **{k: core.address(v) for k, v in views.items()})
        self._solver, self._block, self._problem, self._struct = solver, block, None, None
        self._options = self._xhist = None
        self._fn, self._address = lib.fptc_solve_call, ctypes.addressof(self.call)

    def set_problem(self, problem: HorizonProblem) -> None:
        """Point the call at ``problem``'s struct and at the solver's current options."""
        if problem is not self._problem:
            self._problem, self._struct = problem, core.problem_struct(problem)
            self.call.problem = ctypes.addressof(self._struct)
        if self._solver.options is not self._options:
            self._options = self._solver.options
            self.call.solver = ctypes.addressof(self._solver.core_solver())

    def record(self, iterates: bool):
        """Room for every iterate when ``iterates`` (returned), else none."""
        self._xhist = np.empty((self.hist.size, self.X.size)) if iterates else None
        self.call.xhist = None if self._xhist is None else core.address(self._xhist)
        return self._xhist

    def solve(self, x1: float, x2: float) -> None:
        self._fn(self._address, x1, x2)


def _workspace(solver: HorizonSolver, key, make):
    """The solver's :class:`_Frame` for ``key`` (a horizon length), made by ``make()``
    the first time.  It is reused by every later solve of that length, so one solver
    object serves one thread at a time."""
    spaces = solver.__dict__.setdefault("_workspaces", {})
    space = spaces.get(key)
    if space is None:
        space = spaces[key] = make()
    return space
