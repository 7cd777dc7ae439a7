"""Synthetic run folders in the binding run-folder format, for the claim and
report tests (the verdict code must flip on them)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

DT = 1e-3
N = 1000          # 1 s of steps
R = 8             # steps per horizon
STEP_COLS = ["time", "x_nom", "x_opt", "xd_opt", "xdd_opt", "x", "xd", "xdd", "xdd_des", "r",
             "u", "controller_time"]
HOR_COLS = ["index", "t_start", "status", "iterations", "grad_norm_first", "grad_norm_last",
            "residual_max", "eig_min", "eig_max", "solve_time", "psi", "lambda_max_abs",
            "u_max_abs"]


def write_run(path: Path, *, a_opt=-1e-2, adaptive=True, plan_err=0.1, track_err=0.001,
              track_err_late=None, grad0=15.0, grad1=0.13, eig_min=1e-14, eig_max=30.0,
              acc_err=0.01, deform=0.6, u_noise=50.0, lam_noise=5.0, smooth_plan=False,
              status="ok", u_amp=100.0, u_spike=0.0, residual=1e-12,
              cost_gap=0.0, comparison=True) -> Path:
    """A run folder in the binding format with chosen error levels.

    plan_err: amplitude of x_opt - x^N; track_err: of x - x_opt (track_err_late, if
    given, in the second half); acc_err: relative size of xdd - xdd_des; deform:
    relative size of r - xdd_des; u_noise/lam_noise: amplitude of the planned
    controls/multipliers (white noise, or a slow sine if smooth_plan); u_amp: amplitude
    of the applied force, u_spike: a force added on one step; residual: the plans'
    max |c_j|; cost_gap: relative excess of the plans' cost over the exact optimum in
    the comparison table (exact_comparison.csv, written when ``comparison``).
    """
    rng = np.random.default_rng(1)
    path.mkdir(parents=True, exist_ok=True)
    t = np.arange(N) * DT
    w = 2 * np.pi * 1.5
    x_nom = 2.0 * (1 - np.cos(w * t))
    x_opt = x_nom + plan_err * np.sin(3 * w * t)
    late = track_err if track_err_late is None else track_err_late
    x = x_opt + np.where(t < 0.5, track_err, late) * np.sin(5 * w * t)
    xdd_des = 2.0 * w**2 * np.cos(w * t)
    xdd = xdd_des * (1 + acc_err * np.sin(7 * w * t))
    r = xdd_des * (1 - deform)
    steps = {"time": t, "x_nom": x_nom, "x_opt": x_opt, "xd_opt": np.gradient(x_opt, DT),
             "xdd_opt": xdd_des, "x": x, "xd": np.gradient(x, DT), "xdd": xdd,
             "xdd_des": xdd_des, "r": r, "u": u_amp * np.cos(w * t) + u_spike * (t == t[N // 2]),
             "controller_time": np.full(N, 2e-4)}
    with open(path / "steps.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(STEP_COLS)
        for i in range(N):
            wr.writerow([repr(float(steps[c][i])) for c in STEP_COLS])
    nh = N // R
    if smooth_plan:
        tt = np.arange(nh * R) * DT
        u = (u_noise * np.sin(w * tt)).reshape(nh, R)
        lam = (lam_noise * np.sin(w * tt)).reshape(nh, R)
    else:
        u = u_noise * rng.standard_normal((nh, R))
        lam = lam_noise * rng.standard_normal((nh, R))
    with open(path / "horizons.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(HOR_COLS)
        for k in range(nh):
            wr.writerow([k, k * R * DT, "converged", 100, grad0 * (1 + 0.01 * k),
                         grad1 * (1 + 0.01 * k), residual, eig_min, eig_max, 1e-3, 1.0,
                         np.abs(lam[k]).max(), np.abs(u[k]).max()])
    np.savez(path / "horizons_detail.npz", u=u, lambda_=lam,
             grad_norm=np.tile(np.linspace(grad0, grad1, 101), (nh, 1)),
             eig_min=np.full((nh, 101), eig_min), eig_max=np.full((nh, 101), eig_max),
             x_plan=np.zeros((nh, R + 2)))
    scenario = {"horizon": {"a_opt": a_opt, "a_x": 0.5, "a_u": 100.0, "iterations": 100,
                            "G": R + 2, "replan_every": R, "solver": "fpt"},
                "tracker": {"adaptive": adaptive, "t_on": 8 * DT},
                "timing": {"t_end": N * DT, "dt": DT}}
    if comparison:
        exact = 1.0 + 0.1 * np.arange(nh)
        cols = {"horizon": np.arange(nh), "t_start": np.arange(nh) * R * DT,
                "psi_plan": exact * (1 + cost_gap), "psi_exact": exact,
                "grad_plan": np.full(nh, grad1), "grad_exact": np.full(nh, 1e-12),
                "residual_plan": np.full(nh, residual), "residual_exact": np.full(nh, 1e-15),
                "cost_plan": exact * (1 + cost_gap), "cost_exact": exact,
                "cost_propagated": exact * (1 + cost_gap), "gap": np.full(nh, cost_gap),
                "plan_distance": np.full(nh, 1e-9 + cost_gap * 0.1),
                "exact_status": ["converged"] * nh, "cost_nlp": exact,
                "plan_distance_nlp": np.full(nh, 1e-9)}
        with open(path / "exact_comparison.csv", "w", newline="") as fh:
            wr = csv.writer(fh)
            wr.writerow(list(cols))
            for k in range(nh):
                wr.writerow([cols[c][k] for c in cols])
    (path / "run.json").write_text(json.dumps({"scenario": scenario, "status": status,
                                               "message": "", "summary": {"wall_time": 1.0}}))
    return path
