"""The claim verdicts are computed: synthetic run folders that satisfy and violate
each criterion make the verdict flip."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from _synthetic import N, R, STEP_COLS, write_run

from cosim.reproduction import claims
from cosim.reproduction.claims import CASE_FAST, CASE_OFF, CASE_SLOW, DOES_NOT_HOLD, HOLDS, PARTLY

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
    assert ids == ["fpt_replaces_nlp", "evades_overloads", "fig2_slow", "fig2_grad_contrast",
                   "fig3_tracking", "fig3_grad", "adaptive_on", "adaptive_off",
                   "eig_min_zero", "fluctuations"]
    for c in claims.CLAIMS:
        assert c.statement and c.criterion and c.metrics and c.cases
        assert c.criterion_text() == c.criterion(claims.THRESHOLDS)


def test_criterion_texts_are_formatted_from_the_thresholds():
    by_id = {c.id: c for c in claims.CLAIMS}
    th = dataclasses.replace(claims.THRESHOLDS, barely_reduced_ratio=0.7)
    assert ">= 0.5 " in by_id["fig2_slow"].criterion_text()
    assert ">= 0.7 " in by_id["fig2_slow"].criterion_text(th)
    th = dataclasses.replace(claims.THRESHOLDS, practically_share=0.07)
    assert "at most 7 % of the steps" in by_id["fig3_tracking"].criterion_text(th)
    # every threshold appears in some criterion: changing it changes the text
    before = [c.criterion_text() for c in claims.CLAIMS]
    for f in dataclasses.fields(claims.Thresholds):
        changed = getattr(claims.THRESHOLDS, f.name) * 1.37
        th = dataclasses.replace(claims.THRESHOLDS, **{f.name: changed})
        assert [c.criterion_text(th) for c in claims.CLAIMS] != before, f.name


def test_good_runs_make_every_claim_hold(tmp_path):
    runs = {case: write_run(tmp_path / case, **kw) for case, kw in GOOD.items()}
    got = {v.claim_id: v.verdict for v in claims.judge_all(runs)}
    assert got == {c.id: HOLDS for c in claims.CLAIMS}


FLIPS = [
    # claim, case modifications, expected verdict
    ("fig2_slow", {CASE_SLOW: dict(plan_err=0.1)}, PARTLY),
    ("fig2_slow", {CASE_SLOW: dict(grad1=1.0)}, PARTLY),
    ("fig2_slow", {CASE_SLOW: dict(plan_err=0.1, grad1=1.0)}, DOES_NOT_HOLD),
    ("fig2_grad_contrast", {CASE_SLOW: dict(grad1=0.5)}, PARTLY),
    ("fig2_grad_contrast", {CASE_SLOW: dict(grad1=0.13)}, DOES_NOT_HOLD),
    ("fpt_replaces_nlp", {CASE_FAST: dict(residual=1e-3)}, PARTLY),      # infeasible plans
    ("fpt_replaces_nlp", {CASE_FAST: dict(cost_gap=0.2)}, PARTLY),       # far from optimal
    ("fpt_replaces_nlp", {CASE_FAST: dict(residual=1e-3, cost_gap=-0.2)}, DOES_NOT_HOLD),
    ("fpt_replaces_nlp", {CASE_FAST: dict(comparison=False)}, claims.NOT_JUDGED),
    ("evades_overloads", {CASE_FAST: dict(u_spike=5000.0)}, DOES_NOT_HOLD),  # one overload
    ("evades_overloads", {CASE_FAST: dict(u_amp=5000.0)}, DOES_NOT_HOLD),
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


def test_an_incomplete_run_caps_the_verdict_at_partly(tmp_path):
    runs = {case: write_run(tmp_path / case, **kw) for case, kw in GOOD.items()}
    meta = json.loads((runs[CASE_FAST] / "run.json").read_text())
    meta["status"] = "controller_diverged"
    (runs[CASE_FAST] / "run.json").write_text(json.dumps(meta))
    got = {v.claim_id: v for v in claims.judge_all(runs)}
    for cid in ("fig3_tracking", "fig3_grad", "adaptive_on", "eig_min_zero", "fluctuations",
                "fpt_replaces_nlp", "evades_overloads", "fig2_grad_contrast"):
        assert got[cid].verdict == PARTLY, cid
        assert got[cid].checks["run(s) completed"] is False
    assert got["fig2_slow"].verdict == HOLDS          # reads the other run
    assert got["adaptive_off"].verdict == HOLDS       # a failing run is its point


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
    assert m["grad_norm_first_h1"] == pytest.approx(15.0)
    assert m["n_horizons"] == N // R
    assert m["peak_force"] == pytest.approx(100.0)


def test_a_setting_the_run_lacks_is_the_paper_scenario(tmp_path):
    from cosim.scenario import PAPER_SCENARIO

    run = claims.open_run(write_run(tmp_path / "r", a_opt=-1e-5))
    assert run.setting("horizon.a_opt") == -1e-5                       # the run's own
    assert "alpha_x" not in run.scenario["horizon"]
    assert run.setting("horizon.alpha_x") == PAPER_SCENARIO.horizon.alpha_x
    assert claims.scenario_setting(PAPER_SCENARIO, "timing.dt") == PAPER_SCENARIO.timing.dt
    with pytest.raises(KeyError):
        run.setting("horizon.no_such_key")


def test_the_wellposed_runs_are_judged_under_the_paper_case_keys(tmp_path):
    good = write_run(tmp_path / "wp", residual=1e-12)
    off = write_run(tmp_path / "wp_off", adaptive=False, track_err=0.3)
    runs = claims.wellposed_runs({claims.CASE_WELLPOSED: good, claims.CASE_WELLPOSED_OFF: off,
                                  CASE_FAST: tmp_path / "unused"})
    assert runs == {CASE_FAST: good, CASE_OFF: off}
    wanted = [c for c in claims.CLAIMS if c.id in claims.WELLPOSED_CLAIMS]
    got = {v.claim_id: v.verdict for v in claims.judge_all(runs, claims=wanted)}
    assert set(got) == set(claims.WELLPOSED_CLAIMS)
    assert set(got.values()) == {HOLDS}
    # an infeasible "well-posed" plan flips its verdict as for the paper's run
    bad = write_run(tmp_path / "bad", residual=1e-2)
    got = {v.claim_id: v.verdict for v in claims.judge_all(
        claims.wellposed_runs({claims.CASE_WELLPOSED: bad}), claims=wanted)}
    assert got["fpt_replaces_nlp"] == PARTLY
    assert got["adaptive_off"] == claims.NOT_JUDGED          # its run is absent


def _overloads(path: Path, **kw) -> claims.Verdict:
    runs = {CASE_FAST: write_run(path, **kw)}
    return next(v for v in claims.judge_all(runs) if v.claim_id == "evades_overloads")


def test_the_overload_reference_is_the_force_the_nominal_needs(tmp_path):
    from fpt_controller import preset, required_force

    view = claims.open_run(write_run(tmp_path / "r"))
    need = claims.required_force_of(view)
    np.testing.assert_allclose(need, required_force(preset("approx"), view.steps["x_nom"], 1e-3))
    v = _overloads(tmp_path / "r")
    assert v.values["peak_required_force"] == pytest.approx(float(np.max(np.abs(need))))
    assert v.values["rms_required_force"] == pytest.approx(float(np.sqrt(np.mean(need ** 2))))


@pytest.mark.parametrize("spike_over_bound, expected", [(0.95, HOLDS), (1.01, DOES_NOT_HOLD)])
def test_evades_overloads_is_judged_by_the_peak(tmp_path, spike_over_bound, expected):
    """One step's force just inside or just beyond the bound decides, though the
    RMS force stays far inside its own bound in both runs."""
    need = _overloads(tmp_path / "ref").values["peak_required_force"]
    bound = claims.THRESHOLDS.overload_factor * max(100.0, need)     # A_u = 100 N
    # the synthetic force is 100 cos(w t); the spike adds to it at t = 0.5 s, where it is 0
    v = _overloads(tmp_path / "run", u_spike=spike_over_bound * bound)
    assert v.values["peak_force"] == pytest.approx(spike_over_bound * bound, rel=1e-9)
    assert v.values["overload_ratio"] == pytest.approx(
        spike_over_bound * claims.THRESHOLDS.overload_factor, rel=1e-9)
    assert v.verdict == expected, (v.values, v.checks)
    # the RMS is context: well within its bound either way, and not a check
    assert v.values["rms_force_ratio"] < 1.0
    assert [k for k in v.checks if k != "run(s) completed"] == [
        f"peak |u| <= 1.5 max(A_u, peak force needed) = {bound:.4g} N"]


def test_the_overload_criterion_says_the_peak_decides():
    by_id = {c.id: c for c in claims.CLAIMS}
    text = by_id["evades_overloads"].criterion_text()
    assert "peak applied |u| <= 1.5 max(A_u, peak force the nominal needs)" in text
    assert "context" in text and "does not decide" in text
    th = dataclasses.replace(claims.THRESHOLDS, overload_factor=2.5)
    assert "<= 2.5 max(A_u" in by_id["evades_overloads"].criterion_text(th)
