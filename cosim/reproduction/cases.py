"""``fpt-cosim reproduce``: run the paper's cases, a well-posed variant and a
trade-off study against the plant FMU, then write the report.

What it runs (each a normal run folder under ``--out``):

1. the paper's cases: A_opt = -1e-5 (Fig. 2), A_opt = -1e-2 with the eigenvalues
   of J^T J recorded (Figs. 3, 5, 6, 7), A_opt = -1e-2 with adaptivity off (Fig. 4);
2. the **well-posed variant**: the same cost terms and presets, the Newton horizon
   solver, re-planned every 8 steps from the plant's measured state, on a long
   horizon.  G is chosen by measurement (:func:`choose_G`): the closed loop is run
   for each G of :data:`G_CANDIDATES` and the smallest G whose RMS |x - x^N| is
   within :data:`G_TOLERANCE` of the best is taken (``g_study.csv``);
3. a check of sampled well-posed horizons against an independent NLP solver
   (:mod:`cosim.reproduction.nlp_check`, ``verification.csv``);
4. the **trade-off study**: the well-posed variant over a grid of A_u and A_x;
5. a **sensitivity check**: the A_opt = -1e-2 case with one reading choice of
   docs/method.md changed at a time (:data:`SENSITIVITY`);
6. the **largest stable A_opt** (:data:`A_OPT_SEARCH`, :func:`largest_stable`),
   the **recorded plans against the exact solve** of the same horizons
   (:mod:`cosim.reproduction.exact`) for A_opt = -1e-5, -1e-2, the largest stable
   A_opt and the well-posed run, the well-posed run **without adaptivity**, and the
   **robustness sweeps** (:mod:`cosim.reproduction.robustness`).

``--quick`` shortens every run (and the candidate lists) and the report says so.

:func:`reproduce` runs these as the named stages of :data:`STAGES`, one after
the other (:mod:`cosim.reproduction.driver`: the worker pool, signals and the
record of the stages done in ``reproduce.json``); the report is written once,
by the last stage.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError
from ..metrics import plan_cost, relative_difference
from . import report
from .claims import CASE_FAST, CASE_OFF, CASE_SLOW, CASE_WELLPOSED, CASE_WELLPOSED_OFF
from .driver import (Pool, Signals, Stage, check_signal_at, prepare_out, run_stages,
                     save_manifest)
from .exact import compare_exact, write_comparison
from .runs import cost_weights, open_run, scenario_setting

__all__ = ["reproduce", "Case", "Plan", "make_plan", "choose_G", "G_CANDIDATES", "G_TOLERANCE",
           "verify_wellposed", "grad_probe", "largest_stable", "A_OPT_SEARCH", "STAGES"]

#: Horizon lengths tried for the well-posed variant (full run).
G_CANDIDATES = (10, 50, 100, 200, 400, 800, 1600)
#: G is the smallest candidate whose RMS |x - x^N| is within this fraction of the
#: smallest RMS |x - x^N| measured over all candidates.
G_TOLERANCE = 0.10
#: Steps executed per plan in the well-posed variant (as in the paper's cases).
WELLPOSED_REPLAN = 8
#: Variants of the A_opt = -1e-2 case that change one reading choice of docs/method.md each:
#: (folder name, label, scenario overrides).
SENSITIVITY = (
    ("measured_start", "horizons start from the measured state", {"horizon.start": "measured"}),
    ("shifted_warm_start", "warm start shifted by the 8 executed steps",
     {"horizon.warm_shift": WELLPOSED_REPLAN}),
    ("identity_preconditioner", "h = grad Psi instead of J^T grad Psi",
     {"fpt.preconditioner": "identity"}),
)
#: A_opt values tried for the largest stable step of the paper's case (full run;
#: --quick tries the first two): the largest |A_opt| whose closed-loop run completes
#: with no diverged horizon is the one compared with the exact solver.
A_OPT_SEARCH = (-2e-2, -5e-2, -1e-1, -2e-1, -5e-1, -1.0)
#: Every how many horizons the recorded plans are compared with the exact solution
#: (full run, --quick), and every how many of those also with the NLP solver.
EXACT_EVERY = (5, 2)
NLP_EVERY = (50, 25)
#: Trade-off grid (full run).
TRADEOFF_A_U = (50.0, 100.0, 200.0, 400.0, 800.0)
TRADEOFF_A_X = (0.05, 0.1, 0.5, 1.0)


@dataclass(frozen=True)
class Case:
    """One run of the reproduction."""

    key: str
    """Its key in ``reproduce.json`` (the claims' case keys for the paper's runs)."""
    dir: str
    """Its run folder, relative to the output folder."""
    label: str
    """How the log and the report name it."""
    overrides: dict[str, Any]
    """Its scenario overrides of the paper's scenario (dotted keys)."""
    role: str = "paper"
    """What it is for: "paper", "aopt_search", "g_study", "wellposed", "tradeoff", ..."""


@dataclass(frozen=True)
class Plan:
    """What a reproduction runs: the case lists and the shortening, if any."""

    quick: bool
    t_end: float
    paper: tuple[Case, ...]
    g_candidates: tuple[int, ...]
    tradeoff_a_u: tuple[float, ...]
    tradeoff_a_x: tuple[float, ...]
    n_verify: int
    common: dict[str, Any] = field(default_factory=dict)
    a_opt_search: tuple[float, ...] = A_OPT_SEARCH
    exact_every: int = EXACT_EVERY[0]
    nlp_every: int = NLP_EVERY[0]

    @property
    def quick_note(self) -> str:
        return (f"t_end = {self.t_end:g} s instead of 5 s, G candidates "
                f"{', '.join(map(str, self.g_candidates))}, trade-off grid "
                f"{len(self.tradeoff_a_u)} x {len(self.tradeoff_a_x)}, {self.n_verify} verified "
                "horizons")


def wellposed_overrides(G: int) -> dict[str, Any]:
    return {"horizon.solver": "newton", "horizon.G": int(G), "horizon.start": "measured",
            "horizon.replan_every": WELLPOSED_REPLAN}


def make_plan(quick: bool = False, common: dict[str, Any] | None = None) -> Plan:
    """The full plan, or the shortened one for ``--quick``."""
    t_end = 0.4 if quick else 5.0
    common = {"timing.t_end": t_end, "output.progress": "off", **(common or {})}
    paper = (
        Case(CASE_SLOW, CASE_SLOW, "A_opt = -1e-5 (Fig. 2)",
             {"fpt.a_opt": -1e-5}),
        Case(CASE_FAST, CASE_FAST, "A_opt = -1e-2 (Figs. 3, 5, 6, 7)",
             {"fpt.a_opt": -1e-2, "horizon.eigenvalues": True}),
        Case(CASE_OFF, CASE_OFF, "A_opt = -1e-2, adaptivity off (Fig. 4)",
             {"fpt.a_opt": -1e-2, "tracker.adaptive": False}),
    )
    if quick:
        return Plan(True, t_end, paper, (10, 40, 80), (100.0, 400.0), (0.5,), 2, common,
                    A_OPT_SEARCH[:2], EXACT_EVERY[1], NLP_EVERY[1])
    return Plan(False, t_end, paper, G_CANDIDATES, TRADEOFF_A_U, TRADEOFF_A_X, 10, common)


# ------------------------------------------------------------- in the workers
def _draw(run_dir: str) -> float:
    """Figs 2-7 of one run folder into its figures/ (in a worker process)."""
    from .. import plots

    t0 = time.perf_counter()
    plots.plot_run(run_dir, Path(run_dir) / "figures")
    return time.perf_counter() - t0


def _compare(run_dir: str, every: int, nlp_every: int) -> float:
    """Write the run folder's comparison with the exact solver (in a worker process)."""
    t0 = time.perf_counter()
    write_comparison(run_dir, compare_exact(run_dir, every, nlp_every=nlp_every))
    return time.perf_counter() - t0


#: Roles of the cases whose figures the report shows.
FIGURE_ROLES = ("paper", "wellposed")


# ------------------------------------------------------------------- choice of G
def choose_G(rows: list[dict[str, float]], tolerance: float = G_TOLERANCE) -> int:
    """The smallest G whose RMS |x - x^N| is within ``tolerance`` of the best
    (rows: dicts with ``G`` and ``rms_nominal_err``, from finished runs)."""
    ok = [r for r in rows if math.isfinite(r["rms_nominal_err"])]
    if not ok:
        raise UserError("no well-posed run finished; cannot choose G")
    best = min(r["rms_nominal_err"] for r in ok)
    return int(min(r["G"] for r in ok if r["rms_nominal_err"] <= (1 + tolerance) * best))


def largest_stable(rows: list[dict[str, Any]]) -> float | None:
    """Walking ``rows`` (dicts with ``a_opt``, ``status``, ``horizons_diverged``) by
    increasing |A_opt|: the last A_opt before the first run that did not complete
    (status other than ok) or had a diverged horizon; None if the first did not."""
    best = None
    for r in sorted(rows, key=lambda r: abs(r["a_opt"])):
        if r["status"] != "ok" or r["horizons_diverged"]:
            break
        best = r["a_opt"]
    return best


# ------------------------------------------------------------------ verification
def _vdp_params(spec) -> dict[str, float]:
    from ..master import resolve_model

    return dataclasses.asdict(resolve_model(spec, "approx"))


def verify_wellposed(run_dir: str | Path, n_samples: int) -> list[dict[str, Any]]:
    """Re-solve ``n_samples`` evenly spaced horizons of a well-posed run with the
    independent NLP solver and compare with the recorded Newton plans."""
    from ..master import make_nominal
    from ..scenario import scenario_from_dict
    from .nlp_check import dynamics_residuals, solve_nlp

    view = open_run(run_dir)
    s = scenario_from_dict(view.scenario)
    h = cost_weights(view.setting)
    G, dt = int(view.setting("horizon.G")), float(view.setting("timing.dt"))
    t0 = float(view.setting("timing.t0"))
    params = _vdp_params(view.setting("models.approx"))
    x_plan = np.asarray(view.detail["x_plan"], dtype=float)
    u_plan = np.asarray(view.detail["u"], dtype=float)
    t_start = np.asarray(view.horizons["t_start"], dtype=float)
    n_h = x_plan.shape[0]
    nominal = make_nominal(s, s.n_steps + G)
    rows = []
    picks = sorted(set(np.linspace(1, n_h - 1, n_samples).round().astype(int))) if n_h > 1 else [0]
    for i in picks:
        k = int(round((t_start[i] - t0) / dt))
        x_nom = nominal.window(k, G)
        x, u = x_plan[i], u_plan[i]
        sol = solve_nlp(params, float(x[0]), float(x[1]), x_nom, dt=dt, **h)
        c_newton, c_nlp = plan_cost(x, u, x_nom, h), sol.cost
        rows.append({
            "horizon": int(i), "t_start": float(t_start[i]),
            "newton_residual_max": float(np.max(np.abs(dynamics_residuals(params, x, u, dt)))),
            "nlp_constraint_max": sol.constraint_max,
            "max_abs_dx": float(np.max(np.abs(sol.x - x))),
            "max_abs_du": float(np.max(np.abs(sol.u - u))),
            "cost_newton": c_newton, "cost_nlp": c_nlp,
            "cost_rel_diff": float(relative_difference(c_newton, c_nlp)),
            "nlp_success": bool(sol.success), "nlp_iterations": sol.iterations,
        })
    return rows


#: Single-horizon probe: offsets (m) of x_1, x_2 below the nominal, the start time
#: (s) of the horizon, and the A_opt values tried.
PROBE_OFFSETS = (0.1, 0.2, 0.3, 0.35, 0.4, 0.5)
PROBE_T_START = 0.4
PROBE_A_OPT = (-1e-2, -1e-5)


def grad_probe(common: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """One horizon of the paper's problem, cold-started (u = lambda = 0, positions
    propagated) with x_1, x_2 an offset below the nominal, iterated by the fpt
    solver: how far ||grad Psi|| falls from a given start, and whether it diverges."""
    from fpt_controller import FPTOptions, HorizonProblem, solve_horizon

    from ..master import make_nominal, resolve_model
    from ..scenario import load_scenario

    s = load_scenario(None, dict(common or {}))
    setting = functools.partial(scenario_setting, s)
    G, dt = int(setting("horizon.G")), float(setting("timing.dt"))
    iterations = int(setting("fpt.iterations"))
    problem = HorizonProblem(resolve_model(setting("models.approx"), "approx"), G=G, dt=dt,
                             **cost_weights(setting))
    k = int(round(PROBE_T_START / dt))
    x_nom = make_nominal(s, k + G + 1).window(k, G)
    rows = []
    for a_opt in PROBE_A_OPT:
        for d in PROBE_OFFSETS:
            r = solve_horizon(problem, x_nom[0] - d, x_nom[1] - d, x_nom, solver="fpt",
                              options=FPTOptions(a_opt=a_opt, iterations=iterations))
            g = np.asarray(r.grad_norm, dtype=float)
            rows.append({"a_opt": a_opt, "offset": d, "grad_norm_first": float(g[0]),
                         "grad_norm_last": float(g[-1]), "iterations": int(r.iterations),
                         "status": r.status,
                         "residual_max": float(np.max(np.abs(r.residuals)))})
    return rows


def _write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})


# ---------------------------------------------------------------------- stages
@dataclass
class Reproduction:
    """A reproduction in progress: what its stages share and hand on."""

    root: Path
    """The output folder."""
    plan: Plan
    """What is run."""
    pool: Pool
    """Where the co-simulations and the comparisons run."""
    log: Callable[[str], None]
    """Where the progress lines go."""
    scheduler: Any
    """A Dask scheduler for the robustness sweeps (None: the local pool)."""
    manifest: dict[str, Any]
    """reproduce.json: the cases, the studies' results, the times."""
    started: float
    """time.perf_counter() at the start."""
    stage: Stage | None = None
    """The stage running (set by :func:`cosim.reproduction.driver.run_stages`)."""
    a_cases: list[Case] = field(default_factory=list)
    """The runs of the A_opt search (stage g_study)."""
    g_cases: list[Case] = field(default_factory=list)
    """The runs of the G study (stage g_study)."""
    chosen: Case | None = None
    """The well-posed run of the chosen G (stage choice_of_G)."""

    @property
    def times(self) -> dict[str, float]:
        """Wall times (s) by case key and stage name."""
        return self.manifest["times"]

    @property
    def G(self) -> int:
        """The chosen G (after stage choice_of_G)."""
        return int(self.chosen.overrides["horizon.G"])

    def record(self, case: Case, key: str | None = None, **extra) -> None:
        """``case`` in the manifest's cases (under ``key``, default its own)."""
        self.manifest["cases"][key or case.key] = {"dir": case.dir, "label": case.label,
                                                   "overrides": case.overrides,
                                                   "role": case.role, **extra}

    def run(self, cases: list[Case]) -> None:
        """Run ``cases`` into their folders on the pool, a line on the log for each."""
        n = len(cases)
        self.log(f"{self.stage.label}: {n} run{'s' if n != 1 else ''}")
        by_key = {c.key: c for c in cases}
        count = [0]

        def report(record: dict[str, Any]) -> None:
            count[0] += 1
            case = by_key[record["run_id"]]
            self.times[case.key] = wall = float(record["task_time"])
            m = record.get("summary") or {}
            status = record["status"]
            self.log(f"  [{count[0]}/{n}] {case.label}: {status} in {wall:.1f} s; RMS |x - x^N| "
                     f"{m.get('rms_nominal_err', math.nan):.3g} m, peak force "
                     f"{m.get('peak_force', math.nan):.4g} N"
                     + ("" if status == "ok" else f" ({record.get('message', '')})"))

        self.pool.run([(c.key, self.root / c.dir, {**self.plan.common, **c.overrides})
                       for c in cases], self.stage.name, report)


def _plant_fmu(r: Reproduction) -> None:
    """Build (or find in the cache) the plant FMU once, before the workers need it."""
    common = r.plan.common
    if common.get("plant.kind", "fmu") != "fmu" or common.get("plant.fmu"):
        return
    from ..master import builtin_fmu

    t0 = time.perf_counter()
    path = builtin_fmu(int(common.get("plant.fmi_version", 2)))
    r.log(f"plant FMU: {path} ({time.perf_counter() - t0:.1f} s)")


def _paper_case(plan: Plan, key: str) -> Case:
    return next(c for c in plan.paper if c.key == key)


def _paper_cases(r: Reproduction) -> None:
    r.run(list(r.plan.paper))
    for c in r.plan.paper:
        r.record(c)


def _g_study(r: Reproduction) -> None:
    r.a_cases = [Case(f"aopt_search_{a:g}", f"aopt_search/aopt{a:g}",
                      f"A_opt = {a:g} (stability search)", {"fpt.a_opt": a}, "aopt_search")
                 for a in r.plan.a_opt_search]
    r.g_cases = [Case(f"wellposed_G{G}", f"g_study/G{G}", f"well-posed, G = {G}",
                      wellposed_overrides(G), "g_study") for G in r.plan.g_candidates]
    # one stage, longest runs first: the short ones fill the workers beside the long ones
    r.run(r.g_cases[::-1] + r.a_cases)


def _stability(r: Reproduction) -> None:
    """The largest stable A_opt, from the runs of the search (aopt_search.csv)."""
    fast = _paper_case(r.plan, CASE_FAST)
    rows = []
    for c in [fast] + r.a_cases:
        view = open_run(r.root / c.dir)
        m = view.metrics
        rows.append({"a_opt": float(c.overrides["fpt.a_opt"]), "status": view.status,
                     "horizons_diverged": int(m["horizons_diverged"]),
                     "t_last": m["t_end"], "rms_nominal_err": m["rms_nominal_err"],
                     "peak_force": m["peak_force"], "residual_max": m["residual_max"],
                     "grad_norm_last_median": m["grad_norm_last_median"], "dir": c.dir})
    _write_rows(r.root / "aopt_search.csv", rows)
    stable = largest_stable(rows)
    r.manifest["a_opt_search"] = {"values": [row["a_opt"] for row in rows], "stable": stable}
    if stable is not None and stable != fast.overrides["fpt.a_opt"]:
        c = next(c for c in r.a_cases if c.overrides["fpt.a_opt"] == stable)
        r.record(c, "aopt_stable", label=f"A_opt = {stable:g} (largest stable found)",
                 role="aopt")
    r.log(f"  largest stable A_opt: {stable:g}" if stable is not None
          else "  no A_opt of the search completed")


def _choice_of_G(r: Reproduction) -> None:
    """G by measurement (g_study.csv): the smallest within G_TOLERANCE of the best."""
    rows = []
    for c in r.g_cases:
        view = open_run(r.root / c.dir)
        m = view.metrics
        rows.append({"G": c.overrides["horizon.G"], "status": view.status,
                     "rms_nominal_err": m["rms_nominal_err"],
                     "max_nominal_err": m["max_nominal_err"],
                     "peak_force": m["peak_force"], "residual_max": m["residual_max"],
                     "solve_time_median": m["solve_time_median"],
                     "wall_time": r.times[c.key]})
    _write_rows(r.root / "g_study.csv", rows)
    G = choose_G(rows)
    r.chosen = next(c for c in r.g_cases if c.overrides["horizon.G"] == G)
    best = min(row["rms_nominal_err"] for row in rows if math.isfinite(row["rms_nominal_err"]))
    reason = (f"G = {G}: the closed loop was run for G = "
              f"{', '.join(str(row['G']) for row in rows)}; G = {G} is the smallest whose "
              f"RMS |x - x^N| is within {100 * G_TOLERANCE:g} % of the best measured "
              f"({best:.4g} m); longer horizons cost solve time roughly in proportion to G "
              "and buy less than that.")
    r.log("  " + reason)
    r.record(r.chosen, CASE_WELLPOSED, label=f"well-posed (Newton, G = {G})", role="wellposed",
             g_reason=reason)
    r.manifest["wellposed"] = CASE_WELLPOSED
    r.manifest["tradeoff_reference"] = CASE_FAST
    r.times[CASE_WELLPOSED] = r.times[r.chosen.key]


def _exact_comparison(r: Reproduction) -> None:
    """The recorded plans against the exact solution of the same horizons: the
    paper's runs (some horizons also by the NLP solver) and the well-posed run."""
    t0 = time.perf_counter()
    keys = [k for k in (CASE_SLOW, CASE_FAST, "aopt_stable") if k in r.manifest["cases"]]
    dirs = [str(r.root / r.manifest["cases"][k]["dir"]) for k in keys]
    dirs.append(str(r.root / r.chosen.dir))
    nlp = [r.plan.nlp_every] * len(keys) + [0]
    r.pool.map(_compare, dirs, [r.plan.exact_every] * len(dirs), nlp)
    r.log(f"plans against the exact solution of the same horizons "
          f"({time.perf_counter() - t0:.1f} s)")


def _probe(r: Reproduction) -> None:
    """The single-horizon probe of ||grad Psi|| (Fig. 3's "from 15 to 0.13")."""
    rows = grad_probe({k: v for k, v in r.plan.common.items() if k.startswith("plant.")})
    _write_rows(r.root / "grad_probe.csv", rows)
    r.log(f"single-horizon probe of ||grad Psi||: {len(rows)} solves")


def _verification(r: Reproduction) -> None:
    """Sampled well-posed horizons against the independent NLP solver."""
    r.log(f"well-posed variant: checking {r.plan.n_verify} horizons against the NLP solver")
    t0 = time.perf_counter()
    rows = verify_wellposed(r.root / r.chosen.dir, r.plan.n_verify)
    _write_rows(r.root / "verification.csv", rows)
    worst = max(row["max_abs_dx"] for row in rows)
    r.log(f"  max |x_newton - x_nlp| = {worst:.3g} m over {len(rows)} horizons "
          f"({time.perf_counter() - t0:.1f} s)")


def _tradeoff(r: Reproduction) -> None:
    """The well-posed run without adaptivity and the trade-off grid of A_u, A_x."""
    from ..scenario import load_scenario

    G = r.G
    own = load_scenario(None, {**r.plan.common, **r.chosen.overrides}).horizon
    cases = [Case(f"tradeoff_au{a_u:g}_ax{a_x:g}", f"tradeoff/au{a_u:g}_ax{a_x:g}",
                  f"well-posed, A_u = {a_u:g} N, A_x = {a_x:g} m",
                  {**wellposed_overrides(G), "horizon.a_u": a_u, "horizon.a_x": a_x},
                  "tradeoff")
             for a_x in r.plan.tradeoff_a_x for a_u in r.plan.tradeoff_a_u]
    # the grid point with the chosen run's own A_u, A_x is that run
    reuse = {c.key for c in cases
             if (c.overrides["horizon.a_u"], c.overrides["horizon.a_x"]) == (own.a_u, own.a_x)}
    off = Case(CASE_WELLPOSED_OFF, f"g_study/G{G}_noadapt",
               f"well-posed (Newton, G = {G}), adaptivity off",
               {**wellposed_overrides(G), "tracker.adaptive": False}, "wellposed_off")
    r.run([off] + [c for c in cases if c.key not in reuse])
    r.record(off)
    for c in cases:
        r.manifest["tradeoff"].append({"dir": r.chosen.dir if c.key in reuse else c.dir,
                                       "a_u": c.overrides["horizon.a_u"],
                                       "a_x": c.overrides["horizon.a_x"]})


def _robustness(r: Reproduction) -> None:
    """The robustness sweeps of the well-posed run, adaptivity on and off."""
    from .robustness import SUMMARY_DIR, T_END, run_robustness

    r.log("robustness: model error, measurement noise, force disturbances, force limits "
          "(sweeps, adaptivity on and off)")
    t0 = time.perf_counter()
    t_rob = min(r.plan.t_end, T_END)
    rows = run_robustness(r.root / SUMMARY_DIR,
                          {**r.plan.common, **wellposed_overrides(r.G), "output.plots": False,
                           "timing.t_end": t_rob},
                          t_rob, quick=r.plan.quick, workers=r.pool.jobs, scheduler=r.scheduler)
    _write_rows(r.root / "robustness.csv", rows)
    r.manifest["robustness"] = {"dir": SUMMARY_DIR, "table": "robustness.csv"}
    r.log(f"  {len(rows)} runs in {time.perf_counter() - t0:.1f} s")


def _sensitivity(r: Reproduction) -> None:
    """The A_opt = -1e-2 case with one reading choice changed at a time."""
    fast = _paper_case(r.plan, CASE_FAST)
    cases = [Case(f"sensitivity_{name}", f"sensitivity/{name}", label,
                  {"fpt.a_opt": fast.overrides["fpt.a_opt"], **ov}, "sensitivity")
             for name, label, ov in SENSITIVITY]
    r.run(cases)
    r.manifest["sensitivity"] = [{"dir": fast.dir, "label": "as the paper's case (reference)",
                                  "overrides": {}}] + [
        {"dir": c.dir, "label": c.label,
         "overrides": {k: v for k, v in c.overrides.items() if k != "fpt.a_opt"}}
        for c in cases]


def _figures(r: Reproduction) -> None:
    """Figs. 2-7 of the report's cases, drawn in the workers."""
    r.pool.map(_draw, [str(r.root / c["dir"]) for c in r.manifest["cases"].values()
                       if c["role"] in FIGURE_ROLES])


def _remove_report(root: Path) -> None:
    """The report's files gone (at the start, an earlier reproduction's report would
    describe runs this one replaces; after a failed report stage, a partial one)."""
    for name in report.FILES:
        (root / name).unlink(missing_ok=True)


def _report(r: Reproduction) -> None:
    """report.md, report.html and claims.json, once, from the folder."""
    r.log("report: writing report.md / report.html")
    r.times["total_runs"] = time.perf_counter() - r.started
    save_manifest(r.root, r.manifest)
    try:
        report.write_report(r.root, draw_figures=False)   # the figures are drawn already
    except BaseException:
        _remove_report(r.root)          # no half-written report
        raise


#: The stages of a reproduction, in the order they run.
STAGES: tuple[Stage, ...] = (
    Stage("plant_fmu", "plant FMU", _plant_fmu),
    Stage("paper", "paper's cases", _paper_cases),
    Stage("g_study", "largest stable A_opt; well-posed variant: choice of G", _g_study),
    Stage("stability", "largest stable A_opt", _stability),
    Stage("choice_of_G", "choice of G", _choice_of_G),
    Stage("exact_comparison", "plans against the exact solution", _exact_comparison),
    Stage("probe", "single-horizon probe", _probe),
    Stage("verification", "check against the NLP solver", _verification),
    Stage("tradeoff", "well-posed without adaptivity; trade-off study", _tradeoff),
    Stage("robustness", "robustness sweeps", _robustness),
    Stage("sensitivity", "reading-choice sensitivity (A_opt = -1e-2)", _sensitivity),
    Stage("figures", "figures", _figures),
    Stage("report", "report", _report),
)


# ------------------------------------------------------------------------ driver
def _to_stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _manifest(plan: Plan, jobs: int) -> dict[str, Any]:
    return {"quick": plan.quick, "quick_note": plan.quick_note if plan.quick else "",
            "cases": {}, "tradeoff": [], "times": {},
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                       f"Python {platform.python_version()}",
            "jobs": max(1, int(jobs))}


def reproduce(out: str | Path, *, quick: bool = False, jobs: int = 1,
              common: dict[str, Any] | None = None,
              log: Callable[[str], None] | None = None,
              scheduler: Any = None) -> tuple[Path, Path]:
    """Run every stage of :data:`STAGES` into ``out`` (the report last); returns
    the (md, html) paths.

    ``common`` are scenario overrides applied to every run (e.g. the FMI version);
    ``scheduler`` (a Dask scheduler address) runs the robustness sweeps on that
    cluster instead of the local pool. The first SIGINT or SIGTERM stops it:
    ``reproduce.json`` marks the folder ``interrupted`` and
    :class:`cosim.reproduction.driver.ReproductionInterrupted` is raised.
    """
    log = log or _to_stderr
    check_signal_at(STAGES)      # a misspelt test hook fails before anything is written
    root = prepare_out(out)
    plan = make_plan(quick, common)
    if quick:
        log("reproduce --quick: every run is shortened (" + plan.quick_note + ")")
    signals = Signals()
    with signals.installed():
        r = Reproduction(root, plan, Pool(jobs, signals), log, scheduler, _manifest(plan, jobs),
                         time.perf_counter())
        _remove_report(root)
        run_stages(STAGES, r, root, r.manifest, signals)
    r.times["total"] = time.perf_counter() - r.started
    save_manifest(root, r.manifest)
    judged = json.loads((root / report.CLAIMS_FILE).read_text())
    for v in judged["paper"]:
        log(f"  {v['id']:18s} {v['verdict']}")
    for v in judged["wellposed"]:
        log(f"  {v['id'] + ' (well-posed)':18s} {v['verdict']}")
    md, html = root / report.REPORT_MD, root / report.REPORT_HTML
    log(f"done in {r.times['total']:.1f} s: {md}, {html}")
    return md, html


