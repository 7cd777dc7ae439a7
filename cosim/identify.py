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
           "parse_u_range", "LEVELS", "PROBE_DURATION", "PROBE_BAND", "MAX_FREE_RUN_ERROR",
           "JOIN_TIME"]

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
            raise UserError(_with_flag(str(exc), exc.u_range)) from None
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


def _with_flag(message: str, u_range) -> str:
    if u_range is None:
        return message
    return f"{message} ({_u_range_text(u_range)})"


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
    G = 100
    n = int(round(t_end / dt)) + G
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    try:
        centre = hold_position(model, x0, lo, hi)
    except NominalError as exc:
        raise UserError(_with_flag(f"no nominal for this plant: {exc}", exc.u_range)) from None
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
        raise UserError(_with_flag(f"no nominal for this plant: {exc}", exc.u_range)) from None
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
        "horizon.solver": "newton", "horizon.G": G, "horizon.start": "measured",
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
             u_range: tuple[float, float] = (-1.0, 1.0), duration: float = 20.0, seed: int = 0,
             parameters: Mapping[str, Any] | None = None, interface: str = "auto",
             model_out: str | Path | None = None, plot: bool = True, dt: float = 1e-3,
             t_end: float = 5.0, isolate: bool = False) -> IdentifyResult:
    """Identify the plant FMU and write the model (``model_out``, default
    ``<out stem>_model.toml``), the scenario ``out`` and, with ``plot``, the
    figure ``<out stem>_fit.png``."""
    from fpt_controller.identify import Fit

    from .scenario import scenario_to_toml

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
    scenario, nominal = design_scenario(
        model, info, mapping, u_range=u_range, parameters=parameters, interface=interface,
        start=(float(first.record.x[0]), v_start),
        x_span=(float(fitted_x.min()), float(fitted_x.max())), model_file=model_out,
        out_dir=stem.parent / (stem.name + "_run"), velocity_measured=first.record.v is not None,
        dt=dt, t_end=t_end)
    out.write_text("# written by fpt-cosim identify: run it with fpt-cosim run --config "
                   f"{out.name}\n" + scenario_to_toml(scenario), encoding="utf-8")
    files = {"model": str(model_out), "scenario": str(out)}
    if plot:
        files["figure"] = str(_plot(exps[-1], model, x_free, stem, info, dt))
    return IdentifyResult(fit, exps, probe, design, scenario, files,
                          time.perf_counter() - t_start, nominal)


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
    for k, path in result.files.items():
        lines.append(f"wrote {k}: {path}")
    lines.append(f"({len(result.experiments)} experiments, {result.wall_time:.2f} s)")
    return "\n".join(lines)
