"""``fpt-cosim identify``: experiments on a plant FMU, a model of the family
fitted to them (:mod:`fpt_controller.identify`), and a scenario that runs the
controller on the plant with that model (docs/identify.md).

:func:`record` runs the experiments: each starts from the FMU's initial state
(reset, with the start values given), is driven by its own excitation
(another seed, another amplitude level within the force range) and records
``x``, ``v``, ``a`` (the FMU's outputs where mapped, else Savitzky-Golay
derivatives of ``x``).  :func:`identify` fits on all experiments but the last,
validates on the last, and writes the model TOML, a complete scenario and a
figure of the fit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import UserError

__all__ = ["Experiment", "IdentifyResult", "record", "identify", "design_scenario",
           "parse_u_range", "LEVELS"]

#: Amplitude levels of the experiments' excitations (fractions of the force
#: range's half-width); the last experiment is held back for validation.
LEVELS = (1.0, 0.5, 0.8, 0.65)
#: The force a written scenario's nominal may need, as a fraction of the
#: force range (the rest is left to the tracker's feedback).
FORCE_SHARE = 0.55


@dataclass
class Experiment:
    """One recorded experiment: ``u[k]`` held over step ``k``; ``x``, ``v``,
    ``a`` at the start of step ``k`` (``a[k]`` the response to ``u[k]``), all of
    length ``n``; ``x_end``/``v_end`` the state after the last step."""

    t: np.ndarray
    u: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    seed: int
    level: float
    measured: dict = field(default_factory=dict)


@dataclass
class IdentifyResult:
    """What :func:`identify` found and wrote."""

    fit: Any                      # fpt_controller.identify.Fit
    experiments: list
    scenario: Any                 # cosim.scenario.Scenario
    files: dict
    wall_time: float
    nominal: dict


def parse_u_range(text: str) -> tuple[float, float]:
    """``"LO,HI"`` as floats, ``LO < HI``, both finite; else a UserError."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise UserError(f"--u-range {text!r} is not LO,HI (two numbers, e.g. --u-range=-5,5)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise UserError(f"--u-range {text!r} must be two finite numbers with LO < HI")
    return lo, hi


def record(fmu: str | Path, mapping: Mapping[str, str], *, u_range: tuple[float, float],
           duration: float = 20.0, seed: int = 0, parameters: Mapping[str, Any] | None = None,
           interface: str = "auto", dt: float = 1e-3, levels=LEVELS) -> tuple[list, dict]:
    """Run ``len(levels)`` experiments of ``duration / len(levels)`` s each on the
    FMU; returns the experiments and the FMU's description (``fmu_info`` plus units)."""
    from fpt_controller.identify import differentiate, excitation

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
    plant = FMUPlant(path, mapping, parameters, interface=interface)
    try:
        measured = {"v": "v" in plant.roles, "a": "a" in plant.roles}
        out = []
        for i, level in enumerate(levels):
            u = excitation(n, dt, *u_range, seed=seed * 1000 + i, level=level)
            plant.reset(0.0)
            x = np.empty(n + 1)
            v = np.empty(n + 1)
            a = np.full(n, np.nan)
            x[0], v[0], _ = plant.outputs()
            for k in range(n):
                plant.set_input(float(u[k]))
                plant.step(k * dt, dt)
                x[k + 1], v[k + 1], a[k] = plant.outputs()
            if not np.all(np.isfinite(x)):
                raise UserError("the plant's position became non-finite during an experiment; "
                                "narrow --u-range")
            if not (measured["v"] and measured["a"]):
                vs, as_ = differentiate(x, dt)
                if not measured["v"]:
                    v = vs
                if not measured["a"]:
                    a = as_[:-1]
            out.append(Experiment(dt * np.arange(n), u, x[:-1], v[:-1], a, seed * 1000 + i, level,
                                  dict(measured)))
        info = dict(plant.fmu_info)
    finally:
        plant.close()
    return out, info


def _fit_data(exps, dt):
    """Samples for the regression: with estimated derivatives, positions and
    forces through the differentiation's window too (fpt_controller.identify)."""
    from fpt_controller.identify import smooth

    cols = {k: [] for k in ("x", "v", "a", "u")}
    for e in exps:
        x, u = e.x, e.u
        if not all(e.measured.values()):
            x, u = smooth(e.x, dt), smooth(e.u, dt)
        for k, s in (("x", x), ("v", e.v), ("a", e.a), ("u", u)):
            cols[k].append(s)
    return {k: np.concatenate(v) for k, v in cols.items()}


def design_scenario(model, fmu_info: dict, mapping: Mapping[str, str], *, u_range, x_span,
                    parameters: Mapping[str, Any] | None, interface: str, model_file: Path,
                    out_dir: Path, dt: float = 1e-3, t_end: float = 5.0):
    """A scenario running the controller on the plant with ``model``: a smoothed
    sine about the plant's initial position, its amplitude a quarter of the
    identified position range's half-width, halved until the nominal needs at
    most :data:`FORCE_SHARE` of the force range (estimated with the model), and
    horizon settings scaled to it (docs/identify.md)."""
    from fpt_controller import required_force, shape_trajectory

    from .scenario import load_scenario

    lo, hi = u_range
    x0, x_lo, x_hi = x_span
    amplitude = 0.25 * 0.5 * (x_hi - x_lo)
    period, smoothing, start = 2.0, 0.05, 0.1
    n = int(round(t_end / dt)) + 3
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    for _ in range(12):
        xs = x0 + shape_trajectory("sine", n, dt, amplitude=amplitude, period=period, start=start,
                                   smoothing=smoothing)
        need = required_force(model, xs, dt)
        share = float(np.max(np.abs(need - centre))) / half if need.size else math.inf
        if np.all(np.isfinite(need)) and share <= FORCE_SHARE:
            break
        amplitude *= 0.5
    else:
        raise UserError("no sine nominal found that the identified model can follow within "
                        f"{FORCE_SHARE:.0%} of the force range [{lo:g}, {hi:g}]; widen --u-range")
    G = 100
    sets = {
        "plant.fmu": str(Path(fmu_info["path"]).resolve()),
        "plant.map": dict(mapping),
        "plant.parameters": dict(parameters or {}),
        "plant.interface": interface,
        "models.approx": str(Path(model_file).resolve()),
        "limits.u_min": float(lo), "limits.u_max": float(hi),
        "nominal.shape": "sine", "nominal.amplitude": float(amplitude),
        "nominal.offset": 0.0, "nominal.offset_from_plant": True,
        "nominal.period": period, "nominal.start": start, "nominal.smoothing": smoothing,
        "horizon.solver": "newton", "horizon.G": G, "horizon.start": "measured",
        "horizon.a_x": float(0.02 * amplitude), "horizon.a_u": float(half),
        "timing.t_end": float(t_end), "timing.dt": float(dt),
        "output.dir": str(Path(out_dir).resolve()),
    }
    scenario = load_scenario(None, sets)
    return scenario, {"amplitude": amplitude, "period": period, "force_share": share}


def identify(fmu: str | Path, mapping: Mapping[str, str], *, out: str | Path,
             u_range: tuple[float, float] = (-1.0, 1.0), duration: float = 20.0, seed: int = 0,
             parameters: Mapping[str, Any] | None = None, interface: str = "auto",
             model_out: str | Path | None = None, plot: bool = True, dt: float = 1e-3,
             t_end: float = 5.0) -> IdentifyResult:
    """Identify the plant FMU and write the model (``model_out``, default
    ``<out stem>_model.toml``), the scenario ``out`` and, with ``plot``, the
    figure ``<out stem>_fit.png``."""
    from fpt_controller.identify import IdentificationError, Fit, fit_affine, free_run, nrmse

    from .scenario import scenario_to_toml

    t_start = time.perf_counter()
    out = Path(out)
    stem = out.with_suffix("")
    model_out = Path(model_out) if model_out else stem.parent / (stem.name + "_model.toml")
    exps, info = record(fmu, mapping, u_range=u_range, duration=duration, seed=seed,
                        parameters=parameters, interface=interface, dt=dt)
    fit_exps, val_exps = exps[:-1], exps[-1:]
    data = _fit_data(fit_exps, dt)
    units = {"x": info["units"].get("x", ""), "v": info["units"].get("v", ""),
             "u": info["units"].get("u", "")}
    units = {k: u for k, u in units.items() if u} or None
    try:
        model = fit_affine(data["x"], data["v"], data["a"], data["u"],
                           name=f"identified {info.get('model_name', '')}".strip(), units=units)
    except IdentificationError as exc:
        raise UserError(str(exc)) from None
    ga = np.asarray(model.f_u(data["x"], data["v"], data["u"]), dtype=float)
    acc_rms = math.sqrt(float(np.mean(data["a"] ** 2))) or 1.0
    if float(np.max(np.abs(ga))) * 0.5 * (u_range[1] - u_range[0]) < 1e-3 * acc_rms:
        raise UserError(f"the fitted input gain is too small (|g| <= {np.max(np.abs(ga)):.3g}): "
                        "the force barely acts in these data; check --map u= and --u-range")
    fit_pred = np.asarray(model.f(data["x"], data["v"], data["u"]), dtype=float)
    vdata = _fit_data(val_exps, dt)
    val_pred = np.asarray(model.f(vdata["x"], vdata["v"], vdata["u"]), dtype=float)
    ve = val_exps[0]
    x_free = free_run(model, ve.x[0], ve.v[0], ve.u, dt)[:-1]
    fit = Fit(model, nrmse(data["a"], fit_pred), nrmse(vdata["a"], val_pred), nrmse(ve.x, x_free))
    model_out.parent.mkdir(parents=True, exist_ok=True)
    model_out.write_text(model.to_toml(), encoding="utf-8")
    all_x = np.concatenate([e.x for e in exps])
    scenario, nominal = design_scenario(
        model, info, mapping, u_range=u_range, parameters=parameters, interface=interface,
        x_span=(float(exps[0].x[0]), float(all_x.min()), float(all_x.max())),
        model_file=model_out, out_dir=stem.parent / (stem.name + "_run"), dt=dt, t_end=t_end)
    out.write_text("# written by fpt-cosim identify: run it with fpt-cosim run --config "
                   f"{out.name}\n" + scenario_to_toml(scenario), encoding="utf-8")
    files = {"model": str(model_out), "scenario": str(out)}
    if plot:
        from .plots import plot_identification

        fig_path = stem.parent / (stem.name + "_fit.png")
        plot_identification(ve.t, ve.a, val_pred, ve.x, x_free, fig_path,
                            title=f"{info.get('model_name', 'plant')}: validation experiment",
                            units=info["units"])
        files["figure"] = str(fig_path)
    return IdentifyResult(fit, exps, scenario, files, time.perf_counter() - t_start, nominal)


def report(result: IdentifyResult) -> str:
    """A short text report of :func:`identify`'s result."""
    m = result.fit.model
    lines = [f"model {m.name!r}: xdd = f(x, v) + g(x, v) u"]
    for which, terms in (("f", m.f_terms), ("g", m.g_terms)):
        lines.append(f"  {which}: " + ", ".join(f"{t} {c:.6g}" for t, c in terms.items()))
    lines.append(f"  x_range {m.x_range[0]:.4g} .. {m.x_range[1]:.4g}, "
                 f"v_range {m.v_range[0]:.4g} .. {m.v_range[1]:.4g}")
    f = result.fit
    lines.append(f"NRMSE of xdd: fit {f.nrmse_a_fit:.3g}, validation {f.nrmse_a_val:.3g}; "
                 f"of x in a free run on the validation experiment: {f.nrmse_x_val:.3g}")
    nom = result.nominal
    lines.append(f"nominal: sine of amplitude {nom['amplitude']:.4g}, period {nom['period']:g} s "
                 f"(needs {nom['force_share']:.0%} of the force range by the model)")
    for k, p in result.files.items():
        lines.append(f"wrote {k}: {p}")
    lines.append(f"({len(result.experiments)} experiments, {result.wall_time:.2f} s)")
    return "\n".join(lines)
