"""``fpt-cosim export-controller``: the controller as an FMI 2.0 / 3.0 Co-Simulation FMU.

The FMU runs the controller's compiled core (``fpt_controller/csrc``: the fpt,
newton or projected horizon solver and one controller step, ``fptc_tick``, the very
functions a run's compiled loop calls) with the scenario's controller
(:class:`fpt_controller.core.CompiledController`, the struct a run builds) and
nominal trajectory compiled in, so it runs in any master with no Python
installed. Its model folder is generated here into
a build folder and built by plant_fmu's build step (:func:`plant_fmu.build.build_model`)
as a discrete-time unit (``[model] kind = "discrete"``):

* ``variables.toml``: inputs ``x``, ``v``, ``a``, ``x_ref``; outputs ``u``,
  ``x_opt``, ``xd_opt``, ``xdd_opt``, ``horizon``, ``iterations``,
  ``status``; the settings as parameters with the scenario's values as start
  values (docs/export.md lists them);
* ``controller_data.h``: the nominal positions and the controller's struct
  (``FptcController``) as C99 initializers with hexadecimal literals, so they
  are exact; ``controller_size.h``: its sizes;
* ``model_memory.h`` and ``controller_fmu.c`` (package data next to this
  module): the memory and the adapter between the glue and the controller;
* the core's sources, copied from ``fpt_controller/csrc``, and its layout
  header ``fptc_layout.h``, generated from its table.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
from pathlib import Path

import numpy as np

from ..errors import UserError, output_file

__all__ = ["export_controller", "controller_folder", "controller_variables", "EXPORT_SOURCES",
           "UNBOUNDED"]

#: The adapter and memory header of the controller FMU (package data of cosim.export).
EXPORT_SOURCES = Path(__file__).resolve().parent / "csrc"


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
    items = [_c(v) for v in values]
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
    elif h.solver == "projected":
        docs = {f.name: f.metadata["doc"] for f in dataclasses.fields(opt)}
        solver_rows = [
            integer("max_iter", 111, opt.max_iter, docs["max_iter"], min=0),
            real("tol", 112, opt.tol, "1", docs["tol"], min=0.0)]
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
            "residual), 4 converged at the round-off floor (newton, projected)", "Integer"),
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


def _core_sources():
    from fpt_controller.core import SOURCES

    return SOURCES


def _toml(rows: list[dict], s) -> str:
    import tomli_w

    tm = s.timing
    data = {
        "model": {"name": "fpt_controller", "kind": "discrete",
                  "title": "FPT adaptive receding-horizon controller (fpt-cosim)",
                  "description": "Plans a horizon of G points by fixed point iteration every "
                  "replan_every steps and tracks it with the adaptive tracker; the force u "
                  "from the measured x, v at each communication point",
                  "sources": ["controller_fmu.c", *(p.name for p in _core_sources())],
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
    from fpt_controller import core
    from fpt_controller.solvers import SOLVERS

    from ..master import make_controller, make_nominal, make_plant
    from ..plants import FMUError

    h = s.horizon
    solver = SOLVERS[h.solver](s.solver_options())
    approx, problem, tracker = make_controller(s)
    why = core.compiled_controller_refusal(problem, solver, tracker)
    if why:
        raise UserError(f"export-controller: the FMU runs the controller's compiled core, "
                        f"which cannot run this scenario's controller: {why}")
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
    ctl = core.CompiledController(problem, solver, tracker, R=h.replan_every,
                                  chained=h.start == "chained", warm_shift=h.warm_shift,
                                  dt=s.timing.dt, t0=s.timing.t0)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rows = _variables(s, problem, tracker, solver)
    (folder / "variables.toml").write_text(_toml(rows, s), encoding="utf-8")
    (folder / "controller_size.h").write_text(
        "/* Generated by fpt-cosim export-controller: do not edit. */\n"
        "#ifndef CONTROLLER_SIZE_H\n#define CONTROLLER_SIZE_H\n"
        f"#define CTRL_G {G}\n#define CTRL_N_NOMINAL {positions.size}\n"
        f"#define CTRL_PLAN_SIZE {ctl.layout.size}\n#define CTRL_WORK_SIZE {ctl.layout.work}\n"
        f"#define CTRL_HISTORY {ctl.hist.size}\n"
        f"#define CTRL_SOLVER_FPT {int(ctl.settings.solver.kind == core.code('solver', 'fpt'))}\n"
        "#define CTRL_SOLVER_PROJECTED "
        f"{int(ctl.settings.solver.kind == core.code('solver', 'projected'))}"
        "  /* neither: newton */\n"
        "#endif\n", encoding="utf-8")
    (folder / "controller_data.h").write_text(
        "/* Generated by fpt-cosim export-controller: the scenario's controller (the struct a\n"
        " * run's compiled loop is given, fpt_controller.core.CompiledController) and nominal\n"
        " * positions as exact hexadecimal literals. Do not edit. */\n"
        "#ifndef CONTROLLER_DATA_H\n#define CONTROLLER_DATA_H\n\n"
        "#include <math.h>\n\n#include \"controller_size.h\"\n#include \"fptc.h\"\n\n"
        f"static const FptcController CTRL_SETTINGS = {core.LAYOUT.initializer(ctl.settings)};\n\n"
        + _array("double", "CTRL_NOMINAL", positions)
        + "\n#endif\n", encoding="utf-8")
    (folder / core.LAYOUT.header_name).write_text(core.LAYOUT.header(), encoding="utf-8")
    for path in (*core.SOURCES, *core.CSRC_DIR.glob("*.h"), EXPORT_SOURCES / "controller_fmu.c",
                 EXPORT_SOURCES / "model_memory.h"):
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


def export_controller(s, out: str | Path, fmi_version: int = 2, build_dir=None, *,
                      force: bool = False) -> Path:
    """Build the controller FMU of the resolved scenario ``s`` (FMI ``fmi_version``) and
    write it to ``out``; returns ``out``. The build is cached in ``build_dir``
    (default: ``controllers/`` in :func:`plant_fmu.default_cache_dir`). UserError for
    what cannot be exported, and for an existing ``out`` unless ``force``."""
    import tempfile

    import plant_fmu

    if fmi_version not in plant_fmu.FMI_VERSIONS:
        raise UserError(f"--fmi must be one of {', '.join(map(str, plant_fmu.FMI_VERSIONS))}, "
                        f"not {fmi_version!r}")
    out = output_file(out, "the controller FMU", force=force, parents=True)
    cache = Path(build_dir) if build_dir is not None else \
        plant_fmu.default_cache_dir() / "controllers"
    with tempfile.TemporaryDirectory(prefix="fpt-controller-") as tmp:
        folder = controller_folder(s, Path(tmp) / "fpt_controller")
        try:
            built = plant_fmu.build_model(folder, fmi_version, cache)
        except plant_fmu.BuildError as exc:
            raise UserError(f"cannot build the controller FMU: {exc}") from None
    _prune(cache, keep=built)
    tmp = out.with_name(f".{out.name}.part")
    try:
        if out.parent != Path(""):
            out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(built, tmp)     # whole or not at all
        os.replace(tmp, out)
    except OSError as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise UserError(f"cannot write the controller FMU to {out}: "
                        f"{exc.strerror or exc}") from None
    return out
