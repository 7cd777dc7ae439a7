"""The one-screen summary ``fpt-cosim run`` prints at the end of a run.

Each line states what happened in words a reader can act on: how the
optimiser's horizons ended (a fixed iteration budget is said to be one, not
counted as a failure to converge), the applied against the planned force and
why they differ, and what a deadline miss means in a co-simulation. The
figures come from :func:`cosim.metrics.run_metrics` (the run's ``summary``),
in the plant's units (:func:`cosim.signals.plant_units`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .signals import plant_units

if TYPE_CHECKING:  # pragma: no cover - for the annotations only
    from .master import RunResult

__all__ = ["format_summary", "FORCE_AGREEMENT"]

#: Applied and planned peak force are said to agree when they differ by at most
#: this fraction of the larger one; otherwise the summary gives the reason.
FORCE_AGREEMENT = 0.1


def format_summary(r: "RunResult") -> str:
    """The one-screen summary ``fpt-cosim run`` prints ("n/a" where nothing was
    recorded to compute a figure from)."""
    m, s = r.summary, r.scenario
    dt = s.timing.dt
    units = plant_units(r.fmu.get("units"))
    pos = units["x"]
    rtf = (f"{m['real_time_factor']:.1f}x" if m["n_steps"] and math.isfinite(m["real_time_factor"])
           else "n/a (no step run)")
    lines = [
        f"status              {r.status}: {r.message}",
        f"plant               {r.fmu.get('path') or 'in-process model'}"
        + (f" (FMI {r.fmu.get('fmi_version')})" if r.fmu.get("fmi_version") else ""),
        f"simulated           {m['simulated_time']:.3f} s in {m['n_steps']} steps of "
        f"{1e3 * dt:g} ms, {m['n_horizons']} horizons (G = {s.horizon.G}, re-plan every "
        f"{s.horizon.replan_every})",
        f"{'tracking (' + pos + ')':<20}rms        max",
        f"  x - x_opt     {_num(m['rms_track_err'], '10.3e')} {_num(m['max_track_err'], '10.3e')}",
        f"  x_opt - x_nom {_num(m['rms_plan_err'], '10.3e')} {_num(m['max_plan_err'], '10.3e')}",
        f"  x - x_nom     {_num(m['rms_nominal_err'], '10.3e')} "
        f"{_num(m['max_nominal_err'], '10.3e')}",
        force_line(r),
        *_limits_lines(r),
        *optimiser_lines(r),
        *timing_lines(r),
        f"wall time           {m['wall_time']:.3f} s, real-time factor {rtf} ({r.loop} loop)",
        *_pacing_lines(r),
    ]
    if r.out_dir is not None:
        lines.append(f"results             {r.out_dir}")
    return "\n".join(lines)


def force_line(r: "RunResult") -> str:
    """Peak applied and planned force on one line, with the reason when they differ."""
    m = r.summary
    force = plant_units(r.fmu.get("units"))["u"]
    applied, planned = m["peak_force"], m["peak_planned_u"]
    text = (f"force               peak |u| applied {_num(applied, '.4g')} {force}, planned "
            f"{_num(planned, '.4g')} {force}")
    reason = _force_reason(r, applied, planned)
    return text + (f" ({reason})" if reason else "")


def _force_reason(r: "RunResult", applied: float, planned: float) -> str:
    """Why the applied peak force is not the planned one ("" when they agree)."""
    if not (math.isfinite(applied) and math.isfinite(planned)):
        return ""
    if abs(applied - planned) <= FORCE_AGREEMENT * max(abs(applied), abs(planned)):
        return ""
    if applied < planned and r.summary.get("saturated_steps", 0) > 0:
        return "the tracker clipped the applied force to the limits"
    return ("the tracker's correction: it applies what its model needs to follow the planned "
            "motion from the measured state, not the plan's controls u_j")


def optimiser_lines(r: "RunResult") -> list[str]:
    """How the horizons ended, and the gradient norms and residuals of the plans.

    A solver run without a stopping tolerance (``tol`` unset, as ``fpt`` runs in
    the paper) does its iteration budget on every horizon by design: the line
    says so and how far ||grad Psi|| fell, instead of counting its horizons as
    not converged."""
    m, s = r.summary, r.scenario
    solver = s.horizon.solver
    pos = plant_units(r.fmu.get("units"))["x"]
    head = f"{'optimiser (' + solver + ')':<19} "   # a space also after a long name
    n = m["n_horizons"]
    iterations = np.asarray(r.horizons.get("iterations", ()), dtype=float)[:n]
    iterations = iterations[np.isfinite(iterations)]
    failed = [f"{name} {m[key]}" for name, key in (("diverged", "horizons_diverged"),
                                                   ("singular", "horizons_singular")) if m[key]]
    if _fixed_budget(s) and not m["horizons_converged"]:
        budget = _iterations_text(iterations)
        first = (f"{budget} per horizon (fixed), ||grad Psi|| reduced "
                 f"{_num(m['grad_reduction_median'], '.3g')}-fold (median over {n} horizons)")
    else:
        ended = [f"max_iter {m['horizons_max_iter']}"] if m["horizons_max_iter"] else []
        first = (f"converged {m['horizons_converged']} of {n} horizons"
                 + (f" in median {np.median(iterations):g} iterations (max {iterations.max():g})"
                    if iterations.size else ""))
        failed = ended + failed
    if failed:
        first += "; " + ", ".join(failed)
    second = (f"{'':20}||grad Psi|| horizon 1: {_num(m['grad_norm_first_h1'], '.4g')} -> "
              f"{_num(m['grad_norm_last_h1'], '.4g')}; median "
              f"{_num(m['grad_norm_first_median'], '.4g')} -> "
              f"{_num(m['grad_norm_last_median'], '.4g')}; max |c_j| "
              f"{_num(m['residual_max'], '.3e')} {pos}")
    return [head + first, second]


def _fixed_budget(s) -> bool:
    """Whether the scenario's solver runs its iterations without a stopping rule."""
    try:
        options = s.solver_options()
    except (KeyError, ValueError, TypeError):
        return False
    return hasattr(options, "tol") and options.tol is None


def _iterations_text(iterations: np.ndarray) -> str:
    """``100 iterations`` (every horizon alike) or ``40-100 iterations``."""
    if not iterations.size:
        return "no iterations"
    lo, hi = iterations.min(), iterations.max()
    return f"{hi:g} iterations" if lo == hi else f"{lo:g}-{hi:g} iterations"


def timing_lines(r: "RunResult") -> list[str]:
    """The controller's time per step against dt, and what a deadline miss means here."""
    m, s = r.summary, r.scenario
    dt = s.timing.dt
    misses, steps = m["deadline_misses"], m["n_steps"]
    if s.master.realtime > 0:
        meaning = ("the run is paced to the wall clock, so a miss delays the steps after it "
                   "(the pacing line)")
    else:
        meaning = ("simulated time waits for the controller in a co-simulation, so a miss "
                   "changes no result; on real-time hardware it would be a late force")
    return [
        f"controller time     median {_us(m['controller_time_median'])}, p99 "
        f"{_us(m['controller_time_p99'])}, max {_us(m['controller_time_max'])} per step of "
        f"dt = {1e3 * dt:g} ms",
        f"deadline misses     {misses} of {steps} steps took longer than dt"
        + (f": {meaning}" if misses else ""),
    ]


def _limits_lines(r: "RunResult") -> list[str]:
    """The summary's line on the force limits (none when there are none)."""
    from fpt_controller import SOLVERS

    lim, solver = r.scenario.limits, r.scenario.horizon.solver
    if not any(math.isfinite(v) for v in (lim.u_min, lim.u_max, lim.du_max)):
        return []
    force = plant_units(r.fmu.get("units"))["u"]
    rate = f", rate {lim.du_max:g} {force}/s" if math.isfinite(lim.du_max) else ""
    planned = "" if getattr(SOLVERS.get(solver), "respects_limits", False) else \
        f"; the {solver} plans do not know the limits, only the applied force is clipped"
    return [f"force limits        [{lim.u_min:g}, {lim.u_max:g}] {force}{rate}: clipped in "
            f"{r.summary['saturated_steps']} of {r.summary['n_steps']} steps{planned}"]


def _pacing_lines(r: "RunResult") -> list[str]:
    """The summary's line on the pacing (none when ``master.realtime`` is off)."""
    factor, m = r.scenario.master.realtime, r.summary
    if not factor > 0:
        return []
    return [f"{f'pacing ({factor:g}x)':<20}lateness median {_us(m['lateness_median'])}, p99 "
            f"{_us(m['lateness_p99'])}, max {_us(m['lateness_max'])}; started after their slot "
            f"{m['realtime_misses']} of {m['n_steps']} steps"]


def _us(value: float) -> str:
    """A time in microseconds, or "n/a"."""
    return f"{1e6 * value:.1f} us" if math.isfinite(value) else "n/a"


def _num(value, spec: str) -> str:
    """``value`` formatted by ``spec``; "n/a" (right-aligned as wide) when it is NaN."""
    if isinstance(value, float) and math.isnan(value):
        width = "".join(c for c in spec.split(".")[0] if c.isdigit())
        return "n/a".rjust(int(width) if width else 0)
    return format(value, spec)
