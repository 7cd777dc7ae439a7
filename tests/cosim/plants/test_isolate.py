"""``plant.isolate`` / ``fpt-cosim run --isolate``: the FMU in a child process.
A real compiled FMU that crashes its process (the faulty test model's
``crash_at``, SIGSEGV in doStep) ends the run with status fmu_crashed and exit
code 3 instead of taking the master down; FMU errors cross the process
boundary unchanged; the trajectories are those of the in-process plant."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.plants.isolated import IsolatedPlant
from cosim.master import run
from cosim.plants import FMUError, FMUPlant
from cosim.scenario import load_scenario

from _processes import wait_for_group_gone, wait_for_loop

ROOT = Path(__file__).resolve().parents[3]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*args, cwd, **kw):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=300, **kw)


#: The faulty test model is eq. (9) with Table 1's exact parameters: its model, named
#: (a user FMU run with the paper's default model is refused, docs/identify.md).
FAULTY_MODEL = "models.approx=exact"


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_crashing_fmu_under_isolate_ends_the_run_with_fmu_crashed(build_fmu, fmi, tmp_path):
    out = tmp_path / "o"
    p = _cli("run", "--plant", build_fmu("faulty", fmi), "--param", "crash_at=0.05", "--t-end",
             "0.1", "--set", FAULTY_MODEL, "--isolate", "--no-plots", "--quiet", "--out", out,
             cwd=tmp_path)
    assert p.returncode == 3, p.stderr
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("fpt-cosim: error:")]
    assert len(errors) == 1 and "Traceback" not in p.stderr
    assert "died by signal 11 (SIGSEGV) while stepping at t = 0.05 s" in errors[0]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "fmu_crashed" and "SIGSEGV" in meta["message"]
    assert meta["summary"]["n_steps"] == 50 and len(pd.read_csv(out / "steps.csv")) == 50


def test_without_isolate_the_same_fmu_takes_the_process_down(build_fmu, tmp_path):
    out = tmp_path / "o"
    p = _cli("run", "--plant", build_fmu("faulty", 2), "--param", "crash_at=0.05", "--t-end",
             "0.1", "--set", FAULTY_MODEL, "--no-plots", "--quiet", "--out", out, cwd=tmp_path)
    assert p.returncode == -signal.SIGSEGV
    assert json.loads((out / "run.json").read_text())["status"] == "running"


def test_isolated_and_in_process_plants_give_the_same_run(vdp_fmu, tmp_path):
    base = ["timing.t_end=0.2", f"plant.fmu={vdp_fmu}", "output.plots=false"]
    a = run(load_scenario(None, base), out_dir=tmp_path / "a", progress=False)
    b = run(load_scenario(None, [*base, "plant.isolate=true"]), out_dir=tmp_path / "b",
            progress=False)
    assert a.status == b.status == "ok" and a.summary["n_steps"] == 200
    for col in ("x", "xd", "xdd", "u", "x_opt"):
        np.testing.assert_array_equal(a.steps[col], b.steps[col], err_msg=col)
    assert a.fmu["guid"] == b.fmu["guid"]


@pytest.mark.parametrize("param,status,needle", [
    ("error_at=0.01", "fmu_error", "fmi2DoStep returned Error at t = 0.01 s"),
    ("discard_at=0.01", "fmu_discard", "fmi2DoStep returned Discard at t = 0.01 s"),
    ("fatal_at=0.01", "fmu_fatal", "fmi2DoStep returned Fatal at t = 0.01 s"),
    ("fail_init=true", "fmu_init_failed", "failed to initialise"),
])
def test_fmu_errors_cross_the_process_boundary(build_fmu, param, status, needle, tmp_path):
    name, value = param.split("=")
    value = value == "true" if value in ("true", "false") else float(value)
    with IsolatedPlant(build_fmu("faulty", 2), {}, {name: value}) as plant:
        with pytest.raises(FMUError) as isolated:
            plant.reset(0.0)
            for k in range(100):
                plant.set_input(1.0)
                plant.step(k * 1e-3, 1e-3)
        state = plant.fmi_state
    with FMUPlant(build_fmu("faulty", 2), {}, {name: value}) as plant:
        with pytest.raises(FMUError) as direct:
            plant.reset(0.0)
            for k in range(100):
                plant.set_input(1.0)
                plant.step(k * 1e-3, 1e-3)
        assert state == plant.fmi_state
    assert isolated.value.status == direct.value.status == status
    assert str(isolated.value) == str(direct.value) and needle in str(direct.value)


def test_a_bad_mapping_is_one_user_error_from_the_child(vdp_fmu):
    from cosim.errors import UserError

    with pytest.raises(UserError, match="nosuch"):
        IsolatedPlant(vdp_fmu, {"x": "nosuch"})


def test_ctrl_c_under_isolate_stops_run_and_child(vdp_fmu, tmp_path):
    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "cosim", "run", "--plant", str(vdp_fmu),
                          "--isolate", "--t-end", "60", "--replan-every", "1", "--no-plots",
                          "--progress", "--out", str(out)], cwd=tmp_path, env=_env(),
                         start_new_session=True, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE)
    try:
        wait_for_loop(p)
        os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
        _, err = p.communicate(timeout=60)
        wait_for_group_gone(p.pid, "a process of the run is")  # the child went with it
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert p.returncode == 130 and b"Traceback" not in err
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted", meta["message"]
    assert len(pd.read_csv(out / "steps.csv")) == meta["summary"]["n_steps"] > 0


def test_a_sweep_with_isolate_records_the_crash_and_goes_on(build_fmu, tmp_path):
    """In the driver's own process (--jobs 0) a crashing FMU would end the
    sweep; isolated, it is one run with status fmu_crashed."""
    from cosim.sweep.store import read_summary

    (tmp_path / "sweep.toml").write_text(f"""
[plant]
fmu = "{build_fmu('faulty', 2)}"
isolate = true
[timing]
t_end = 0.05
[output]
plots = false
[sweep.grid]
"plant.parameters.crash_at" = [1e300, 0.02]
""")
    p = _cli("sweep", "sweep.toml", "--out", "out", "--jobs", "0", "--quiet", cwd=tmp_path)
    assert p.returncode == 1 and "1 failed of 2" in p.stdout, p.stderr  # 1: a run failed
    rows = {r["plant.parameters.crash_at"]: r for r in read_summary(tmp_path / "out")}
    assert rows[1e300]["status"] == "ok" and rows[1e300]["n_steps"] == 50
    assert rows[0.02]["status"] == "fmu_crashed" and "SIGSEGV" in rows[0.02]["message"]
    assert rows[0.02]["n_steps"] == 20


def test_a_reply_interrupted_halfway_is_finished_by_the_next_read():
    """Ctrl-C while a reply is half read: the bytes already read are kept, and the
    next read returns that same reply (not its middle taken as a length)."""
    import pickle
    import struct

    from cosim.plants.isolated import _Replies

    r, w = os.pipe()
    data = pickle.dumps(("ok", (1.0, 2.0, 3.0)))
    framed = struct.pack("<I", len(data)) + data
    replies = _Replies(r)

    def interrupt(*_):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        os.write(w, framed[:7])
        signal.setitimer(signal.ITIMER_REAL, 0.2)
        with pytest.raises(KeyboardInterrupt):
            replies.receive()          # blocks for the rest until the alarm
        os.write(w, framed[7:] + framed)
        assert replies.receive() == ("ok", (1.0, 2.0, 3.0))
        assert replies.receive(timeout=1.0) == ("ok", (1.0, 2.0, 3.0))
        with pytest.raises(subprocess.TimeoutExpired):
            replies.receive(timeout=0.05)
        os.close(w)
        with pytest.raises(EOFError):
            replies.receive()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        os.close(r)
