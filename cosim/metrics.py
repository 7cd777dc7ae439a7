"""Every metric of a run, computed in one place (:func:`run_metrics`).

The run.json ``summary``, the console summary of ``fpt-cosim run``, the sweeps'
``summary.csv``, the claims' verdicts and the reproduction report all read the
dict :func:`run_metrics` returns; :data:`METRICS` lists its keys with unit and
definition (in the order of the dict).

The NaN rule, the same for every metric:

* **Closed-loop signals** (the errors ``*_track_err``, ``*_plan_err``,
  ``*_nominal_err``, ``peak_force`` and ``rms_force``) are over the recorded steps; a
  non-finite sample (a diverged run) counts as infinitely large, so it makes
  their max and RMS ``inf``.
* **Statistics of diagnostics** (||grad Psi||, residuals, eigenvalues, planned
  controls and multipliers, roughness, solve and controller times) ignore the
  non-finite entries; they are NaN when no finite entry is left.
* **Nothing recorded** (no step, no horizon) gives NaN, except for counts,
  which are 0. Single recorded values (``grad_norm_*_h1``, ``t_end``) are as
  recorded.

The helpers :func:`abs_error`, :func:`peak`, :func:`rms` and
:func:`finite_stat` apply the rule; claims that need the same quantities over a
part of a run (after the tracker's switch-on, the second half) use them.

The same rule holds for the other quantities computed here: the cost of eq.
(10a) along a run or over a plan (:func:`closed_loop_cost`, :func:`plan_cost`;
a non-finite term makes it ``inf``, nothing recorded NaN) and the summary of a
run's comparison with the exact solution of its horizons
(:func:`comparison_metrics`, :data:`COMPARISON_METRICS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from fpt_controller.layout import STATUSES as _STATUSES

__all__ = ["Metric", "METRICS", "UNITS", "run_metrics", "column", "abs_error", "peak", "rms",
           "finite_stat", "roughness", "executed", "COST_WEIGHTS", "horizon_cost",
           "closed_loop_cost", "plan_cost", "relative_difference", "COMPARISON_METRICS",
           "comparison_metrics"]


@dataclass(frozen=True)
class Metric:
    """One key of :func:`run_metrics`: its unit ("" for a pure number) and definition."""

    name: str
    unit: str
    definition: str


_ROUGH = "roughness RMS(diff s) / RMS(s - mean s) of "
_EXEC = " (the executed part, first replan_every entries, of each plan in time order)"

#: The metrics of a run, in the order :func:`run_metrics` returns them.
METRICS: tuple[Metric, ...] = (
    Metric("rms_track_err", "m", "RMS of x - x_opt over the recorded steps"),
    Metric("max_track_err", "m", "max |x - x_opt|"),
    Metric("rms_plan_err", "m", "RMS of x_opt - x_nom"),
    Metric("max_plan_err", "m", "max |x_opt - x_nom|"),
    Metric("rms_nominal_err", "m", "RMS of x - x_nom"),
    Metric("max_nominal_err", "m", "max |x - x_nom|"),
    Metric("peak_force", "N", "max |u| of the applied force"),
    Metric("rms_force", "N", "RMS of the applied force u"),
    Metric("peak_planned_u", "N", "max |u_j| over every planned control"),
    Metric("peak_lambda", "", "max |lambda_j| over every plan's multipliers"),
    Metric("saturated_steps", "", "number of steps whose force was clipped to the force limits"),
    Metric("roughness_force", "", _ROUGH + "the applied force u"),
    Metric("roughness_u_plan", "", _ROUGH + "the planned controls" + _EXEC),
    Metric("roughness_lambda_plan", "", _ROUGH + "the planned multipliers" + _EXEC),
    Metric("grad_norm_first_h1", "", "||grad Psi|| at iteration 0 of the first horizon"),
    Metric("grad_norm_last_h1", "", "||grad Psi|| at the last iteration of the first horizon"),
    Metric("grad_norm_first_median", "", "median over horizons of ||grad Psi|| at iteration 0"),
    Metric("grad_norm_last_median", "", "median over horizons of the final ||grad Psi||"),
    Metric("grad_first_max", "", "largest ||grad Psi|| at iteration 0 of any horizon"),
    Metric("grad_last_max", "", "largest final ||grad Psi|| of any horizon"),
    Metric("grad_ratio_median", "",
           "median over horizons of ||grad Psi||_end / ||grad Psi||_0 (horizons with "
           "||grad Psi||_0 > 0)"),
    Metric("grad_reduction_median", "",
           "median over horizons of ||grad Psi||_0 / ||grad Psi||_end (horizons with "
           "||grad Psi||_end > 0)"),
    Metric("residual_max", "m", "max |c_j| of the plans' dynamics residuals"),
    Metric("eig_min_min", "", "smallest eigenvalue of J^T J of any horizon"),
    Metric("eig_min_median", "", "median over horizons of the smallest eigenvalue of J^T J"),
    Metric("eig_max_max", "", "largest eigenvalue of J^T J of any horizon"),
    Metric("eig_rel_median", "",
           "median over horizons of eig_min / eig_max of J^T J (horizons with eig_max > 0)"),
    Metric("solve_time_median", "s", "median horizon solve time"),
    Metric("solve_time_max", "s", "largest horizon solve time"),
    Metric("controller_time_median", "s", "median controller time per step"),
    Metric("controller_time_p99", "s", "99th percentile of the controller time per step"),
    Metric("controller_time_max", "s", "largest controller time per step"),
    Metric("deadline_misses", "", "number of steps whose controller time exceeded dt"),
    Metric("real_time_factor", "", "simulated_time / wall_time"),
    Metric("lateness_median", "s",
           "median lateness of a step's start against its start time on the wall clock "
           "(master.realtime; NaN when not paced)"),
    Metric("lateness_p99", "s", "99th percentile of the lateness per step"),
    Metric("lateness_max", "s", "largest lateness of a step"),
    Metric("realtime_misses", "",
           "number of steps that started after their slot: later than the start time of the "
           "next step (lateness >= dt / master.realtime)"),
    Metric("wall_time", "s", "wall-clock time of the step loop (setup excluded)"),
    Metric("simulated_time", "s", "n_steps * dt"),
    Metric("t_end", "s", "time of the last recorded step"),
    Metric("dt", "s", "communication step"),
    Metric("n_steps", "", "number of recorded steps"),
    Metric("n_horizons", "", "number of planned horizons"),
    *(Metric(f"horizons_{s}", "", f"number of horizons with status {s}") for s in _STATUSES),
)

#: Unit of each metric by name.
UNITS: dict[str, str] = {m.name: m.unit for m in METRICS}


# ------------------------------------------------------------------ the NaN rule
def column(table: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    """Column ``name`` of ``table`` as floats (empty when absent)."""
    return np.asarray(table[name], dtype=float) if name in table else np.zeros(0)


def abs_error(a: np.ndarray, b: np.ndarray | float = 0.0) -> np.ndarray:
    """|a - b| with a non-finite entry (a diverged run) counted as infinite."""
    e = np.abs(np.asarray(a, dtype=float) - b)
    e[~np.isfinite(e)] = np.inf
    return e


def peak(e: np.ndarray) -> float:
    """max of ``e`` (from :func:`abs_error`); NaN when empty."""
    return float(np.max(e)) if e.size else math.nan


def rms(e: np.ndarray) -> float:
    """RMS of ``e`` (from :func:`abs_error`): inf if an entry is; NaN when empty."""
    return float(np.sqrt(np.mean(np.square(e)))) if e.size else math.nan


def finite_stat(f: Callable[[np.ndarray], float], a) -> float:
    """``f`` over the finite entries of ``a``; NaN when there is none."""
    a = np.asarray(a, dtype=float).reshape(-1)
    a = a[np.isfinite(a)]
    return float(f(a)) if a.size else math.nan


def roughness(s) -> float:
    """RMS of the step-to-step change over the RMS spread of the finite samples
    of ``s`` (0 for a constant signal, sqrt(2) for white noise); NaN for fewer
    than three."""
    s = np.asarray(s, dtype=float)
    s = s[np.isfinite(s)]
    if s.size < 3:
        return math.nan
    spread = float(np.sqrt(np.mean(np.square(s - s.mean()))))
    if spread == 0.0:
        return 0.0
    return float(np.sqrt(np.mean(np.square(np.diff(s))))) / spread


def executed(plans, replan_every: int | None) -> np.ndarray:
    """The executed part (first ``replan_every`` entries, all when None) of each
    planned horizon (rows of ``plans``), concatenated in time order."""
    arr = np.asarray(plans, dtype=float)
    if arr.ndim != 2 or arr.size == 0:
        return np.zeros(0)
    r = arr.shape[1] if replan_every is None else max(1, min(int(replan_every), arr.shape[1]))
    return arr[:, :r].reshape(-1)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den where den > 0, else NaN."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / den, np.nan)


def _max_abs(a) -> float:
    return finite_stat(lambda v: np.max(np.abs(v)), a)


# ------------------------------------------------------------------ the metrics
def run_metrics(steps: Mapping[str, np.ndarray], horizons: Mapping[str, np.ndarray],
                detail: Mapping[str, np.ndarray], *, dt: float, wall_time: float = math.nan,
                replan_every: int | None = None, realtime: float = 0.0) -> dict:
    """Every metric of :data:`METRICS` of one run (NaN rule: module docstring).

    ``steps`` and ``horizons`` are the columns of steps.csv and horizons.csv
    (:class:`cosim.results.Recorder` or :func:`cosim.results.load_run`),
    ``detail`` the arrays of horizons_detail.npz; ``dt`` the communication
    step (s), ``wall_time`` the run's wall-clock time (s), ``replan_every`` the
    steps executed per plan (for the roughness of the planned signals),
    ``realtime`` the run's ``master.realtime`` (0: not paced; the slot of a
    step is dt / realtime of wall-clock time).
    """
    # the samples of a diverging run overflow on squaring: inf, by the NaN rule
    with np.errstate(over="ignore", invalid="ignore"):
        return _run_metrics(steps, horizons, detail, dt, wall_time, replan_every, realtime)


def _run_metrics(steps, horizons, detail, dt, wall_time, replan_every, realtime) -> dict:
    x, x_opt, x_nom = column(steps, "x"), column(steps, "x_opt"), column(steps, "x_nom")
    track, plan, nominal = abs_error(x, x_opt), abs_error(x_opt, x_nom), abs_error(x, x_nom)
    force = column(steps, "u")
    ct = column(steps, "controller_time")
    late = column(steps, "lateness")
    slot = dt / realtime if realtime > 0 else math.inf
    t = column(steps, "time")
    g0, g1 = column(horizons, "grad_norm_first"), column(horizons, "grad_norm_last")
    eig_min, eig_max = column(horizons, "eig_min"), column(horizons, "eig_max")
    solve = column(horizons, "solve_time")
    status = [str(v) for v in horizons.get("status", ())]
    u_plan, lam_plan = detail.get("u", np.zeros((0, 0))), detail.get("lambda_", np.zeros((0, 0)))
    n_steps = int(x.size)
    simulated = n_steps * dt
    m = {
        "rms_track_err": rms(track), "max_track_err": peak(track),
        "rms_plan_err": rms(plan), "max_plan_err": peak(plan),
        "rms_nominal_err": rms(nominal), "max_nominal_err": peak(nominal),
        "peak_force": peak(abs_error(force)),
        "rms_force": rms(abs_error(force)),
        "peak_planned_u": _max_abs(u_plan),
        "peak_lambda": _max_abs(lam_plan),
        "saturated_steps": int(np.sum(column(steps, "saturated") > 0)),
        "roughness_force": roughness(force),
        "roughness_u_plan": roughness(executed(u_plan, replan_every)),
        "roughness_lambda_plan": roughness(executed(lam_plan, replan_every)),
        "grad_norm_first_h1": float(g0[0]) if g0.size else math.nan,
        "grad_norm_last_h1": float(g1[0]) if g1.size else math.nan,
        "grad_norm_first_median": finite_stat(np.median, g0),
        "grad_norm_last_median": finite_stat(np.median, g1),
        "grad_first_max": finite_stat(np.max, g0),
        "grad_last_max": finite_stat(np.max, g1),
        "grad_ratio_median": finite_stat(np.median, _ratio(g1, g0)),
        "grad_reduction_median": finite_stat(np.median, _ratio(g0, g1)),
        "residual_max": finite_stat(np.max, column(horizons, "residual_max")),
        "eig_min_min": finite_stat(np.min, eig_min),
        "eig_min_median": finite_stat(np.median, eig_min),
        "eig_max_max": finite_stat(np.max, eig_max),
        "eig_rel_median": finite_stat(np.median, _ratio(eig_min, eig_max)),
        "solve_time_median": finite_stat(np.median, solve),
        "solve_time_max": finite_stat(np.max, solve),
        "controller_time_median": finite_stat(np.median, ct),
        "controller_time_p99": finite_stat(lambda a: np.percentile(a, 99), ct),
        "controller_time_max": finite_stat(np.max, ct),
        "deadline_misses": int(np.sum(ct > dt)),
        "real_time_factor": simulated / wall_time if wall_time > 0 else math.nan,
        "lateness_median": finite_stat(np.median, late),
        "lateness_p99": finite_stat(lambda a: np.percentile(a, 99), late),
        "lateness_max": finite_stat(np.max, late),
        "realtime_misses": int(np.sum(late >= slot)),
        "wall_time": float(wall_time),
        "simulated_time": simulated,
        "t_end": float(t[-1]) if t.size else math.nan,
        "dt": dt,
        "n_steps": n_steps,
        "n_horizons": len(status),
    }
    for s in _STATUSES:
        m[f"horizons_{s}"] = status.count(s)
    return m


# ------------------------------------------------------------ the cost of eq. (10a)
#: The weights of the cost of eq. (10a) by their scenario names (``horizon.<name>``):
#: A_x (m), alpha_x, A_u (N), alpha_u, B_u.
COST_WEIGHTS = ("a_x", "alpha_x", "a_u", "alpha_u", "b_u")


def horizon_cost(x, x_nom, u, weights: Mapping[str, float]) -> float:
    """The tracking and control terms of eq. (10a),
    ``sum_j |(x^N_j - x_j)/A_x|^alpha_x + B_u sum_j |u_j/A_u|^alpha_u``
    (no multiplier term), with ``weights`` keyed by :data:`COST_WEIGHTS`;
    positions in m, forces in N. A non-finite term (a diverged sample) makes
    it inf; nothing to sum gives NaN."""
    x, x_nom, u = (np.asarray(a, dtype=float) for a in (x, x_nom, u))
    if x.size == 0 and u.size == 0:
        return math.nan
    with np.errstate(over="ignore", invalid="ignore"):
        track = np.abs((x_nom - x) / weights["a_x"]) ** weights["alpha_x"]
        force = np.abs(u / weights["a_u"]) ** weights["alpha_u"]
    if not (np.all(np.isfinite(track)) and np.all(np.isfinite(force))):
        return math.inf
    return float(np.sum(track) + weights["b_u"] * np.sum(force))


def closed_loop_cost(steps: Mapping[str, np.ndarray], weights: Mapping[str, float]) -> float:
    """The horizon cost of eq. (10a) summed along the realised trajectory:
    :func:`horizon_cost` of the recorded x, x_nom and applied u of every step
    (``weights`` may be another run's, so that runs planned with other weights
    compare on one scale). A run that stopped early counts the steps it made."""
    x, x_nom, u = column(steps, "x"), column(steps, "x_nom"), column(steps, "u")
    n = min(x.size, x_nom.size, u.size)
    return horizon_cost(x[:n], x_nom[:n], u[:n], weights)


def plan_cost(x_plan, u_plan, x_nom, weights: Mapping[str, float]) -> float:
    """The cost of eq. (10a) of one plan: :func:`horizon_cost` over its
    positions x_3..x_G against the nominal window (x_1, x_2 are given, not
    planned) and its controls u_1..u_{G-2}."""
    return horizon_cost(np.asarray(x_plan, dtype=float)[2:], np.asarray(x_nom, dtype=float)[2:],
                        u_plan, weights)


def relative_difference(a, b):
    """(a - b) / |b| elementwise (|b| floored at 1e-300, so b = 0 gives a huge
    number rather than a division by zero)."""
    return (np.asarray(a, dtype=float) - b) / np.maximum(np.abs(b), 1e-300)


# ------------------------------------------- the plans against the exact solution
#: The summary of a run's comparison with the exact solution of its horizons
#: (:func:`comparison_metrics`, from the columns of ``exact_comparison.csv``).
COMPARISON_METRICS: tuple[Metric, ...] = (
    Metric("optimality_gap", "",
           "sum |cost_plan - cost_exact| / sum |cost_exact| over the compared horizons (0 when "
           "both are 0, inf when only the exact cost is)"),
    Metric("optimality_gap_propagated", "",
           "sum (cost_propagated - cost_exact) / sum |cost_exact|: the excess cost of the "
           "trajectory the recorded controls give (0 when the exact costs sum to 0)"),
    Metric("plan_distance_median", "m", "median over compared horizons of max |x_plan - x_exact|"),
    Metric("plan_distance_max", "m", "largest max |x_plan - x_exact| of a compared horizon"),
    Metric("residual_plan_max", "m", "max |c_j| of the recorded plans compared"),
    Metric("residual_exact_max", "m", "max |c_j| of the exact solutions"),
    Metric("grad_plan_median", "", "median ||grad Psi|| of the recorded plans compared"),
    Metric("grad_exact_median", "", "median ||grad Psi|| of the exact solutions"),
    Metric("horizons_compared", "", "number of horizons compared"),
    Metric("nlp_horizons", "", "number of compared horizons also solved by the NLP solver"),
    Metric("nlp_cost_rel_diff_max", "",
           "largest |cost_nlp - cost_exact| / |cost_exact| of those horizons"),
    Metric("nlp_plan_distance_max", "m", "largest max |x_plan - x_nlp| of those horizons"),
)


def comparison_metrics(cmp: Mapping[str, np.ndarray]) -> dict[str, float | int]:
    """Every metric of :data:`COMPARISON_METRICS` of the comparison columns
    ``cmp`` (``cost_plan``, ``cost_exact``, ``cost_propagated``,
    ``plan_distance``, ``residual_*``, ``grad_*``, ``cost_nlp``,
    ``plan_distance_nlp``, one entry per compared horizon). The statistics
    ignore non-finite entries (the NaN rule of the diagnostics); the NLP
    columns are NaN on the horizons it did not solve."""
    plan, exact, prop = (column(cmp, c) for c in ("cost_plan", "cost_exact", "cost_propagated"))
    total = float(np.sum(np.abs(exact)))
    if total > 0:
        gap = float(np.sum(np.abs(plan - exact))) / total
        gap_prop = float(np.sum(prop - exact)) / total
    else:
        gap = 0.0 if np.allclose(plan, 0.0) else math.inf
        gap_prop = 0.0
    nlp = column(cmp, "cost_nlp")
    solved = np.isfinite(nlp)
    return {
        "optimality_gap": gap, "optimality_gap_propagated": gap_prop,
        "plan_distance_median": finite_stat(np.median, column(cmp, "plan_distance")),
        "plan_distance_max": finite_stat(np.max, column(cmp, "plan_distance")),
        "residual_plan_max": finite_stat(np.max, column(cmp, "residual_plan")),
        "residual_exact_max": finite_stat(np.max, column(cmp, "residual_exact")),
        "grad_plan_median": finite_stat(np.median, column(cmp, "grad_plan")),
        "grad_exact_median": finite_stat(np.median, column(cmp, "grad_exact")),
        "horizons_compared": int(exact.size),
        "nlp_horizons": int(np.sum(solved)),
        "nlp_cost_rel_diff_max": finite_stat(
            np.max, np.abs(relative_difference(nlp[solved], exact[solved]))),
        "nlp_plan_distance_max": finite_stat(np.max,
                                             column(cmp, "plan_distance_nlp")[solved]),
    }
