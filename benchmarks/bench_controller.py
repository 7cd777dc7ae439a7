"""Benchmark of fpt_controller on the paper's scenario.

Prints medians over many chained horizons (G = 10, dt = 1 ms, Table 1 presets,
nominal from the generator under 300 N, re-planned every 8 steps with u and
lambda reused) of the per-horizon wall time of

* ``fpt``    G = 10, 100 iterations, A_opt = -1e-2       (target <= 20 us)
* ``newton`` G = 10 to ||grad Psi|| < 1e-9               (target <= 30 us)
* ``newton`` G = 200 to ||grad Psi|| < 1e-9              (target <= 300 us)
* the adaptive tracker, per step                          (target <= 5 us)

each through ``HorizonSolver.solve`` (one solver object, as the master uses it)
next to the pure-numpy reference implementation on the same horizons; then

* the kernels alone (``fpt_solve_kernel``, ``newton_solve_kernel``, called
  directly with their work arrays) against the kernels as they were before
  them (``benchmarks/_kernels_baseline.py``), interleaved in one process, with
  the floor of the fpt iteration: its non-integer powers alone (8 per
  iteration at G = 10, the tracking term's ``|e|^(alpha_x - 2)``, alpha_x = 6.1);
* a G-scan of ``newton`` (G = 10, 25, 50, 100, 200, 400): us per horizon and
  per grid point, through ``solve`` and for the kernels before and after;
* generic over the model family, against the kernels as they were when
  specific to eq. (9) (``benchmarks/_vdp_kernels_baseline.py``):
  van der Pol on the generic kernels, fpt and newton G = 10   (target <= 1.2x),
  an 8-term member, f = {x, v, x^3, x^2*v, sin(x), tanh(v/eps)},
  g = {1, x^2}, fpt and newton G = 10                         (target <= 1.5x).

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

import numba as nb  # noqa: E402

from fpt_controller import (  # noqa: E402
    SOLVERS, AdaptiveTracker, AffineModel, FPTOptions, HorizonProblem, NewtonOptions,
    NominalTrajectory, initial_guess, preset, solve_horizon, warm_start,
)
from fpt_controller.problem import BANDWIDTH  # noqa: E402
from fpt_controller.solvers import _kernels  # noqa: E402
from fpt_controller.solvers.base import _kernel_config  # noqa: E402

import _kernels_baseline as before  # noqa: E402
import _vdp_kernels_baseline as baseline  # noqa: E402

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
    """Best-of-``repeat`` wall time of ``solve`` on each case, one solver object for all."""
    times = []
    results = []
    solve = SOLVERS[solver](options).solve
    for (x1, x2, x_nom, X0), _ in cases:
        best = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            r = solve(problem, x1, x2, x_nom, X0, False, backend)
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
    return float(np.median(fast)), float(np.median(ref))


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


#: The 8-term member: approx van der Pol plus a sine, a Coulomb term and a gain growing with x^2.
EIGHT_TERMS = AffineModel(
    {"x": -65.0, "v": 0.975, "x^3": -0.4, "x^2*v": -0.75, "sin(x)": 0.5, "tanh(v/eps)": -0.2},
    {"1": 0.75, "x^2": 0.05}, x_range=(-5.0, 5.0), v_range=(-100.0, 100.0), name="eight-term")


def _fpt_kernel(module, cfg, options):
    """A run of the fpt kernel of ``module``: the entry point of _kernels, or the ``_fpt`` of a
    baseline (which allocates its work arrays on every call)."""
    phi = options.phi
    hist = np.empty(options.iterations + 1)
    none = np.empty((1, 1))
    if module is _kernels:
        opt = _kernels.fpt_options(options.a_opt, phi.slope, phi.offset, options.xi_star,
                                   options.iterations, -1.0, 0, options.divergence_factor)
        spaces = {}

        def run(X, x1, x2, xn):
            if X.size not in spaces:
                spaces[X.size] = _kernels.fpt_workspace(X.size) + (np.empty(X.size // 3),)
            vec, co, res = spaces[X.size]
            return _kernels.fpt_solve_kernel(X, x1, x2, xn, cfg, opt, vec, co, hist, none,
                                             False, res)[:2]
        return run

    def run(X, x1, x2, xn):
        return module._fpt(X, x1, x2, xn, cfg, options.a_opt, phi.slope, phi.offset,
                           options.xi_star, options.iterations, -1.0, 0,
                           options.divergence_factor, hist, none, False)
    return run


def _newton_kernel(module, cfg, options):
    """A run of the newton kernel of ``module`` (see :func:`_fpt_kernel`)."""
    regs = np.asarray(options.regularization, dtype=float)
    hist = np.empty(options.max_iter + 1)
    none = np.empty((1, 1))
    if module is _kernels:
        opt = _kernels.newton_options(options.tol, options.max_iter, options.armijo,
                                      options.min_step, options.divergence_factor,
                                      options.polish, options.polish_residual_cap,
                                      options.roundoff_floor)
        spaces = {}

        def run(X, x1, x2, xn):
            if X.size not in spaces:
                spaces[X.size] = (_kernels.newton_workspace(X.size, BANDWIDTH)
                                  + (np.empty(X.size // 3),))
            vec, co, band, flags, res = spaces[X.size]
            return _kernels.newton_solve_kernel(X, x1, x2, xn, cfg, opt, regs, vec, co, band,
                                                flags, hist, none, False, res)[:2]
        return run

    def run(X, x1, x2, xn):
        band = np.empty((X.size, 3 * BANDWIDTH + 1))
        return module._newton(X, x1, x2, xn, cfg, options.tol, options.max_iter, options.armijo,
                              options.min_step, regs, options.divergence_factor, options.polish,
                              options.polish_residual_cap, options.roundoff_floor, band, hist,
                              none, False)
    return run


def _before_config(problem):
    """``cfg`` of benchmarks/_kernels_baseline.py (its layout of the model block)."""
    model = problem.model
    affine = model.as_affine() if hasattr(model, "as_affine") else model
    return np.array((problem.dt, problem.a_x, problem.alpha_x, problem.a_u, problem.alpha_u,
                     problem.b_u, problem.terminal_weight)
                    + before.model_block(affine.eps, affine.f_terms, affine.g_terms)
                    + (problem.u_min, problem.u_max))


def _time_kernels(runs, cases, repeat=5):
    """Per-case best-of-``repeat`` wall time of each run, interleaved, and its iterations;
    ``cases[r]`` are the inputs of run ``r`` (all of the same length)."""
    times = np.full((len(runs), len(cases[0])), math.inf)
    iters = np.zeros((len(runs), len(cases[0])), dtype=int)
    for c in range(len(cases[0])):
        for _ in range(repeat):
            for r, run in enumerate(runs):
                x1, x2, x_nom, X0 = cases[r][c]
                X = X0.copy()
                t0 = time.perf_counter()
                k, _code = run(X, x1, x2, x_nom)
                times[r, c] = min(times[r, c], time.perf_counter() - t0)
                iters[r, c] = k
    return times, iters


def bench_generic_kernels(nominal, n):
    """The kernels alone: generic (van der Pol and the 8-term member) against the baseline."""
    vdp = HorizonProblem(preset("approx"))
    eight = HorizonProblem(EIGHT_TERMS)
    old_cfg = np.array((vdp.dt, vdp.a_x, vdp.alpha_x, vdp.a_u, vdp.alpha_u, vdp.b_u,
                        vdp.terminal_weight) + vdp.model.params)
    fpt, newton = FPTOptions(a_opt=-1e-2), NewtonOptions(tol=1e-9)
    rows = []
    # fpt: a fixed 100 iterations, so all three run on the same (van der Pol) horizons
    cases = [inputs for inputs, _ in chained_horizons(vdp, nominal, "fpt", fpt, n)]
    runs = [_fpt_kernel(m, cfg, fpt) for m, cfg in
            ((baseline, old_cfg), (_kernels, _kernel_config(vdp)), (_kernels, _kernel_config(eight)))]
    times, iters = _time_kernels(runs, [cases] * 3)
    rows += [("fpt G=10 x 100, vdp specialised (baseline)", times[0], iters[0], None),
             ("fpt G=10 x 100, vdp generic", times[1], iters[1], 1.2),
             ("fpt G=10 x 100, 8-term generic", times[2], iters[2], 1.5)]
    # newton: iterations depend on the horizon, so each model runs on its own chained horizons
    cases = [inputs for inputs, _ in chained_horizons(vdp, nominal, "newton", newton, n)]
    cases8 = [inputs for inputs, _ in chained_horizons(eight, nominal, "newton", newton, n)]
    runs = [_newton_kernel(m, cfg, newton) for m, cfg in
            ((baseline, old_cfg), (_kernels, _kernel_config(vdp)), (_kernels, _kernel_config(eight)))]
    times, iters = _time_kernels(runs, [cases, cases, cases8])
    rows += [("newton G=10, vdp specialised (baseline)", times[0], iters[0], None),
             ("newton G=10, vdp generic", times[1], iters[1], 1.2),
             ("newton G=10, 8-term generic", times[2], iters[2], 1.5)]
    print()
    print(f"kernels alone, medians over {n} chained horizons (best of 5 each, interleaved); "
          "the 8-term target is read against the baseline, its ratio to vdp generic is also given")
    print(f"{'case':<44} {'median [us]':>11} {'vs baseline':>11} {'target':>7}  {'':<5} "
          f"{'vs vdp generic':>14}  iterations median")
    base = generic = None
    for label, t, its, target in rows:
        med = float(np.median(t))
        if target is None:
            base = med
        elif target == 1.2:
            generic = med
        ratio = med / base
        verdict = "" if target is None else ("pass" if ratio <= target else "short")
        versus = f"{med / generic:.2f}x" if target == 1.5 else ""
        print(f"{label:<44} {med * 1e6:>11.1f} {ratio:>10.2f}x "
              f"{'-' if target is None else f'{target:.1f}x':>7}  {verdict:<5} {versus:>14}  "
              f"{np.median(its):.0f}")


@nb.njit(cache=True)
def _power_floor(e, alpha, iterations):
    """The non-integer powers of ``iterations`` fpt iterations alone: one ``|e_j|^(alpha - 2)``
    per grid point per iteration, as the tracking term needs (e varied so nothing is hoisted)."""
    acc = 0.0
    for k in range(iterations):
        d = k * 1e-12
        for j in range(e.shape[0]):
            acc += abs(e[j] + d) ** (alpha - 2.0)
    return acc


@nb.njit(cache=True)
def _pass_floor(X, x1, x2, xn, cfg, g, co, iterations):
    """The gradient and coefficients pass of the fpt kernel alone, ``iterations`` times."""
    acc = 0.0
    for _ in range(iterations):
        acc += _kernels._gradient_coefficients(X, x1, x2, xn, cfg, g, co, True)
    return acc


def _best(fn, repeat):
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_before_after(nominal, n):
    """The kernels alone against benchmarks/_kernels_baseline.py, and the fpt floor."""
    fpt, newton = FPTOptions(a_opt=-1e-2), NewtonOptions(tol=1e-9)
    print()
    print(f"kernels alone against the kernels before the entry points (_kernels_baseline.py), "
          f"medians over chained horizons (best of 5 each, interleaved)")
    print(f"{'case':<34} {'before [us]':>11} {'after [us]':>11} {'ratio':>7} {'target':>7}  met  "
          f"iterations median")
    out = []
    for label, G, solver, options, count, target in (
            ("fpt G=10 x 100", 10, "fpt", fpt, n, 20e-6),
            ("newton G=10", 10, "newton", newton, n, 30e-6),
            ("newton G=200", 200, "newton", newton, max(10, n // 2), 300e-6)):
        problem = HorizonProblem(preset("approx"), G=G)
        cases = [inputs for inputs, _ in chained_horizons(problem, nominal, solver, options, count)]
        make = _fpt_kernel if solver == "fpt" else _newton_kernel
        runs = [make(before, _before_config(problem), options),
                make(_kernels, _kernel_config(problem), options)]
        times, iters = _time_kernels(runs, [cases] * 2)
        old, new = np.median(times[0]), np.median(times[1])
        print(f"{label:<34} {old * 1e6:>11.1f} {new * 1e6:>11.1f} {old / new:>6.2f}x "
              f"{target * 1e6:>7.0f}  {'yes' if new <= target else 'NO ':<4} "
              f"{np.median(iters[1]):.0f} (before {np.median(iters[0]):.0f})")
        out.append((label, float(old), float(new), target))
    # the floor of fpt G = 10 x 100: its powers alone, and its gradient pass alone
    problem = HorizonProblem(preset("approx"), G=10)
    (x1, x2, x_nom, X0), _ = chained_horizons(problem, nominal, "fpt", fpt, 1)[0]
    e = (x_nom[2:] - X0[:problem.m]) / problem.a_x
    cfg = _kernel_config(problem)
    g, co = _kernels.fpt_workspace(problem.n_unknowns)
    g = g[0]
    _power_floor(e, problem.alpha_x, 100)
    _pass_floor(X0, x1, x2, x_nom, cfg, g, co, 100)
    powers = _best(lambda: _power_floor(e, problem.alpha_x, 100), 200)
    passes = _best(lambda: _pass_floor(X0, x1, x2, x_nom, cfg, g, co, 100), 200)
    print(f"{'floor: fpt G=10 x 100 powers':<34} {'':>11} {powers * 1e6:>11.1f}   "
          f"({problem.m * 100} powers |e|^{problem.alpha_x - 2:g}, "
          f"{powers / (problem.m * 100) * 1e9:.1f} ns each)")
    print(f"{'floor: fpt G=10 x 100 grad passes':<34} {'':>11} {passes * 1e6:>11.1f}   "
          f"(the gradient and Hessian coefficients pass alone, 100 times)")
    return out, powers, passes


GSCAN = (10, 25, 50, 100, 200, 400)


def bench_gscan(nominal, n):
    """newton to 1e-9 for G = 10 .. 400: us per horizon and per grid point, through solve
    (one solver object) and for the kernels alone before and after."""
    options = NewtonOptions(tol=1e-9)
    print()
    print(f"newton G-scan, medians over chained horizons ({n} per G, best of 3)")
    print(f"{'G':>5} {'solve [us]':>11} {'per G [us]':>11} {'kernel [us]':>12} "
          f"{'before [us]':>12} {'ratio':>7} {'per G after':>12}  iterations median")
    for G in GSCAN:
        problem = HorizonProblem(preset("approx"), G=G)
        chain = chained_horizons(problem, nominal, "newton", options, n)
        fast, res = time_solves(problem, chain, "newton", options, "auto", repeat=3)
        cases = [inputs for inputs, _ in chain]
        runs = [_newton_kernel(before, _before_config(problem), options),
                _newton_kernel(_kernels, _kernel_config(problem), options)]
        times, iters = _time_kernels(runs, [cases] * 2, repeat=3)
        med, old, new = np.median(fast), np.median(times[0]), np.median(times[1])
        print(f"{G:>5} {med * 1e6:>11.1f} {med / G * 1e6:>11.2f} {new * 1e6:>12.1f} "
              f"{old * 1e6:>12.1f} {old / new:>6.2f}x {new / G * 1e6:>12.2f}  "
              f"{np.median([r.iterations for r in res]):.0f}")


#: The solves timed through ``HorizonSolver.solve``: label, G, solver, options, target (s).
SOLVES = (("fpt  G=10, 100 iterations", 10, "fpt", FPTOptions(a_opt=-1e-2), 20e-6),
          ("newton G=10", 10, "newton", NewtonOptions(tol=1e-9), 30e-6),
          ("newton G=200", 200, "newton", NewtonOptions(tol=1e-9), 300e-6))


def _nominal(n10):
    return NominalTrajectory.from_model(preset("generator"), 300.0, 1e-3, n10 * REPLAN * 1e-3 + 1.0)


def _solves(nominal, n10, n200):
    print(f"{'':<28} {'fast [us]':>10} {'numpy [us]':>12} {'ratio':>9} {'target':>9}  met")
    return [bench_solver(label, G, solver, options, n10 if G == 10 else n200,
                         60 if G == 10 else 30, target, nominal)
            for label, G, solver, options, target in SOLVES]


def rows(quick: bool = False) -> list:
    """The figures of ``python -m benchmarks``: each solve through ``solve`` against the
    numpy reference, each kernel alone against the kernels before, the fpt floors."""
    from _table import Row

    n10, n200 = (60, 30) if quick else (600, 300)
    nominal = _nominal(n10)
    out = [Row(f"{label.split()[0]} G={G} per horizon, solve", fast * 1e6, "us",
               target=target * 1e6, baseline=ref * 1e6, baseline_name="numpy reference",
               on="value")
           for (label, G, *_, target), (fast, ref) in zip(SOLVES, _solves(nominal, n10, n200))]
    kernels, powers, passes = bench_before_after(nominal, n10)
    out += [Row(f"{label} kernel alone", new * 1e6, "us", target=target * 1e6,
                baseline=old * 1e6, baseline_name="kernels before", on="value")
            for label, old, new, target in kernels]
    out += [Row("fpt G=10 x 100 floor: its powers alone", powers * 1e6, "us"),
            Row("fpt G=10 x 100 floor: its gradient passes alone", passes * 1e6, "us")]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer horizons")
    args = parser.parse_args(argv)
    n10, n200 = (60, 30) if args.quick else (600, 300)
    nominal = _nominal(n10)
    print(f"fpt_controller benchmark, paper scenario; medians over chained horizons "
          f"({n10} for G=10, {n200} for G=200); numpy reference on a subset")
    _solves(nominal, n10, n200)
    bench_tracker(5000)
    bench_before_after(nominal, n10)
    bench_gscan(nominal, 20 if args.quick else 100)
    bench_generic_kernels(nominal, n10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
