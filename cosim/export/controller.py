"""``fpt-cosim export-controller``: the controller as an FMI 2.0 / 3.0 Co-Simulation FMU.

The FMU runs the controller's C implementation
(``fpt_controller/csrc/fpt_controller.c``: the fpt or newton horizon solver and one tick
of the compiled master loop, :mod:`cosim.compiled_loop`, without the plant) with the
scenario's model, settings and nominal trajectory compiled in, so it runs in
any master with no Python installed. Its model folder is generated here into
a build folder and built by plant_fmu's build step (:func:`plant_fmu.build.build_model`)
as a discrete-time unit (``[model] kind = "discrete"``):

* ``variables.toml``: inputs ``x``, ``v``, ``a``, ``x_ref``; outputs ``u``,
  ``x_opt``, ``xd_opt``, ``xdd_opt``, ``horizon``, ``iterations``,
  ``status``; the settings as parameters with the scenario's values as start
  values (docs/export.md lists them);
* ``controller_data.h``: the nominal positions and the kernels' arrays
  (``cfg``, ``opt``, ``ip``, ``fp``, ``mp``) as C99 hexadecimal literals, so
  they are exact;
* ``model_memory.h`` and ``controller_fmu.c`` (package data next to this
  module): the memory and the adapter between the glue and the controller;
* ``fpt_controller.c`` / ``.h``, copied from ``fpt_controller/csrc``.

:func:`c_library` builds the same C source into a plain shared library for
ctypes (the tests compare it with the numba kernels).
"""

from __future__ import annotations

import ctypes
import math
import os
import shutil
from pathlib import Path

import numpy as np

from ..errors import UserError

__all__ = ["export_controller", "controller_folder", "controller_variables", "c_library",
           "CSRC_DIR", "EXPORT_SOURCES", "UNBOUNDED"]

CSRC_DIR = Path(__file__).resolve().parents[2] / "fpt_controller" / "csrc"
#: The adapter and memory header of the controller FMU (package data of cosim.export).
EXPORT_SOURCES = Path(__file__).resolve().parent / "csrc"

_D = ctypes.POINTER(ctypes.c_double)
_I64 = ctypes.POINTER(ctypes.c_int64)
_INT = ctypes.POINTER(ctypes.c_int)


class Tick(ctypes.Structure):
    """``FptcTick`` of fpt_controller.h."""

    _fields_ = [("u", ctypes.c_double), ("x_opt", ctypes.c_double), ("xd_opt", ctypes.c_double),
                ("xdd_opt", ctypes.c_double), ("xdd_des", ctypes.c_double),
                ("r", ctypes.c_double), ("saturated", ctypes.c_int),
                ("replanned", ctypes.c_int), ("solved", ctypes.c_int),
                ("iterations", ctypes.c_int),
                ("status", ctypes.c_int), ("psi", ctypes.c_double),
                ("grad_norm0", ctypes.c_double), ("grad_norm", ctypes.c_double)]


def c_library(out_dir=None) -> ctypes.CDLL:
    """``fpt_controller.c`` built as a plain shared library (cached) and loaded,
    its functions' argument types set."""
    import plant_fmu

    try:
        path = plant_fmu.build_library("fpt_controller", [CSRC_DIR / "fpt_controller.c"], out_dir)
    except plant_fmu.BuildError as exc:
        raise UserError(f"cannot build the controller's C library: {exc}") from None
    lib = ctypes.CDLL(str(path))
    lib.fptc_solve.restype = ctypes.c_int
    lib.fptc_solve.argtypes = [_D, ctypes.c_int, ctypes.c_double, ctypes.c_double, _D, _D, _D,
                               _D, _D, _D, _D, _INT, _D, _D, _D, _D, _D]
    lib.fptc_newton.restype = ctypes.c_int
    lib.fptc_newton.argtypes = [_D, ctypes.c_int, ctypes.c_double, ctypes.c_double, _D, _D, _D,
                                _D, ctypes.c_int, _D, _D, _D, ctypes.c_int, ctypes.c_char_p, _D,
                                _D, _INT, _D, _D, _D, _D, _D]
    lib.fptc_tick.restype = ctypes.c_int
    lib.fptc_tick.argtypes = [_I64, _D, _D, _D, _D, _D, ctypes.c_int, _D, ctypes.c_int64,
                              ctypes.c_double, ctypes.c_double, _D, _D, ctypes.POINTER(Tick)]
    lib.fptc_reset.restype = None
    lib.fptc_reset.argtypes = [_D, ctypes.c_int]
    lib.fptc_commit.restype = None
    lib.fptc_commit.argtypes = [_D, ctypes.c_double]
    return lib


# ------------------------------------------------------------------ the model folder

#: Stands for an infinite limit in a parameter (a start value must be finite).
UNBOUNDED = 1.7976931348623157e308

_UNITS = {"m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
          "N": {"kg": 1, "m": 1, "s": -2}, "N/s": {"kg": 1, "m": 1, "s": -3}, "1/s": {"s": -1},
          "1": {}}


def _c(value: float) -> str:
    """``value`` as an exact C99 literal (hexadecimal)."""
    value = float(value)
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return value.hex()


def _array(ctype: str, name: str, values) -> str:
    items = [str(int(v)) for v in values] if ctype == "int64_t" else [_c(v) for v in values]
    rows = [", ".join(items[i:i + 4]) for i in range(0, len(items), 4)]
    body = ",\n    ".join(rows)
    return f"static const {ctype} {name}[{len(items)}] = {{\n    {body}\n}};\n"


def _finite(value: float) -> float:
    """A limit as a parameter's start value: +-inf as +-:data:`UNBOUNDED`."""
    return max(-UNBOUNDED, min(UNBOUNDED, float(value)))


def _variables(s, problem, tracker, solver) -> list[dict]:
    """The rows of the controller FMU's variable table."""
    h, tm, lim, opt = s.horizon, s.timing, s.limits, solver.options
    G = h.G

    def real(name, vr, start, unit, description, **kw):
        return dict(name=name, vr=vr, causality="parameter", variability="fixed",
                    start=float(start), description=description,
                    **({"unit": unit} if unit else {}), **kw)

    def flag(name, vr, start, description):
        return dict(name=name, vr=vr, type="Boolean", causality="parameter",
                    variability="fixed", start=bool(start), description=description)

    def integer(name, vr, start, description, **kw):
        return dict(name=name, vr=vr, type="Integer", causality="parameter",
                    variability="fixed", start=int(start), description=description, **kw)

    if h.solver == "fpt":
        solver_rows = [
            real("a_opt", 110, opt.a_opt, "1", "A_opt of eq. (8a), the optimiser's step"),
            integer("iterations", 111, opt.iterations, "fixed point iterations per horizon",
                    min=0),
            real("tol", 112, -1.0 if opt.tol is None else opt.tol, "1", "stop a solve once "
                 "||grad Psi|| <= tol; < 0: run every iteration")]
    else:
        solver_rows = [
            integer("max_iter", 111, opt.max_iter, "most Newton iterations per horizon", min=0),
            real("tol", 112, opt.tol, "1", "a solve has converged once its KKT residual is "
                 "<= tol", min=0.0)]

    def inp(name, vr, unit, description):
        return dict(name=name, vr=vr, causality="input", variability="continuous", start=0.0,
                    unit=unit, description=description)

    def out(name, vr, unit, description, type="Real"):
        return dict(name=name, vr=vr, type=type, causality="output",
                    variability="continuous" if type == "Real" else "discrete",
                    initial="calculated", description=description,
                    dependencies=["x", "v", "x_ref"],
                    **({"unit": unit} if unit else {}))

    return [
        inp("x", 10, "m", "measured position of the plant at this communication point"),
        inp("v", 11, "m/s", "measured velocity of the plant at this communication point"),
        inp("a", 12, "m/s2", "the plant's acceleration under this step's force u, read after "
            "setting u (used when use_a; stored by doStep for the next step's adaptation)"),
        inp("x_ref", 13, "m", "nominal position held over the horizon (used when "
            "external_nominal)"),
        out("u", 20, "N", "force to apply to the plant over this step"),
        out("x_opt", 21, "m", "planned position at this step"),
        out("xd_opt", 22, "m/s", "planned velocity at this step"),
        out("xdd_opt", 23, "m/s2", "planned acceleration at this step"),
        out("xdd_des", 24, "m/s2", "desired acceleration of the tracker's PD law"),
        out("saturated", 25, None, "the force was clipped to the limits", "Boolean"),
        out("horizon", 26, None, "number of the current horizon (from 0)", "Integer"),
        out("iterations_done", 27, None, "iterations of the last horizon solve", "Integer"),
        out("status", 28, None, "status of the last horizon solve: 0 converged, 1 max_iter "
            "(ran every iteration), 2 diverged, 3 singular (newton: no step reduced the "
            "residual), 4 converged at the round-off floor (newton)", "Integer"),
        integer("G", 100, G, "grid points per horizon (fixed at export)", min=G, max=G),
        real("dt", 101, tm.dt, "s", "sample time: every communication step is dt (fixed at "
             "export)", min=tm.dt, max=tm.dt),
        real("t0", 102, tm.t0, "s", "time of step 0: the FMU starts at t0 (fixed at export)",
             min=tm.t0, max=tm.t0),
        *solver_rows,
        real("a_x", 113, problem.a_x, "m", "A_x, tracking error scale", min=1e-300),
        real("alpha_x", 114, problem.alpha_x, "1", "alpha_x, tracking error exponent",
             min=1.0 + 2.0 ** -52),
        real("a_u", 115, problem.a_u, "N", "A_u, force scale", min=1e-300),
        real("alpha_u", 116, problem.alpha_u, "1", "alpha_u, force exponent",
             min=1.0 + 2.0 ** -52),
        real("b_u", 117, problem.b_u, "1", "B_u, control cost weight", min=0.0),
        real("terminal_weight", 118, problem.terminal_weight, "1", "extra weight of the last "
             "grid point's tracking term", min=0.0),
        integer("replan_every", 119, h.replan_every, "steps per plan before re-planning",
                min=1, max=G - 2),
        flag("chained", 120, h.start == "chained", "a new plan starts from the previous plan "
             "(else from the measured state)"),
        integer("warm_shift", 121, h.warm_shift, "warm start: entry j of the new u, lambda is "
                "entry j + warm_shift of the previous", min=0),
        flag("adaptive", 130, tracker.enabled, "deform the desired acceleration (section 4)"),
        real("lambda", 131, tracker.lambda_, "1/s", "Lambda of the PD law", min=1e-300),
        real("a_dc", 132, tracker.a_dc, "1", "A_dc of the fpt deformation"),
        real("t_on", 133, _finite(tracker.t_on), "s", "time the adaptivity switches on "
             f"(-{UNBOUNDED!r}: always)"),
        flag("tanh_deformation", 134, tracker.deformation == "tanh", "the tanh deformation "
             "instead of eq. (8a)"),
        real("tanh_k", 135, tracker.tanh_k, "m/s2", "K of the tanh deformation"),
        real("tanh_b", 136, tracker.tanh_b, "1", "B of the tanh deformation", min=-1.0, max=1.0),
        real("tanh_a", 137, tracker.tanh_a, None, "A of the tanh deformation (s2/m)"),
        real("u_min", 140, _finite(lim.u_min), "N", f"smallest force (-{UNBOUNDED!r}: none)"),
        real("u_max", 141, _finite(lim.u_max), "N", f"largest force ({UNBOUNDED!r}: none)"),
        real("du_max", 142, _finite(lim.du_max), "N/s", "largest change of the force per "
             f"second ({UNBOUNDED!r}: none)", min=1e-300),
        flag("use_a", 150, True, "adapt to the input a; false: to the backward difference of "
             "the velocity input v over dt"),
        flag("external_nominal", 151, False, "follow the input x_ref (held over the horizon) "
             "instead of the nominal compiled in"),
    ]


def controller_variables(s) -> list[dict]:
    """The controller FMU's variables for the resolved scenario ``s`` (rows of its
    ``variables.toml``; docs/export.md shows them for the paper's scenario)."""
    from fpt_controller.solvers import SOLVERS

    from ..master import make_controller

    _approx, problem, tracker = make_controller(s)
    return _variables(s, problem, tracker, SOLVERS[s.horizon.solver](s.solver_options()))


def _toml(rows: list[dict], s) -> str:
    import tomli_w

    tm = s.timing
    data = {
        "model": {"name": "fpt_controller", "kind": "discrete",
                  "title": "FPT adaptive receding-horizon controller (fpt-cosim)",
                  "description": "Plans a horizon of G points by fixed point iteration every "
                  "replan_every steps and tracks it with the adaptive tracker; the force u "
                  "from the measured x, v at each communication point",
                  "sources": ["controller_fmu.c", "fpt_controller.c"],
                  "checks": ["initialization"]},
        "experiment": {"start": tm.t0, "stop": tm.t_end, "step": tm.dt},
        "units": {u: _UNITS[u] for u in sorted({r.get("unit", "s") for r in rows} - {"s"})},
        "variable": rows,
    }
    return ("# Generated by fpt-cosim export-controller from a scenario: the controller FMU's "
            "variables.\n" + tomli_w.dumps(data))


def controller_folder(s, folder: str | Path) -> Path:
    """Write the controller FMU's model folder for the resolved scenario ``s`` into
    ``folder`` (created); UserError for a scenario the FMU cannot run."""
    from fpt_controller import LinearPhi
    from fpt_controller.models import AffineModel, VanDerPol
    from fpt_controller.solvers import SOLVERS, FPTSolver, NewtonSolver

    from ..compiled_loop import controller_arrays, kernel_arguments
    from ..master import make_controller, make_nominal, make_plant
    from ..plants import FMUError

    h = s.horizon
    if h.solver not in ("fpt", "newton"):
        raise UserError(f"export-controller exports the fpt and newton solvers only; the "
                        f"scenario's horizon.solver is {h.solver!r}")
    solver = SOLVERS[h.solver](s.solver_options())
    if type(solver) not in (FPTSolver, NewtonSolver) or (
            type(solver) is FPTSolver and not (isinstance(solver.options.phi, LinearPhi)
                                               and isinstance(solver.options.preconditioner, str))):
        raise UserError("export-controller: the fpt solver has a phi or preconditioner of its "
                        "own, which the C controller does not have")
    approx, problem, tracker = make_controller(s)
    if type(approx) not in (VanDerPol, AffineModel):
        raise UserError(f"export-controller: the controller's model models.approx = "
                        f"{s.models.approx!r} is a {type(approx).__name__}; the FMU runs "
                        "VanDerPol and the model family (AffineModel) only")
    if not isinstance(tracker.phi, LinearPhi):
        raise UserError("export-controller: the tracker has a phi of its own")
    G = h.G
    plant = make_plant(s)             # the run starts from where the plant is
    try:
        plant.reset(s.timing.t0)
        x_start, xd_start, _ = plant.outputs()
    except FMUError as exc:
        raise UserError(f"export-controller: the plant's initial state (the start of the "
                        f"nominal) cannot be read: {exc}") from None
    finally:
        plant.close()
    positions = np.ascontiguousarray(make_nominal(s, s.n_steps + G, x_start, xd_start).positions,
                                     dtype=float)
    kind, opt, regs, cfg, *_work = kernel_arguments(solver, problem, 3 * (G - 2))
    ip, fp, mp = controller_arrays(s, problem, tracker, kind)
    mp = np.concatenate([mp, np.zeros(27 - mp.size)])
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rows = _variables(s, problem, tracker, solver)
    (folder / "variables.toml").write_text(_toml(rows, s), encoding="utf-8")
    (folder / "controller_size.h").write_text(
        "/* Generated by fpt-cosim export-controller: do not edit. */\n"
        "#ifndef CONTROLLER_SIZE_H\n#define CONTROLLER_SIZE_H\n"
        f"#define CTRL_G {G}\n#define CTRL_N_NOMINAL {positions.size}\n"
        f"#define CTRL_SOLVER {kind}  /* 0 fpt, 1 newton */\n#define CTRL_N_REGS {len(regs)}\n"
        "#endif\n", encoding="utf-8")
    (folder / "controller_data.h").write_text(
        "/* Generated by fpt-cosim export-controller: the scenario's nominal positions and\n"
        " * the controller's arrays (cosim.compiled_loop, fpt_controller.solvers._kernels) as\n"
        " * exact hexadecimal literals. Do not edit. */\n"
        "#ifndef CONTROLLER_DATA_H\n#define CONTROLLER_DATA_H\n\n"
        "#include <math.h>\n#include <stdint.h>\n\n#include \"controller_size.h\"\n\n"
        + _array("int64_t", "CTRL_IP", ip) + _array("double", "CTRL_FP", fp)
        + _array("double", "CTRL_MP", mp) + _array("double", "CTRL_CFG", cfg)
        + _array("double", "CTRL_OPT", opt)
        + _array("double", "CTRL_REGS", list(regs) if len(regs) else [0.0])
        + _array("double", "CTRL_NOMINAL", positions)
        + "\n#endif\n", encoding="utf-8")
    for path in (CSRC_DIR / "fpt_controller.c", CSRC_DIR / "fpt_controller.h",
                 EXPORT_SOURCES / "controller_fmu.c", EXPORT_SOURCES / "model_memory.h"):
        shutil.copyfile(path, folder / path.name)
    return folder


#: Controller FMUs kept in the build cache, the most recently used.
CACHED_CONTROLLERS = 16


def _prune(cache: Path, keep: Path) -> None:
    """Mark ``keep`` used and remove all but the :data:`CACHED_CONTROLLERS` most
    recently used controller FMUs from ``cache`` (each scenario builds its own)."""
    try:
        os.utime(keep)
        builds = sorted(cache.glob("fpt_controller-fmi*.fmu"), key=lambda p: p.stat().st_mtime,
                        reverse=True)
        for old in builds[CACHED_CONTROLLERS:]:
            old.unlink(missing_ok=True)
    except OSError:  # another process pruned or used it meanwhile: nothing lost
        pass


def export_controller(s, out: str | Path, fmi_version: int = 2, build_dir=None) -> Path:
    """Build the controller FMU of the resolved scenario ``s`` (FMI ``fmi_version``) and
    write it to ``out``; returns ``out``. The build is cached in ``build_dir``
    (default: ``controllers/`` in :func:`plant_fmu.default_cache_dir`). UserError for
    what cannot be exported."""
    import tempfile

    import plant_fmu

    if fmi_version not in plant_fmu.FMI_VERSIONS:
        raise UserError(f"--fmi must be one of {', '.join(map(str, plant_fmu.FMI_VERSIONS))}, "
                        f"not {fmi_version!r}")
    out = Path(out)
    cache = Path(build_dir) if build_dir is not None else \
        plant_fmu.default_cache_dir() / "controllers"
    with tempfile.TemporaryDirectory(prefix="fpt-controller-") as tmp:
        folder = controller_folder(s, Path(tmp) / "fpt_controller")
        try:
            built = plant_fmu.build_model(folder, fmi_version, cache)
        except plant_fmu.BuildError as exc:
            raise UserError(f"cannot build the controller FMU: {exc}") from None
    _prune(cache, keep=built)
    try:
        if out.parent != Path(""):
            out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(built, out)
    except OSError as exc:
        raise UserError(f"cannot write the controller FMU to {out}: {exc}") from None
    return out
