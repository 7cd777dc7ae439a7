"""The local execution engine's bookkeeping, with a stand-in for the run.

The stand-in only exercises delivery, crash recovery and ordering; everything
that claims co-simulation behaviour is in test_sweep.py with the real master
and the real plant FMU.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cosim.sweep.executors import execute_local, map_local
from cosim.sweep.worker import RunTask, worker_name


def stand_in(task: RunTask, fmu=None, series=None):
    """Pretend to run: fail on request, kill the worker process on request."""
    if task.scenario == "die":
        os._exit(3)
    if task.scenario == "raise":
        raise RuntimeError("stand-in exception")
    if isinstance(task.scenario, Path):  # fail on the first attempt only
        try:
            task.scenario.touch(exist_ok=False)
        except FileExistsError:
            pass
        else:
            raise RuntimeError("stand-in exception, first attempt")
    record = {"run_id": task.run_id, "index": task.index, "overrides": task.overrides,
              "status": "ok", "message": "", "summary": {"value": task.index ** 2},
              "task_time": 0.0, "worker": worker_name()}
    return record, {"out.txt": str(task.index).encode()}


def tasks(kinds):
    return [RunTask(f"id{i}", i, {"i": i}, kind, None) for i, kind in enumerate(kinds)]


@pytest.mark.parametrize("workers", [0, 2])
def test_every_task_delivered_once(workers):
    got = []
    execute_local(tasks(["ok"] * 7), {}, lambda r, f: got.append((r, f)),
                  workers=workers, runner=stand_in)
    assert sorted(r["index"] for r, _ in got) == list(range(7))
    assert all(f["out.txt"] == str(r["index"]).encode() for r, f in got)
    if workers:
        assert all(r["worker"].split(":")[-1] != str(os.getpid()) for r, _ in got)


def test_an_exception_escaping_the_runner_is_a_failed_run():
    got = {}
    execute_local(tasks(["ok", "raise", "ok"]), {}, lambda r, f: got.update({r["index"]: r}),
                  workers=2, runner=stand_in)
    assert got[1]["status"] == "error" and "stand-in exception" in got[1]["message"]
    assert got[0]["status"] == got[2]["status"] == "ok"


def test_a_run_that_kills_its_worker_is_recorded_and_the_rest_finish():
    got = {}
    kinds = ["ok", "ok", "die", "ok", "ok", "die", "ok", "ok", "ok"]
    execute_local(tasks(kinds), {}, lambda r, f: got.update({r["index"]: r}), workers=2,
                  runner=stand_in)
    assert sorted(got) == list(range(len(kinds)))
    assert [got[i]["status"] for i in range(len(kinds))] == [
        "crashed" if k == "die" else "ok" for k in kinds]


def test_a_long_sweep_goes_to_the_pool_in_groups_and_every_run_is_recorded_once():
    """With enough runs the pool's tasks carry several runs each; a run that
    raises is that run's error, one that kills its worker is found alone and
    recorded as crashed, and every other run of the sweep is recorded once, ok."""
    from cosim.sweep.executors import RUNS_PER_TASK, TASKS_PER_WORKER

    n = 2 * RUNS_PER_TASK * TASKS_PER_WORKER
    kinds = ["ok"] * n
    kinds[5], kinds[21] = "raise", "die"
    got = []
    execute_local(tasks(kinds), {}, lambda r, f: got.append(r), workers=2,
                  runner=stand_in)
    assert sorted(r["index"] for r in got) == list(range(n))
    status = {r["index"]: r["status"] for r in got}
    assert status[5] == "error" and status[21] == "crashed"
    assert all(status[i] == "ok" for i in range(n) if i not in (5, 21))


def test_the_pool_gets_groups_of_runs_only_for_a_long_sweep(monkeypatch):
    from cosim.sweep import executors

    sizes = []
    submitted = []
    original_submit = executors.ProcessPoolExecutor.submit

    def submit(self, fn, *args, **kwargs):
        if fn is executors._run_local:
            submitted.append(len(args[1]))
        return original_submit(self, fn, *args, **kwargs)

    monkeypatch.setattr(executors.ProcessPoolExecutor, "submit", submit)
    execute_local(tasks(["ok"] * 7), {}, lambda r, f: None, workers=2, runner=stand_in)
    sizes.append(max(submitted))
    submitted.clear()
    n = 2 * executors.RUNS_PER_TASK * executors.TASKS_PER_WORKER
    execute_local(tasks(["ok"] * n), {}, lambda r, f: None, workers=2, runner=stand_in)
    sizes.append(max(submitted))
    assert sizes == [1, executors.RUNS_PER_TASK] and sum(submitted) == n



def test_progress_line_counts_done_failed_and_estimates_time_left():
    import io

    from cosim.sweep.runner import Progress

    out = io.StringIO()
    bar = Progress(total=4, already=1, stream=out)
    bar.update(ok=True)
    bar.update(ok=False)
    bar.update(ok=True)
    bar.close()
    last = out.getvalue().strip().splitlines()[-1]
    assert last.startswith("sweep: 4/4 done, 1 failed,") and "ETA 0:00:00" in last
    assert bar.new == 3 and bar.failed == 1


def test_a_worker_without_the_drivers_files_uses_the_copy_it_was_sent(tmp_path):
    """nominal.file on a cluster worker that cannot see the driver's disk."""
    import dataclasses

    from cosim.scenario import PAPER_SCENARIO
    from cosim.sweep.worker import _with_local_files, fmu_digest

    data = b"time,x\n0.0,0.0\n1.0,0.5\n"
    missing = tmp_path / "only-on-the-driver.csv"
    scenario = dataclasses.replace(
        PAPER_SCENARIO, nominal=dataclasses.replace(PAPER_SCENARIO.nominal, file=str(missing)))
    task = RunTask("id", 0, {}, scenario, None, nominal_digest=fmu_digest(data))
    local = Path(_with_local_files(task, data).scenario.nominal.file)
    assert local != missing and local.suffix == ".csv" and local.read_bytes() == data
    with pytest.raises(RuntimeError, match="not sent"):
        _with_local_files(dataclasses.replace(task, nominal_digest="0" * 64), None)
    missing.write_bytes(data)  # readable here (shared file system): left as it is
    assert _with_local_files(task, data) is task


def test_dask_retries_a_failing_task_and_records_one_that_always_fails(tmp_path):
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    from cosim.sweep.executors import DASK_ATTEMPTS, execute_dask

    flaky = tmp_path / "attempted"
    got = {}
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        execute_dask(tasks(["ok", flaky, "raise"]), {}, lambda r, f: got.update({r["index"]: r}),
                     scheduler=client, runner=stand_in)
    assert DASK_ATTEMPTS > 1 and flaky.exists()
    assert got[0]["status"] == got[1]["status"] == "ok" and got[1]["summary"] == {"value": 1}
    assert got[2]["status"] == "error" and "stand-in exception" in got[2]["message"]


def test_a_run_that_raises_after_it_started_gets_a_final_run_json(monkeypatch):
    """The master's run.json says "running" from the start; when the run raises
    before it could replace it, the worker writes the failure in its place."""
    import json

    from cosim import master
    from cosim.scenario import load_scenario
    from cosim.sweep.worker import execute

    def broken(*args, **kwargs):
        raise RuntimeError("metrics broke")

    monkeypatch.setattr(master, "run_metrics", broken)
    scenario = load_scenario(None, ["plant.kind=model", "timing.t_end=0.01"])
    record, files = execute(RunTask("id0", 0, {}, scenario, None, keep_files=True))
    meta = json.loads(files["run.json"])
    assert record["status"] == meta["status"] == "error"
    assert "metrics broke" in meta["message"] and "error.txt" in files


def test_a_dask_result_that_cannot_be_fetched_is_computed_again(tmp_path, monkeypatch):
    """A finished task whose result the client cannot fetch (as when the worker
    holding it was just killed) is submitted again, and its record arrives once."""
    pytest.importorskip("distributed")
    from distributed import Client, Future, LocalCluster

    from cosim.sweep.executors import execute_dask

    fetch = Future.result
    failed = []

    def result_once_lost(self, *args, **kwargs):
        if not failed:
            failed.append(self.key)
            raise RuntimeError("<asyncio.locks.Event object> is bound to a different event loop")
        return fetch(self, *args, **kwargs)

    monkeypatch.setattr(Future, "result", result_once_lost)
    got = []
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        execute_dask(tasks(["ok", "ok"]), {}, lambda r, f: got.append(r), scheduler=client,
                     runner=stand_in)
    assert len(failed) == 1
    assert sorted(r["index"] for r in got) == [0, 1] and all(r["status"] == "ok" for r in got)


def test_a_dask_run_cancelled_with_its_scattered_file_scatters_it_again(monkeypatch):
    """When the only worker holding a scattered FMU dies, the scheduler cancels the
    tasks that need it (FutureCancelledError): the FMU is scattered again and the
    run computed again, its record arriving once."""
    pytest.importorskip("distributed")
    from distributed import Client, Future, LocalCluster
    from distributed.client import FutureCancelledError

    from cosim.sweep.executors import execute_dask

    fetch, scatter = Future.result, Client.scatter
    cancelled, scattered = [], []

    def result_once_cancelled(self, *args, **kwargs):
        if not cancelled:
            cancelled.append(self.key)
            raise FutureCancelledError(self.key, reason="lost dependency (stand-in)")
        return fetch(self, *args, **kwargs)

    def counting_scatter(self, data, *args, **kwargs):
        scattered.append(data)
        return scatter(self, data, *args, **kwargs)

    monkeypatch.setattr(Future, "result", result_once_cancelled)
    monkeypatch.setattr(Client, "scatter", counting_scatter)
    got = []
    runs = [RunTask(f"id{i}", i, {}, "ok", "fmu-a") for i in range(2)]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        execute_dask(runs, {"fmu-a": b"the FMU"}, lambda r, f: got.append(r), scheduler=client,
                     runner=stand_in)
    assert len(cancelled) == 1 and scattered == [b"the FMU", b"the FMU"]
    assert sorted(r["index"] for r in got) == [0, 1] and all(r["status"] == "ok" for r in got)


def test_a_long_sweep_goes_to_dask_a_few_runs_per_task_grouped_by_their_files():
    from cosim.sweep.executors import RUNS_PER_TASK, TASKS_PER_WORKER, _batches

    short = tasks(["ok"] * 5)
    assert [len(g) for g in _batches(short, 1)] == [1] * 5   # a short sweep: one run per task
    n = RUNS_PER_TASK * TASKS_PER_WORKER * 2
    many = [RunTask(f"id{i}", i, {}, "ok", "fmu-a" if i < n // 2 else "fmu-b")
            for i in range(n + 1)]
    groups = _batches(many, 2)
    assert [t for g in groups for t in g] == many            # every run once, in order
    assert max(len(g) for g in groups) == RUNS_PER_TASK
    assert all(len({t.fmu_digest for t in g}) == 1 for g in groups)  # one FMU per task
    assert len(groups) >= TASKS_PER_WORKER * 2
    assert max(len(g) for g in _batches(many, 64)) == 1      # many threads: one run each


def test_dask_runs_in_groups_are_each_delivered_once_and_a_failing_one_is_found(tmp_path):
    """A group whose task fails is split: the run that raises is recorded as an
    error, every other run of the sweep once as ok."""
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    from cosim.sweep.executors import RUNS_PER_TASK, TASKS_PER_WORKER, execute_dask

    n = RUNS_PER_TASK * TASKS_PER_WORKER
    kinds = ["ok"] * n
    kinds[5] = "raise"
    got = []
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        execute_dask(tasks(kinds), {}, lambda r, f: got.append((r, f)), scheduler=client,
                     runner=stand_in)
    assert sorted(r["index"] for r, _ in got) == list(range(n))
    by_index = {r["index"]: (r, f) for r, f in got}
    assert by_index[5][0]["status"] == "error" and "stand-in" in by_index[5][0]["message"]
    assert all(by_index[i][0]["status"] == "ok" and by_index[i][1]["out.txt"] == str(i).encode()
               for i in range(n) if i != 5)


def test_a_pool_that_breaks_while_runs_are_submitted_loses_none(monkeypatch):
    """A pool can break between two submissions (a worker died meanwhile): its
    submit raises, and the run it was given still runs, in the next pool."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from cosim.sweep import executors

    calls = {"n": 0}

    class Breaking(ProcessPoolExecutor):
        def submit(self, *args, **kwargs):
            calls["n"] += 1
            if calls["n"] == 3:
                raise BrokenProcessPool("a worker died (stand-in)")
            return super().submit(*args, **kwargs)

    monkeypatch.setattr(executors, "ProcessPoolExecutor", Breaking)
    got = {}
    kinds = ["ok"] * 6
    execute_local(tasks(kinds), {}, lambda r, f: got.update({r["index"]: r}), workers=2,
                  runner=stand_in)
    assert calls["n"] > 3 and sorted(got) == list(range(len(kinds)))
    assert all(r["status"] == "ok" for r in got.values())


def _square_in(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def _fail_on(x: int) -> int:
    if x == 2:
        raise ValueError("stand-in failure")
    return x


@pytest.mark.parametrize("workers", [0, 2])
def test_map_local_returns_the_results_in_order(workers):
    got = map_local(_square_in, [(i,) for i in range(6)], workers=workers)
    assert [v for v, _ in got] == [i * i for i in range(6)]
    pids = {pid for _, pid in got}
    assert (pids == {os.getpid()}) if workers == 0 else (os.getpid() not in pids)


def test_map_local_passes_an_error_on():
    with pytest.raises(ValueError, match="stand-in failure"):
        map_local(_fail_on, [(i,) for i in range(4)], workers=2)
