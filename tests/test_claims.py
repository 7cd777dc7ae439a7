"""The claim verdicts are computed: synthetic run folders that satisfy and violate
each criterion make the verdict flip."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cosim import claims
from cosim.claims import CASE_FAST, CASE_OFF, CASE_SLOW, DOES_NOT_HOLD, HOLDS, PARTLY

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
              status="ok") -> Path:
    """A run folder in the binding format with chosen error levels.

    plan_err: amplitude of x_opt - x^N; track_err: of x - x_opt (track_err_late, if
    given, in the second half); acc_err: relative size of xdd - xdd_des; deform:
    relative size of r - xdd_des; u_noise/lam_noise: amplitude of the planned
    controls/multipliers (white noise, or a slow sine if smooth_plan).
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
             "xdd_des": xdd_des, "r": r, "u": 100 * np.cos(w * t),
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
                         grad1 * (1 + 0.01 * k), 1e-12, eig_min, eig_max, 1e-3, 1.0,
                         np.abs(lam[k]).max(), np.abs(u[k]).max()])
    np.savez(path / "horizons_detail.npz", u=u, lambda_=lam,
             grad_norm=np.tile(np.linspace(grad0, grad1, 101), (nh, 1)),
             eig_min=np.full((nh, 101), eig_min), eig_max=np.full((nh, 101), eig_max),
             x_plan=np.zeros((nh, R + 2)))
    scenario = {"horizon": {"a_opt": a_opt, "a_x": 0.5, "a_u": 100.0, "iterations": 100,
                            "G": R + 2, "replan_every": R, "solver": "fpt"},
                "tracker": {"adaptive": adaptive, "t_on": 8 * DT},
                "timing": {"t_end": N * DT, "dt": DT}}
    (path / "run.json").write_text(json.dumps({"scenario": scenario, "status": status,
                                               "message": "", "summary": {"wall_time": 1.0}}))
    return path


GOOD = {
    CASE_SLOW: dict(a_opt=-1e-5, plan_err=1.5, grad0=15.0, grad1=14.0),
    CASE_FAST: dict(),
    CASE_OFF: dict(adaptive=False, track_err=0.3),
}


def verdict(tmp_path: Path, claim_id: str, **changes) -> claims.Verdict:
    """The verdict of one claim with GOOD runs, one case modified by changes
    given as case=dict(...)."""
    runs = {}
    for case, kw in GOOD.items():
        runs[case] = write_run(tmp_path / case, **{**kw, **changes.get(case, {})})
    (v,) = [v for v in claims.judge_all(runs) if v.claim_id == claim_id]
    return v


def test_every_claim_has_a_judge_and_criterion():
    ids = [c.id for c in claims.CLAIMS]
    assert ids == ["fig2_slow", "fig3_tracking", "fig3_grad", "adaptive_on", "adaptive_off",
                   "eig_min_zero", "fluctuations"]
    for c in claims.CLAIMS:
        assert c.statement and c.criterion and c.metrics and c.cases


def test_good_runs_make_every_claim_hold(tmp_path):
    runs = {case: write_run(tmp_path / case, **kw) for case, kw in GOOD.items()}
    got = {v.claim_id: v.verdict for v in claims.judge_all(runs)}
    assert got == {c.id: HOLDS for c in claims.CLAIMS}


FLIPS = [
    # claim, case modifications, expected verdict
    ("fig2_slow", {CASE_SLOW: dict(plan_err=0.1)}, PARTLY),
    ("fig2_slow", {CASE_SLOW: dict(grad1=1.0)}, PARTLY),
    ("fig2_slow", {CASE_SLOW: dict(plan_err=0.1, grad1=1.0)}, DOES_NOT_HOLD),
    ("fig3_tracking", {CASE_FAST: dict(plan_err=0.5005)}, PARTLY),     # just over, briefly
    ("fig3_tracking", {CASE_FAST: dict(plan_err=1.0)}, DOES_NOT_HOLD),
    ("fig3_tracking", {CASE_FAST: dict(plan_err=0.1, track_err=0.8)}, DOES_NOT_HOLD),
    ("fig3_grad", {CASE_FAST: dict(grad1=1.0)}, PARTLY),
    ("fig3_grad", {CASE_FAST: dict(grad1=10.0)}, DOES_NOT_HOLD),
    ("fig3_grad", {CASE_FAST: dict(grad0=1.0, grad1=0.01)}, HOLDS),
    ("adaptive_on", {CASE_FAST: dict(track_err=0.2)}, PARTLY),
    ("adaptive_on", {CASE_SLOW: dict(acc_err=0.5)}, PARTLY),
    ("adaptive_on", {CASE_FAST: dict(deform=0.0)}, PARTLY),
    ("adaptive_on", {CASE_FAST: dict(track_err=0.2, acc_err=0.5, deform=0.0),
                     CASE_SLOW: dict(track_err=0.2, acc_err=0.5, deform=0.0)}, DOES_NOT_HOLD),
    ("adaptive_off", {CASE_OFF: dict(track_err=0.3, track_err_late=0.01)}, PARTLY),
    ("adaptive_off", {CASE_OFF: dict(track_err=0.01)}, DOES_NOT_HOLD),
    ("eig_min_zero", {CASE_FAST: dict(eig_min=1e-6)}, PARTLY),
    ("eig_min_zero", {CASE_FAST: dict(eig_min=1.0)}, DOES_NOT_HOLD),
    ("fluctuations", {CASE_FAST: dict(u_noise=1e-3)}, PARTLY),          # controls stay ~0
    ("fluctuations", {CASE_FAST: dict(smooth_plan=True)}, DOES_NOT_HOLD),
]


@pytest.mark.parametrize("claim_id, changes, expected", FLIPS,
                         ids=[f"{c}-{i}" for i, (c, _, _) in enumerate(FLIPS)])
def test_verdict_flips_when_a_criterion_is_violated(tmp_path, claim_id, changes, expected):
    v = verdict(tmp_path, claim_id, **changes)
    assert v.verdict == expected, (v.values, v.checks)


def test_diverged_off_run_counts_as_not_approaching(tmp_path):
    runs = {case: write_run(tmp_path / case, **kw) for case, kw in GOOD.items()}
    off = runs[CASE_OFF]
    # cut the run at 0.3 s with a non-finite last position, as a diverged plant leaves it
    lines = (off / "steps.csv").read_text().splitlines()[:301]
    lines[-1] = ",".join(["0.3"] + ["nan"] * (len(STEP_COLS) - 1))
    (off / "steps.csv").write_text("\n".join(lines) + "\n")
    (v,) = [v for v in claims.judge_all(runs) if v.claim_id == "adaptive_off"]
    assert v.verdict == HOLDS


def test_missing_data_is_not_judged(tmp_path):
    runs = {CASE_FAST: write_run(tmp_path / "f", eig_min=np.nan, eig_max=np.nan)}
    got = {v.claim_id: v.verdict for v in claims.judge_all(runs)}
    assert got["eig_min_zero"] == claims.NOT_JUDGED
    assert got["fig2_slow"] == claims.NOT_JUDGED          # its run is absent
    assert got["fig3_grad"] == HOLDS


def test_case_metrics_read_the_csv(tmp_path):
    run = write_run(tmp_path / "r", plan_err=0.25, track_err=0.002)
    m = claims.case_metrics(run)
    assert m["max_plan_err"] == pytest.approx(0.25, rel=1e-3)
    assert m["rms_plan_err"] == pytest.approx(0.25 / np.sqrt(2), rel=2e-2)
    assert m["max_track_err"] == pytest.approx(0.002, rel=1e-3)
    assert m["grad_first_h1"] == pytest.approx(15.0)
    assert m["n_horizons"] == N // R
    assert m["peak_force"] == pytest.approx(100.0)
