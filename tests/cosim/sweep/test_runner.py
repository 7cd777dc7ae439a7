"""Sweeps with the real master and the real plant FMU: local pool, a Dask
LocalCluster, single runs, failures, kill and resume."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.results import load_run
from cosim.sweep import load_sweep, run_sweep
from cosim.sweep.store import read_summary

from _processes import wait_for_group_gone

ROOT = Path(__file__).resolve().parents[3]

#: Columns that measure time on this machine, not the co-simulation.
TIMING = {"worker", "task_time", "task_cpu", "wall_time", "solve_time_median", "controller_time_median",
          "controller_time_p99", "controller_time_max", "deadline_misses",
          "real_time_factor", "solve_time_max"}

BASE = """
[timing]
t_end = {t_end}
"""

SMALL = """
[sweep]
base = "base.toml"

[sweep.grid]
"fpt.a_opt" = [-1e-5, -1e-3, -1e-2]
"tracker.adaptive" = [true, false]
"""


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory):
    import plant_fmu

    os.environ.setdefault("FPT_COSIM_CACHE", str(tmp_path_factory.mktemp("fmu-cache")))
    return Path(plant_fmu.build(2))


def env():
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], cwd=ROOT,
                          env=env(), capture_output=True, text=True, **kw)


def write_small(folder: Path, t_end: float = 0.5) -> Path:
    (folder / "base.toml").write_text(BASE.format(t_end=t_end))
    (folder / "sweep.toml").write_text(SMALL)
    return folder / "sweep.toml"


def comparable(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def assert_rows_equal(a, b):
    assert [r["run_id"] for r in a] == [r["run_id"] for r in b]
    for ra, rb in zip(comparable(a), comparable(b)):
        assert ra.keys() == rb.keys()
        for k in ra:
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and isinstance(vb, float) and math.isnan(va):
                assert math.isnan(vb), k
            else:
                assert va == vb, (ra["run_id"], k, va, vb)


def toml_value(v):
    return ("true" if v else "false") if isinstance(v, bool) else repr(v)


def kill_one_dask_worker_after_first_result(client, journal: Path) -> threading.Thread:
    """Kill a busy worker process once the first run is recorded (Dask must
    re-run its task elsewhere; the sweep must still record it once)."""
    pids = client.run(os.getpid)

    def killer():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if journal.exists() and journal.read_text().count("\n") >= 1:
                os.kill(next(iter(pids.values())), signal.SIGKILL)
                return
            time.sleep(0.05)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    return t


def test_local_pool_dask_cluster_and_single_runs_agree(tmp_path, fmu_path):
    from distributed import Client, LocalCluster

    sweep = load_sweep(write_small(tmp_path))
    assert len(sweep.runs) == 6

    local = run_sweep(sweep, tmp_path / "local", workers=2, progress=False)
    assert (local.total, local.ran, local.skipped) == (6, 6, 0)
    local_rows = read_summary(tmp_path / "local")
    assert len(local_rows) == 6
    assert sum(r["status"] == "ok" for r in local_rows) >= 3
    # two worker processes, each reused for several runs
    workers = {r["worker"] for r in local_rows}
    assert len(workers) <= 2 and os.getpid() not in {int(w.split(":")[-1]) for w in workers}

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        killer = kill_one_dask_worker_after_first_result(client, tmp_path / "dask" /
                                                         "results.jsonl")
        dask = run_sweep(sweep, tmp_path / "dask", scheduler=cluster.scheduler_address,
                         progress=False)
        killer.join()
    assert dask.ran == 6
    dask_rows = read_summary(tmp_path / "dask")
    assert all(r["worker"].startswith("tcp://") for r in dask_rows), "; ".join(
        f"{r['worker']!r} {r['status']} {r['message'][:60]}" for r in dask_rows)
    journal = (tmp_path / "dask" / "results.jsonl").read_text().splitlines()
    assert sorted(json.loads(x)["run_id"] for x in journal) == sorted(r.run_id for r in sweep.runs)
    assert_rows_equal(local_rows, dask_rows)

    # each scenario alone with `fpt-cosim run`, two at a time
    single = {}
    procs = []
    for run in sweep.runs:
        sets = [f"--set={k}={toml_value(v)}" for k, v in run.overrides.items()]
        out = tmp_path / "single" / run.run_id
        procs.append((run, out, subprocess.Popen(
            [sys.executable, "-m", "cosim", "run", "--config", tmp_path / "base.toml",
             *sets, "--out", out, "--no-plots", "--quiet"], cwd=ROOT, env=env(),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
        if len(procs) % 2 == 0 or run is sweep.runs[-1]:
            for _, _, p in procs[-2:]:
                p.wait(timeout=120)
    for run, out, p in procs:
        meta = json.loads((out / "run.json").read_text())
        single[run.run_id] = meta
    for row in local_rows:
        meta = single[row["run_id"]]
        assert (meta["status"], meta["message"]) == (row["status"], row["message"])
        for key, value in meta["summary"].items():
            if key in TIMING or not isinstance(value, (int, float)):
                continue
            assert row[key] == pytest.approx(value, rel=1e-12, abs=0, nan_ok=True), key
        # the whole trajectory, not only its summary: the reused FMU instance
        # (reset between runs) behaves as a fresh one
        a = load_run(tmp_path / "local" / "runs" / row["run_id"]).steps
        b = load_run(tmp_path / "single" / row["run_id"]).steps
        for col in ("x", "xd", "xdd", "u", "x_opt", "r"):
            np.testing.assert_allclose(a[col], b[col], rtol=1e-12, atol=0, err_msg=col)
        swept = json.loads((tmp_path / "dask" / "runs" / row["run_id"] / "run.json")
                           .read_text())["scenario"]
        assert {k: v for k, v in meta["scenario"].items() if k != "output"} == \
            {k: v for k, v in swept.items() if k != "output"}


FAILING = """
[timing]
t_end = 0.1

[[sweep.zip]]
"fpt.a_opt" = [-1e-2, 1e3, -1e-2, -1e-3]
"plant.map.u" = ["u", "u", "no_such_input", "u"]
"""


def test_failing_runs_are_recorded_and_the_rest_complete(tmp_path, fmu_path):
    (tmp_path / "fail.toml").write_text(FAILING)
    p = cli("sweep", tmp_path / "fail.toml", "--out", tmp_path / "out", "--jobs", 2)
    assert p.returncode == 1, p.stderr  # some runs failed
    rows = read_summary(tmp_path / "out")
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert [r["status"] for r in rows] == ["ok", "controller_diverged", "setup_error", "ok"]
    assert "diverged" in rows[1]["message"]
    assert "no_such_input" in rows[2]["message"]
    assert "2 failed of 4" in p.stdout
    for r in rows:  # every run has its folder, failed ones included
        meta = json.loads((tmp_path / "out" / "runs" / r["run_id"] / "run.json").read_text())
        assert meta["status"] == r["status"]
    assert math.isfinite(rows[0]["rms_track_err"]) and math.isfinite(rows[3]["rms_track_err"])


RESUME = """
[timing]
t_end = 0.3

[sweep.grid]
"fpt.a_opt" = [-1e-2, -5e-3, -2e-3, -1e-3]
"tracker.lambda_" = [1.5, 2.0]
"""


def test_killed_sweep_resumes_with_every_run_once(tmp_path, fmu_path):
    (tmp_path / "resume.toml").write_text(RESUME)
    out = tmp_path / "out"
    journal = out / "results.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim", "sweep", tmp_path / "resume.toml", "--out", out,
         "--jobs", "2"], cwd=ROOT, env=env(), start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and journal.read_text().count("\n") >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep finished before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver, its pool and fork server
        proc.wait()
    before = [json.loads(x) for x in journal.read_text().splitlines() if x.endswith("}")]
    assert 2 <= len(before) < 8

    again = cli("sweep", tmp_path / "resume.toml", "--out", out)
    assert again.returncode != 0 and "--resume" in again.stderr  # refuses to mix
    resumed = cli("sweep", tmp_path / "resume.toml", "--out", out, "--jobs", 2,
                  "--resume", timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{len(before)} already done" in resumed.stdout

    rows = read_summary(out)
    sweep = load_sweep(tmp_path / "resume.toml")
    assert [r["run_id"] for r in rows] == [r.run_id for r in sweep.runs]
    assert all(r["status"] == "ok" for r in rows)
    # nothing ran twice: one journal record per run, the first ones kept as they were
    records = [json.loads(x) for x in journal.read_text().splitlines() if x.strip()]
    assert sorted(r["run_id"] for r in records) == sorted(r.run_id for r in sweep.runs)
    by_id = {r["run_id"]: r for r in records}
    for r in before:
        assert by_id[r["run_id"]] == r
    # every run has its whole folder; nothing half-written is left
    for r in rows:
        meta = json.loads((out / "runs" / r["run_id"] / "run.json").read_text())
        assert meta["status"] == "ok"
        assert load_run(out / "runs" / r["run_id"]).steps["time"].size > 0
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(r["run_id"] for r in rows)

    # resuming a finished sweep runs nothing
    idle = cli("sweep", tmp_path / "resume.toml", "--out", out, "--resume")
    assert idle.returncode == 0 and "0 run(s) finished, 8 already done" in idle.stdout


def test_cli_against_a_dask_scheduler_and_worker(tmp_path, fmu_path):
    """What docs/sweep.md tells users: `dask scheduler`, `dask worker`, then
    `fpt-cosim sweep --scheduler` (here with the scheduler file). The worker
    runs in its own folder: it gets the FMU from the sweep, not from a path."""
    write_small(tmp_path, t_end=0.2)
    sched_file = tmp_path / "scheduler.json"
    worker_dir = tmp_path / "elsewhere"
    worker_dir.mkdir()
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
             "--port", "0", "--scheduler-file", sched_file, "--no-dashboard"], env=env(),
            cwd=worker_dir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True))
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", "--scheduler-file", sched_file,
             "--nworkers", "2", "--nthreads", "1", "--no-dashboard",
             "--local-directory", worker_dir],
            env=env(), cwd=worker_dir, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True))
        p = cli("sweep", tmp_path / "sweep.toml", "--out", tmp_path / "out", "--scheduler",
                sched_file, timeout=120)
        address = json.loads(sched_file.read_text())["address"]
        cli("sweep", tmp_path / "sweep.toml", "--out", tmp_path / "out2", "--scheduler",
            address, "--summary-only", timeout=120)
    finally:
        for proc in reversed(procs):
            os.killpg(proc.pid, signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert "of 6" in p.stdout, p.stderr
    rows = read_summary(tmp_path / "out")
    assert len(rows) == 6 and all(r["worker"].startswith("tcp://") for r in rows)
    assert sum(r["status"] == "ok" for r in rows) >= 3
    assert all((tmp_path / "out" / "runs" / r["run_id"] / "steps.csv").exists() for r in rows)
    assert not (tmp_path / "out2" / "runs").exists()
    assert_rows_equal(rows, read_summary(tmp_path / "out2"))


def test_sigterm_stops_workers_and_keeps_what_finished(tmp_path, fmu_path):
    (tmp_path / "resume.toml").write_text(RESUME)
    out = tmp_path / "out"
    journal = out / "results.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim", "sweep", tmp_path / "resume.toml", "--out", out,
         "--jobs", "2"], cwd=ROOT, env=env(), start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and journal.read_text().count("\n") >= 1:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)  # the driver only
        rc = proc.wait(timeout=30)
        # the pool's workers and fork server go with it
        wait_for_group_gone(proc.pid, "processes of the stopped sweep are")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    if rc == 0:
        pytest.skip("the sweep finished before SIGTERM arrived")
    assert rc == 143 and "interrupted" in proc.stderr.read()  # 128 + SIGTERM
    recorded = [json.loads(x)["run_id"] for x in journal.read_text().splitlines()]
    assert [r["run_id"] for r in read_summary(out)] == [
        r.run_id for r in load_sweep(tmp_path / "resume.toml").runs if r.run_id in recorded]


def test_a_bad_field_is_refused_before_anything_runs(tmp_path):
    (tmp_path / "bad.toml").write_text('[sweep.grid]\n"fpt.a_opt" = [-1e-3]\n'
                                       '"horizon.no_such_field" = [1, 2]\n')
    p = cli("sweep", tmp_path / "bad.toml", "--out", tmp_path / "out")
    assert p.returncode == 2 and "no_such_field" in p.stderr
    assert not (tmp_path / "out" / "sweep.json").exists()


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_after_a_run_ends_the_sweep_with_what_it_recorded(tmp_path, fmu_path, signame):
    """The signal raised in the sweep's process after its first record: exit
    128 + the signal, one message, sweep.json "interrupted", summary.csv of the
    runs recorded, no half-written run folder, no process and no scratch
    folder left; --resume runs the others."""
    from cosim.errors import SIGNAL_AT
    from cosim.sweep.store import MANIFEST

    (tmp_path / "resume.toml").write_text(RESUME)
    out = tmp_path / "out"
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim", "sweep", tmp_path / "resume.toml", "--out", out,
         "--jobs", "2", "--quiet"], cwd=ROOT, start_new_session=True,
        env={**env(), SIGNAL_AT: f"{signame}@sweep:result", "FPT_COSIM_SCRATCH": str(scratch)},
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        rc = proc.wait(timeout=180)
        wait_for_group_gone(proc.pid, "processes of the stopped sweep are")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    err = proc.stderr.read()
    assert rc == 128 + signal.Signals[signame], err
    lines = [ln for ln in err.splitlines() if ln.startswith("fpt-cosim:")]
    assert len(lines) == 1 and "Traceback" not in err
    assert "after 1 run(s) of this sweep" in lines[0] and "--resume runs the others" in lines[0]
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "interrupted" and manifest["message"] in lines[0]
    rows = read_summary(out)
    assert len(rows) == 1 and (out / "runs" / rows[0]["run_id"] / "run.json").is_file()
    assert sorted(p.name for p in (out / "runs").iterdir()) == [rows[0]["run_id"]]
    assert list(scratch.iterdir()) == []        # the workers' scratch folders went with them
    p = cli("sweep", tmp_path / "resume.toml", "--out", out, "--jobs", "0", "--resume")
    assert p.returncode in (0, 1), p.stderr
    assert json.loads((out / MANIFEST).read_text())["status"] == "done"
    assert len(read_summary(out)) == len(load_sweep(tmp_path / "resume.toml").runs)


def test_a_sweep_of_many_runs_needs_yes_and_memory(tmp_path, monkeypatch):
    from cosim import errors
    from cosim.errors import UserError

    grid = ["fpt.a_opt=" + ",".join(str(-1e-3 * (i + 1)) for i in range(200)),
            "fpt.iterations=" + ",".join(str(i + 1) for i in range(100))]
    with pytest.raises(UserError, match=r"the sweep's 20000 runs \(200 fpt.a_opt x 100 "
                       r"fpt.iterations\) are more than 10000: .*pass --yes"):
        load_sweep(None, grid=grid)
    monkeypatch.setattr(errors, "available_memory", lambda: 50 << 20)
    with pytest.raises(UserError, match=r"to set up needs about 120 MB of memory, more than "
                       r"the 52.4 MB available"):
        load_sweep(None, grid=grid, yes=True)
    monkeypatch.undo()
    p = cli("sweep", *(f"--grid={g}" for g in grid), "--out", tmp_path / "o", "--dry-run")
    assert p.returncode == 0 and len(p.stdout.splitlines()) == 20000   # a dry run lists them
    assert not (tmp_path / "o").exists()


def test_the_sweep_files_have_the_mode_of_new_files(tmp_path):
    from cosim.sweep.store import MANIFEST, SUMMARY

    old = os.umask(0o027)
    try:
        run_sweep(load_sweep(None, grid=["fpt.a_opt=-1e-2"], sets=["plant.kind=model",
                                                                   "timing.t_end=0.01"]),
                  tmp_path / "out", workers=0, progress=False)
    finally:
        os.umask(old)
    for name in (MANIFEST, SUMMARY, "results.jsonl"):
        assert (tmp_path / "out" / name).stat().st_mode & 0o777 == 0o640, name


@pytest.mark.parametrize("where, cause", [("file", "it is a file, not a folder"),
                                          ("in_a_file", "is not a folder")])
def test_an_output_folder_it_cannot_write_is_one_message(tmp_path, where, cause):
    (tmp_path / "a_file").write_text("keep me")
    target = tmp_path / "a_file" if where == "file" else tmp_path / "a_file" / "sweep"
    p = cli("sweep", "--grid", "fpt.a_opt=-1e-2", "--set", "timing.t_end=0.01", "--out", target)
    assert p.returncode == 2 and cause in p.stderr and "Traceback" not in p.stderr
    assert (tmp_path / "a_file").read_text() == "keep me"


def test_a_killed_sweeps_scratch_folder_is_removed_by_the_next(tmp_path, monkeypatch):
    """kill -9 leaves the pool's scratch folder; the next sweep there removes
    the folders of sweeps whose process is gone (and keeps a live one's)."""
    from cosim.sweep import executors

    monkeypatch.setenv("FPT_COSIM_SCRATCH", str(tmp_path))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    orphan = tmp_path / f"{executors.SCRATCH_PREFIX}{dead}-x1"
    alive = tmp_path / f"{executors.SCRATCH_PREFIX}{os.getppid()}-x2"
    for folder in (orphan, alive):
        (folder / "worker").mkdir(parents=True)
    with executors._scratch_folder() as folder:
        assert Path(folder).parent == tmp_path and Path(folder).is_dir()
    assert not orphan.exists() and alive.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == [alive.name]
