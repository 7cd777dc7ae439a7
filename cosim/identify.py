"""``fpt-cosim identify``: experiments on a plant FMU, a model of the family
fitted to them (:mod:`fpt_controller.identify`), and a scenario that runs the
controller on the plant with that model (docs/identify.md).

:func:`record` runs a short probe (:data:`PROBE_DURATION` s of a broadband
excitation), fits the probe's linear model, designs the experiments from it
(band, hold time, settling time: :func:`fpt_controller.identify.design_excitation`)
and runs them; each starts from the FMU's initial state (reset, with the
start values given) and is driven by its own excitation (another seed,
another amplitude level within the force range).  :func:`identify` fits on
all experiments but the last (from their settling time on), validates on the
last, and writes the model TOML, a complete scenario and a figure of the fit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import UserError

__all__ = ["Experiment", "IdentifyResult", "record", "identify", "design_scenario",
           "parse_u_range", "RangeRefusal", "Trial", "Sizing", "run_trial", "size_realtime",
           "budget_key", "Identified", "identified", "identification_key", "LEVELS",
           "PROBE_DURATION", "PROBE_BAND", "MAX_FREE_RUN_ERROR", "JOIN_TIME", "DEFAULT_U_RANGE",
           "STEP_SHARE", "HORIZONS", "REPLAN_EVERY", "CONVERGED_SHARE", "choose_trial",
           "replan_interval"]

#: Amplitude levels of the experiments' excitations (fractions of the force
#: range's half-width); the last experiment is held back for validation.
LEVELS = (1.0, 0.5, 0.8, 0.65)
#: Length (s), band (Hz) and hold time (s) of the probe's excitation.
PROBE_DURATION = 2.0
PROBE_BAND = (0.2, 20.0)
PROBE_HOLD = 0.25
#: Steps over which a free run's initial velocity is fitted to the positions
#: when the plant does not output its velocity.
START_STEPS = 200
#: Time constant (s) of the written nominal's join from the plant's initial state.
JOIN_TIME = 0.1
#: A model whose free run misses the held-back experiment's positions by more
#: than this NRMSE is refused.
MAX_FREE_RUN_ERROR = 0.05
#: The horizon solver of the written scenario: the projected Newton method,
#: whose steps and stopping rule are in the plant's units (A_x, A_u), so that
#: active or inactive force limits do not stall it (docs/controller.md).
SOLVER = "projected"
#: The force range of the experiments and of the scenario's limits when none
#: is given (``--u-range``; ``run --plant`` then widens it to the ranges its
#: refusals name, docs/identify.md).
DEFAULT_U_RANGE = (-1.0, 1.0)


@dataclass(frozen=True, eq=False)
class Experiment:
    """One recorded experiment."""

    record: Any
    """The samples (:class:`fpt_controller.identify.Record`; ``v``/``a`` only where
    the FMU outputs them)."""
    settle: int
    """Steps before the force's effect stands out from the free motion (not fitted)."""
    seed: int
    """Seed of its excitation."""
    level: float
    """Amplitude level of its excitation (share of the force range's half-width)."""
    velocity: np.ndarray
    """The velocities ``v_0 .. v_n``: measured, or estimated from the positions."""


@dataclass(frozen=True, eq=False)
class IdentifyResult:
    """What :func:`identify` found and wrote."""

    fit: Any
    """The model and its errors (:class:`fpt_controller.identify.Fit`)."""
    experiments: list
    """The :class:`Experiment` records, the held-back one last."""
    probe: Any
    """The probe's linear model (:class:`fpt_controller.identify.Probe`)."""
    design: Any
    """The experiments' design (:class:`fpt_controller.identify.ExcitationDesign`)."""
    scenario: Any
    """The written scenario (:class:`cosim.scenario.Scenario`)."""
    files: dict
    """Role -> path of every file written."""
    wall_time: float
    """Seconds spent."""
    nominal: dict
    """The written nominal: amplitude, period, the force share it needs."""
    sizing: Any = None
    """How the horizon, re-planning and iteration budget were chosen (:class:`Sizing`)."""


def parse_u_range(text: str) -> tuple[float, float]:
    """``"LO,HI"`` as floats, ``LO < HI``, both finite; else a UserError."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise UserError(f"--u-range {text!r} is not LO,HI (two numbers, e.g. "
                        "--u-range=-5,5)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise UserError(f"--u-range {text!r} must be two finite numbers with LO < HI")
    return lo, hi


def _u_range_text(u_range) -> str:
    return f"--u-range={u_range[0]:.4g},{u_range[1]:.4g}"


def _run_experiment(plant, u: np.ndarray, dt: float, measured: dict):
    """Reset the plant and drive it with ``u``: a Record of what it outputs."""
    from fpt_controller.identify import Record

    n = u.size
    plant.reset(0.0)
    x = np.empty(n + 1)
    v = np.empty(n + 1)
    a = np.full(n, np.nan)
    x[0], v[0], _ = plant.outputs()
    for k in range(n):
        plant.set_input(float(u[k]))
        if measured["a"]:
            a[k] = plant.read_outputs()[2]       # right after u_k is set
        plant.step(k * dt, dt)
        x[k + 1], v[k + 1], _ = plant.outputs()
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
        raise UserError("the plant's position became non-finite during an experiment; "
                        "narrow --u-range")
    return Record(x, u, v if measured["v"] else None, a if measured["a"] else None)


def _velocity(rec, dt: float) -> np.ndarray:
    from fpt_controller.identify import choose_width, differentiate

    if rec.v is not None:
        return rec.v
    return differentiate(rec.x, dt, max(2, choose_width([rec.x], dt) // 2))[0]


def record(fmu: str | Path, mapping: Mapping[str, str], *, u_range: tuple[float, float],
           duration: float = 20.0, seed: int = 0, parameters: Mapping[str, Any] | None = None,
           interface: str = "auto", dt: float = 1e-3, levels=LEVELS, isolate: bool = False):
    """The probe and ``len(levels)`` experiments of ``duration / len(levels)``
    s each (plus the settling time) on the FMU (in a child process with
    ``isolate``, as ``run --isolate``); returns the experiments, the probe, the
    design and the FMU's description (``fmu_info`` plus units)."""
    from fpt_controller.identify import (IdentificationError, design_excitation, excitation,
                                         fit_probe)

    from .plants import FMUPlant

    path = Path(fmu)
    if not path.is_file():
        raise UserError(f"plant FMU {str(path)!r} does not exist")
    if not duration > 0:
        raise UserError(f"--duration must be > 0 s, got {duration!r}")
    n = int(round(duration / len(levels) / dt))
    if n < 200:
        raise UserError(f"--duration {duration:g} s gives {n} steps per experiment; give at least "
                        f"{200 * len(levels) * dt:g} s")
    if isolate:
        from .plants.isolated import IsolatedPlant

        plant = IsolatedPlant(path, mapping, parameters, interface=interface)
    else:
        plant = FMUPlant(path, mapping, parameters, interface=interface)
    try:
        bound = plant.fmu_info["mapping"]
        measured = {"v": "v" in bound, "a": "a" in bound}
        n_probe = int(round(PROBE_DURATION / dt))
        u_probe = excitation(n_probe, dt, *u_range, seed=seed * 1000 + 999, f_lo=PROBE_BAND[0],
                             f_hi=PROBE_BAND[1], hold=PROBE_HOLD)
        probe_rec = _run_experiment(plant, u_probe, dt, measured)
        probe = fit_probe(probe_rec, dt)
        v_start = float(_velocity(probe_rec, dt)[0])
        try:
            design = design_excitation(probe, u_range, float(probe_rec.x[0]), v_start, dt)
        except IdentificationError as exc:
            raise RangeRefusal(str(exc), exc.u_range) from None
        settle = int(math.ceil(design.settle / dt))
        out = []
        for i, level in enumerate(levels):
            s = seed * 1000 + i
            u = excitation(settle + n, dt, *u_range, seed=s, level=level, f_lo=design.f_lo,
                           f_hi=design.f_hi, hold=design.hold)
            rec = _run_experiment(plant, u, dt, measured)
            out.append(Experiment(rec, settle, s, level, _velocity(rec, dt)))
        info = dict(plant.fmu_info)
    finally:
        plant.close()
    return out, probe, design, info


class RangeRefusal(UserError):
    """A refusal that names the force range that would do (``u_range``; None:
    none known), as ``--u-range=LO,HI`` at the end of its message."""

    def __init__(self, message: str, u_range=None):
        self.u_range = None if u_range is None else (float(u_range[0]), float(u_range[1]))
        super().__init__(message if u_range is None else
                         f"{message} ({_u_range_text(self.u_range)})")


def design_scenario(model, fmu_info: dict, mapping: Mapping[str, str], *, u_range, start,
                    x_span, parameters: Mapping[str, Any] | None, interface: str,
                    model_file: Path, out_dir: Path, velocity_measured: bool = True,
                    dt: float = 1e-3, t_end: float = 5.0):
    """A scenario running the controller on the plant with ``model``: a smoothed
    sine centred where the model holds the plant with at most half the force
    range (the position nearest the plant's initial one,
    :func:`fpt_controller.trajectory.hold_position`), joined from the plant's
    initial state ``start = (x0, v0)`` (:func:`~fpt_controller.trajectory.join_trajectory`,
    time constant :data:`JOIN_TIME`); its amplitude a quarter of the fitted
    position range's half-width (``x_span``), reduced until the sine needs at
    most :data:`~fpt_controller.trajectory.FORCE_SHARE` of the force range
    (estimated with the model); horizon settings scaled to it (docs/identify.md).
    A UserError, with the ``--u-range`` that would do, when the range cannot
    hold or join the plant."""
    from fpt_controller import required_force, shape_trajectory
    from fpt_controller.trajectory import (FORCE_SHARE, NominalError, hold_force, hold_position,
                                           join_trajectory)

    from .scenario import load_scenario

    lo, hi = u_range
    x0, v0 = start
    G = max(HORIZONS)
    n = int(round(t_end / dt)) + G
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    try:
        centre = hold_position(model, x0, lo, hi)
    except NominalError as exc:
        raise RangeRefusal(f"no nominal for this plant: {exc}", exc.u_range) from None
    held = abs(float(hold_force(model, np.array([centre]))[0]) - mid) / half
    amplitude = 0.25 * 0.5 * (x_span[1] - x_span[0])
    period, smoothing, begin = 2.0, 0.05, 0.1
    for _ in range(60):
        reference = centre + shape_trajectory("sine", n, dt, amplitude=amplitude, period=period,
                                              start=begin, smoothing=smoothing)
        need = required_force(model, reference, dt)
        share = float(np.max(np.abs(need - mid))) / half if need.size else math.inf
        if np.all(np.isfinite(need)) and share <= FORCE_SHARE:
            break
        room, used = FORCE_SHARE - held, share - held
        amplitude *= min(0.5, 0.9 * room / used) if room > 0 and used > 0 else 0.5
    else:
        raise UserError("no sine nominal found that the identified model can follow within "
                        f"{FORCE_SHARE:.0%} of the force range [{lo:g}, {hi:g}]; widen --u-range")
    try:
        join_trajectory(model, reference, dt, x0, v0, lo, hi, time_constant=JOIN_TIME)
    except NominalError as exc:
        raise RangeRefusal(f"no nominal for this plant: {exc}", exc.u_range) from None
    sets = {
        "plant.fmu": str(Path(fmu_info["path"]).resolve()),
        "plant.map": dict(mapping),
        "plant.parameters": dict(parameters or {}),
        "plant.interface": interface,
        "models.approx": str(Path(model_file).resolve()),
        "limits.u_min": float(lo), "limits.u_max": float(hi),
        "nominal.shape": "sine", "nominal.amplitude": float(amplitude),
        "nominal.offset": 0.0, "nominal.offset_from_plant": True, "nominal.hold": True,
        "nominal.join": JOIN_TIME,
        "nominal.period": period, "nominal.start": begin, "nominal.smoothing": smoothing,
        "horizon.solver": SOLVER, "horizon.G": G, "horizon.replan_every": REPLAN_EVERY,
        "horizon.start": "measured",
        "horizon.a_x": float(0.02 * amplitude), "horizon.a_u": float(half),
        "timing.t_end": float(t_end), "timing.dt": float(dt),
        "output.dir": str(Path(out_dir).resolve()),
    }
    if not velocity_measured:
        sets["plant.v0"] = float(v0)
    scenario = load_scenario(None, sets)
    return scenario, {"amplitude": amplitude, "period": period, "force_share": share,
                      "centre": centre, "hold_share": held}


def _fit(exps, dt: float, info: dict, design):
    """The model of the fitting experiments (from their settling time on) and
    the details of the fit; a UserError when none is usable."""
    from fpt_controller.identify import (FORCE_VISIBILITY, IdentificationError, NoForceTerm,
                                         fit_records)

    units = {k: info["units"].get(k, "") for k in ("x", "v", "u")}
    units = {k: u for k, u in units.items() if u} or None
    span = (np.concatenate([e.record.x for e in exps]),
            np.concatenate([e.velocity for e in exps]))
    try:
        return fit_records([e.record.after(e.settle) for e in exps], dt, span=span, units=units,
                           name=f"identified {info.get('model_name', '')}".strip())
    except NoForceTerm as exc:
        if design.force_effect >= FORCE_VISIBILITY * design.free_motion:
            raise UserError(
                f"{exc}: yet the force reaches {design.force_effect:.3g} in acceleration against "
                f"a free motion of {design.free_motion:.3g}, so the plant may not be second order "
                "in the mapped position with an acceleration affine in the force (a position the "
                "force moves directly or through its velocity; check --map x= and u=)") from None
        raise UserError(f"{exc} (--u-range)") from None
    except IdentificationError as exc:
        raise UserError(str(exc)) from None
    except ValueError as exc:       # e.g. experiments shorter than the test function
        raise UserError(f"the experiments give no model: {exc}; try a longer --duration") \
            from None


def _validate(model, details: dict, val, dt: float):
    """Equation NRMSE on the fitted rows and on the held-back experiment's, the
    free run's position NRMSE on the held-back experiment (after its settling
    time), the free run's positions and its initial velocity (measured, or
    the one that fits the first positions best)."""
    from fpt_controller.identify import free_run, initial_velocity, nrmse, record_rows
    from fpt_controller.models import TERMS

    y, theta = details["rows"]
    coef = details["selection"].coef
    rec = val.record
    yv, thv = record_rows([rec.after(val.settle)], dt, details["width"], TERMS, TERMS, model.eps)
    v0 = float(val.velocity[0])
    if rec.v is None:   # estimated: the start of a record is where the estimate is worst
        v0 = initial_velocity(model, rec.x, rec.u, dt, v0,
                              min(4 * (details["width"] or 1), START_STEPS))
    x_free = free_run(model, float(rec.x[0]), v0, rec.u, dt)
    s = val.settle
    return (nrmse(y, theta @ coef), nrmse(yv, thv @ coef), nrmse(val.record.x[s:], x_free[s:]),
            x_free, v0)


def identify(fmu: str | Path, mapping: Mapping[str, str], *, out: str | Path,
             u_range: tuple[float, float] = DEFAULT_U_RANGE, duration: float = 20.0, seed: int = 0,
             parameters: Mapping[str, Any] | None = None, interface: str = "auto",
             model_out: str | Path | None = None, plot: bool = True, dt: float = 1e-3,
             t_end: float = 5.0, isolate: bool = False, size: bool = True) -> IdentifyResult:
    """Identify the plant FMU and write the model (``model_out``, default
    ``<out stem>_model.toml``), the scenario ``out`` and, with ``plot``, the
    figure ``<out stem>_fit.png``. With ``size`` the scenario's horizon,
    re-planning interval and iteration budget come from trials timed on the
    identified model (:func:`size_realtime`); without, they are
    ``max(HORIZONS)``, :data:`REPLAN_EVERY` and the solver's default."""
    from fpt_controller.identify import Fit

    from .scenario import apply_overrides, scenario_to_toml

    t_start = time.perf_counter()
    out = Path(out)
    stem = out.with_suffix("")
    model_out = Path(model_out) if model_out else stem.parent / (stem.name + "_model.toml")
    exps, probe, design, info = record(fmu, mapping, u_range=u_range, duration=duration, seed=seed,
                                       parameters=parameters, interface=interface, dt=dt,
                                       isolate=isolate)
    model, details = _fit(exps[:-1], dt, info, design)
    e_fit, e_val, e_free, x_free, v_start = _validate(model, details, exps[-1], dt)
    fit = Fit(model, e_fit, e_val, e_free, {"width": details["width"],
                                            "steps": details["selection"].steps})
    if not e_free <= MAX_FREE_RUN_ERROR:
        raise UserError(_poor_fit_message(fit, design, u_range))
    model_out.parent.mkdir(parents=True, exist_ok=True)
    model_out.write_text(model.to_toml(), encoding="utf-8")
    fitted_x = np.concatenate([e.record.x[e.settle:] for e in exps])
    first = exps[0]
    start = (float(first.record.x[0]), v_start)
    scenario, nominal = design_scenario(
        model, info, mapping, u_range=u_range, parameters=parameters, interface=interface,
        start=start,
        x_span=(float(fitted_x.min()), float(fitted_x.max())), model_file=model_out,
        out_dir=stem.parent / (stem.name + "_run"), velocity_measured=first.record.v is not None,
        dt=dt, t_end=t_end)
    sizing = size_realtime(scenario, start) if size else \
        Sizing({}, None, (), "fixed settings, not sized", STEP_SHARE * dt)
    if sizing.settings:
        scenario = apply_overrides(scenario, sizing.settings)
    _write_atomic(out, "# written by fpt-cosim identify: run it with fpt-cosim run --config "
                  f"{out.name}\n" + scenario_to_toml(scenario))
    files = {"model": str(model_out), "scenario": str(out)}
    if plot:
        files["figure"] = str(_plot(exps[-1], model, x_free, stem, info, dt))
    return IdentifyResult(fit, exps, probe, design, scenario, files,
                          time.perf_counter() - t_start, nominal, sizing)


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all, so that a reader finds the
    whole file or none (the cache of ``run --plant``; :func:`cosim.results.write_whole`)."""
    from .results import write_whole

    write_whole(Path(path), lambda f: f.write(text), text=True)


def _poor_fit_message(fit, design, u_range) -> str:
    return (f"no model of the family explains the held-back experiment: its free run misses the "
            f"positions by an NRMSE of {fit.nrmse_x_val:.3g} (at most {MAX_FREE_RUN_ERROR:g}), "
            f"the equation by {fit.nrmse_a_val:.3g}; the plant may not be second order in the "
            "mapped position with an acceleration affine in the force (check --map x= and u=), "
            "or the force range reaches too little against its free motion "
            f"({design.force_effect:.3g} against {design.free_motion:.3g} in acceleration): "
            "try a wider --u-range or a longer --duration")


def _plot(val, model, x_free, stem: Path, info: dict, dt: float) -> Path:
    from fpt_controller.identify import differentiate

    from .plots import plot_identification

    rec = val.record
    a = rec.a if rec.a is not None else differentiate(rec.x, dt)[1][:-1]
    t = dt * np.arange(rec.u.size)
    pred = np.asarray(model.f(rec.x[:-1], val.velocity[:-1], rec.u), dtype=float)
    fig_path = stem.parent / (stem.name + "_fit.png")
    estimated = "" if rec.a is not None else " (acceleration estimated from the positions)"
    title = f"{info.get('model_name', 'plant')}: validation experiment{estimated}"
    plot_identification(t, a, pred, rec.x[:-1], x_free[:-1], fig_path, title=title,
                        units=info["units"])
    return fig_path


def _sizing_line(sizing, s) -> str:
    h = s.horizon
    key = budget_key(h.solver)
    budget = f", {key} = {_budget_of(s)}" if key else ""
    head = f"real time: {h.solver}, G = {h.G}, re-plan every {h.replan_every} steps{budget}"
    c = sizing.chosen if sizing is not None else None
    if c is None:
        return f"{head} ({sizing.note if sizing is not None else 'not sized'})"
    tried = "; ".join(f"G {t.G}: budget {t.budget}, p99 {t.cpu_p99 * 1e3:.3g} ms, nominal "
                      f"{t.nominal_error:.2g}, converged {t.converged:.0%}" for t in sizing.trials)
    return (f"{head}: {sizing.note} ({c.replans} horizons of a {TRIAL_TIME:g} s trial on the "
            f"model, {c.converged:.0%} converged, RMS(x - x_nom) {c.nominal_error:.2g} of its "
            f"range; tried {tried})")


def report(result: IdentifyResult) -> str:
    """A short text report of :func:`identify`'s result."""
    m = result.fit.model
    p, d = result.probe, result.design
    f_n = p.natural_frequency / (2 * math.pi)
    lines = [f"probe: gain {p.b:.4g}, natural frequency {f_n:.4g} Hz, "
             f"damping ratio {p.damping_ratio:.3g}; excitation {d.f_lo:.3g}-{d.f_hi:.3g} Hz, "
             f"steps held {d.hold:.3g} s, fitted from {d.settle:.3g} s on (force reach "
             f"{d.force_effect:.3g} against a free motion of {d.free_motion:.3g})",
             f"model {m.name!r}: xdd = f(x, v) + g(x, v) u"]
    for which, terms in (("f", m.f_terms), ("g", m.g_terms)):
        lines.append(f"  {which}: " + ", ".join(f"{t} {c:.6g}" for t, c in terms.items()))
    lines.append(f"  x_range {m.x_range[0]:.4g} .. {m.x_range[1]:.4g}, "
                 f"v_range {m.v_range[0]:.4g} .. {m.v_range[1]:.4g}")
    f = result.fit
    lines.append(f"NRMSE of xdd: fit {f.nrmse_a_fit:.3g}, validation {f.nrmse_a_val:.3g}; "
                 f"of x in a free run on the validation experiment: {f.nrmse_x_val:.3g}")
    nom = result.nominal
    lines.append(f"nominal: sine of amplitude {nom['amplitude']:.4g}, period {nom['period']:g} s "
                 f"about x = {nom['centre']:.4g} (held with {nom['hold_share']:.0%} of the force "
                 f"range, {nom['force_share']:.0%} with the sine, by the model), joined from the "
                 "plant's initial state")
    lines.append(_sizing_line(result.sizing, result.scenario))
    for k, path in result.files.items():
        lines.append(f"wrote {k}: {path}")
    lines.append(f"({len(result.experiments)} experiments, {result.wall_time:.2f} s)")
    return "\n".join(lines)


# --- real time by construction ----------------------------------------------------------

#: Share of the step that a re-plan step (the horizon solve and the tracker) may
#: take: the 99th percentile of its CPU time in a trial is sized to it.
STEP_SHARE = 0.5
#: Horizon lengths tried (grid points), the longest first; the longest is also
#: the scenario's without sizing.
HORIZONS = (100, 50, 25, 16)
#: Steps per plan, unless the trial's re-plans exceed the step so often that
#: more than :data:`MISS_SHARE` of the steps would miss their deadline.
REPLAN_EVERY = 8
MISS_SHARE = 1e-3
#: Simulated time (s) of a trial, and of the calibration that gives a horizon's
#: CPU time per iteration (with :data:`CALIBRATION_BUDGET` iterations at most).
TRIAL_TIME = 1.0
CALIBRATION_TIME = 0.2
CALIBRATION_BUDGET = 10
#: The iteration budgets tried (a factor of about 1.4 apart; one trial each at
#: most per horizon length).
BUDGETS = (1, 2, 3, 4, 6, 8, 11, 16, 23, 32, 45, 64, 90, 128)
#: The search starts at this many times the budget the calibration allows.
BUDGET_START = 2.0
#: Horizon lengths whose trials follow the nominal within this factor of the
#: best count as equally good (then the one whose horizons converge most often).
ERROR_TIE = 1.1
#: Trials whose horizons converge at least this often are preferred (the plan
#: is then the optimum, not an iterate continued at the next re-plan).
CONVERGED_SHARE = 0.99


@dataclass(frozen=True)
class Trial:
    """The controller of a scenario closed around the identified model (as the
    plant, RK4 at the step) over a part of the run, each step timed."""

    G: int
    """Grid points per horizon."""
    R: int
    """Steps per plan."""
    budget: int
    """The solver's iteration budget (``max_iter``, ``iterations``)."""
    replans: int
    """Horizons planned."""
    cpu_p99: float
    """99th percentile of the re-plan steps' CPU time (s)."""
    wall_p99: float
    """... of their wall time (s; on a busy machine above the CPU time)."""
    per_iteration: float
    """Median over the re-plan steps of CPU time per iteration (s)."""
    over_step: float
    """Share of the re-plan steps whose CPU time exceeded the step dt."""
    converged: float
    """Share of the horizons that converged."""
    iterations_max: int
    """The most iterations a horizon took."""
    nominal_error: float
    """RMS(x - x_nom) / range(x_nom) of the model over the trial (inf: the
    trial failed: a horizon not planned, a force or state not finite)."""


@dataclass(frozen=True)
class Sizing:
    """The horizon, re-planning and iteration budget :func:`size_realtime` chose."""

    settings: dict
    """Scenario key -> value (``horizon.G``, ``horizon.replan_every``, the budget)."""
    chosen: Trial | None
    """The trial of the chosen settings (None: not sized)."""
    trials: tuple
    """The trial of every horizon length tried."""
    note: str
    """Why the settings are what they are (one sentence)."""
    limit: float
    """The CPU time a re-plan step may take (s): :data:`STEP_SHARE` of the step."""


def budget_key(solver: str) -> str:
    """The scenario key of solver ``solver``'s iteration budget (its ``max_iter``
    or ``iterations`` setting); "" for a solver without either."""
    from .scenario import solver_settings

    keys = {st.name: st.key for st in solver_settings(solver)}
    return next((keys[n] for n in ("max_iter", "iterations") if n in keys), "")


def trial_refusal(scenario) -> str:
    """Why the controller of ``scenario`` cannot be timed by :func:`run_trial`
    (no compiled core, a solver without a compiled path), or ""."""
    from fpt_controller import SOLVERS, core

    from .master import make_controller

    why = core.unavailable()
    if why:
        return f"the compiled core is not available ({why})"
    _, problem, tracker = make_controller(scenario)
    return core.compiled_controller_refusal(problem, SOLVERS[scenario.horizon.solver](
        scenario.solver_options()), tracker)


def run_trial(scenario, start, nominal: np.ndarray, seconds: float) -> Trial:
    """The controller of ``scenario`` (its compiled step,
    :class:`fpt_controller.core.CompiledController`, the step the compiled
    master loop calls) closed around its own model, started at ``start = (x0,
    v0)`` on the positions ``nominal`` (at least ``seconds / dt + G`` of them),
    for ``seconds`` of simulated time; each step's CPU and wall time measured."""
    from fpt_controller import SOLVERS
    from fpt_controller.core import CompiledController
    from fpt_controller.layout import code

    from .master import make_controller
    from .plants import ModelPlant

    s, h, dt = scenario, scenario.horizon, scenario.timing.dt
    model, problem, tracker = make_controller(s)
    solver = SOLVERS[h.solver](s.solver_options())
    ctl = CompiledController(problem, solver, tracker, R=h.replan_every,
                             chained=h.start == "chained", warm_shift=h.warm_shift, dt=dt,
                             t0=s.timing.t0)
    plant = ModelPlant(model, *start, max_substep=dt)
    n = int(round(seconds / dt))
    window = np.ascontiguousarray(nominal, dtype=float)
    cpu, wall, iterations, converged = [], [], [], 0
    xs = np.full(n, np.nan)
    wins = {code("status", "converged"), code("status", "floor")}
    x, xd, _ = plant.outputs()
    clock, cpu_clock, out = time.perf_counter, time.thread_time, ctl.out
    failed = False
    for k in range(n):
        w0, c0 = clock(), cpu_clock()
        failed = ctl.tick(k, x, xd, window[k:]) != 0
        c1, w1 = cpu_clock(), clock()
        if failed:
            break
        if out.replanned:
            cpu.append(c1 - c0)
            wall.append(w1 - w0)
            iterations.append(out.solve.iterations)
            converged += out.solve.status in wins
        xs[k] = x
        if not math.isfinite(out.u):
            failed = True
            break
        plant.set_input(out.u)
        plant.step(k * dt, dt)
        x, xd, xdd = plant.outputs()
        if not (math.isfinite(x) and math.isfinite(xd)):
            failed = True
            break
        ctl.commit(xdd)
    cpu_a, its = np.array(cpu), np.maximum(np.array(iterations), 1)
    span = float(np.ptp(window[:n]))
    error = math.inf if failed or not span > 0 else \
        math.sqrt(float(np.mean((xs - window[:n]) ** 2))) / span
    return Trial(G=h.G, R=h.replan_every, budget=_budget_of(s), replans=len(cpu),
                 cpu_p99=_p(cpu_a, 99), wall_p99=_p(np.array(wall), 99),
                 per_iteration=_p(cpu_a / its, 50),
                 over_step=float(np.mean(cpu_a > dt)) if cpu else 0.0,
                 converged=converged / len(cpu) if cpu else 0.0,
                 iterations_max=int(max(iterations, default=0)), nominal_error=error)


def _p(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else 0.0


def _budget_of(s) -> int:
    key = budget_key(s.horizon.solver)
    return int(s.solvers[s.horizon.solver][key.split(".", 1)[1]]) if key else 0


def _fit_budget(scenario, G: int, start, nominal, limit: float) -> Trial:
    """The trial of horizon length ``G`` with the largest iteration budget of
    :data:`BUDGETS` found whose re-plan steps' CPU time stays within ``limit``
    at the 99th percentile, one trial per budget at most: from
    :data:`BUDGET_START` times the budget a calibration's CPU time per
    iteration allows, down the ladder while the budget does not fit, then up
    while it fits and the horizons use it up. (An iteration costs more when its
    line search works harder, and the budget changes which horizons do, so the
    time is neither proportional to the budget nor always growing with it: a
    search from above finds the larger budgets that fit.) Without a budget
    that fits, the trial of the smallest tried."""
    from .scenario import apply_overrides

    key = budget_key(scenario.horizon.solver)
    base = {"horizon.G": G, "horizon.replan_every": min(REPLAN_EVERY, G - 2)}

    def trial(budget: int, seconds: float = TRIAL_TIME) -> Trial:
        return run_trial(apply_overrides(scenario, {**base, key: budget}), start, nominal, seconds)

    per_iteration = trial(CALIBRATION_BUDGET, CALIBRATION_TIME).per_iteration
    allowed = BUDGET_START * limit / per_iteration if per_iteration > 0 else CALIBRATION_BUDGET
    i = max([0] + [j for j, b in enumerate(BUDGETS) if b <= allowed])
    fits, failed = None, len(BUDGETS)
    for _ in BUDGETS:
        last = trial(BUDGETS[i])
        if last.cpu_p99 <= limit:
            fits = last if fits is None or last.budget > fits.budget else fits
            if last.iterations_max < last.budget or i + 1 >= failed:
                break                   # the horizons do not use it up, or the next failed
            i += 1
        else:
            failed = i
            if fits is not None or i == 0:
                break
            i -= 1
    return fits if fits is not None else last


def choose_trial(trials, limit: float) -> tuple[Trial, str]:
    """Of the ``trials`` whose re-plan steps' CPU time stays within ``limit`` (s)
    at the 99th percentile and that ran to their end, those that converged on
    at least :data:`CONVERGED_SHARE` of their horizons if any do, of those
    that follow the nominal within :data:`ERROR_TIE` of the best the one
    whose horizons converge most often (then the longest); without one that
    fits, the fastest. With a sentence saying which it is."""
    fit = [t for t in trials if t.cpu_p99 <= limit and math.isfinite(t.nominal_error)]
    if not fit:
        fastest = min(trials, key=lambda t: t.cpu_p99)
        return fastest, (f"no horizon length fits {limit * 1e3:.3g} ms on this machine: the "
                         f"fastest, p99 {fastest.cpu_p99 * 1e3:.3g} ms with a budget of "
                         f"{fastest.budget}")
    fit = [t for t in fit if t.converged >= CONVERGED_SHARE] or fit
    best = min(t.nominal_error for t in fit)
    chosen = max((t for t in fit if t.nominal_error <= ERROR_TIE * best),
                 key=lambda t: (t.converged, t.G))
    return chosen, (f"the re-plan steps' CPU time p99 {chosen.cpu_p99 * 1e3:.3g} ms within "
                    f"{limit * 1e3:.3g} ms")


def replan_interval(trial: Trial) -> int:
    """:data:`REPLAN_EVERY`, or more where the trial's share of re-plan steps
    beyond the step would make more than :data:`MISS_SHARE` of the steps miss
    (at most ``G - 2``)."""
    return min(max(REPLAN_EVERY, math.ceil(trial.over_step / MISS_SHARE)), trial.G - 2)


def size_realtime(scenario, start, *, share: float = STEP_SHARE,
                  horizons=HORIZONS) -> Sizing:
    """The horizon length, re-planning interval and iteration budget that keep
    the controller of ``scenario`` within ``share`` of the step, from the CPU
    times measured in trials on its own model started at ``start = (x0, v0)``
    (:func:`run_trial`): per horizon length the largest budget that fits
    (:func:`_fit_budget`); of those that fit, the one whose trial follows the
    nominal best (:func:`choose_trial`); the
    re-planning interval :data:`REPLAN_EVERY`, or longer where the trial's
    re-plans exceed the step so often that more than :data:`MISS_SHARE` of the
    steps would. The scenario's own settings stay where there is no trial
    (:func:`trial_refusal`)."""
    from .master import make_nominal

    dt = scenario.timing.dt
    limit = share * dt
    key = budget_key(scenario.horizon.solver)
    why = trial_refusal(scenario) or ("" if key else f"the solver {scenario.horizon.solver!r} "
                                      "has no iteration budget")
    if why:
        return Sizing({}, None, (), f"not sized: {why}", limit)
    n_points = int(round(TRIAL_TIME / dt)) + max(horizons)
    nominal = make_nominal(scenario, max(n_points, scenario.n_steps + max(horizons)),
                           *start).positions
    trials = tuple(_fit_budget(scenario, G, start, nominal, limit) for G in horizons)
    chosen, note = choose_trial(trials, limit)
    settings = {"horizon.G": chosen.G, "horizon.replan_every": replan_interval(chosen), key:
                chosen.budget}
    return Sizing(settings, chosen, trials, note, limit)


# --- run --plant: an identification for the run, cached -----------------------------------

#: The folder of the build cache (:func:`plant_fmu.default_cache_dir`) that keeps
#: the identifications of ``run --plant``, one sub-folder per key.
CACHE_FOLDER = "identified"
#: Identifications at most per run --plant without a force range: the default
#: range, then each time the range the refusal names.
RANGE_TRIES = 4
#: The files of one cached identification.
CACHE_SCENARIO = "ident.toml"
CACHE_KEY = "key.json"


@dataclass(frozen=True)
class Identified:
    """The identified scenario of a plant FMU, from the cache or made now."""

    scenario: Path
    """The scenario file :func:`identify` wrote."""
    cached: bool
    """Found in the cache (else identified now)."""
    u_range: tuple
    """The force range it was identified with (and the scenario's limits)."""
    wall_time: float
    """Seconds spent (reading the cache, or identifying)."""
    note: str = ""
    """How the force range was chosen when none was given ("" when it was)."""


def _outward(u_range, digits: int = 4) -> tuple[float, float]:
    """``u_range`` widened to ``digits`` significant figures (the range a
    refusal names, as the scenario's limits)."""
    def up(v: float) -> float:
        if v == 0.0:
            return 0.0
        scale = 10.0 ** (math.floor(math.log10(abs(v))) - digits + 1)
        return math.ceil(v / scale) * scale
    lo, hi = u_range
    return (0.0 - float(f"{up(-lo):.{digits}g}"), float(f"{up(hi):.{digits}g}") + 0.0)


def _interval(u_range) -> str:
    return f"[{u_range[0]:.4g}, {u_range[1]:.4g}]"


def _refused(exc: RangeRefusal, tried: list, default: bool) -> UserError:
    """The refusal of the last of the force ranges ``tried``, saying which were
    and how to give the one it names to ``run``."""
    ranges = " and ".join(_interval(r) for r in tried)
    which = f"the force range{'s' if len(tried) > 1 else ''} {ranges}" + \
        (" (the default, then the ranges the refusals named)" if default and len(tried) > 1
         else " (the default)" if default else "")
    hint = "" if exc.u_range is None else (
        f"; give it the range named with --set limits.u_min={exc.u_range[0]:.4g} --set "
        f"limits.u_max={exc.u_range[1]:.4g}")
    return UserError(f"no model of the plant identified with {which}: {exc}{hint}")


def identification_key(fmu: str | Path, mapping: Mapping[str, str],
                       parameters: Mapping[str, Any] | None, u_range, *, interface: str = "auto",
                       dt: float = 1e-3) -> dict:
    """What an identification for ``run --plant`` depends on: the FMU's sha256,
    the map, the parameters, the force range asked for (None: the default
    resolution), the interface, the step and the package's version."""
    import hashlib
    from importlib import metadata

    digest = hashlib.sha256()
    with open(fmu, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    try:
        version = metadata.version("fpt-cosim")
    except metadata.PackageNotFoundError:      # pragma: no cover - a source tree
        version = ""
    return {"fmu_sha256": digest.hexdigest(), "map": dict(sorted(mapping.items())),
            "parameters": {k: parameters[k] for k in sorted(parameters or {})},
            "u_range": None if u_range is None else [float(u_range[0]), float(u_range[1])],
            "interface": interface, "dt": float(dt), "version": version}


def identified(fmu: str | Path, mapping: Mapping[str, str], *,
               parameters: Mapping[str, Any] | None = None, u_range=None,
               interface: str = "auto", dt: float = 1e-3, isolate: bool = False,
               cache_dir: str | Path | None = None) -> Identified:
    """The scenario :func:`identify` writes for the FMU, from the cache
    (``<cache_dir>/identified/<key>/``, ``cache_dir`` default
    :func:`plant_fmu.default_cache_dir`) when it holds one for the same
    :func:`identification_key`, else identified now and cached. Without a
    force range, :data:`DEFAULT_U_RANGE`, then (up to :data:`RANGE_TRIES`
    identifications in all) each time the range a refusal names
    (:class:`RangeRefusal`: the probe's, the hold's or the join's), widened to
    4 significant figures; a UserError naming the ranges tried when the last
    is refused too, or when the range given is."""
    import hashlib
    import json

    from plant_fmu import default_cache_dir

    t0 = time.perf_counter()
    key = identification_key(fmu, mapping, parameters, u_range, interface=interface, dt=dt)
    text = json.dumps(key, sort_keys=True)
    folder = Path(cache_dir or default_cache_dir()) / CACHE_FOLDER / \
        hashlib.sha256(text.encode()).hexdigest()[:24]
    scenario = folder / CACHE_SCENARIO
    if scenario.is_file():
        from .scenario import load_scenario

        lim = load_scenario(scenario).limits
        return Identified(scenario, True, (lim.u_min, lim.u_max), time.perf_counter() - t0)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot make the identification cache {str(folder)!r}: "
                        f"{exc.strerror or exc} (FPT_COSIM_CACHE names another)") from None
    _write_atomic(folder / CACHE_KEY, json.dumps(key, indent=1, sort_keys=True) + "\n")
    asked = DEFAULT_U_RANGE if u_range is None else tuple(u_range)
    common = dict(out=scenario, parameters=parameters, interface=interface, plot=False, dt=dt,
                  isolate=isolate)
    tried = []
    while True:
        try:
            identify(fmu, mapping, u_range=asked, **common)
            break
        except RangeRefusal as exc:
            tried.append(asked)
            if u_range is not None or exc.u_range is None or len(tried) >= RANGE_TRIES \
                    or _outward(exc.u_range) in tried:
                raise _refused(exc, tried, u_range is None) from None
            asked = _outward(exc.u_range)
    note = "" if not tried else (
        "refused with the default force range " + ", then ".join(_interval(r) for r in tried)
        + f"; identified with {_interval(asked)}, the range the last refusal named")
    return Identified(scenario, False, asked, time.perf_counter() - t0, note)
