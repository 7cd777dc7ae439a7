"""The paper's claims as data, each with a verdict computed from run folders.

Every claim of the paper (``docs/method.md``, "The paper's claims") is a :class:`Claim`:
the paper's statement, the run(s) it reads, the metrics it measures, a criterion
stated in words, and a ``judge`` function that turns run folders into a
:class:`Verdict` (``holds`` / ``partly`` / ``does not hold`` plus the measured
values).  Nothing here is written by hand: a verdict is only ever computed from
``steps.csv``, ``horizons.csv``, ``horizons_detail.npz`` and ``run.json`` of the
run folders passed in.

The runs a claim reads are named by case keys (:data:`CASE_SLOW`,
:data:`CASE_FAST`, :data:`CASE_OFF`); :func:`judge_all` takes a mapping from case
key to run folder (or already loaded :class:`RunView`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..metrics import abs_error, column, comparison_metrics, peak, rms
from ..scenario import PAPER_SCENARIO
from .exact import read_comparison
# the run folders' views live in .runs; the names stay importable from here
from .runs import RunView, case_metrics, open_run, scenario_setting

__all__ = [
    "CASE_SLOW",
    "CASE_FAST",
    "CASE_OFF",
    "CASE_WELLPOSED",
    "CASE_WELLPOSED_OFF",
    "WELLPOSED_CLAIMS",
    "wellposed_runs",
    "required_force_of",
    "HOLDS",
    "PARTLY",
    "DOES_NOT_HOLD",
    "NOT_JUDGED",
    "THRESHOLDS",
    "Claim",
    "Verdict",
    "RunView",
    "scenario_setting",
    "open_run",
    "case_metrics",
    "CLAIMS",
    "judge_all",
]

#: Case keys: the paper's three runs.
CASE_SLOW = "aopt_1e-5"          # A_opt = -1e-5, Fig. 2
CASE_FAST = "aopt_1e-2"          # A_opt = -1e-2, Figs. 3, 5, 6, 7
CASE_OFF = "aopt_1e-2_noadapt"   # A_opt = -1e-2, adaptivity off, Fig. 4
#: Case keys of the well-posed variant: the chosen run and the same without adaptivity.
#: The claims about adaptivity and overloads are judged on them as well, by passing
#: them under CASE_FAST / CASE_SLOW / CASE_OFF (:func:`wellposed_runs`).
CASE_WELLPOSED = "wellposed"
CASE_WELLPOSED_OFF = "wellposed_noadapt"

HOLDS = "holds"
PARTLY = "partly"
DOES_NOT_HOLD = "does not hold"
#: Only when the data a claim reads is absent (a run missing, eigenvalues not recorded).
NOT_JUDGED = "not judged"


@dataclass(frozen=True)
class Thresholds:
    """The numbers the criteria compare against (one place, quoted in the report)."""

    #: Fig. 2 "barely reduced": median over horizons of ||grad Psi||_end / ||grad Psi||_0
    #: at or above this (less than a factor 2 reduction).
    barely_reduced_ratio: float = 0.5
    #: Fig. 3 "kept under A_x ... practically": share of steps over A_x allowed for "partly".
    practically_share: float = 0.05
    #: Fig. 3 "from about 15 to about 0.13": median reduction factor for "holds" (the
    #: paper's is 15/0.13 = 115; within a factor ~2) ...
    grad_reduction_holds: float = 50.0
    #: ... and the median final ||grad Psi|| at most this (ten times the paper's 0.13).
    grad_final_holds: float = 1.3
    #: a reduction factor at least this gives "partly" (the iteration clearly works).
    grad_reduction_partly: float = 2.0
    #: "follows" / "approaches": |x - x_opt| within this fraction of A_x.
    follow_fraction_of_ax: float = 0.1
    #: realised accelerations "follow" desired: RMS(xdd - xdd_des) <= this * RMS(xdd_des).
    acc_follow_rel: float = 0.1
    #: deformed "differ": RMS(r - xdd_des) >= this * RMS(xdd - xdd_des).
    deformed_differ_factor: float = 3.0
    #: eigenvalue "is 0": median over horizons of eig_min/eig_max at most this.
    eig_zero_rel: float = 1e-10
    #: "stagnation" (partly): iterations * |A_opt|/2 * eig_min at most this (the
    #: iteration removes less than 0.1 % of the error along that direction per horizon).
    stagnation_progress: float = 1e-3
    #: "fluctuate strongly": roughness RMS(diff s)/RMS(s - mean s) at least this (a
    #: signal below 10 Hz on the 1 ms grid has < 0.07; white noise has 1.41).
    roughness_strong: float = 0.5
    #: planned controls must reach this fraction of A_u to count as fluctuating signals.
    control_floor_of_au: float = 0.01
    #: Fig. 2 against Fig. 3: the median final ||grad Psi|| at A_opt = -1e-5 is at least
    #: this many times the one at A_opt = -1e-2 for "holds" ...
    grad_contrast_holds: float = 10.0
    #: ... and at least this many times for "partly".
    grad_contrast_partly: float = 2.0
    #: "FPT replaces the NLP solve": a plan is feasible when max |c_j| is at most this (m;
    #: 1e-6 m per step is an acceleration error of 1 m/s^2 at dt = 1 ms) ...
    feasible_residual: float = 1e-6
    #: ... and optimal when sum |Psi_plan - Psi_exact| / sum Psi_exact over the compared
    #: horizons is at most this.
    optimality_gap: float = 0.01
    #: "evades dynamical overloads": the peak |u| at most this many times the larger of
    #: A_u and the peak force the nominal needs (fpt_controller.required_force).
    overload_factor: float = 1.5


THRESHOLDS = Thresholds()


# ------------------------------------------------------------------------ metrics
def _after(run: RunView, t_from: float) -> np.ndarray:
    return column(run.steps, "time") >= t_from - 1e-12


def _acc_metrics(run: RunView) -> dict[str, float]:
    sel = _after(run, float(run.setting("tracker.t_on")))
    xdd, des, r, x, x_opt = (column(run.steps, c)[sel]
                             for c in ("xdd", "xdd_des", "r", "x", "x_opt"))
    return {
        "rms_xdd_des": rms(abs_error(des)),
        "rms_xdd_minus_des": rms(abs_error(xdd, des)),
        "rms_r_minus_des": rms(abs_error(r, des)),
        "max_track_err_after_on": peak(abs_error(x, x_opt)),
    }


def _a_x(run: RunView) -> float:
    return float(run.setting("horizon.a_x"))


def required_force_of(run: RunView) -> np.ndarray:
    """The force the controller's model needs to follow the run's nominal
    (:func:`fpt_controller.required_force` of ``x_nom``), N."""
    from fpt_controller import required_force

    from ..master import resolve_model

    x_nom = column(run.steps, "x_nom")
    x_nom = x_nom[np.isfinite(x_nom)]
    model = resolve_model(run.setting("models.approx"), "approx")
    return required_force(model, x_nom, float(run.setting("timing.dt")))


# ------------------------------------------------------------------------- claims
@dataclass(frozen=True)
class Verdict:
    """A claim's computed verdict with the values it was computed from."""

    claim_id: str
    verdict: str
    values: dict[str, float]
    checks: dict[str, bool] = field(default_factory=dict)
    note: str = ""


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and how a reproduction judges it."""

    id: str
    figures: str
    statement: str
    cases: tuple[str, ...]
    metrics: tuple[str, ...]
    #: the criterion in words, formatted from the thresholds ``judge`` compares
    #: against (:meth:`criterion_text`)
    criterion: Callable[[Thresholds], str]
    judge: Callable[[Mapping[str, RunView], Thresholds], Verdict]
    #: a run that did not complete (status other than "ok") caps the verdict at
    #: "partly" -- except for a claim about the run failing to track (Fig. 4)
    needs_complete_run: bool = True

    def criterion_text(self, thresholds: Thresholds = THRESHOLDS) -> str:
        """The criterion with the numbers of ``thresholds``."""
        return self.criterion(thresholds)


def _combine(checks: Mapping[str, bool]) -> str:
    ok = list(checks.values())
    if ok and all(ok):
        return HOLDS
    if any(ok):
        return PARTLY
    return DOES_NOT_HOLD


def _judge_fig2(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    run = runs[CASE_SLOW]
    m = case_metrics(run)
    a_x = _a_x(run)
    checks = {
        "plan far from nominal (max |x_opt - x^N| > A_x)": m["max_plan_err"] > a_x,
        f"grad Psi barely reduced (median end/start >= {th.barely_reduced_ratio:g})":
            bool(m["grad_ratio_median"] >= th.barely_reduced_ratio),
    }
    vals = {k: m[k] for k in ("max_plan_err", "rms_plan_err", "grad_norm_first_h1",
                              "grad_norm_last_h1", "grad_norm_first_median",
                              "grad_norm_last_median", "grad_ratio_median")}
    vals["A_x"] = a_x
    return Verdict("fig2_slow", _combine(checks), vals, checks)


def _judge_fig3_tracking(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    run = runs[CASE_FAST]
    m = case_metrics(run)
    a_x = _a_x(run)
    x, x_opt, x_nom = (column(run.steps, c) for c in ("x", "x_opt", "x_nom"))
    over = np.maximum(abs_error(x_opt, x_nom), abs_error(x, x_nom)) >= a_x
    share = float(np.mean(over)) if over.size else math.nan
    strictly = m["max_plan_err"] < a_x and m["max_nominal_err"] < a_x
    checks = {"max |x_opt - x^N| and max |x - x^N| < A_x": bool(strictly)}
    verdict = HOLDS if strictly else (PARTLY if share <= th.practically_share else DOES_NOT_HOLD)
    vals = {k: m[k] for k in ("max_plan_err", "rms_plan_err", "max_nominal_err", "rms_nominal_err")}
    vals["share_over_A_x"] = share
    vals["A_x"] = a_x
    checks[f"share of steps over A_x <= {th.practically_share:g}"] = bool(share <= th.practically_share)
    return Verdict("fig3_tracking", verdict, vals, checks)


def _judge_fig3_grad(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    m = case_metrics(runs[CASE_FAST])
    red, last = m["grad_reduction_median"], m["grad_norm_last_median"]
    strong = bool(red >= th.grad_reduction_holds and last <= th.grad_final_holds)
    clear = bool(red >= th.grad_reduction_partly)
    verdict = HOLDS if strong else (PARTLY if clear else DOES_NOT_HOLD)
    checks = {
        f"median reduction >= {th.grad_reduction_holds:g} and median end <= {th.grad_final_holds:g}": strong,
        f"median reduction >= {th.grad_reduction_partly:g}": clear,
    }
    vals = {k: m[k] for k in ("grad_norm_first_h1", "grad_norm_last_h1",
                              "grad_norm_first_median", "grad_norm_last_median",
                              "grad_first_max", "grad_reduction_median", "horizons_diverged")}
    return Verdict("fig3_grad", verdict, vals, checks)


def _judge_adaptive_on(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    checks: dict[str, bool] = {}
    vals: dict[str, float] = {}
    for case in (CASE_FAST, CASE_SLOW):
        if case not in runs:
            continue
        run = runs[case]
        a = _acc_metrics(run)
        tol = th.follow_fraction_of_ax * _a_x(run)
        for k, v in a.items():
            vals[f"{k} [{case}]"] = v
        checks[f"{case}: max |x - x_opt| <= {tol:g} m"] = bool(a["max_track_err_after_on"] <= tol)
        checks[f"{case}: RMS(xdd - xdd_des) <= {th.acc_follow_rel:g} RMS(xdd_des)"] = bool(
            a["rms_xdd_minus_des"] <= th.acc_follow_rel * a["rms_xdd_des"])
        checks[f"{case}: RMS(r - xdd_des) >= {th.deformed_differ_factor:g} RMS(xdd - xdd_des)"] = bool(
            a["rms_r_minus_des"] >= th.deformed_differ_factor * a["rms_xdd_minus_des"]
            and a["rms_r_minus_des"] > 0)
    return Verdict("adaptive_on", _combine(checks), vals, checks)


def _judge_adaptive_off(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    run = runs[CASE_OFF]
    m = case_metrics(run)
    tol = th.follow_fraction_of_ax * _a_x(run)
    e = abs_error(column(run.steps, "x"), column(run.steps, "x_opt"))
    t_end = float(run.setting("timing.t_end"))
    t = column(run.steps, "time")
    second_half = e[t[: e.size] >= 0.5 * t_end] if e.size else e
    if second_half.size == 0:  # stopped before half time (diverged): the error is the last seen
        second_half = e[-1:] if e.size else np.array([math.inf])
    vals = {
        "max_track_err": m["max_track_err"],
        "rms_track_err_second_half": rms(second_half),
        "t_last": m["t_end"],
        "run_status": 0.0 if str(run.meta.get("status", "ok")) == "ok" else 1.0,
    }
    if CASE_FAST in runs:
        vals["rms_track_err_adaptive_on"] = case_metrics(runs[CASE_FAST])["rms_track_err"]
    stays_away = bool(vals["rms_track_err_second_half"] > tol)
    departs = bool(vals["max_track_err"] > tol)
    verdict = HOLDS if stays_away else (PARTLY if departs else DOES_NOT_HOLD)
    checks = {f"RMS |x - x_opt| over the second half > {tol:g} m": stays_away,
              f"max |x - x_opt| > {tol:g} m": departs}
    return Verdict("adaptive_off", verdict, vals, checks,
                   note="" if vals["run_status"] == 0.0 else f"run status: {run.meta.get('status')}")


def _judge_eig(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    run = runs[CASE_FAST]
    m = case_metrics(run)
    iters = float(run.setting("fpt.iterations"))
    a_opt = abs(float(run.setting("fpt.a_opt")))
    progress = iters * a_opt / 2.0 * m["eig_min_median"]
    zero = bool(m["eig_rel_median"] <= th.eig_zero_rel)
    stagn = bool(progress <= th.stagnation_progress)
    verdict = HOLDS if zero else (PARTLY if stagn else DOES_NOT_HOLD)
    vals = {k: m[k] for k in ("eig_min_min", "eig_min_median", "eig_max_max", "eig_rel_median")}
    vals["stagnation_progress"] = progress
    checks = {f"median eig_min/eig_max <= {th.eig_zero_rel:g}": zero,
              f"iterations*|A_opt|/2*eig_min <= {th.stagnation_progress:g}": stagn}
    if not math.isfinite(m["eig_rel_median"]):
        return Verdict("eig_min_zero", NOT_JUDGED, vals, checks, "eigenvalues were not recorded")
    return Verdict("eig_min_zero", verdict, vals, checks)


def _judge_fluct(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    run = runs[CASE_FAST]
    m = case_metrics(run)
    a_u = float(run.setting("horizon.a_u"))
    floor = th.control_floor_of_au * a_u
    checks = {
        f"multipliers: roughness >= {th.roughness_strong:g}": bool(
            m["roughness_lambda_plan"] >= th.roughness_strong),
        f"controls: roughness >= {th.roughness_strong:g} and peak |u| >= {floor:g} N": bool(
            m["roughness_u_plan"] >= th.roughness_strong and m["peak_planned_u"] >= floor),
    }
    vals = {k: m[k] for k in ("roughness_lambda_plan", "roughness_u_plan", "peak_lambda",
                              "peak_planned_u", "roughness_force", "peak_force")}
    return Verdict("fluctuations", _combine(checks), vals, checks)


def _judge_grad_contrast(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    slow = case_metrics(runs[CASE_SLOW])
    vals = {"grad_norm_last_median [aopt_1e-5]": slow["grad_norm_last_median"],
            "grad_ratio_median [aopt_1e-5]": slow["grad_ratio_median"]}
    if CASE_FAST not in runs:
        return Verdict("fig2_grad_contrast", NOT_JUDGED, vals, {}, f"run {CASE_FAST!r} missing")
    fast = case_metrics(runs[CASE_FAST])
    vals["grad_norm_last_median [aopt_1e-2]"] = fast["grad_norm_last_median"]
    vals["grad_ratio_median [aopt_1e-2]"] = fast["grad_ratio_median"]
    contrast = slow["grad_norm_last_median"] / fast["grad_norm_last_median"] \
        if fast["grad_norm_last_median"] > 0 else math.inf
    vals["grad_contrast"] = contrast
    strong = bool(contrast >= th.grad_contrast_holds)
    clear = bool(contrast >= th.grad_contrast_partly)
    checks = {f"median final ||grad Psi||, -1e-5 over -1e-2 >= {th.grad_contrast_holds:g}": strong,
              f"median final ||grad Psi||, -1e-5 over -1e-2 >= {th.grad_contrast_partly:g}": clear}
    verdict = HOLDS if strong else (PARTLY if clear else DOES_NOT_HOLD)
    return Verdict("fig2_grad_contrast", verdict, vals, checks)


#: The comparison metrics (cosim.metrics.COMPARISON_METRICS) fpt_replaces_nlp reports.
_COMPARISON_VALUES = ("optimality_gap", "optimality_gap_propagated", "plan_distance_median",
                      "plan_distance_max", "residual_exact_max", "grad_plan_median",
                      "grad_exact_median", "horizons_compared")


def _judge_replaces_nlp(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    run = runs[CASE_FAST]
    m = case_metrics(run)
    vals = {"residual_max": m["residual_max"]}
    feasible = bool(m["residual_max"] <= th.feasible_residual)
    checks = {f"plans feasible: max |c_j| <= {th.feasible_residual:g} m": feasible}
    cmp = read_comparison(run.path)
    if cmp is None or not cmp["horizon"].size:
        return Verdict("fpt_replaces_nlp", NOT_JUDGED, vals, checks,
                       "no comparison with the exact solver in the run folder")
    c = comparison_metrics(cmp)
    vals.update({k: c[k] for k in _COMPARISON_VALUES})
    gap = c["optimality_gap"]
    optimal = bool(gap <= th.optimality_gap)
    checks[f"cost within {100 * th.optimality_gap:g} % of the exact optimum"] = optimal
    return Verdict("fpt_replaces_nlp", _combine(checks), vals, checks)


def _overload_reference(run: RunView) -> dict[str, float]:
    """A_u and the peak and RMS force the nominal needs (N), the scale the applied
    force is measured against."""
    need = abs_error(required_force_of(run))
    return {"A_u": float(run.setting("horizon.a_u")), "peak_required_force": peak(need),
            "rms_required_force": rms(need)}


def _judge_overloads(runs: Mapping[str, RunView], th: Thresholds) -> Verdict:
    run = runs[CASE_FAST]
    m = case_metrics(run)
    ref = _overload_reference(run)
    allowed = max(ref["A_u"], ref["peak_required_force"])
    vals = {"peak_force": m["peak_force"], **ref,
            "overload_ratio": m["peak_force"] / allowed,
            # context only: an overload is a peak event, the RMS does not decide
            "rms_force": m["rms_force"],
            "rms_force_ratio": m["rms_force"] / max(ref["A_u"], ref["rms_required_force"])}
    k = th.overload_factor
    within = bool(m["peak_force"] <= k * allowed)
    checks = {f"peak |u| <= {k:g} max(A_u, peak force needed) = {k * allowed:.4g} N": within}
    return Verdict("evades_overloads", HOLDS if within else DOES_NOT_HOLD, vals, checks)


#: What the paper reports for Fig. 3: ||grad Psi|| from about 15 to about 0.13.
PAPER_GRAD_START = 15.0
PAPER_GRAD_END = 0.13
#: The frequency (Hz) of the slow signal the fluctuation criterion compares with.
SMOOTH_SIGNAL_HZ = 10.0


def _sine_roughness(hz: float, dt: float) -> float:
    """Roughness (see :func:`cosim.metrics.roughness`) of a sine of ``hz`` sampled every ``dt``."""
    return 2.0 * math.sin(math.pi * hz * dt)


def _fig2_criterion(th: Thresholds) -> str:
    return ("holds if max |x_opt - x^N| > A_x AND the median over horizons of "
            f"||grad Psi||_end/||grad Psi||_0 >= {th.barely_reduced_ratio:g} (less than a factor "
            f"{1 / th.barely_reduced_ratio:.3g} reduction); partly if one of the two; does not "
            "hold if neither.")


def _fig3_tracking_criterion(th: Thresholds) -> str:
    return ("holds if max |x_opt - x^N| < A_x and max |x - x^N| < A_x over the whole run; partly "
            f"if either error reaches A_x on at most {100 * th.practically_share:g} % of the steps "
            "(\"practically\"); does not hold otherwise.")


def _fig3_grad_criterion(th: Thresholds) -> str:
    return (f"holds if the median reduction factor is >= {th.grad_reduction_holds:g} (the "
            f"paper's is {PAPER_GRAD_START / PAPER_GRAD_END:.0f}) and the median final "
            f"||grad Psi|| <= {th.grad_final_holds:g} ({th.grad_final_holds / PAPER_GRAD_END:.3g} "
            f"times the paper's {PAPER_GRAD_END:g}); partly if the median reduction factor is >= "
            f"{th.grad_reduction_partly:g}; does not hold otherwise.")


def _adaptive_on_criterion(th: Thresholds) -> str:
    return (f"per case, after t_on: max |x - x_opt| <= {th.follow_fraction_of_ax:g} A_x; "
            f"RMS(xdd - xdd_des) <= {th.acc_follow_rel:g} RMS(xdd_des); RMS(r - xdd_des) >= "
            f"{th.deformed_differ_factor:g} RMS(xdd - xdd_des). holds if every check passes in "
            "every case, does not hold if none, partly otherwise.")


def _adaptive_off_criterion(th: Thresholds) -> str:
    tol = f"{th.follow_fraction_of_ax:g} A_x"
    return (f"holds if RMS |x - x_opt| over the second half of the run > {tol} (it stays away; "
            f"the same {tol} that defines \"follows\" above); partly if only max |x - x_opt| > "
            f"{tol} (it departs, then approaches); does not hold if max |x - x_opt| <= {tol}.")


def _eig_criterion(th: Thresholds) -> str:
    return (f"holds if the median over horizons of eig_min/eig_max <= {th.eig_zero_rel:g} (zero "
            "to working precision); partly if not, but iterations*|A_opt|/2*median eig_min <= "
            f"{th.stagnation_progress:g} (the iteration cannot move along that direction: "
            "stagnation); does not hold otherwise.")


def _fluct_criterion(th: Thresholds) -> str:
    dt = float(scenario_setting(PAPER_SCENARIO, "timing.dt"))
    return ("holds if the roughness of the planned multipliers and of the planned controls are "
            f"both >= {th.roughness_strong:g} (a sine below {SMOOTH_SIGNAL_HZ:g} Hz on the "
            f"{1e3 * dt:g} ms grid has < {_sine_roughness(SMOOTH_SIGNAL_HZ, dt):.2g}, white noise "
            f"{math.sqrt(2):.3g}) and the planned controls reach {th.control_floor_of_au:g} A_u; "
            "partly if one of the two; does not hold if neither.")


def _grad_contrast_criterion(th: Thresholds) -> str:
    return ("the median over horizons of the final ||grad Psi|| at A_opt = -1e-5 divided by the "
            f"one at A_opt = -1e-2: holds if >= {th.grad_contrast_holds:g}; partly if >= "
            f"{th.grad_contrast_partly:g}; does not hold otherwise. (The reduction ratio "
            "end/start within a horizon does not tell the two apart: warm starts leave "
            "little to reduce in either.)")


def _replaces_nlp_criterion(th: Thresholds) -> str:
    return (f"(a) feasibility: max |c_j| of every plan <= {th.feasible_residual:g} m; (b) "
            "optimality, on every compared horizon re-solved exactly (Newton, same x_1, x_2, "
            "nominal window and weights): sum |cost_plan - cost_exact| / sum cost_exact <= "
            f"{th.optimality_gap:g}. Both: holds; one: partly; neither: does not hold; not "
            "judged without the comparison.")


def _overloads_criterion(th: Thresholds) -> str:
    k = f"{th.overload_factor:g}"
    return (f"holds if the peak applied |u| <= {k} max(A_u, peak force the nominal needs); "
            "does not hold otherwise. An overload is a peak event: one step beyond that bound "
            "is one, however small the force is elsewhere, so the RMS |u| (against "
            "max(A_u, RMS force the nominal needs)) is reported as context and does not "
            "decide. The force needed is fpt_controller.required_force of x^N through the "
            "controller's model.")


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "fpt_replaces_nlp", "Sections 2-3",
        "The fixed point iteration replaces the solution of the constrained optimisation "
        "(the NLP) on each horizon.",
        (CASE_FAST,),
        ("max |c_j| of the plans", "cost of the plan against the exact optimum of the same "
         "horizon", "distance of the plan from the exact one"),
        _replaces_nlp_criterion,
        _judge_replaces_nlp,
    ),
    Claim(
        "evades_overloads", "Introduction, eq. (10a)",
        "The control-force term of the cost lets the controller evade dynamical overloads.",
        (CASE_FAST,),
        ("peak applied |u|", "A_u", "peak force the nominal needs",
         "RMS applied |u| and RMS force the nominal needs (context)"),
        _overloads_criterion,
        _judge_overloads,
    ),
    Claim(
        "fig2_slow", "Fig. 2",
        "A_opt = -1e-5: the \"optimised\" trajectory is very far from the nominal one, and "
        "the internal iteration does not improve ||grad Psi|| much.",
        (CASE_SLOW,),
        ("max/RMS |x_opt - x^N|", "||grad Psi|| at iteration 0 and at the end (first horizon, "
         "median over horizons)"),
        _fig2_criterion,
        _judge_fig2,
    ),
    Claim(
        "fig2_grad_contrast", "Figs. 2, 3",
        "With A_opt = -1e-5 the iteration leaves ||grad Psi|| high, with A_opt = -1e-2 it "
        "brings it down.",
        (CASE_SLOW, CASE_FAST),
        ("median final ||grad Psi|| of each case", "their ratio"),
        _grad_contrast_criterion,
        _judge_grad_contrast,
    ),
    Claim(
        "fig3_tracking", "Fig. 3",
        "A_opt = -1e-2: the tracking error is practically kept under A_x = "
        f"{scenario_setting(PAPER_SCENARIO, 'horizon.a_x'):g} m.",
        (CASE_FAST,),
        ("max/RMS |x_opt - x^N|", "max/RMS |x - x^N|", "share of steps with an error >= A_x"),
        _fig3_tracking_criterion,
        _judge_fig3_tracking,
    ),
    Claim(
        "fig3_grad", "Fig. 3",
        f"A_opt = -1e-2: ||grad Psi|| went down from about {PAPER_GRAD_START:g} to about "
        f"{PAPER_GRAD_END:g}.",
        (CASE_FAST,),
        ("||grad Psi|| at iteration 0 and at the end (first horizon, median over horizons)",
         "median reduction factor ||grad Psi||_0/||grad Psi||_end"),
        _fig3_grad_criterion,
        _judge_fig3_grad,
    ),
    Claim(
        "adaptive_on", "Figs. 2, 3, 5",
        "Adaptivity on (from the 2nd horizon): the realised trajectory follows the optimised "
        "one (in both cases); the realised second derivatives follow the desired ones, while "
        "the deformed ones differ considerably.",
        (CASE_FAST, CASE_SLOW),
        ("max |x - x_opt| after switch-on", "RMS(xdd - xdd_des)", "RMS(r - xdd_des)",
         "RMS(xdd_des)"),
        _adaptive_on_criterion,
        _judge_adaptive_on,
    ),
    Claim(
        "adaptive_off", "Fig. 4",
        "Adaptivity off: the realised trajectory does not even approach the optimised one.",
        (CASE_OFF,),
        ("max |x - x_opt|", "RMS |x - x_opt| over the second half of the run"),
        _adaptive_off_criterion,
        _judge_adaptive_off,
        needs_complete_run=False,
    ),
    Claim(
        "eig_min_zero", "Fig. 6",
        "The minimal eigenvalue of J^T J is 0, so the iteration stagnates (the remnant of "
        "grad Psi).",
        (CASE_FAST,),
        ("min/max eigenvalue of J^T J", "median eig_min/eig_max",
         "stagnation number iterations*|A_opt|/2*eig_min"),
        _eig_criterion,
        _judge_eig,
    ),
    Claim(
        "fluctuations", "Fig. 7",
        "The Lagrange multipliers and the control signals fluctuate strongly.",
        (CASE_FAST,),
        ("roughness RMS(diff s)/RMS(s - mean s) of the executed planned u and lambda",
         "peak planned |u| and |lambda|"),
        _fluct_criterion,
        _judge_fluct,
    ),
)


#: The claims that are judged on the well-posed variant as well (its runs under the
#: paper's case keys, :func:`wellposed_runs`).
WELLPOSED_CLAIMS = ("fpt_replaces_nlp", "evades_overloads", "fig3_tracking", "adaptive_on",
                    "adaptive_off")


def wellposed_runs(runs: Mapping[str, str | Path | RunView]) -> dict[str, str | Path | RunView]:
    """The well-posed runs under the case keys the claims read: the chosen run as
    CASE_FAST, its run without adaptivity as CASE_OFF."""
    out = {}
    if CASE_WELLPOSED in runs:
        out[CASE_FAST] = runs[CASE_WELLPOSED]
    if CASE_WELLPOSED_OFF in runs:
        out[CASE_OFF] = runs[CASE_WELLPOSED_OFF]
    return out


def judge_all(runs: Mapping[str, str | Path | RunView],
              thresholds: Thresholds = THRESHOLDS,
              claims: Sequence[Claim] = CLAIMS) -> list[Verdict]:
    """Verdicts of every claim (a claim whose run is missing is ``not judged``)."""
    views = {k: open_run(v) for k, v in runs.items()}
    out = []
    for claim in claims:
        if claim.cases[0] not in views:
            out.append(Verdict(claim.id, NOT_JUDGED, {}, {},
                               note=f"run {claim.cases[0]!r} missing"))
            continue
        verdict = claim.judge(views, thresholds)
        if claim.needs_complete_run:
            failed = [c for c in claim.cases if c in views
                      and str(views[c].meta.get("status", "ok")) != "ok"]
            checks = dict(verdict.checks)
            checks["run(s) completed"] = not failed
            note = verdict.note
            if failed:
                note = "; ".join(filter(None, [note, ", ".join(
                    f"{c} ended with {views[c].meta.get('status')}" for c in failed)]))
            verdict = Verdict(verdict.claim_id,
                              PARTLY if failed and verdict.verdict == HOLDS else verdict.verdict,
                              verdict.values, checks, note)
        out.append(verdict)
    return out
