"""Benchmark of fpt_controller on the paper's scenario.

Prints medians over many chained horizons (G = 10, dt = 1 ms, Table 1 presets,
nominal from the generator under 300 N, re-planned every 8 steps with u and
lambda reused) of the per-horizon wall time of

* ``fpt``    G = 10, 100 iterations, A_opt = -1e-2       (target <= 100 us)
* ``newton`` G = 10 to ||grad Psi|| < 1e-9               (target <= 150 us)
* ``newton`` G = 200 to ||grad Psi|| < 1e-9              (target <= 3 ms)
* the adaptive tracker, per step                          (target <= 5 us)

each next to the pure-numpy reference implementation on the same horizons.
Run:  python benchmarks/bench_controller.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from fpt_controller import (  # noqa: E402
    AdaptiveTracker, FPTOptions, HorizonProblem, NewtonOptions, NominalTrajectory, initial_guess,
    preset, solve_horizon, warm_start,
)

REPLAN = 8


def chained_horizons(problem, nominal, solver, options, n):
    """Inputs (x1, x2, x_nom, X0) of n chained horizons and the solutions."""
    out = []
    x1 = x2 = 0.0
    prev = None
    for k in range(n):
        x_nom = nominal.window(k * REPLAN, problem.G)
        X0 = initial_guess(problem, x1, x2) if prev is None else warm_start(problem, prev, x1, x2, 0)
        r = solve_horizon(problem, x1, x2, x_nom, X0=X0, solver=solver, options=options)
        out.append(((x1, x2, x_nom, X0), r))
        x1, x2 = float(r.x[REPLAN]), float(r.x[REPLAN + 1])
        prev = r
    return out


def time_solves(problem, cases, solver, options, backend, repeat=1):
    times = []
    results = []
    for (x1, x2, x_nom, X0), _ in cases:
        best = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            r = solve_horizon(problem, x1, x2, x_nom, X0=X0, solver=solver, options=options,
                              backend=backend)
            best = min(best, time.perf_counter() - t0)
        times.append(best)
        results.append(r)
    return np.array(times), results


def row(label, fast, ref, target, extra=""):
    fm, rm = np.median(fast), np.median(ref)
    ok = "yes" if fm <= target else "NO"
    print(f"{label:<28} {fm * 1e6:>10.1f} {rm * 1e6:>12.1f} {rm / fm:>8.1f}x {target * 1e6:>9.0f}  {ok:<4} {extra}")


def bench_solver(label, G, solver, options, n, n_ref, target, nominal):
    problem = HorizonProblem(preset("approx"), G=G)
    cases = chained_horizons(problem, nominal, solver, options, n)      # also compiles the kernel
    fast, res = time_solves(problem, cases, solver, options, "auto", repeat=3)
    step = max(1, n // n_ref)
    ref, _ = time_solves(problem, cases[::step], solver, options, "numpy")
    extra = ""
    if solver == "newton":
        g = np.array([r.grad_norm[-1] for r in res])
        its = np.array([r.iterations for r in res])
        floor = sum("round-off floor" in r.message for r in res)
        extra = (f"iters median {np.median(its):.0f} max {its.max()}; ||grad Psi|| < 1e-9 on "
                 f"{np.mean(g < 1e-9) * 100:.0f}% ({floor} stopped at the float64 floor, "
                 f"max {g.max():.1e}); max |c_j| {max(r.residual_max for r in res):.1e} m; "
                 f"statuses {sorted(set(r.status for r in res))}")
    else:
        ratio = np.array([r.grad_norm[-1] / max(r.grad_norm[0], 1e-300) for r in res])
        extra = (f"||grad Psi|| last/first median {np.median(ratio):.3f}; "
                 f"statuses {sorted(set(r.status for r in res))}")
    row(label, fast, ref, target, extra)


def bench_tracker(n_steps):
    """Replays the inputs of a closed loop (exact plant, approx model) through step()."""
    exact = preset("exact")
    tracker = AdaptiveTracker(preset("approx"))
    dt = 1e-3
    x = v = 0.0
    f_prev = None
    inputs = []
    for n in range(n_steps):
        t = n * dt
        q_opt, qd_opt, qdd_opt = 0.3 + 0.5 * math.sin(2 * t), math.cos(2 * t), -2 * math.sin(2 * t)
        inputs.append((t, x, v, q_opt, qd_opt, qdd_opt, f_prev))
        u = tracker.step(t, x, v, q_opt, qd_opt, qdd_opt, f_prev)
        f_prev = exact.f(x, v, u)
        v += dt * f_prev          # semi-implicit Euler is enough to produce realistic inputs
        x += dt * v
    best = math.inf
    for _ in range(5):
        tracker.reset()
        step = tracker.step
        t0 = time.perf_counter()
        for args in inputs:
            step(*args)
        best = min(best, (time.perf_counter() - t0) / len(inputs))
    ok = "yes" if best <= 5e-6 else "NO"
    print(f"{'tracker step':<28} {best * 1e6:>10.2f} {'-':>12} {'-':>9} {5:>9.0f}  {ok:<4} "
          f"(plain floats and math; no separate numpy path)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer horizons")
    args = parser.parse_args(argv)
    n10, n200 = (60, 30) if args.quick else (600, 300)
    nominal = NominalTrajectory.from_model(preset("generator"), 300.0, 1e-3, n10 * REPLAN * 1e-3 + 1.0)
    print(f"fpt_controller benchmark, paper scenario; medians over chained horizons "
          f"({n10} for G=10, {n200} for G=200); numpy reference on a subset")
    print(f"{'':<28} {'fast [us]':>10} {'numpy [us]':>12} {'ratio':>9} {'target':>9}  met")
    bench_solver("fpt  G=10, 100 iterations", 10, "fpt", FPTOptions(a_opt=-1e-2), n10, 60, 100e-6, nominal)
    bench_solver("newton G=10", 10, "newton", NewtonOptions(tol=1e-9), n10, 60, 150e-6, nominal)
    bench_solver("newton G=200", 200, "newton", NewtonOptions(tol=1e-9), n200, 30, 3e-3, nominal)
    bench_tracker(5000)
    return 0


if __name__ == "__main__":
    sys.exit(main())
