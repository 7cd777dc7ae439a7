"""The controller's compiled core: the C library built from ``fpt_controller/csrc``.

The library holds the two horizon solvers (``solvers.c``), one step of the
receding-horizon controller with the adaptive tracker and the integration of
the paper's nominal generator (``controller.c``). What C and Python share is
written once in ``csrc/layout.toml``: the model family's terms, the solver
statuses and the structs (:data:`LAYOUT`; the C header is generated from it
at build time, and these ctypes classes at import).

:func:`library` builds the library with plant_fmu's build step on first use
(about a second; cached by a hash of its sources, flags and compiler, so a
later process only loads it) and loads it with ctypes. The numpy code of
:mod:`fpt_controller.problem` and :mod:`fpt_controller.solvers` stays the
readable specification; the tests hold the two to 1e-9.

:func:`problem_struct` and :func:`family_struct` fill the structs from the
Python objects; the solvers fill their own (``HorizonSolver.core_solver``);
:class:`CompiledController` holds a whole controller (its settings, memory,
plan and work space) for a master loop or the controller FMU to call.
"""

from __future__ import annotations

import ctypes
import warnings
from functools import lru_cache
import numpy as np

from .layout import CSRC_DIR, LAYOUT, STATUS_NAMES, STATUSES, TERMS, code, reported_status

__all__ = ["LAYOUT", "TERMS", "STATUS_NAMES", "STATUSES", "CSRC_DIR", "SOURCES", "library",
           "ready", "unavailable", "problem_struct", "family_struct", "CompiledController",
           "compiled_controller_refusal", "vdp_positions", "reported_status", "code",
           "Family", "Problem", "Solver", "Solve", "Controller", "Memory", "Tick", "PlanLayout"]

#: The C sources of the core (their headers lie beside them).
SOURCES = (CSRC_DIR / "solvers.c", CSRC_DIR / "controller.c")

Family = LAYOUT.struct("FptcFamily")
Problem = LAYOUT.struct("FptcProblem")
FptOptions = LAYOUT.struct("FptcFptOptions")
NewtonOptions = LAYOUT.struct("FptcNewtonOptions")
Solver = LAYOUT.struct("FptcSolver")
Solve = LAYOUT.struct("FptcSolve")
SolveCall = LAYOUT.struct("FptcSolveCall")
Controller = LAYOUT.struct("FptcController")
Memory = LAYOUT.struct("FptcMemory")
Tick = LAYOUT.struct("FptcTick")
PlanLayout = LAYOUT.struct("FptcPlanLayout")


# ------------------------------------------------------------------ the library

_P = ctypes.c_void_p
_D = ctypes.POINTER(ctypes.c_double)


@lru_cache(maxsize=None)
def library() -> ctypes.CDLL:
    """The core, built (once, cached on disk) and loaded; its functions' prototypes set.

    Raises :class:`plant_fmu.BuildError` when it cannot be built (no C compiler)."""
    from plant_fmu.build import build_library

    path = build_library("fptc", SOURCES, headers={LAYOUT.header_name: LAYOUT.header()})
    lib = ctypes.CDLL(str(path))
    LAYOUT.check_sizes(lib)
    i32, i64, dbl = ctypes.c_int32, ctypes.c_int64, ctypes.c_double
    for name, res, args in (
            ("fptc_work_size", i64, [i32]),
            ("fptc_solve", None, [_P, _P, i32, dbl, dbl, _P, _P, _P, _P, _P, _P, _P]),
            ("fptc_solve_call", None, [_P, dbl, dbl]),
            ("fptc_floor", dbl, [_P, i32, dbl, dbl, _P, _P, _P]),
            ("fptc_plan_layout", None, [i32, _P]),
            ("fptc_reset", None, [_P]),
            ("fptc_tick", ctypes.c_int, [_P, _P, _P, _P, _P, i64, dbl, dbl, _P, _P]),
            ("fptc_commit", None, [_P, dbl]),
            ("fptc_vdp_positions", None, [_P, i64, dbl, dbl, dbl, dbl, i32, _P]),
            ("fptc_is_eq9", i32, [_P]),
            ("fptc_pieces", dbl, [_P, i32, dbl, dbl, _P, _P, _P, i32, _P, _P, _P, _P, _P, _P,
                                  _P, _P])):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    return lib


@lru_cache(maxsize=None)
def unavailable() -> str:
    """Why the core cannot be built or loaded here (then the numpy reference runs, and a
    warning says so once), or "" where it can."""
    from plant_fmu.build import BuildError

    try:
        library()
    except (BuildError, OSError) as exc:
        warnings.warn(f"the controller's C core is not available ({exc}); the numpy "
                      "reference runs instead, far slower", RuntimeWarning, stacklevel=3)
        return str(exc)
    return ""


def ready() -> bool:
    """Whether the core can be built and loaded here (:func:`unavailable` says why not)."""
    return not unavailable()


def address(a: np.ndarray) -> int:
    """The address of a C-contiguous array's data, for the core's pointer arguments."""
    return a.__array_interface__["data"][0]


# ------------------------------------------------------------------ the structs

def family_struct(model) -> Family:
    """The family member of ``model`` (an AffineModel, or VanDerPol through its
    ``as_affine``) as the core's struct."""
    from .models import VanDerPol

    affine = model.as_affine() if type(model) is VanDerPol else model
    s = Family()
    s.f[:] = [float(affine.f_terms.get(t, 0.0)) for t in TERMS]
    s.g[:] = [float(affine.g_terms.get(t, 0.0)) for t in TERMS]
    s.eps = float(affine.eps)
    return s


def problem_struct(problem) -> Problem:
    """A :class:`~fpt_controller.problem.HorizonProblem` as the core's struct (its model
    must be of the family: AffineModel or VanDerPol)."""
    return Problem(problem.dt, problem.a_x, problem.alpha_x, problem.a_u, problem.alpha_u,
                   problem.b_u, problem.terminal_weight, problem.u_min, problem.u_max,
                   family_struct(problem.model))


class CompiledController:
    """One receding-horizon controller in the core: its settings (:class:`Controller`),
    memory, plan and work space, and one step at a time (:meth:`tick`, :meth:`commit`).

    Parameters
    ----------
    problem : HorizonProblem
        Each horizon's problem; its model (AffineModel or VanDerPol) is also the
        tracker's and the starts'.
    solver : HorizonSolver
        One with a compiled path (``solver.core_solver()`` not None).
    tracker : AdaptiveTracker
        With a linear phi; its model must be the problem's.
    R : int
        Steps per plan (1 <= R <= G - 2).
    chained : bool
        A plan starts from the previous plan's points (else from the measured state).
    warm_shift : int
        The warm start's shift of u and lambda.
    dt, t0 : float
        Step (s) and time of step 0 (s).

    The structs and arrays are the attributes :attr:`settings`, :attr:`memory`,
    :attr:`plan`, :attr:`work`, :attr:`hist`; a compiled master loop is handed
    their addresses (:meth:`pointers`) and calls the core's ``fptc_tick`` itself.
    """

    def __init__(self, problem, solver, tracker, *, R: int, chained: bool, warm_shift: int,
                 dt: float, t0: float) -> None:
        from .fixed_point import LinearPhi
        from .models import VanDerPol

        why = compiled_controller_refusal(problem, solver, tracker)
        if why:
            raise ValueError(f"no compiled controller: {why}")
        lib = library()
        G = problem.G
        c = Controller()
        c.problem = problem_struct(problem)
        c.solver = solver.core_solver()
        model = problem.model
        if type(model) is VanDerPol:
            c.model = code("model", "vanderpol")
            c.vdp[:] = model.params
        else:
            c.model = code("model", "affine")
        phi = tracker.phi
        assert isinstance(phi, LinearPhi)
        for name, value in (("dt", dt), ("t0", t0), ("lambda_", tracker.lambda_),
                            ("a_dc", tracker.a_dc), ("t_on", tracker.t_on),
                            ("slope", phi.slope), ("offset", phi.offset),
                            ("xi_star", tracker.xi_star), ("tanh_k", tracker.tanh_k),
                            ("tanh_b", tracker.tanh_b), ("tanh_a", tracker.tanh_a),
                            ("u_min", tracker.u_min), ("u_max", tracker.u_max),
                            ("du_max", tracker.du_max)):
            setattr(c, name, float(value))
        c.G, c.R, c.chained, c.warm_shift = G, int(R), bool(chained), int(warm_shift)
        c.adaptive = bool(tracker.enabled)
        c.deformation = code("deformation", tracker.deformation)
        c.limited = bool(tracker.limited)
        self.settings = c
        self.layout = PlanLayout()
        lib.fptc_plan_layout(G, ctypes.addressof(self.layout))
        self.memory = Memory()
        self.plan = np.zeros(self.layout.size)
        self.work = np.zeros(self.layout.work)
        self.hist = np.zeros(solver.history_length)
        self.out = Tick()
        self._lib = lib
        self.reset()

    def reset(self) -> None:
        """Back to before the first step."""
        self._lib.fptc_reset(ctypes.addressof(self.memory))
        self.plan[:] = 0.0

    def part(self, name: str) -> np.ndarray:
        """A view of one part of the plan array (a field of :class:`PlanLayout`: "X",
        "X0", "x", "xd", "xdd", "residuals")."""
        G = self.settings.G
        size = {"X": 3 * (G - 2), "X0": 3 * (G - 2), "residuals": G - 2}.get(name, G)
        start = getattr(self.layout, name)
        return self.plan[start:start + size]

    def tick(self, k: int, x: float, xd: float, xn: np.ndarray) -> int:
        """Step ``k`` from the measured ``x, xd`` and the nominal window ``xn`` (G
        positions from step k, C-contiguous float64); the result is :attr:`out`.
        Returns 0, or 1 when the horizon could not be planned."""
        return self._lib.fptc_tick(ctypes.addressof(self.settings), ctypes.addressof(self.memory),
                                   address(self.plan), address(self.work), address(xn), k, x, xd,
                                   address(self.hist), ctypes.addressof(self.out))

    def commit(self, xdd: float) -> None:
        """The plant's acceleration under this step's force."""
        self._lib.fptc_commit(ctypes.addressof(self.memory), xdd)


def compiled_controller_refusal(problem, solver, tracker) -> str:
    """Why :class:`CompiledController` cannot run this controller, or ""."""
    from .fixed_point import LinearPhi
    from .models import AffineModel, VanDerPol
    from .tracker import AdaptiveTracker

    if solver.core_solver() is None:
        return f"the solver {solver.name!r} has no compiled path"
    if type(problem.model) not in (VanDerPol, AffineModel):
        return (f"the controller's model is a {type(problem.model).__name__}, not a VanDerPol "
                "or AffineModel")
    if tracker.model is not problem.model:
        return "the tracker's model is not the horizon problem's"
    if type(tracker) is not AdaptiveTracker or not isinstance(tracker.phi, LinearPhi):
        return "the tracker has a phi of its own"
    return ""


def pieces(problem, X, x1: float, x2: float, x_nom, y, eq9: bool = False) -> dict:
    """The solvers' pieces at ``X`` (``fptc_pieces``), for tests against the numpy
    reference: ``g_fpt``, ``g`` (grad Psi by each solver's powers), ``norm`` (of ``g``),
    ``co`` (the Hessian's coefficients), ``hy`` (its product with ``y``), ``band`` (the KKT
    matrix in the per-grid-point order, band storage), ``floor``, ``residuals``,
    ``tracking``, ``control``, ``lambda_c``."""
    G, m = problem.G, problem.m
    n, bw = 3 * m, 3 * LAYOUT.constants["BANDWIDTH"] + 1
    out = {"g_fpt": np.empty(n), "g": np.empty(n), "co": np.empty((10, m)), "hy": np.empty(n),
           "band": np.empty((n, bw)), "residuals": np.empty(m)}
    X, xn, y = (np.ascontiguousarray(a, dtype=float) for a in (X, x_nom, y))
    floor, costs, struct = ctypes.c_double(), Solve(), problem_struct(problem)
    out["norm"] = library().fptc_pieces(
        ctypes.addressof(struct), G, x1, x2, address(xn), address(X), address(y),
        bool(eq9), *(address(out[k]) for k in ("g_fpt", "g", "co", "hy", "band", "residuals")),
        ctypes.addressof(floor), ctypes.addressof(costs))
    out.update(floor=floor.value, tracking=costs.tracking, control=costs.control,
               lambda_c=costs.lambda_c)
    return out


def is_eq9(model) -> bool:
    """Whether the solvers run ``model`` (a family member) by eq. (9)'s shorter evaluation."""
    struct = family_struct(model)           # held: the call reads it
    return bool(library().fptc_is_eq9(ctypes.addressof(struct)))


def vdp_positions(n: int, x: float, v: float, u: float, h: float, substeps: int,
                  params) -> np.ndarray:
    """``n`` positions of eq. (9) (``params`` m, k, b, d, c, e) under the constant force
    ``u``: ``x`` and then one every ``substeps`` RK4 steps of size ``h``."""
    out = np.empty(int(n))
    p = np.array([float(q) for q in params])
    library().fptc_vdp_positions(address(out), int(n), float(x), float(v), float(u), float(h),
                                 int(substeps), address(p))
    return out

