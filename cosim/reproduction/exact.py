"""The recorded plans of a run against the exact solution of the same horizons.

For every k-th horizon of a run, the horizon problem of eq. (10a) is rebuilt from
the run folder alone -- the same x_1, x_2 (the plan's first two positions), the
same nominal window, the same weights and model -- and solved by the ``newton``
solver (cold start), and, where scipy is installed and asked for, by the
independent NLP of :mod:`cosim.reproduction.nlp_check`.  Per horizon it measures

* ``psi_*``: Psi of eq. (10a) at the recorded plan and at the exact solution;
* ``grad_*``: ||grad Psi|| there;
* ``residual_*``: max |c_j|, the plan's violation of the dynamics (m);
* ``cost_*``: the cost (tracking + control terms of Psi, no multiplier term);
* ``cost_propagated``: the cost of the trajectory the recorded controls give
  when the model is run with them (``HorizonProblem.propagate``) -- a feasible
  plan, so ``gap = (cost_propagated - cost_exact) / cost_exact`` is the
  optimality gap of the recorded controls (>= 0 up to the exact solver's
  tolerance);
* ``plan_distance``: max |x_plan - x_exact| over the horizon (m).

The ``fpt_replaces_nlp`` claim reads these rows from ``exact_comparison.csv`` in
the run folder (:data:`FILE`), which :func:`write_comparison` writes.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..metrics import relative_difference
from .runs import RunView, open_run

__all__ = ["FILE", "COLUMNS", "horizon_problem", "compare_exact", "write_comparison",
           "read_comparison"]

#: The comparison table inside a run folder.
FILE = "exact_comparison.csv"
#: Its columns, in order.
COLUMNS = ("horizon", "t_start", "psi_plan", "psi_exact", "grad_plan", "grad_exact",
           "residual_plan", "residual_exact", "cost_plan", "cost_exact", "cost_propagated",
           "gap", "plan_distance", "exact_status", "cost_nlp", "plan_distance_nlp")


def horizon_problem(view: RunView):
    """The run's horizon problem and its nominal on every grid point it needs."""
    from fpt_controller import HorizonProblem

    from ..master import make_nominal, resolve_model
    from ..scenario import scenario_from_dict

    s = scenario_from_dict(view.scenario)
    setting = view.setting
    G, dt = int(setting("horizon.G")), float(setting("timing.dt"))
    problem = HorizonProblem(resolve_model(setting("models.approx"), "approx"), G=G, dt=dt,
                             a_x=float(setting("horizon.a_x")),
                             alpha_x=float(setting("horizon.alpha_x")),
                             a_u=float(setting("horizon.a_u")),
                             alpha_u=float(setting("horizon.alpha_u")),
                             b_u=float(setting("horizon.b_u")),
                             terminal_weight=float(setting("horizon.terminal_weight")))
    x = np.asarray(view.steps.get("x", []), dtype=float)
    xd = np.asarray(view.steps.get("xd", []), dtype=float)
    x0 = float(x[0]) if x.size else None
    v0 = float(xd[0]) if xd.size else None
    nominal = make_nominal(s, s.n_steps + G, x0, v0)
    return problem, nominal


def _picks(n_h: int, every: int) -> list[int]:
    return list(range(0, n_h, max(1, int(every))))


def compare_exact(run_dir: str | Path | RunView, every: int = 1, *,
                  nlp_every: int = 0) -> list[dict[str, Any]]:
    """Rows of the comparison (see the module text) for horizons 0, every, 2 every, ...;
    ``nlp_every`` > 0 also solves every ``nlp_every``-th of those with the NLP,
    starting from the ``nlp_every // 2``-th (the first horizons start at rest)."""
    from fpt_controller import initial_guess, solve_horizon

    view = open_run(run_dir)
    problem, nominal = horizon_problem(view)
    G, dt = problem.G, problem.dt
    t0 = float(view.setting("timing.t0"))
    x_plan = np.asarray(view.detail["x_plan"], dtype=float)
    u_plan = np.asarray(view.detail["u"], dtype=float)
    lam_plan = np.asarray(view.detail["lambda_"], dtype=float)
    t_start = np.asarray(view.horizons["t_start"], dtype=float)
    n_h = min(x_plan.shape[0], t_start.size)
    weights = dict(a_x=problem.a_x, alpha_x=problem.alpha_x, a_u=problem.a_u,
                   alpha_u=problem.alpha_u, b_u=problem.b_u)
    rows = []
    for n, i in enumerate(_picks(n_h, every)):
        x, u, lam = x_plan[i], u_plan[i], lam_plan[i]
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(lam))):
            continue
        k = int(round((t_start[i] - t0) / dt))
        x_nom = nominal.window(k, G)
        x1, x2 = float(x[0]), float(x[1])
        X = problem.pack(x[2:], u, lam)
        ex = solve_horizon(problem, x1, x2, x_nom, initial_guess(problem, x1, x2),
                           solver="newton")
        if ex.status != "converged":          # a second chance from the recorded plan
            again = solve_horizon(problem, x1, x2, x_nom, X, solver="newton")
            if np.linalg.norm(problem.gradient(again.X, x1, x2, x_nom)) < \
                    np.linalg.norm(problem.gradient(ex.X, x1, x2, x_nom)):
                ex = again
        cost_plan = sum(problem.cost_terms(X, x_nom))
        cost_exact = sum(problem.cost_terms(ex.X, x_nom))
        Xp = problem.pack(problem.propagate(x1, x2, u), u, np.zeros(problem.m))
        cost_prop = sum(problem.cost_terms(Xp, x_nom))
        row = {
            "horizon": i, "t_start": float(t_start[i]),
            "psi_plan": problem.psi(X, x1, x2, x_nom), "psi_exact": float(ex.psi),
            "grad_plan": float(np.linalg.norm(problem.gradient(X, x1, x2, x_nom))),
            "grad_exact": float(np.linalg.norm(problem.gradient(ex.X, x1, x2, x_nom))),
            "residual_plan": float(np.max(np.abs(problem.residuals(X, x1, x2)))),
            "residual_exact": float(np.max(np.abs(ex.residuals))),
            "cost_plan": cost_plan, "cost_exact": cost_exact, "cost_propagated": cost_prop,
            "gap": float(relative_difference(cost_prop, cost_exact)),
            "plan_distance": float(np.max(np.abs(x - ex.x))),
            "exact_status": ex.status, "cost_nlp": math.nan, "plan_distance_nlp": math.nan,
        }
        if nlp_every > 0 and n % nlp_every == nlp_every // 2:
            try:
                from .nlp_check import solve_nlp
            except ImportError:                 # scipy absent: the Newton column only
                solve_nlp = None
            if solve_nlp is not None:
                params = _vdp_parameters(view)
                if params is not None:
                    sol = solve_nlp(params, x1, x2, x_nom, dt=dt, **weights)
                    row["cost_nlp"] = float(sol.cost)
                    row["plan_distance_nlp"] = float(np.max(np.abs(x - sol.x)))
        rows.append(row)
    return rows


def _vdp_parameters(view: RunView) -> dict[str, float] | None:
    """The van der Pol parameters of the run's model (None for another model)."""
    import dataclasses

    from fpt_controller import VANDERPOL_PARAMETERS

    from ..master import resolve_model

    model = resolve_model(view.setting("models.approx"), "approx")
    if not dataclasses.is_dataclass(model):
        return None
    params = dataclasses.asdict(model)
    return params if all(k in params for k in VANDERPOL_PARAMETERS) else None


def write_comparison(run_dir: str | Path, rows: list[dict[str, Any]]) -> Path:
    """``exact_comparison.csv`` in the run folder."""
    path = Path(run_dir) / FILE
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(COLUMNS))
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(r[k]) if isinstance(r[k], float) else r[k]) for k in COLUMNS})
    return path


def read_comparison(run_dir: str | Path | None) -> dict[str, np.ndarray] | None:
    """The columns of the run folder's comparison (None when it has none)."""
    if run_dir is None or not (Path(run_dir) / FILE).is_file():
        return None
    with open(Path(run_dir) / FILE, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, np.ndarray] = {}
    for k in COLUMNS:
        vals = [r.get(k, "") for r in rows]
        try:
            out[k] = np.array([float(v) for v in vals], dtype=float)
        except ValueError:
            out[k] = np.array(vals, dtype=object)
    return out
