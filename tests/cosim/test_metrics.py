"""The metrics of a run: one table, one NaN rule (empty, diverged and normal runs),
and the same numbers for the run.json summary and a run folder read back."""

import math

import numpy as np
import pytest

from cosim import metrics
from cosim.master import RunResult, format_summary, run
from cosim.metrics import METRICS, run_metrics
from cosim.reproduction import claims
from cosim.results import STEP_COLUMNS, Recorder, load_run
from cosim.scenario import PAPER_SCENARIO, load_scenario

DT = 1e-3
COUNTS = {"deadline_misses", "realtime_misses", "saturated_steps", "n_steps", "n_horizons",
          "horizons_converged", "horizons_max_iter", "horizons_diverged", "horizons_singular"}
SIGNALS = {"rms_track_err", "max_track_err", "rms_plan_err", "max_plan_err",
           "rms_nominal_err", "max_nominal_err", "peak_force", "rms_force"}


def _steps(**cols):
    n = len(next(iter(cols.values())))
    base = {c: np.zeros(n) for c in STEP_COLUMNS}
    base["time"] = np.arange(n) * DT
    base.update({k: np.asarray(v, dtype=float) for k, v in cols.items()})
    return base


def _horizons(first, last, status=None, **cols):
    n = len(first)
    out = {"grad_norm_first": np.asarray(first, float), "grad_norm_last": np.asarray(last, float),
           "status": np.array(status or ["converged"] * n, dtype=str)}
    for c in ("residual_max", "eig_min", "eig_max", "solve_time"):
        out[c] = np.asarray(cols.get(c, np.full(n, np.nan)), dtype=float)
    return out


def test_the_table_lists_every_metric_in_order():
    empty = Recorder(1, 1, 10, 5)
    got = run_metrics(empty.step_columns(), empty.horizon_columns(), empty.detail(), dt=DT)
    names = [m.name for m in METRICS]
    assert names == list(got) and len(set(names)) == len(names)
    for m in METRICS:
        assert m.definition and m.unit in ("", "m", "N", "s"), m
    assert metrics.UNITS["max_plan_err"] == "m"


def test_nothing_recorded_gives_nan_and_zero_counts():
    rec = Recorder(5, 1, 10, 5)
    m = run_metrics(rec.step_columns(), rec.horizon_columns(), rec.detail(), dt=DT,
                    wall_time=0.5, replan_every=8)
    for k, v in m.items():
        if k in COUNTS:
            assert v == 0, k
        elif k not in ("dt", "simulated_time", "wall_time", "real_time_factor"):
            assert math.isnan(v), k
    assert m["simulated_time"] == 0.0 and m["real_time_factor"] == 0.0 and m["dt"] == DT


def test_normal_run():
    x_nom = np.array([0.0, 1.0, 2.0, 3.0])
    x_opt = x_nom + [0.0, 0.1, -0.2, 0.1]
    x = x_opt + [0.0, 0.0, 0.3, -0.4]
    u = np.array([1.0, -5.0, 2.0, 0.0])
    ct = np.array([1e-4, 2e-4, 3e-3, 1e-4])
    steps = _steps(x_nom=x_nom, x_opt=x_opt, x=x, u=u, controller_time=ct)
    horizons = _horizons([15.0, 10.0, 8.0], [0.15, 1.0, 8.0], ["converged", "max_iter", "diverged"],
                         residual_max=[1e-3, 2e-3, 5e-4], eig_min=[1e-12, 2e-12, 4e-12],
                         eig_max=[10.0, 20.0, 40.0], solve_time=[1e-3, 2e-3, 4e-3])
    plans = np.array([[1.0, -2.0, 9.0], [3.0, 4.0, -9.5]])
    detail = {"u": plans, "lambda_": 0.5 * plans}
    m = run_metrics(steps, horizons, detail, dt=DT, wall_time=0.002, replan_every=2)
    assert m["max_track_err"] == pytest.approx(0.4)
    assert m["rms_track_err"] == pytest.approx(math.sqrt((0.09 + 0.16) / 4))
    assert m["max_plan_err"] == pytest.approx(0.2) and m["max_nominal_err"] == pytest.approx(0.3)
    assert m["rms_plan_err"] == pytest.approx(math.sqrt(0.06 / 4))
    assert m["peak_force"] == 5.0 and m["rms_force"] == pytest.approx(math.sqrt(30.0 / 4))
    assert m["peak_planned_u"] == 9.5 and m["peak_lambda"] == 4.75
    assert m["roughness_u_plan"] == pytest.approx(metrics.roughness([1.0, -2.0, 3.0, 4.0]))
    assert m["grad_norm_first_h1"] == 15.0 and m["grad_norm_last_h1"] == 0.15
    assert m["grad_norm_first_median"] == 10.0 and m["grad_norm_last_median"] == 1.0
    assert m["grad_first_max"] == 15.0 and m["grad_last_max"] == 8.0
    assert m["grad_ratio_median"] == pytest.approx(0.1)
    assert m["grad_reduction_median"] == pytest.approx(10.0)
    assert m["residual_max"] == 2e-3
    assert m["eig_min_min"] == 1e-12 and m["eig_max_max"] == 40.0
    assert m["eig_rel_median"] == pytest.approx(1e-13)
    assert m["solve_time_median"] == 2e-3 and m["solve_time_max"] == 4e-3
    assert m["controller_time_max"] == 3e-3 and m["deadline_misses"] == 1
    assert m["simulated_time"] == pytest.approx(4e-3) and m["real_time_factor"] == pytest.approx(2)
    assert m["t_end"] == pytest.approx(3e-3) and m["n_steps"] == 4 and m["n_horizons"] == 3
    assert (m["horizons_converged"], m["horizons_max_iter"], m["horizons_diverged"],
            m["horizons_singular"]) == (1, 1, 1, 0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_diverged_sample_makes_the_errors_infinite_and_diagnostics_ignore_it(bad):
    x_nom = np.zeros(5)
    steps = _steps(x_nom=x_nom, x_opt=x_nom + 0.1, x=[0.1, 0.2, bad, 0.1, 0.1],
                   u=[1.0, 2.0, bad, 1.0, 1.0], controller_time=[1e-4, 2e-4, bad, 3e-4, 4e-4])
    horizons = _horizons([15.0, bad, 5.0], [1.0, bad, 0.5], residual_max=[1e-3, bad, 2e-3])
    detail = {"u": np.array([[1.0, bad], [2.0, 3.0]]), "lambda_": np.array([[bad, -4.0]])}
    m = run_metrics(steps, horizons, detail, dt=DT, wall_time=1.0)
    for k in ("rms_track_err", "max_track_err", "rms_nominal_err", "max_nominal_err",
              "peak_force", "rms_force"):
        assert m[k] == math.inf, k
    assert m["max_plan_err"] == pytest.approx(0.1)          # x_opt stayed finite
    assert m["grad_norm_first_median"] == 10.0 and m["grad_norm_last_median"] == 0.75
    assert m["grad_first_max"] == 15.0 and m["residual_max"] == 2e-3
    assert m["controller_time_max"] == 4e-4 and m["controller_time_median"] == 2.5e-4
    assert m["peak_planned_u"] == 3.0 and m["peak_lambda"] == 4.0
    assert math.isfinite(m["roughness_force"]) and math.isfinite(m["grad_ratio_median"])
    assert m["n_steps"] == 5 and m["n_horizons"] == 3
    # the console summary says inf for the diverged errors, not nan
    result = RunResult("plant_diverged", "diverged", steps, horizons, detail, m, PAPER_SCENARIO)
    track = next(line for line in format_summary(result).splitlines() if "x - x_opt" in line)
    assert track.split()[-2:] == ["inf", "inf"]


def test_run_json_and_the_folder_read_back_give_the_same_metrics(tmp_path):
    s = load_scenario(None, ["plant.kind=model", "timing.t_end=0.05", "horizon.eigenvalues=true",
                             "output.progress=off"])
    result = run(s, out_dir=tmp_path)
    data = load_run(tmp_path)
    again = run_metrics(data.steps, data.horizons, data.detail, dt=s.timing.dt,
                        wall_time=data.summary["wall_time"],
                        replan_every=s.horizon.replan_every)
    claimed = claims.case_metrics(tmp_path)          # what the claims and the report read
    assert list(again) == list(claimed) == list(result.summary) == list(data.summary)
    for k, v in result.summary.items():
        for got in (again, claimed, data.summary):
            assert got[k] == pytest.approx(v, rel=0, abs=0, nan_ok=True), k


PAPER_WEIGHTS = dict(a_x=0.5, alpha_x=6.1, a_u=100.0, alpha_u=8.0, b_u=100.0)


def test_closed_loop_cost_sums_the_horizon_cost_along_the_run():
    x_nom = np.array([0.0, 1.0, 2.0, 3.0])
    x = x_nom + [0.0, 0.1, -0.3, 0.2]
    u = np.array([10.0, -50.0, 120.0, 0.0])
    steps = _steps(x_nom=x_nom, x=x, u=u)
    own = float(np.sum(np.abs((x_nom - x) / 0.5) ** 6.1) + 100.0 * np.sum(np.abs(u / 100.0) ** 8))
    assert metrics.closed_loop_cost(steps, PAPER_WEIGHTS) == pytest.approx(own, rel=1e-14)
    # other weights: the cost on that scale
    w = dict(a_x=1.0, alpha_x=2.0, a_u=50.0, alpha_u=2.0, b_u=1.0)
    other = float(np.sum((x_nom - x) ** 2) + np.sum((u / 50.0) ** 2))
    assert metrics.closed_loop_cost(steps, w) == pytest.approx(other, rel=1e-14)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_the_cost_follows_the_nan_rule(bad):
    diverged = _steps(x_nom=np.zeros(3), x=[0.0, bad, 0.1], u=np.ones(3))
    assert metrics.closed_loop_cost(diverged, PAPER_WEIGHTS) == math.inf
    assert math.isnan(metrics.closed_loop_cost(_steps(x=[], u=[]), PAPER_WEIGHTS))
    assert metrics.plan_cost([0.0, 0.0, bad], [1.0], [0.0, 0.0, 0.0], PAPER_WEIGHTS) == math.inf


def test_the_cost_of_a_plan_leaves_out_its_given_first_two_positions():
    x_nom = np.array([0.0, 0.5, 1.0, 1.5])
    x_plan = np.array([9.0, -9.0, 1.25, 1.0])          # x_1, x_2 far off: not counted
    u = np.array([50.0, -100.0])
    want = (0.25 / 0.5) ** 6.1 + (0.5 / 0.5) ** 6.1 + 100.0 * (0.5 ** 8 + 1.0)
    assert metrics.plan_cost(x_plan, u, x_nom, PAPER_WEIGHTS) == pytest.approx(want, rel=1e-14)


def _comparison(**cols):
    n = len(next(iter(cols.values())))
    base = {c: np.zeros(n) for c in ("cost_plan", "cost_exact", "cost_propagated",
                                     "plan_distance", "residual_plan", "residual_exact",
                                     "grad_plan", "grad_exact")}
    base.update({"cost_nlp": np.full(n, np.nan), "plan_distance_nlp": np.full(n, np.nan)})
    base.update({k: np.asarray(v, dtype=float) for k, v in cols.items()})
    return base


def test_comparison_metrics():
    cmp = _comparison(cost_plan=[1.1, 2.0, 3.3], cost_exact=[1.0, 2.0, 3.0],
                      cost_propagated=[1.0, 2.2, 3.0], plan_distance=[1e-3, 5e-3, 2e-3],
                      grad_exact=[1e-9, np.nan, 3e-9], cost_nlp=[np.nan, 2.002, np.nan],
                      plan_distance_nlp=[np.nan, 4e-3, np.nan])
    c = metrics.comparison_metrics(cmp)
    assert list(c) == [m.name for m in metrics.COMPARISON_METRICS]
    assert c["optimality_gap"] == pytest.approx(0.4 / 6.0, rel=1e-12)
    assert c["optimality_gap_propagated"] == pytest.approx(0.2 / 6.0, rel=1e-12)
    assert c["plan_distance_median"] == 2e-3 and c["plan_distance_max"] == 5e-3
    assert c["grad_exact_median"] == pytest.approx(2e-9)        # the NaN left out
    assert c["horizons_compared"] == 3 and c["nlp_horizons"] == 1
    assert c["nlp_cost_rel_diff_max"] == pytest.approx(1e-3, rel=1e-9)
    assert c["nlp_plan_distance_max"] == 4e-3


def test_comparison_metrics_of_zero_costs_and_of_nothing():
    zero = metrics.comparison_metrics(_comparison(cost_plan=[0.0, 0.0]))
    assert zero["optimality_gap"] == 0.0 and zero["optimality_gap_propagated"] == 0.0
    off = metrics.comparison_metrics(_comparison(cost_plan=[0.0, 1.0]))
    assert off["optimality_gap"] == math.inf
    none = metrics.comparison_metrics(_comparison(cost_plan=[]))
    assert none["horizons_compared"] == 0 and none["nlp_horizons"] == 0
    assert math.isnan(none["plan_distance_max"]) and math.isnan(none["nlp_cost_rel_diff_max"])


# --- columns longer than one block -----------------------------------------------------

@pytest.mark.parametrize("n, seed", [(7, 0), (8, 1), (1000, 2), (1001, 3), (4097, 4)])
def test_order_statistics_over_blocks_are_numpys(n, seed, monkeypatch):
    """The median and the 99th percentile of a column longer than a block
    (found block by block) are np.median's and np.percentile's to the bit,
    with ties, negative values, zeros of both signs and NaN among them."""
    monkeypatch.setattr(metrics, "BLOCK", 64)
    rng = np.random.default_rng(seed)
    a = rng.standard_normal(n) * 10.0 ** rng.integers(-5, 5, n)
    a[rng.integers(0, n, n // 5)] = 0.5                      # ties
    a[rng.integers(0, n, max(1, n // 9))] = np.nan
    a[0] = -0.0
    s = metrics._series({"c": a}, "c")
    assert not s.single or n <= 64
    finite = a[np.isfinite(a)]
    assert metrics._median(s) == np.median(finite)
    assert metrics._percentile(s, 99) == np.percentile(finite, 99)
    for q in (0, 37.5, 50, 100):
        assert metrics._percentile(s, q) == np.percentile(finite, q), q
    assert metrics._extreme(s, np.max) == finite.max()


def test_a_long_run_has_the_metrics_of_its_columns_held_whole(monkeypatch):
    """The same columns give the same metrics as one block and in blocks of
    64 rows: counts, extremes and order statistics equal, sums to rounding."""
    rng = np.random.default_rng(5)
    n, n_h = 3000, 375
    steps = _steps(x=rng.standard_normal(n), x_opt=rng.standard_normal(n),
                   x_nom=rng.standard_normal(n), u=rng.standard_normal(n) * 100,
                   controller_time=rng.random(n) * 2e-3, saturated=rng.random(n) > 0.9)
    horizons = _horizons(rng.random(n_h) + 1, rng.random(n_h), solve_time=rng.random(n_h))
    detail = {"u": rng.standard_normal((n_h, 8)), "lambda_": rng.standard_normal((n_h, 8))}
    whole = run_metrics(steps, horizons, detail, dt=DT, wall_time=1.0, replan_every=8)
    monkeypatch.setattr(metrics, "BLOCK", 64)
    blocks = run_metrics(steps, horizons, detail, dt=DT, wall_time=1.0, replan_every=8)
    for k, v in whole.items():
        if isinstance(v, int) or "median" in k or "max" in k or "p99" in k or "peak" in k:
            assert blocks[k] == v or (math.isnan(v) and math.isnan(blocks[k])), k
        else:
            assert blocks[k] == pytest.approx(v, rel=1e-12, nan_ok=True), k
