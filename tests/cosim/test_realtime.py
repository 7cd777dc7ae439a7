"""Soft real-time pacing of the master (master.realtime, --realtime): the pacing
logic on a simulated clock, the lateness column and metrics of paced runs, the
command line, and one run measured against the wall clock (marker realtime)."""

import io
import json
import math
import os
import time
from contextlib import redirect_stdout

import numpy as np
import pytest

from cosim.cli import main
from cosim.master import Pacer, format_summary, run
from cosim.metrics import run_metrics
from cosim.reproduction import claims
from cosim.results import STEP_COLUMNS, load_run
from cosim.scenario import load_scenario

MODEL = ["plant.kind=model", "output.progress=off"]


class SimClock:
    """A clock that advances by ``tick`` per reading and by the time asked plus
    ``overshoot`` per sleep (as ``time.sleep``, which wakes up late)."""

    def __init__(self, tick=1e-7, overshoot=5e-5):
        self.t, self.tick, self.overshoot = 10.0, tick, overshoot
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        self.t += self.tick
        return self.t

    def sleep(self, seconds: float) -> None:
        assert seconds > 0
        self.sleeps.append(seconds)
        self.t += seconds + self.overshoot


def _pace(work, period=1e-3, spin=1e-4, **clock):
    """Step start times and lateness of a paced loop whose step k takes work[k] s."""
    c = SimClock(**clock)
    p = Pacer(period, clock=c, sleep=c.sleep, spin=spin)
    p.begin()
    starts, late = [], []
    for w in work:
        late.append(p.wait(len(starts)))
        starts.append(c.t)
        c.t += w
    return p, c, np.array(starts) - p.start, np.array(late)


def test_a_step_waits_for_its_start_time_sleeping_then_polling():
    p, c, starts, late = _pace([2e-4] * 5)
    due = np.arange(5) * 1e-3
    assert np.all(starts >= due) and np.all(late >= 0)
    np.testing.assert_allclose(starts - due, late, atol=1e-6)   # lateness = start - start time
    assert late.max() < 1e-6            # the poll ends within a clock reading of the time
    # each step but the first slept until spin before its time: 1 ms - 0.2 ms work - 0.1 ms
    assert len(c.sleeps) == 4
    np.testing.assert_allclose(c.sleeps, 7e-4, atol=1e-6)


def test_without_polling_the_start_is_as_late_as_the_sleep():
    _, _, _, late = _pace([2e-4] * 5, spin=0.0, overshoot=5e-5)
    assert late[1:] == pytest.approx(5e-5, abs=1e-6)


def test_a_late_step_starts_at_once_and_the_schedule_is_kept():
    # step 2 takes 2.5 periods: steps 3 and 4 are due on arrival and start back to back,
    # step 5 is on time again; no step starts before its own start time
    work = [1e-4, 1e-4, 2.5e-3, 1e-4, 1e-4, 1e-4, 1e-4]
    _, _, starts, late = _pace(work)
    due = np.arange(len(work)) * 1e-3
    assert np.all(starts >= due - 1e-12)
    # step 2 starts at 2 ms and ends at 4.5 ms: step 3 (due at 3 ms) starts 1.5 ms late,
    # step 4 (due at 4 ms) right after it at 4.6 ms
    assert late[3] == pytest.approx(1.5e-3, abs=1e-6)
    assert late[4] == pytest.approx(0.6e-3, abs=1e-6)
    assert late[5] < 1e-6 and late[6] < 1e-6                     # caught up
    assert starts[-1] == pytest.approx(due[-1], abs=1e-6)         # the schedule did not shift


def test_the_period_must_be_positive():
    with pytest.raises(ValueError, match="period"):
        Pacer(0.0)


def test_lateness_metrics():
    n = 200
    late = np.full(n, 1e-6)
    late[[10, 50]] = [4e-4, 3e-3]        # one late within its slot, one after the next slot
    steps = {c: np.zeros(n) for c in STEP_COLUMNS}
    steps["lateness"] = late
    m = run_metrics(steps, {}, {}, dt=1e-3, realtime=1.0)
    assert m["lateness_median"] == 1e-6 and m["lateness_max"] == 3e-3
    assert m["lateness_p99"] == pytest.approx(np.percentile(late, 99))
    assert m["realtime_misses"] == 1
    # ten times faster than real time: slots of 0.1 ms, both late steps missed theirs
    assert run_metrics(steps, {}, {}, dt=1e-3, realtime=10.0)["realtime_misses"] == 2
    steps["lateness"] = np.full(n, np.nan)          # not paced
    m = run_metrics(steps, {}, {}, dt=1e-3)
    assert math.isnan(m["lateness_median"]) and math.isnan(m["lateness_max"])
    assert m["realtime_misses"] == 0


def test_a_paced_run_records_the_lateness_of_every_step(tmp_path):
    s = load_scenario(None, MODEL + ["timing.t_end=0.05", "master.realtime=20"])
    r = run(s, out_dir=tmp_path)
    late = r.steps["lateness"]
    assert r.ok and r.loop == "python" and late.size == 50
    assert np.all(np.isfinite(late)) and np.all(late >= 0)
    m = r.summary
    assert m["lateness_max"] == late.max() and m["lateness_median"] == np.median(late)
    assert m["realtime_misses"] == int(np.sum(late >= 1e-3 / 20))
    # the run lasts at least its schedule: 50 slots
    assert m["wall_time"] >= 50 * 1e-3 / 20
    # the folder read back and the claims give the same metrics
    meta = json.loads((tmp_path / "run.json").read_text())
    data = load_run(tmp_path)
    np.testing.assert_array_equal(data.steps["lateness"], late)
    for got in (meta["summary"], claims.case_metrics(tmp_path)):
        for k in ("lateness_median", "lateness_p99", "lateness_max", "realtime_misses"):
            assert got[k] == m[k], k
    assert "pacing (20x)" in format_summary(r) and "lateness median" in format_summary(r)


def test_an_unpaced_run_has_no_lateness():
    r = run(load_scenario(None, MODEL + ["timing.t_end=0.02"]))
    assert np.all(np.isnan(r.steps["lateness"])) and r.summary["realtime_misses"] == 0
    assert "pacing" not in format_summary(r)


@pytest.mark.parametrize("flag, factor", [(["--realtime"], 1.0), (["--realtime", "40"], 40.0),
                                          (["--realtime=40"], 40.0)])
def test_the_realtime_flag(flag, factor, tmp_path):
    out = tmp_path / "run"
    with redirect_stdout(io.StringIO()) as text:
        code = main(["run", "--model-plant", "--no-plots", "--no-progress", "--out", str(out),
                     "--set", "timing.t_end=0.02", *flag])
    assert code == 0
    assert json.loads((out / "run.json").read_text())["scenario"]["master"]["realtime"] == factor
    assert f"pacing ({factor:g}x)" in text.getvalue()


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_a_bad_factor_is_refused_with_one_message(value, tmp_path, capsys):
    code = main(["run", "--model-plant", "--no-plots", "--out", str(tmp_path / "run"),
                 f"--realtime={value}"])
    err = capsys.readouterr().err
    assert code == 2 and "master.realtime" in err and "Traceback" not in err
    assert err.count("\n") == 1


@pytest.mark.realtime
def test_a_2_s_run_in_real_time_takes_2_s(build_fmu):
    if os.getloadavg()[0] > 0.75 * (os.cpu_count() or 1):
        pytest.skip(f"machine loaded (load average {os.getloadavg()[0]:.1f}): wall-clock "
                    "pacing not measurable")
    s = load_scenario(None, [f"plant.fmu={build_fmu('vanderpol', 2)}", "timing.t_end=2",
                             "master.realtime=1", "output.progress=off"])
    t0 = time.perf_counter()
    r = run(s)
    total = time.perf_counter() - t0
    m = r.summary
    assert r.ok and r.loop == "python"
    assert m["wall_time"] == pytest.approx(2.0, rel=0.05) and total >= m["wall_time"]
    # the last step starts at 1.999 s plus its lateness; the loop ends at 2 s, or later
    assert m["wall_time"] >= max(2.0, 1.999 + r.steps["lateness"][-1])
    assert 0 <= m["lateness_median"] <= m["lateness_p99"] <= m["lateness_max"] < 0.1
    assert m["realtime_misses"] == int(np.sum(r.steps["lateness"] >= 1e-3))


def test_an_interrupted_paced_run_keeps_the_lateness_recorded(tmp_path):
    def progress(k, n):
        if k >= 256:
            raise KeyboardInterrupt

    s = load_scenario(None, MODEL + ["timing.t_end=1", "master.realtime=50"])
    r = run(s, out_dir=tmp_path, progress=progress)
    assert r.status == "interrupted" and r.exit_code == 130
    data = load_run(tmp_path)
    late = data.steps["lateness"]
    assert late.size == 257 and np.all(np.isfinite(late)) and np.all(late >= 0)
    assert data.summary["lateness_max"] == late.max()
