"""The fork server's warm-up (cosim.sweep._preload): what the pool's workers
inherit loaded, so their first run does not load it again."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from cosim.scenario import PAPER_SCENARIO, apply_overrides
from cosim.sweep.executors import WARMUP_FMU, _builtin_fmu, _worker_environment
from cosim.sweep.worker import RunTask

ROOT = Path(__file__).resolve().parents[3]

#: Imports the warm-up as the fork server does, then reports what it loaded.
PROBE = """
import gc, json, sys
import cosim.sweep._preload
from cosim import core as loop_core
from fpt_controller import core
print(json.dumps({"loop": loop_core.library.cache_info().currsize,
                  "controller": core.library.cache_info().currsize,
                  "fmpy": "fmpy" in sys.modules, "frozen": gc.get_freeze_count() > 0}))
"""


def _loaded(env_fmu: str | None) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop(WARMUP_FMU, None)
    if env_fmu is not None:
        env[WARMUP_FMU] = env_fmu
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_with_the_builtin_fmu_named_the_warm_up_loads_the_compiled_loop_and_fmpy(build_fmu):
    fmu = str(build_fmu("vanderpol", 2))
    assert _loaded(fmu) == {"loop": 1, "controller": 1, "fmpy": True, "frozen": True}


def test_without_an_fmu_named_the_warm_up_runs_no_fmu():
    got = _loaded(None)
    assert got["loop"] == 0 and got["controller"] == 1 and not got["fmpy"] and got["frozen"]


def test_only_the_builtin_fmu_is_named_for_the_warm_up(tmp_path):
    builtin = apply_overrides(PAPER_SCENARIO, {"timing.t_end": 0.1})
    own = apply_overrides(PAPER_SCENARIO, {"plant.fmu": str(tmp_path / "my.fmu")})
    model = apply_overrides(PAPER_SCENARIO, {"plant.kind": "model"})
    user = RunTask("a", 0, {}, own, "d" * 64, str(tmp_path / "my.fmu"))
    plain = RunTask("b", 1, {}, model, None)
    built = RunTask("c", 2, {}, builtin, "e" * 64, "/cache/vanderpol.fmu")
    assert _builtin_fmu([user, plain]) == ""
    assert _builtin_fmu([user, plain, built]) == "/cache/vanderpol.fmu"


def test_the_warm_up_fmu_is_named_only_while_the_workers_start(monkeypatch):
    monkeypatch.delenv(WARMUP_FMU, raising=False)
    with _worker_environment("/cache/vanderpol.fmu"):
        assert os.environ[WARMUP_FMU] == "/cache/vanderpol.fmu"
    assert WARMUP_FMU not in os.environ
    with _worker_environment(""):
        assert WARMUP_FMU not in os.environ


#: A runner that reports whether its worker process had the compiled loop's library
#: loaded before the run (written next to the sweep, importable by the pool's workers
#: through PYTHONPATH).
FIRST_RUN = """
from cosim import core
from cosim.sweep.worker import execute


def first_run_loads(task, fmu=None, series=None):
    before = core.library.cache_info().currsize
    record, files = execute(task, fmu, series)
    record["summary"] = dict(record["summary"], loop_signatures_before=before)
    return record, files
"""

SWEEP = """
import sys
from cosim.sweep import load_sweep, run_sweep
import first_run

if __name__ == "__main__":
    run_sweep(load_sweep(sys.argv[1]), sys.argv[2], workers=1, progress=False,
              runner=first_run.first_run_loads)
"""


def test_a_pool_worker_starts_with_the_compiled_loop_loaded(tmp_path):
    """A fresh worker of the local pool (forked from the warmed fork server of a
    new sweep process) finds the compiled loop loaded at its first run."""
    (tmp_path / "first_run.py").write_text(FIRST_RUN)
    (tmp_path / "sweep.py").write_text(SWEEP)
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text('[timing]\nt_end = 0.1\n[sweep]\nkeep = "none"\n'
                          '[sweep.grid]\n"fpt.a_opt" = [-1e-2, -1e-3]\n')
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(tmp_path), env.get("PYTHONPATH", "")])
    r = subprocess.run([sys.executable, str(tmp_path / "sweep.py"), str(sweep_file),
                        str(tmp_path / "out")], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    records = [json.loads(line) for line in
               (tmp_path / "out" / "results.jsonl").read_text().splitlines()]
    assert len(records) == 2 and all(r["status"] == "ok" for r in records)
    assert [r["summary"]["loop_signatures_before"] for r in records] == [1, 1]
