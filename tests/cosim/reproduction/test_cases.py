"""``fpt-cosim reproduce --quick`` against the real plant FMU: the report has a
verdict for every claim, its numbers are those of the run folders, and the
well-posed variant's plans are dynamically feasible constrained optima."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from cosim.reproduction import claims
from cosim.reproduction.report import fmt
from cosim.reproduction.cases import choose_G, verify_wellposed
from cosim.reproduction.nlp_check import _vdp

VERDICTS = {claims.HOLDS, claims.PARTLY, claims.DOES_NOT_HOLD}


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = {}
    for k in rows[0]:
        try:
            out[k] = np.array([float(r[k]) for r in rows])
        except ValueError:
            out[k] = np.array([r[k] for r in rows])
    return out


def _table(md: str, heading: str) -> list[list[str]]:
    """Rows (cells, header first) of the first table after ``heading``."""
    part = md.split(heading, 1)[1]
    rows = []
    for line in part.splitlines()[1:]:
        if line.startswith("|"):
            if set(line) <= set("|-"):
                continue
            cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
            rows.append([c.strip().replace("\\|", "|") for c in cells])
        elif rows:
            break
    return rows


def test_report_has_a_verdict_for_every_claim(repro):
    md = (repro / "report.md").read_text()
    rows = _table(md, "## The paper's claims")
    header, body = rows[0], rows[1:]
    assert header[-1] == "verdict"
    got = {r[0].split(" ")[0]: r[-1] for r in body}
    assert set(got) == {c.id for c in claims.CLAIMS}
    assert set(got.values()) <= VERDICTS
    assert "QUICK RUN" in md                         # --quick says so
    html = (repro / "report.html").read_text()
    # Figs 2-7 of four cases (Fig. 6 only where eigenvalues were recorded: one case),
    # the trade-off, exact-comparison and robustness figures, all embedded
    assert html.count("data:image/png;base64,") == 4 * 5 + 1 + 3
    assert html.count("Fig. 6 (eigenvalues of J^T J) is not shown") == 3
    assert "alt='Tracking error against peak force" in html
    assert "src='" not in html.replace("src='data:", "")   # nothing linked from outside


def test_verdicts_in_report_are_those_computed_from_the_runs(repro):
    man = json.loads((repro / "reproduce.json").read_text())
    runs = {k: repro / v["dir"] for k, v in man["cases"].items() if v["role"] == "paper"}
    computed = {v.claim_id: v.verdict for v in claims.judge_all(runs)}
    rows = _table((repro / "report.md").read_text(), "## The paper's claims")[1:]
    assert {r[0].split(" ")[0]: r[-1] for r in rows} == computed


def test_report_numbers_match_the_csvs(repro):
    md = (repro / "report.md").read_text()
    man = json.loads((repro / "reproduce.json").read_text())
    rows = _table(md, "## Metrics per case")
    header = rows[0]
    table = {r[0]: dict(zip(header, r)) for r in rows[1:]}
    for key in (claims.CASE_FAST, "wellposed"):
        case = man["cases"][key]
        s = _read_csv(repro / case["dir"] / "steps.csv")
        h = _read_csv(repro / case["dir"] / "horizons.csv")
        col = case["label"]
        assert table["max |x_opt - x^N|"][col] == fmt(float(np.max(np.abs(s["x_opt"] - s["x_nom"]))))
        assert table["RMS |x - x^N|"][col] == fmt(float(np.sqrt(np.mean((s["x"] - s["x_nom"]) ** 2))))
        assert table["peak applied force |u|"][col] == fmt(float(np.max(np.abs(s["u"]))))
        assert table["||grad Psi|| end, first horizon"][col] == fmt(float(h["grad_norm_last"][0]))
        assert table["steps"][col] == str(len(s["time"]))
    # the trade-off table: peak force of each run
    trade = _table(md, "## Trade-off study")
    th = trade[0]
    for r in trade[1:]:
        row = dict(zip(th, r))
        s = _read_csv(repro / row["folder"] / "steps.csv")
        assert row["peak force [N]"] == fmt(float(np.max(np.abs(s["u"]))))


def test_grad_probe_is_in_the_report(repro):
    from cosim.reproduction.cases import PROBE_A_OPT, PROBE_OFFSETS

    probe = _read_csv(repro / "grad_probe.csv")
    assert len(probe["offset"]) == len(PROBE_OFFSETS) * len(PROBE_A_OPT)
    rows = _table((repro / "report.md").read_text(), "### Probe")
    assert len(rows) - 1 == len(probe["offset"])
    for r, g0 in zip(rows[1:], probe["grad_norm_first"]):
        assert r[2] == fmt(float(g0))


def test_G_is_the_one_the_measurement_chose(repro):
    g = _read_csv(repro / "g_study.csv")
    rows = [{"G": int(G), "rms_nominal_err": e} for G, e in zip(g["G"], g["rms_nominal_err"])]
    man = json.loads((repro / "reproduce.json").read_text())
    wp = claims.open_run(repro / man["cases"]["wellposed"]["dir"])
    assert int(wp.setting("horizon.G")) == choose_G(rows)
    assert wp.setting("horizon.solver") == "newton"
    assert wp.setting("horizon.start") == "measured"


def _max_dynamics_residual(view: claims.RunView, params: dict) -> float:
    """max |c_j| of every recorded plan, recomputed from x_plan and u."""
    dt = float(view.setting("timing.dt"))
    worst = 0.0
    for x, u in zip(view.detail["x_plan"], view.detail["u"]):
        n = x.size - 2
        f = _vdp(params, x[:n], (x[1:n + 1] - x[:n]) / dt, u)[0]
        worst = max(worst, float(np.max(np.abs(x[2:] - 2 * x[1:n + 1] + x[:n] - dt * dt * f))))
    return worst


def test_wellposed_plans_satisfy_the_dynamics(repro):
    import dataclasses

    from cosim.scenario import resolve_model

    params = dict(m=2.0, k=130.0, b=1.5, d=1.3, c=0.8, e=1.5)      # the approx preset
    folders = [p.parent for p in repro.glob("**/run.json")]
    wellposed = [claims.open_run(p) for p in folders]
    wellposed = [v for v in wellposed if v.setting("horizon.solver") == "newton"]
    assert len(wellposed) >= 4        # the G study, the trade-off and robustness runs
    for view in wellposed:
        assert view.meta["status"] == "ok", view.path
        own = dataclasses.asdict(resolve_model(view.setting("models.approx"), "approx"))
        assert _max_dynamics_residual(view, own) <= 1e-9, view.path
        assert np.nanmax(view.horizons["residual_max"]) <= 1e-9, view.path
    # the paper's plans, by contrast, do not obey them (what the report says)
    fast = claims.open_run(repro / claims.CASE_FAST)
    assert _max_dynamics_residual(fast, params) > 1e-6


def test_wellposed_newton_agrees_with_independent_nlp(repro):
    man = json.loads((repro / "reproduce.json").read_text())
    rows = verify_wellposed(repro / man["cases"]["wellposed"]["dir"], 3)
    assert len(rows) >= 2
    for r in rows:
        assert r["nlp_success"], r
        assert r["nlp_constraint_max"] <= 1e-9
        assert r["max_abs_dx"] <= 1e-6, r
        # Newton's plan is at least as good as the NLP optimum (to rounding)
        assert r["cost_rel_diff"] <= 1e-8, r
        assert abs(r["cost_rel_diff"]) <= 1e-6, r
    # the report's own check table was written and agrees as well
    ver = _read_csv(repro / "verification.csv")
    assert np.all(ver["max_abs_dx"] <= 1e-6)


def test_choose_G_takes_the_smallest_within_tolerance():
    rows = [{"G": 10, "rms_nominal_err": 2.0}, {"G": 100, "rms_nominal_err": 1.05},
            {"G": 200, "rms_nominal_err": 1.0}, {"G": 50, "rms_nominal_err": math.nan}]
    assert choose_G(rows, 0.10) == 100
    assert choose_G(rows, 0.01) == 200


def test_claims_json_holds_every_verdict_of_the_report(repro):
    data = json.loads((repro / "claims.json").read_text())
    assert [v["id"] for v in data["paper"]] == [c.id for c in claims.CLAIMS]
    assert {v["id"] for v in data["wellposed"]} == set(claims.WELLPOSED_CLAIMS)
    rows = _table((repro / "report.md").read_text(), "## The paper's claims")[1:]
    assert {r[0].split(" ")[0]: r[-1] for r in rows} == {v["id"]: v["verdict"]
                                                          for v in data["paper"]}
    for v in data["paper"] + data["wellposed"]:
        assert v["verdict"] in VERDICTS | {claims.NOT_JUDGED}
        assert v["criterion"] and v["statement"]
    # the headline claims come first in the conclusion, with their measured numbers
    md = (repro / "report.md").read_text()
    conclusion = md.split("## Conclusion", 1)[1].split("\n## ", 1)[0]
    fast = claims.case_metrics(repro / claims.CASE_FAST)
    assert fmt(fast["residual_max"]) in conclusion and fmt(fast["peak_force"]) in conclusion
    for cid in ("fpt_replaces_nlp", "evades_overloads"):
        assert f"{cid}: **" in conclusion


def test_exact_comparison_of_the_recorded_plans(repro):
    from cosim.reproduction.exact import read_comparison

    man = json.loads((repro / "reproduce.json").read_text())
    paper = read_comparison(repro / claims.CASE_FAST)
    wp = read_comparison(repro / man["cases"]["wellposed"]["dir"])
    for cmp in (paper, wp):
        assert cmp["horizon"].size >= 10
        assert np.all(cmp["exact_status"] == "converged")
        assert np.max(cmp["residual_exact"]) <= 1e-9       # the exact plans are feasible
        # a feasible plan costs at least the optimum of its horizon (to the solver's tolerance)
        assert np.all(cmp["cost_propagated"] >= cmp["cost_exact"] * (1 - 1e-6) - 1e-12)
    # the well-posed plans are the exact ones; the paper's are neither feasible nor optimal
    assert np.max(wp["plan_distance"]) <= 1e-6
    assert np.max(paper["residual_plan"]) > 1e-6
    assert np.max(paper["plan_distance"]) > 1e-3
    # the same numbers as the recorded plans: residuals of the paper's run as horizons.csv has them
    h = claims.open_run(repro / claims.CASE_FAST).horizons
    idx = paper["horizon"].astype(int)
    np.testing.assert_allclose(paper["residual_plan"], h["residual_max"][idx], rtol=1e-6,
                               atol=1e-15)
    # the independent NLP solver agrees with Newton where it was run
    ok = np.isfinite(paper["cost_nlp"])
    assert ok.any()
    np.testing.assert_allclose(paper["cost_nlp"][ok], paper["cost_exact"][ok], rtol=1e-6,
                               atol=1e-12)


def test_the_grad_contrast_tells_the_two_step_sizes_apart(repro):
    """Within a horizon both A_opt reduce ||grad Psi|| by a similar ratio (warm starts
    leave little to reduce), so the old ratio does not discriminate; the final level
    does, by more than the criterion's factor."""
    slow = claims.case_metrics(repro / claims.CASE_SLOW)
    fast = claims.case_metrics(repro / claims.CASE_FAST)
    assert abs(slow["grad_ratio_median"] - fast["grad_ratio_median"]) < 0.3
    v = next(v for v in claims.judge_all({claims.CASE_SLOW: repro / claims.CASE_SLOW,
                                          claims.CASE_FAST: repro / claims.CASE_FAST})
             if v.claim_id == "fig2_grad_contrast")
    assert v.values["grad_contrast"] >= claims.THRESHOLDS.grad_contrast_holds
    assert v.verdict == claims.HOLDS
    # the same run against itself gives no contrast
    same = next(v for v in claims.judge_all({claims.CASE_SLOW: repro / claims.CASE_FAST,
                                             claims.CASE_FAST: repro / claims.CASE_FAST})
                if v.claim_id == "fig2_grad_contrast")
    assert same.verdict == claims.DOES_NOT_HOLD


def test_robustness_runs_through_the_sweep_and_matches_the_wellposed_run(repro):
    from cosim.reproduction.robustness import cases as robustness_cases

    rows = _read_csv(repro / "robustness.csv")
    names = [c.name for c in robustness_cases(0.4, quick=True)]
    assert len(rows["case"]) == 2 * len(names)
    assert set(rows["case"]) == set(names)
    assert (repro / "robustness" / "perturbations" / "summary.csv").is_file()
    # the unperturbed case with adaptivity on is the well-posed run itself
    man = json.loads((repro / "reproduce.json").read_text())
    wp = claims.case_metrics(repro / man["cases"]["wellposed"]["dir"])
    i = [k for k, (c, a) in enumerate(zip(rows["case"], rows["adaptive"]))
         if c == "nominal" and a == "True"][0]
    assert rows["rms_track_err"][i] == pytest.approx(wp["rms_track_err"], rel=1e-9)
    assert rows["peak_force"][i] == pytest.approx(wp["peak_force"], rel=1e-9)
    # force limits hold the controller's force inside them
    j = [k for k, c in enumerate(rows["case"]) if c.startswith("limits")]
    assert all(rows["peak_force"][k] <= 60.0 + 1e-9 for k in j)
    table = _table((repro / "report.md").read_text(), "## Robustness")
    assert len(table) - 1 == len(rows["case"])


def test_report_provenance_and_trade_off_reference(repro):
    import hashlib

    md = (repro / "report.md").read_text()
    meta = json.loads((repro / claims.CASE_FAST / "run.json").read_text())
    path = meta["fmu"]["path"]
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    rows = {r[0]: r[1] for r in _table(md, "## Provenance")[1:]}
    assert rows["sha256 of the FMU file"] == digest
    assert rows["GUID / instantiation token"] == meta["fmu"]["guid"]
    scen = {r[0]: r[1] for r in _table(md, "## Scenario")[1:]}
    assert path in scen["plant.fmu"]
    for section in ("## Closed-loop cost", "## Controller timing and deadline misses",
                    "## Plans against the exact solution of the same horizons"):
        assert section in md
    # every internal link of the markdown leads to a heading
    import re as _re

    anchors = set(_re.findall(r"\]\(#([a-z0-9-]+)\)", md))
    html = (repro / "report.html").read_text()
    assert anchors and all(f"id='{a}'" in html for a in anchors)
