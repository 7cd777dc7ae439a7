"""The run / plot / inspect commands: results and figures where they say, one-line
errors without tracebacks, non-zero exit codes, Ctrl-C."""

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from cosim.cli import main
from cosim.plots import FIGURES

ROOT = Path(__file__).resolve().parents[1]


def test_run_writes_csv_and_figures(vdp_fmu, fmi_version, tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "--plant", str(vdp_fmu), "--t-end", "0.2", "--out", str(out),
               "--no-progress"])
    text = capsys.readouterr().out
    assert rc == 0
    for name in ("steps.csv", "horizons.csv", "horizons_detail.npz", "run.json",
                 "scenario.toml") + FIGURES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert "status              ok" in text and "real-time factor" in text
    assert "deadline misses" in text and "x - x_opt" in text
    meta = json.loads((out / "run.json").read_text())
    assert meta["fmu"]["fmi_version"] == f"{fmi_version}.0"
    assert len(pd.read_csv(out / "steps.csv")) == 200


def test_plot_command(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--model-plant", "--t-end", "0.05", "--out", str(out), "--no-plots",
                 "--quiet", "--eigenvalues"]) == 0
    assert not (out / FIGURES[0]).exists()
    assert main(["plot", str(out), "-o", str(tmp_path / "figs")]) == 0
    listed = capsys.readouterr().out.split()
    assert sorted(Path(p).name for p in listed) == sorted(FIGURES)
    for f in FIGURES:
        assert (tmp_path / "figs" / f).stat().st_size > 5000


def test_options_reach_the_scenario(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--model-plant", "--t-end", "0.02", "--out", str(out), "--quiet",
                 "--no-plots", "--a-opt=-1e-5", "--replan-every", "4", "--start", "measured",
                 "--no-adaptive", "--set", "tracker.lambda_=3", "--iterations", "20"]) == 0
    sc = json.loads((out / "run.json").read_text())["scenario"]
    assert sc["horizon"]["a_opt"] == -1e-5 and sc["horizon"]["replan_every"] == 4
    assert sc["horizon"]["start"] == "measured" and sc["tracker"]["adaptive"] is False
    assert sc["tracker"]["lambda_"] == 3.0 and sc["horizon"]["iterations"] == 20
    assert sc["plant"]["kind"] == "model" and sc["timing"]["t_end"] == 0.02


def test_config_file(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text("[timing]\nt_end = 0.02\n[plant]\nkind = \"model\"\n[output]\nplots = false\n")
    assert main(["run", "--config", str(cfg), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    assert len(pd.read_csv(tmp_path / "r" / "steps.csv")) == 20


def test_inspect(build_fmu, fmi_version, capsys):
    assert main(["inspect", str(build_fmu("duffing", fmi_version))]) == 0
    out = capsys.readouterr().out
    assert "real inputs (role u):        F" in out
    for name in ("pos", "vel", "acc"):
        assert name in out


@pytest.mark.parametrize("args, needle, code", [
    (["run", "--plant", "/nonexistent/plant.fmu"], "does not exist", 2),
    (["run", "--set", "horizon.G=ten"], "'horizon.G' must be an integer", 2),
    (["run", "--set", "horizon.bogus=1"], "unknown setting 'horizon.bogus'", 2),
    (["run", "--map", "u"], "not ROLE=VARIABLE", 2),
    (["plot", "/nonexistent/run"], "not a run folder", 2),
    (["inspect", "/nonexistent/plant.fmu"], "does not exist", 2),
])
def test_user_errors_one_line(args, needle, code, tmp_path, capsys):
    rc = main(args + (["--out", str(tmp_path / "o"), "--quiet"] if args[0] == "run" else []))
    err = capsys.readouterr().err
    assert rc == code and needle in err and "Traceback" not in err


def test_fault_mid_run_exit_code_and_message(build_fmu, tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["run", "--plant", str(build_fmu("faulty", 2)), "--param", "discard_at=0.03",
               "--t-end", "0.1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3 and "returned Discard at t = 0.03 s" in err and "Traceback" not in err
    assert err.count("\n") == 1
    assert json.loads((out / "run.json").read_text())["status"] == "fmu_discard"


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_subprocess_user_error_has_no_traceback(tmp_path):
    p = subprocess.run([sys.executable, "-m", "cosim", "run", "--plant", str(tmp_path / "x.fmu"),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       cwd=tmp_path, env=_env(), timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().startswith("fpt-cosim: error:") and "Traceback" not in p.stderr


def test_ctrl_c_writes_partial_results(vdp_fmu, tmp_path):
    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "cosim", "run", "--plant", str(vdp_fmu),
                          "--t-end", "60", "--out", str(out), "--progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path, env=_env())
    try:
        # wait for the progress bar: the loop is running
        deadline, seen = time.time() + 90, b""
        while b"%" not in seen and time.time() < deadline and p.poll() is None:
            r, _, _ = select.select([p.stderr], [], [], 1.0)
            if r:
                seen += os.read(p.stderr.fileno(), 4096)
        assert b"%" in seen, seen
        time.sleep(0.3)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    err = err.decode()
    assert p.returncode == 130
    assert "interrupted" in err and "Traceback" not in err
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted" and "Ctrl-C" in meta["message"]
    n = meta["summary"]["n_steps"]
    assert 0 < n < 60000 and len(pd.read_csv(out / "steps.csv")) == n
