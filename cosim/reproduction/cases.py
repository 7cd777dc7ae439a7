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
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import functools
import json
import math
import multiprocessing
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import UserError
from ..metrics import plan_cost, relative_difference
from . import claims as _claims
from .exact import compare_exact, write_comparison
from .runs import cost_weights, open_run, scenario_setting

__all__ = ["reproduce", "Case", "Plan", "make_plan", "choose_G",
           "G_CANDIDATES", "G_TOLERANCE", "verify_wellposed", "grad_probe", "largest_stable",
    "A_OPT_SEARCH"]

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
    """One run: its folder (relative to ``--out``), label and scenario overrides."""

    key: str
    dir: str
    label: str
    overrides: dict[str, Any]
    role: str = "paper"          # "paper", "g_study", "wellposed", "tradeoff"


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
        Case(_claims.CASE_SLOW, _claims.CASE_SLOW, "A_opt = -1e-5 (Fig. 2)",
             {"fpt.a_opt": -1e-5}),
        Case(_claims.CASE_FAST, _claims.CASE_FAST, "A_opt = -1e-2 (Figs. 3, 5, 6, 7)",
             {"fpt.a_opt": -1e-2, "horizon.eigenvalues": True}),
        Case(_claims.CASE_OFF, _claims.CASE_OFF, "A_opt = -1e-2, adaptivity off (Fig. 4)",
             {"fpt.a_opt": -1e-2, "tracker.adaptive": False}),
    )
    if quick:
        return Plan(True, t_end, paper, (10, 40, 80), (100.0, 400.0), (0.5,), 2, common,
                    A_OPT_SEARCH[:2], EXACT_EVERY[1], NLP_EVERY[1])
    return Plan(False, t_end, paper, G_CANDIDATES, TRADEOFF_A_U, TRADEOFF_A_X, 10, common)


# --------------------------------------------------------------------------- runs
def _run_case(out_dir: str, overrides: dict[str, Any]) -> tuple[str, str, float]:
    """Run one scenario into ``out_dir`` (in a worker process)."""
    from ..master import run
    from ..scenario import load_scenario

    t0 = time.perf_counter()
    scenario = load_scenario(None, overrides)
    result = run(scenario, out_dir=out_dir, progress=False)
    return result.status, result.message, time.perf_counter() - t0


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


class _Runner:
    """Runs cases in up to ``jobs`` worker processes and reports each on ``log``."""

    def __init__(self, root: Path, jobs: int, log: Callable[[str], None]):
        self.root, self.jobs, self.log = root, max(1, int(jobs)), log
        self.times: dict[str, float] = {}
        self.pool = None
        if self.jobs > 1:
            self.pool = cf.ProcessPoolExecutor(self.jobs,
                                               mp_context=multiprocessing.get_context("spawn"))

    def close(self):
        if self.pool is not None:
            self.pool.shutdown()

    def map(self, fn: Callable, *iterables) -> list:
        """``fn`` over the arguments, in the workers (here without a pool)."""
        if self.pool is None:
            return list(map(fn, *iterables))
        return list(self.pool.map(fn, *iterables))

    def run(self, cases: list[Case], common: dict[str, Any], stage: str) -> None:
        n = len(cases)
        self.log(f"{stage}: {n} run{'s' if n != 1 else ''}")
        args = [(str(self.root / c.dir), {**common, **c.overrides}) for c in cases]
        if self.pool is None:
            results = (_run_case(*a) for a in args)
        else:
            futures = [self.pool.submit(_run_case, *a) for a in args]
            results = (f.result() for f in futures)
        for i, (case, (status, message, wall)) in enumerate(zip(cases, results), 1):
            self.times[case.key] = wall
            m = _claims.case_metrics(self.root / case.dir)
            self.log(f"  [{i}/{n}] {case.label}: {status} in {wall:.1f} s; "
                     f"RMS |x - x^N| {m['rms_nominal_err']:.3g} m, peak force "
                     f"{m['peak_force']:.4g} N" + ("" if status == "ok" else f" ({message})"))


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


# ------------------------------------------------------------------------- driver
def reproduce(out: str | Path, *, quick: bool = False, jobs: int = 1,
              common: dict[str, Any] | None = None,
              log: Callable[[str], None] | None = None,
              scheduler: Any = None) -> tuple[Path, Path]:
    """Run everything into ``out`` and write the report; returns (md, html) paths.

    ``common`` are scenario overrides applied to every run (e.g. the FMI version);
    ``scheduler`` (a Dask scheduler address) runs the robustness sweeps on that
    cluster instead of the local pool.
    """
    from . import report

    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    plan = make_plan(quick, common)
    t_all = time.perf_counter()
    if quick:
        log("reproduce --quick: every run is shortened (" + plan.quick_note + ")")
    _ensure_fmu(plan, log)
    runner = _Runner(root, jobs, log)
    manifest: dict[str, Any] = {"quick": plan.quick, "quick_note": plan.quick_note if quick else "",
                                "cases": {}, "tradeoff": [], "times": {},
                                "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                                           f"Python {platform.python_version()}",
                                "jobs": runner.jobs}
    try:
        # 1. the paper's cases
        runner.run(list(plan.paper), plan.common, "paper's cases")
        for c in plan.paper:
            manifest["cases"][c.key] = {"dir": c.dir, "label": c.label,
                                        "overrides": c.overrides, "role": c.role}

        # 1a. the largest stable A_opt, by measurement
        a_cases = [Case(f"aopt_search_{a:g}", f"aopt_search/aopt{a:g}",
                        f"A_opt = {a:g} (stability search)", {"fpt.a_opt": a}, "aopt_search")
                   for a in plan.a_opt_search]
        g_cases = [Case(f"wellposed_G{G}", f"g_study/G{G}", f"well-posed, G = {G}",
                        wellposed_overrides(G), "g_study") for G in plan.g_candidates]
        # one stage with the G study, longest runs first: the short ones fill the workers
        # beside the long ones
        runner.run(g_cases[::-1] + a_cases, plan.common,
                   "largest stable A_opt; well-posed variant: choice of G")
        fast = next(c for c in plan.paper if c.key == _claims.CASE_FAST)
        a_rows = []
        for c in [fast] + a_cases:
            view = _claims.open_run(root / c.dir)
            m = _claims.case_metrics(view)
            a_rows.append({"a_opt": float(c.overrides["fpt.a_opt"]), "status": view.status,
                           "horizons_diverged": int(m["horizons_diverged"]),
                           "t_last": m["t_end"], "rms_nominal_err": m["rms_nominal_err"],
                           "peak_force": m["peak_force"], "residual_max": m["residual_max"],
                           "grad_norm_last_median": m["grad_norm_last_median"], "dir": c.dir})
        _write_rows(root / "aopt_search.csv", a_rows)
        a_stable = largest_stable(a_rows)
        manifest["a_opt_search"] = {"values": [r["a_opt"] for r in a_rows], "stable": a_stable}
        if a_stable is not None and a_stable != fast.overrides["fpt.a_opt"]:
            c = next(c for c in a_cases if c.overrides["fpt.a_opt"] == a_stable)
            manifest["cases"]["aopt_stable"] = {
                "dir": c.dir, "label": f"A_opt = {a_stable:g} (largest stable found)",
                "overrides": c.overrides, "role": "aopt"}
        log(f"  largest stable A_opt: {a_stable:g}" if a_stable is not None
            else "  no A_opt of the search completed")

        # 1b. the recorded plans against the exact solution of the same horizons
        t0 = time.perf_counter()
        dirs = [str(root / manifest["cases"][key]["dir"])
                for key in (_claims.CASE_SLOW, _claims.CASE_FAST, "aopt_stable")
                if key in manifest["cases"]]
        runner.map(_compare, dirs, [plan.exact_every] * len(dirs), [plan.nlp_every] * len(dirs))
        runner.times["exact_comparison"] = time.perf_counter() - t0
        log(f"plans against the exact solution of the same horizons "
            f"({runner.times['exact_comparison']:.1f} s)")

        # 1c. the single-horizon probe of ||grad Psi|| (Fig. 3's "from 15 to 0.13")
        probe = grad_probe({k: v for k, v in plan.common.items() if k.startswith("plant.")})
        _write_rows(root / "grad_probe.csv", probe)
        log(f"single-horizon probe of ||grad Psi||: {len(probe)} solves")

        # 2. the well-posed variant: G by measurement
        g_rows = []
        for c in g_cases:
            view = _claims.open_run(root / c.dir)
            m = _claims.case_metrics(view)
            g_rows.append({"G": c.overrides["horizon.G"], "status": view.status,
                           "rms_nominal_err": m["rms_nominal_err"],
                           "max_nominal_err": m["max_nominal_err"],
                           "peak_force": m["peak_force"], "residual_max": m["residual_max"],
                           "solve_time_median": m["solve_time_median"],
                           "wall_time": runner.times[c.key]})
        _write_rows(root / "g_study.csv", g_rows)
        G = choose_G(g_rows)
        chosen = next(c for c in g_cases if c.overrides["horizon.G"] == G)
        best = min(r["rms_nominal_err"] for r in g_rows if math.isfinite(r["rms_nominal_err"]))
        reason = (f"G = {G}: the closed loop was run for G = "
                  f"{', '.join(str(r['G']) for r in g_rows)}; G = {G} is the smallest whose "
                  f"RMS |x - x^N| is within {100 * G_TOLERANCE:g} % of the best measured "
                  f"({best:.4g} m); longer horizons cost solve time roughly in proportion to G "
                  "and buy less than that.")
        log("  " + reason)
        manifest["cases"]["wellposed"] = {"dir": chosen.dir, "label": f"well-posed (Newton, G = {G})",
                                          "overrides": chosen.overrides, "role": "wellposed",
                                          "g_reason": reason}
        manifest["wellposed"] = "wellposed"
        manifest["tradeoff_reference"] = _claims.CASE_FAST
        runner.times["wellposed"] = runner.times[chosen.key]
        d = root / chosen.dir
        write_comparison(d, compare_exact(d, plan.exact_every))

        # 3. the independent check of sampled horizons
        log(f"well-posed variant: checking {plan.n_verify} horizons against the NLP solver")
        t0 = time.perf_counter()
        ver = verify_wellposed(root / chosen.dir, plan.n_verify)
        _write_rows(root / "verification.csv", ver)
        worst = max(r["max_abs_dx"] for r in ver)
        log(f"  max |x_newton - x_nlp| = {worst:.3g} m over {len(ver)} horizons "
            f"({time.perf_counter() - t0:.1f} s)")
        runner.times["verification"] = time.perf_counter() - t0

        # 4. the trade-off study
        t_cases = [Case(f"tradeoff_au{a_u:g}_ax{a_x:g}", f"tradeoff/au{a_u:g}_ax{a_x:g}",
                        f"well-posed, A_u = {a_u:g} N, A_x = {a_x:g} m",
                        {**wellposed_overrides(G), "horizon.a_u": a_u, "horizon.a_x": a_x},
                        "tradeoff")
                   for a_x in plan.tradeoff_a_x for a_u in plan.tradeoff_a_u]
        reuse = {c.key for c in t_cases if c.overrides["horizon.a_u"] == 100.0
                 and c.overrides["horizon.a_x"] == 0.5}
        to_run = [c for c in t_cases if c.key not in reuse]
        off = Case(_claims.CASE_WELLPOSED_OFF, f"g_study/G{G}_noadapt",
                   f"well-posed (Newton, G = {G}), adaptivity off",
                   {**wellposed_overrides(G), "tracker.adaptive": False}, "wellposed_off")
        runner.run([off] + to_run, plan.common, "well-posed without adaptivity; trade-off study")
        manifest["cases"][off.key] = {"dir": off.dir, "label": off.label,
                                      "overrides": off.overrides, "role": off.role}
        for c in t_cases:
            d = chosen.dir if c.key in reuse else c.dir   # the paper's A_u, A_x: the run above
            manifest["tradeoff"].append({"dir": d, "a_u": c.overrides["horizon.a_u"],
                                         "a_x": c.overrides["horizon.a_x"]})

        # 4b. robustness of the well-posed variant, adaptivity on and off (sweeps)
        from .robustness import SUMMARY_DIR, T_END, run_robustness

        log("robustness: model error, measurement noise, force disturbances, force limits "
            "(sweeps, adaptivity on and off)")
        t0 = time.perf_counter()
        t_rob = min(plan.t_end, T_END)
        rob = run_robustness(root / SUMMARY_DIR,
                             {**plan.common, **wellposed_overrides(G), "output.plots": False,
                              "timing.t_end": t_rob},
                             t_rob, quick=plan.quick, workers=runner.jobs,
                             scheduler=scheduler)
        _write_rows(root / "robustness.csv", rob)
        runner.times["robustness"] = time.perf_counter() - t0
        manifest["robustness"] = {"dir": SUMMARY_DIR, "table": "robustness.csv"}
        log(f"  {len(rob)} runs in {runner.times['robustness']:.1f} s")

        # 5. sensitivity of the A_opt = -1e-2 case to the reading choices
        fast = next(c for c in plan.paper if c.key == _claims.CASE_FAST)
        s_cases = [Case(f"sensitivity_{name}", f"sensitivity/{name}", label,
                        {"fpt.a_opt": -1e-2, **ov}, "sensitivity")
                   for name, label, ov in SENSITIVITY]
        runner.run(s_cases, plan.common, "reading-choice sensitivity (A_opt = -1e-2)")
        manifest["sensitivity"] = [{"dir": fast.dir, "label": "as the paper's case (reference)",
                                    "overrides": {}}] + [
            {"dir": c.dir, "label": c.label,
             "overrides": {k: v for k, v in c.overrides.items() if k != "fpt.a_opt"}}
            for c in s_cases]

        # 6. the figures of the report's cases, drawn in the workers
        t0 = time.perf_counter()
        runner.map(_draw, [str(root / c["dir"]) for c in manifest["cases"].values()
                           if c["role"] in FIGURE_ROLES])
        runner.times["figures"] = time.perf_counter() - t0
    finally:
        runner.close()
    manifest["times"] = {**runner.times, "total_runs": time.perf_counter() - t_all}
    (root / report.MANIFEST).write_text(json.dumps(manifest, indent=2))

    log("report: drawing figures and writing report.md / report.html")
    t0 = time.perf_counter()
    report.write_report(root, draw_figures=False)   # the figures are drawn already
    manifest["times"]["report"] = time.perf_counter() - t0
    manifest["times"]["total"] = time.perf_counter() - t_all
    (root / report.MANIFEST).write_text(json.dumps(manifest, indent=2))
    md, html = report.write_report(root, draw_figures=False)   # again, with the final times
    judged = json.loads((root / report.CLAIMS_FILE).read_text())
    for v in judged["paper"]:
        log(f"  {v['id']:18s} {v['verdict']}")
    for v in judged["wellposed"]:
        log(f"  {v['id'] + ' (well-posed)':18s} {v['verdict']}")
    log(f"done in {manifest['times']['total']:.1f} s: {md}, {html}")
    return md, html


def _ensure_fmu(plan: Plan, log) -> None:
    """Build (or find in the cache) the plant FMU once, before the workers need it."""
    if plan.common.get("plant.kind", "fmu") != "fmu" or plan.common.get("plant.fmu"):
        return
    from ..master import builtin_fmu

    t0 = time.perf_counter()
    path = builtin_fmu(int(plan.common.get("plant.fmi_version", 2)))
    log(f"plant FMU: {path} ({time.perf_counter() - t0:.1f} s)")
