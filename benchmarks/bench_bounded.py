"""Benchmark of the solvers that keep the force limits, ``newton`` and ``projected``.

The scenario of an identified plant in small units: a rotating inertia
``xdd = -0.5 v + 500 u`` (rad, N m) as plant and model, G = 100, A_x = 0.00143
rad, A_u = 0.01 N m, a sine of 0.0713 rad and 2 s, re-planned from the measured
state every 8 steps for 5 s (625 horizons), the force limited to +-0.002 N m
(below the free plan's peak of 0.0026: the limit acts), +-0.005, +-0.01, +-0.1
(it does not) and without limits. Per solver and limit: the horizons converged
and at max_iter, the iterations per horizon (median, 99th percentile, maximum;
``newton`` counts its steps taken, ``projected`` every KKT system it solves,
steps taken or not), the solve time (median, 99th percentile) and the tracking
errors of the run. Then one horizon alone (a cold start at rest, the sine
unsmoothed) with A_x = 0.00143 and 0.0357 rad, on the numpy reference:
iterations and status (newton with max_iter = 2000).

Run:  python benchmarks/bench_bounded.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parent.parent))

from _table import Row, format_table  # noqa: E402

INERTIA = {"f": {"v": -0.5}, "g": {"1": 500.0}, "name": "inertia"}
LIMITS = (0.002, 0.005, 0.01, 0.1, math.inf)
SOLVERS = ("newton", "projected")


def scenario(solver: str, limit: float, t_end: float):
    from cosim.scenario import scenario_from_dict

    return scenario_from_dict({
        "plant": {"kind": "model"}, "models": {"plant": INERTIA, "approx": INERTIA},
        "nominal": {"shape": "sine", "amplitude": 0.0713, "period": 2.0},
        "horizon": {"solver": solver, "G": 100, "a_x": 0.00143, "a_u": 0.01,
                    "start": "measured"},
        "limits": {"u_min": -limit, "u_max": limit}, "timing": {"t_end": t_end},
        "output": {"plots": False, "progress": "off"}})


def run_figures(solver: str, limit: float, t_end: float) -> dict:
    from cosim.master import run

    r = run(scenario(solver, limit, t_end))
    hz, st = r.horizons, r.steps
    it, status, ts = hz["iterations"], hz["status"], hz["solve_time"]
    return {"n": len(status), "converged": int(np.sum(status == "converged")),
            "max_iter": int(np.sum(status == "max_iter")), "p50": float(np.median(it)),
            "p99": float(np.percentile(it, 99)), "max": float(np.max(it)),
            "t50": float(np.median(ts)), "t99": float(np.percentile(ts, 99)),
            "nominal": float(np.sqrt(np.mean((st["x"] - st["x_nom"]) ** 2))),
            "plan": float(np.sqrt(np.mean((st["x"] - st["x_opt"]) ** 2))),
            "peak": float(np.max(np.abs(st["u"])))}


def horizon_figures(solver: str, a_x: float, limit: float) -> tuple[str, int, float]:
    from fpt_controller import AffineModel, HorizonProblem, shape_trajectory, solve_horizon

    model = AffineModel(INERTIA["f"], INERTIA["g"], name="inertia")
    p = HorizonProblem(model, G=100, a_x=a_x, a_u=0.01, u_min=-limit, u_max=limit)
    x_nom = shape_trajectory("sine", 100, 1e-3, amplitude=0.0713, period=2.0, smoothing=0.0)
    options = {"max_iter": 2000} if solver == "newton" else {}
    t = time.perf_counter()
    r = solve_horizon(p, 0.0, 0.0, x_nom, solver=solver, options=options, backend="numpy")
    return r.status, r.iterations, time.perf_counter() - t


def all_runs(t_end: float) -> dict:
    """``(solver, limit) -> run_figures`` for every solver and limit."""
    return {(s, limit): run_figures(s, limit, t_end) for limit in LIMITS for s in SOLVERS}


def table_rows(figures: dict) -> list[Row]:
    out = []
    for limit in LIMITS:
        new, old = figures["projected", limit], figures["newton", limit]
        name = f"+-{limit:g} N m" if math.isfinite(limit) else "no limits"
        out.append(Row(f"projected, {name}: horizons converged", new["converged"] / new["n"],
                       "1", target=0.99, goal=">=", on="value",
                       note=f"newton {old['converged']}/{old['n']}"))
        out.append(Row(f"projected, {name}: p99 iterations", new["p99"], "1",
                       baseline=old["p99"], baseline_name="newton's p99",
                       note=f"KKT solves; max {new['max']:.0f} (newton {old['max']:.0f})"))
        out.append(Row(f"projected, {name}: p99 solve time", new["t99"] * 1e3, "ms",
                       baseline=old["t99"] * 1e3, baseline_name="newton's"))
    return out


def rows(quick: bool = False) -> list[Row]:
    return table_rows(all_runs(1.0 if quick else 5.0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 s runs instead of 5 s")
    args = ap.parse_args(argv)
    figures = all_runs(1.0 if args.quick else 5.0)
    print("| solver | limit (N m) | converged | max_iter | iterations p50 / p99 / max | "
          "solve p50 / p99 (ms) | rms(x - x_nom) (rad) | rms(x - x_opt) (rad) | peak abs(u) (N m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (solver, limit), d in figures.items():
        print(f"| {solver} | {limit:g} | {d['converged']}/{d['n']} | {d['max_iter']} | "
              f"{d['p50']:.0f} / {d['p99']:.0f} / {d['max']:.0f} | "
              f"{d['t50'] * 1e3:.2f} / {d['t99'] * 1e3:.2f} | {d['nominal']:.3g} | "
              f"{d['plan']:.3g} | {d['peak']:.3g} |")
    print()
    print("| one horizon, numpy | A_x (rad) | no limits | +-0.1 N m | +-0.01 N m |")
    print("|---|---|---|---|---|")
    for solver in SOLVERS:
        for a_x in (0.00143, 0.0357):
            cells = []
            for limit in (math.inf, 0.1, 0.01):
                status, k, t = horizon_figures(solver, a_x, limit)
                cells.append(f"{status} in {k} ({t:.2f} s)")
            print(f"| {solver} | {a_x:g} | " + " | ".join(cells) + " |", flush=True)
    print()
    print(format_table(table_rows(figures)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
