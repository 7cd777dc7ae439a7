"""Benchmark of fpt_controller's horizon solvers and tracker on the paper's scenario.

Medians over chained horizons (G = 10, dt = 1 ms, Table 1 presets, nominal
from the generator under 300 N, re-planned every 8 steps with u and lambda
reused, as a run does) of the per-horizon time of

* ``fpt``    G = 10, 100 iterations, A_opt = -1e-2       (target <= 20 us)
* ``newton`` G = 10 to ||grad Psi|| < 1e-9               (target <= 30 us)
* ``newton`` G = 200 to ||grad Psi|| < 1e-9              (target <= 300 us)

each two ways: through ``HorizonSolver.solve`` on the C core (one solver
object, as the Python master loop calls it; best of 3 per horizon), next to
the numpy reference (``backend="numpy"``) on a subset of the same horizons;
and the core alone, ``fptc_solve`` called from C on the same horizons
(``benchmarks/_solves.c``: no Python, no foreign-function call; wall and CPU
time per horizon, best of 3). Then

* the floor of the fpt iteration: its non-integer powers alone (8 per
  iteration at G = 10, the tracking term's ``|e|^(alpha_x - 2)``, alpha_x = 6.1);
* the adaptive tracker per step (``AdaptiveTracker.step``, plain Python
  floats; the compiled loop runs its C twin inside ``fptc_tick``)  (target <= 5 us);
* a G-scan of ``newton`` (G = 10, 25, 50, 100, 200, 400): us per horizon and
  per grid point, through ``solve`` and the core alone;
* the model family on the core: an 8-term member, f = {x, v, x^3, x^2*v,
  sin(x), tanh(v/eps)}, g = {1, x^2}, against van der Pol (which the core runs
  by eq. (9)'s shorter evaluation), fpt and newton G = 10, the core alone.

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
    SOLVERS, AdaptiveTracker, AffineModel, FPTOptions, HorizonProblem, NewtonOptions,
    NominalTrajectory, preset,
)

import _native  # noqa: E402

REPLAN = 8
#: Repeats per horizon; each horizon's fastest is kept (the machine is shared).
REPEAT = 3

#: The solves: label, G, solver, options, target (s per horizon).
SOLVES = (("fpt G=10 x 100", 10, "fpt", FPTOptions(a_opt=-1e-2), 20e-6),
          ("newton G=10", 10, "newton", NewtonOptions(tol=1e-9), 30e-6),
          ("newton G=200", 200, "newton", NewtonOptions(tol=1e-9), 300e-6))

GSCAN = (10, 25, 50, 100, 200, 400)

#: The 8-term member: approx van der Pol plus a sine, a Coulomb term and a gain growing with x^2.
EIGHT_TERMS = AffineModel(
    {"x": -65.0, "v": 0.975, "x^3": -0.4, "x^2*v": -0.75, "sin(x)": 0.5, "tanh(v/eps)": -0.2},
    {"1": 0.75, "x^2": 0.05}, x_range=(-5.0, 5.0), v_range=(-100.0, 100.0), name="eight-term")


def _nominal(n: int) -> NominalTrajectory:
    """The generator's nominal, long enough for n horizons of the longest G."""
    return NominalTrajectory.from_model(preset("generator"), 300.0, 1e-3,
                                        (n * REPLAN + max(GSCAN)) * 1e-3 + 0.1)


def _chain(model, G, solver, options, nominal, n):
    problem = HorizonProblem(model, G=G)
    solver = SOLVERS[solver](options)
    return problem, solver, _native.chained_horizons(problem, solver, nominal.positions, REPLAN, n)


def time_solve(problem, solver, horizons, backend, repeat=REPEAT):
    """Per horizon, the fastest of ``repeat`` calls of ``solver.solve`` (wall, CPU s),
    and the results."""
    wall = np.full(len(horizons), math.inf)
    cpu = np.full(len(horizons), math.inf)
    results = []
    solve, clock, cpu_clock = solver.solve, time.perf_counter, time.thread_time
    for i, (x1, x2, xn, X0) in enumerate(horizons):
        for _ in range(repeat):
            c0, t0 = cpu_clock(), clock()
            r = solve(problem, x1, x2, xn, X0, False, backend)
            t1, c1 = clock(), cpu_clock()
            wall[i], cpu[i] = min(wall[i], t1 - t0), min(cpu[i], c1 - c0)
        results.append(r)
    return wall, cpu, results


def time_core(problem, solver, horizons, repeat=REPEAT):
    """Per horizon, the fastest of ``repeat`` core solves timed in C (wall, CPU s), and
    the iterations."""
    runs = [_native.solve_times(solver, problem, horizons) for _ in range(repeat)]
    wall = np.min([r["wall"] for r in runs], axis=0)
    cpu = np.min([r["cpu"] for r in runs], axis=0)
    return wall, cpu, runs[0]["iterations"]


def _describe(solver, results) -> str:
    statuses = sorted(set(r.status for r in results))
    if solver.name != "newton":
        ratio = np.array([r.grad_norm[-1] / max(r.grad_norm[0], 1e-300) for r in results])
        return f"||grad Psi|| last/first median {np.median(ratio):.3f}; statuses {statuses}"
    g = np.array([r.grad_norm[-1] for r in results])
    its = np.array([r.iterations for r in results])
    floor = sum("round-off floor" in r.message for r in results)
    return (f"iterations median {np.median(its):.0f} max {its.max()}; ||grad Psi|| < 1e-9 on "
            f"{np.mean(g < 1e-9) * 100:.0f}% ({floor} stopped at the float64 floor, max "
            f"{g.max():.1e}); max |c_j| {max(r.residual_max for r in results):.1e} m; "
            f"statuses {statuses}")


def bench_solves(nominal, n10, n200, n_ref) -> list[dict]:
    """Each of SOLVES through solve, in the numpy reference and in the core alone."""
    out = []
    for label, G, name, options, target in SOLVES:
        problem, solver, horizons = _chain(preset("approx"), G, name, options, nominal,
                                           n10 if G == 10 else n200)
        wall, cpu, results = time_solve(problem, solver, horizons, "c")
        ref, _, _ = time_solve(problem, solver, horizons[::max(1, len(horizons) // n_ref)],
                               "numpy", repeat=1)
        core_wall, core_cpu, _ = time_core(problem, solver, horizons)
        out.append({"label": label, "G": G, "target": target, "n": len(horizons),
                    "solve": float(np.median(wall)), "solve_cpu": float(np.median(cpu)),
                    "numpy": float(np.median(ref)), "core": float(np.median(core_wall)),
                    "core_cpu": float(np.median(core_cpu)),
                    "about": _describe(solver, results)})
    return out


def bench_powers(nominal) -> tuple[float, float, int, float]:
    """The floor of fpt G = 10 x 100: its 8 x 100 powers alone (best of 200; wall, CPU s),
    their number and exponent."""
    problem = HorizonProblem(preset("approx"), G=10)
    _, _, horizons = _chain(preset("approx"), 10, "fpt", FPTOptions(a_opt=-1e-2), nominal, 1)
    _x1, _x2, xn, X0 = horizons[0]
    e = (xn[2:] - X0[:problem.m]) / problem.a_x
    best = [_native.powers(e, problem.alpha_x, 100) for _ in range(200)]
    return (min(b[0] for b in best), min(b[1] for b in best), problem.m * 100,
            problem.alpha_x - 2.0)


def bench_tracker(n_steps: int) -> tuple[float, float]:
    """Replays the inputs of a closed loop (exact plant, approx model) through step();
    the fastest of 5 passes, seconds per step (wall, CPU)."""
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
    wall = cpu = math.inf
    for _ in range(5):
        tracker.reset()
        step = tracker.step
        c0, t0 = time.thread_time(), time.perf_counter()
        for args in inputs:
            step(*args)
        wall = min(wall, (time.perf_counter() - t0) / len(inputs))
        cpu = min(cpu, (time.thread_time() - c0) / len(inputs))
    return wall, cpu


def bench_gscan(nominal, n) -> list[dict]:
    """newton to 1e-9 for each G of GSCAN: through solve and the core alone."""
    options = NewtonOptions(tol=1e-9)
    out = []
    for G in GSCAN:
        problem, solver, horizons = _chain(preset("approx"), G, "newton", options, nominal, n)
        wall, _, results = time_solve(problem, solver, horizons, "c")
        core_wall, core_cpu, its = time_core(problem, solver, horizons)
        out.append({"G": G, "solve": float(np.median(wall)), "core": float(np.median(core_wall)),
                    "core_cpu": float(np.median(core_cpu)),
                    "iterations": float(np.median(its))})
    return out


def bench_family(nominal, n) -> list[dict]:
    """The core alone on van der Pol and on the 8-term member, fpt and newton G = 10
    (each model on its own chained horizons)."""
    out = []
    for name, options in (("fpt", FPTOptions(a_opt=-1e-2)), ("newton", NewtonOptions(tol=1e-9))):
        row = {"solver": name}
        for key, model in (("vdp", preset("approx")), ("eight", EIGHT_TERMS)):
            problem, solver, horizons = _chain(model, 10, name, options, nominal, n)
            wall, cpu, its = time_core(problem, solver, horizons)
            row[key] = float(np.median(wall))
            row[key + "_cpu"] = float(np.median(cpu))
            row[key + "_iterations"] = float(np.median(its))
        out.append(row)
    return out


def _sizes(quick: bool) -> dict:
    """Horizons per measurement: G = 10, G = 200, the numpy subset, the G-scan and the
    family comparison."""
    if quick:
        return {"n10": 60, "n200": 30, "n_ref": 20, "gscan": 20, "family": 60}
    return {"n10": 600, "n200": 300, "n_ref": 60, "gscan": 100, "family": 600}


def rows(quick: bool = False) -> list:
    """The figures of ``python -m benchmarks``: each solve through ``solve`` against the
    numpy reference and in the core alone, the fpt floor, the tracker, the G-scan, the
    8-term member against van der Pol."""
    from _table import Row

    n = _sizes(quick)
    nominal = _nominal(max(n["n10"], n["family"]))
    out = []
    for s in bench_solves(nominal, n["n10"], n["n200"], n["n_ref"]):
        out.append(Row(f"{s['label']} per horizon, solve() on the core", s["solve"] * 1e6, "us",
                       target=s["target"] * 1e6, baseline=s["numpy"] * 1e6,
                       baseline_name="numpy reference", on="value", cpu=s["solve_cpu"] * 1e6,
                       note=s["about"]))
        out.append(Row(f"{s['label']} per horizon, the core alone", s["core"] * 1e6, "us",
                       target=s["target"] * 1e6, baseline=s["solve"] * 1e6,
                       baseline_name="solve()", on="value", cpu=s["core_cpu"] * 1e6))
    wall, cpu, count, power = bench_powers(nominal)
    out.append(Row("fpt G=10 x 100 floor: its powers alone", wall * 1e6, "us", cpu=cpu * 1e6,
                   note=f"{count} powers |e|^{power:g}"))
    wall, cpu = bench_tracker(2000 if quick else 5000)
    out.append(Row("tracker step (Python)", wall * 1e6, "us", target=5.0, on="value",
                   cpu=cpu * 1e6))
    for g in bench_gscan(nominal, n["gscan"]):
        out.append(Row(f"newton G={g['G']} per grid point, the core alone", g["core"] / g["G"] * 1e6,
                       "us", baseline=g["solve"] / g["G"] * 1e6, baseline_name="solve()",
                       cpu=g["core_cpu"] / g["G"] * 1e6,
                       note=f"iterations median {g['iterations']:.0f}"))
    for f in bench_family(nominal, n["family"]):
        out.append(Row(f"{f['solver']} G=10, 8-term member, the core alone", f["eight"] * 1e6,
                       "us", baseline=f["vdp"] * 1e6, baseline_name="van der Pol",
                       cpu=f["eight_cpu"] * 1e6))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer horizons")
    args = parser.parse_args(argv)
    n = _sizes(args.quick)
    nominal = _nominal(max(n["n10"], n["family"]))
    print(f"fpt_controller benchmark, paper scenario; medians over chained horizons "
          f"({n['n10']} for G=10, {n['n200']} for G=200; best of {REPEAT} each; numpy "
          f"reference on {n['n_ref']}); load average {os.getloadavg()[0]:.2f}")
    print(f"{'':<16} {'solve [us]':>10} {'cpu':>7} {'core [us]':>10} {'cpu':>7} "
          f"{'numpy [us]':>11} {'numpy/solve':>11} {'target':>7}  met  ")
    for s in bench_solves(nominal, n["n10"], n["n200"], n["n_ref"]):
        met = "yes" if s["solve"] <= s["target"] else "NO"
        core_met = "yes" if s["core"] <= s["target"] else "NO"
        print(f"{s['label']:<16} {s['solve'] * 1e6:>10.1f} {s['solve_cpu'] * 1e6:>7.1f} "
              f"{s['core'] * 1e6:>10.1f} {s['core_cpu'] * 1e6:>7.1f} {s['numpy'] * 1e6:>11.1f} "
              f"{s['numpy'] / s['solve']:>10.0f}x {s['target'] * 1e6:>7.0f}  "
              f"{met}/{core_met}  {s['about']}")
    wall, cpu, count, power = bench_powers(nominal)
    print(f"floor of fpt G=10 x 100: its {count} powers |e|^{power:g} alone {wall * 1e6:.1f} us "
          f"(CPU {cpu * 1e6:.1f} us, {wall / count * 1e9:.1f} ns each)")
    wall, cpu = bench_tracker(5000)
    print(f"tracker step (Python floats and math): {wall * 1e6:.2f} us (CPU {cpu * 1e6:.2f} us; "
          f"target 5 us: {'met' if wall <= 5e-6 else 'MISSED'})")
    print(f"\nnewton G-scan, medians over {n['gscan']} chained horizons per G (best of {REPEAT})")
    print(f"{'G':>5} {'solve [us]':>11} {'per G':>7} {'core [us]':>10} {'per G':>7} "
          f"{'core cpu':>9}  iterations median")
    for g in bench_gscan(nominal, n["gscan"]):
        print(f"{g['G']:>5} {g['solve'] * 1e6:>11.1f} {g['solve'] / g['G'] * 1e6:>7.2f} "
              f"{g['core'] * 1e6:>10.1f} {g['core'] / g['G'] * 1e6:>7.2f} "
              f"{g['core_cpu'] * 1e6:>9.1f}  {g['iterations']:.0f}")
    print(f"\nthe model family on the core alone, G = 10, medians over {n['family']} chained "
          "horizons (each model its own)")
    for f in bench_family(nominal, n["family"]):
        print(f"  {f['solver']:<7} van der Pol {f['vdp'] * 1e6:7.1f} us (CPU "
              f"{f['vdp_cpu'] * 1e6:.1f}, {f['vdp_iterations']:.0f} iterations), 8-term "
              f"{f['eight'] * 1e6:7.1f} us (CPU {f['eight_cpu'] * 1e6:.1f}, "
              f"{f['eight_iterations']:.0f} iterations): {f['eight'] / f['vdp']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
