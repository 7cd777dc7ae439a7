"""The local execution engine's bookkeeping, with a stand-in for the run.

The stand-in only exercises delivery, crash recovery and ordering; everything
that claims co-simulation behaviour is in test_sweep.py with the real master
and the real plant FMU.
"""

from __future__ import annotations

import os

import pytest

from cosim.sweep import execute_local
from cosim.sweep_worker import RunTask, worker_name


def stand_in(task: RunTask, fmu=None):
    """Pretend to run: fail on request, kill the worker process on request."""
    if task.scenario == "die":
        os._exit(3)
    if task.scenario == "raise":
        raise RuntimeError("stand-in exception")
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



def test_progress_line_counts_done_failed_and_estimates_time_left():
    import io

    from cosim.sweep import Progress

    out = io.StringIO()
    bar = Progress(total=4, already=1, stream=out)
    bar.update(ok=True)
    bar.update(ok=False)
    bar.update(ok=True)
    bar.close()
    last = out.getvalue().strip().splitlines()[-1]
    assert last.startswith("sweep: 4/4 done, 1 failed,") and "ETA 0:00:00" in last
    assert bar.new == 3 and bar.failed == 1
