"""The run / plot / inspect commands: results and figures where they say, one-line
errors without tracebacks, non-zero exit codes, Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from cosim.cli import main
from cosim.plots import FIGURES

from _processes import wait_for_loop

ROOT = Path(__file__).resolve().parents[3]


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
    assert sc["fpt"]["a_opt"] == -1e-5 and sc["horizon"]["replan_every"] == 4
    assert sc["horizon"]["start"] == "measured" and sc["tracker"]["adaptive"] is False
    assert sc["tracker"]["lambda_"] == 3.0 and sc["fpt"]["iterations"] == 20
    assert sc["plant"]["kind"] == "model" and sc["timing"]["t_end"] == 0.02


def test_config_file(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text("[timing]\nt_end = 0.02\n[plant]\nkind = \"model\"\n[output]\nplots = false\n")
    assert main(["run", "--config", str(cfg), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    assert len(pd.read_csv(tmp_path / "r" / "steps.csv")) == 20


def test_inspect(build_fmu, fmi_version, capsys):
    assert main(["inspect", str(build_fmu("duffing", fmi_version))]) == 0
    out = capsys.readouterr().out
    assert "inputs for the force u:       F" in out
    assert "--map u=F,x=pos,v=vel,a=acc" in out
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


def _errors(stderr: str) -> str:
    """stderr without the warnings a run gives before it starts (the error stays one line)."""
    return "".join(line for line in stderr.splitlines(keepends=True)
                   if not line.startswith("fpt-cosim: warning:"))


#: The faulty test model is eq. (9) with Table 1's exact parameters: its model, named
#: (a user FMU run with the paper's default model is refused, docs/identify.md).
FAULTY_MODEL = "models.approx=exact"


def test_fault_mid_run_exit_code_and_message(build_fmu, tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["run", "--plant", str(build_fmu("faulty", 2)), "--param", "discard_at=0.03",
               "--set", FAULTY_MODEL, "--t-end", "0.1", "--out", str(out), "--quiet"])
    err = _errors(capsys.readouterr().err)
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
                          "--t-end", "60", "--replan-every", "1", "--out", str(out),
                          "--progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path, env=_env())
    try:
        wait_for_loop(p)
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


def test_failed_rerun_leaves_no_stale_figures(build_fmu, tmp_path):
    out = tmp_path / "o"
    assert main(["run", "--model-plant", "--t-end", "0.02", "--out", str(out), "--quiet"]) == 0
    assert all((out / f).is_file() for f in FIGURES)
    rc = main(["run", "--plant", str(build_fmu("faulty", 2)), "--param", "error_at=0.01",
               "--set", FAULTY_MODEL, "--t-end", "0.02", "--out", str(out), "--quiet"])
    assert rc == 3 and not any((out / f).exists() for f in FIGURES)
    assert json.loads((out / "run.json").read_text())["status"] == "fmu_error"


# --- every bad input and fault through the command line ---------------------------------------

def _case_fmu(case, build_fmu, tmp_path):
    """The FMU file and extra arguments of one bad-input case."""
    from _fmu_files import (malformed, not_a_zip, without_binaries, without_inputs,
                            zip_without_model_description)

    vdp, faulty = build_fmu("vanderpol", 2), build_fmu("faulty", 3)
    return {
        "nonexistent": (tmp_path / "missing.fmu", []),
        "not_a_zip": (not_a_zip(tmp_path / "a.fmu"), []),
        "zip_not_fmu": (zip_without_model_description(tmp_path / "b.fmu"), []),
        "malformed": (malformed(vdp, tmp_path / "c.fmu"), []),
        "no_binary": (without_binaries(vdp, tmp_path / "d.fmu"), []),
        "missing_variable": (vdp, ["--map", "u=force,x=x"]),
        "no_real_input": (without_inputs(vdp, tmp_path / "e.fmu"), []),
        "fail_init": (faulty, ["--param", "fail_init=true", "--set", FAULTY_MODEL]),
        "error_mid_run": (faulty, ["--param", "error_at=0.02", "--set", FAULTY_MODEL]),
        "discard_mid_run": (faulty, ["--param", "discard_at=0.02", "--set", FAULTY_MODEL]),
        "controller_nan": (vdp, ["--a-opt=-1e3"]),
    }[case]


@pytest.mark.parametrize("case, needle, status, code, n_steps", [
    ("nonexistent", "does not exist", "setup_error", 2, 0),
    ("not_a_zip", "not a zip archive", "setup_error", 2, 0),
    ("zip_not_fmu", "no modelDescription.xml", "setup_error", 2, 0),
    ("malformed", "malformed modelDescription.xml", "setup_error", 2, 0),
    ("no_binary", "no binary for this platform", "setup_error", 2, 0),
    ("missing_variable", "no variable 'force'", "setup_error", 2, 0),
    ("no_real_input", "no numeric input variable", "setup_error", 2, 0),
    ("fail_init", "failed to initialise", "fmu_init_failed", 3, 0),
    ("error_mid_run", "returned Error at t = 0.02 s", "fmu_error", 3, 20),
    ("discard_mid_run", "returned Discard at t = 0.02 s", "fmu_discard", 3, 20),
    ("controller_nan", "diverged", "controller_diverged", 4, 0),
])
def test_bad_input_and_faults(case, needle, status, code, n_steps, build_fmu, tmp_path, capsys):
    fmu, extra = _case_fmu(case, build_fmu, tmp_path)
    out = tmp_path / "out"
    rc = main(["run", "--plant", str(fmu), "--t-end", "0.05", "--out", str(out), "--quiet"]
              + extra)
    err = _errors(capsys.readouterr().err)
    assert rc == code
    assert err.startswith("fpt-cosim: error:") and err.count("fpt-cosim: error:") == 1
    assert needle in err and "Traceback" not in err
    if status == "setup_error":      # refused in the setup: nothing written
        assert not out.exists()
        return
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == status and needle in meta["message"]
    assert meta["summary"]["n_steps"] == n_steps
    assert len(pd.read_csv(out / "steps.csv")) == n_steps


def test_map_empty_role_means_estimate(vdp_fmu, tmp_path):
    from cosim.scenario import parse_map

    assert parse_map("u=F, x=pos ,v=,a=") == {"u": "F", "x": "pos", "v": "", "a": ""}
    out = tmp_path / "o"
    assert main(["run", "--plant", str(vdp_fmu), "--map", "v=,a=", "--t-end", "0.05", "--out",
                 str(out), "--quiet", "--no-plots"]) == 0
    meta = json.loads((out / "run.json").read_text())
    assert meta["fmu"]["mapping"] == {"u": "u", "x": "x"}
    assert meta["status"] == "ok"


def test_version(capsys):
    from importlib import metadata

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"fpt-cosim {metadata.version('fpt-cosim')}"


def test_a_run_without_steps_has_no_nan_in_its_summary_and_nothing_to_plot(build_fmu,
                                                                          tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "--plant", str(build_fmu("faulty", 3)), "--param", "fail_init=true",
                 "--out", str(out), "--quiet"]) == 3
    from cosim.master import format_summary, run
    from cosim.scenario import load_scenario

    r = run(load_scenario(None, ["plant.kind=model", "fpt.a_opt=1e3", "timing.t_end=0.02"]),
            progress=False)
    assert r.summary["n_steps"] == 0 and "nan" not in format_summary(r)
    capsys.readouterr()
    assert main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds no recorded step" in err and "fmu_init_failed" in err
    assert not list(out.glob("*.png"))


def test_a_closed_stdout_ends_quietly_with_the_results_on_disk(vdp_fmu, tmp_path):
    """`fpt-cosim run | head` with the reader gone before the summary: no
    traceback, the exit status of a process stopped by SIGPIPE, and a complete
    run folder."""
    out = tmp_path / "r"
    p = subprocess.Popen([sys.executable, "-m", "cosim", "run", "--plant", str(vdp_fmu),
                          "--t-end", "0.05", "--no-plots", "--no-progress", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=120) == 141, err
    assert "Traceback" not in err, err
    assert json.loads((out / "run.json").read_text())["status"] == "ok"
    assert len(pd.read_csv(out / "steps.csv")) == 50


# --- sizes checked before they bite, nothing overwritten without asking ---------------------

@pytest.mark.parametrize("args, needle", [
    (["--set", "horizon.G=100000000"], r"horizon.G \(horizons of 100000000 grid points\) needs "
                                       r"about 51.2 GB of memory, more than the"),
    (["--t-end", "1e9"], r"timing.t_end \(1e\+12 steps of dt = 0.001 s\) needs about "
                         r"8 TB of memory"),
    (["--t-end", "1e308"], r"give inf steps, more than a run counts"),
    (["--set", "fpt.iterations=1000000000"], r"fpt.iterations \(an iteration history of "
                                             r"1000000001 entries per horizon\) needs about"),
    (["--set", "fpt.iterations=1e308"], r"needs more memory than any machine has"),
    (["--set", "timing.dt=1e-9", "--t-end", "1e-5"], r"timing.dt = 1e-09 s is too short for this "
                                                     r"plant"),
    (["--map", "u=u,x=x,u=v"], r"--map maps the role 'u' twice \(u=u and u=v\)"),
])
def test_what_cannot_run_is_refused_before_anything_is_made(args, needle, tmp_path, capsys,
                                                            monkeypatch):
    import re

    from cosim import errors

    monkeypatch.setattr(errors, "available_memory", lambda: 32 << 30)   # a 34 GB machine
    out = tmp_path / "o"
    rc = main(["run", "--no-plots", "--quiet", "--out", str(out), *args])
    err = capsys.readouterr().err
    assert rc == 2 and re.search(needle, err) and err.count("\n") == 1, err
    assert not out.exists()


def test_a_run_folder_beyond_the_free_disk_is_refused(tmp_path, capsys, monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(1 << 40, 1 << 40, 10 << 20))
    rc = main(["run", "--model-plant", "--t-end", "100", "--no-plots", "--quiet", "--out",
               str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "would write about" in err and "more than the 10.5 MB free" in err
    assert not (tmp_path / "o").exists()


def test_a_setup_error_leaves_an_earlier_run_byte_for_byte(vdp_fmu, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "--plant", str(vdp_fmu), "--t-end", "0.05", "--quiet", "--out",
                 str(out)]) == 0
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    assert main(["run", "--plant", str(vdp_fmu), "--map", "u=uu,x=x", "--t-end", "0.05",
                 "--quiet", "--out", str(out)]) == 2          # a typo in --map
    assert "no variable 'uu'" in capsys.readouterr().err
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before


@pytest.mark.parametrize("command", ["export-controller", "export-ssp", "identify"])
def test_an_existing_file_is_replaced_only_with_force(command, vdp_fmu, tmp_path, capsys):
    target = tmp_path / {"export-controller": "c.fmu", "export-ssp": "s.ssp",
                         "identify": "i.toml"}[command]
    target.write_text("keep me")
    args = {"export-controller": ["export-controller"], "export-ssp": ["export-ssp"],
            "identify": ["identify", str(vdp_fmu), "--map", "u=u,x=x,v=v,a=a", "--duration",
                         "0.8", "--no-plots"]}[command] + ["--quiet", "--out", str(target)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"{str(target)!r} exists; pass --force to replace it" in err and err.count("\n") == 1
    assert target.read_text() == "keep me"
    assert main([*args, "--force"]) == 0
    assert target.read_bytes() != b"keep me"


def test_identify_refuses_a_duration_beyond_the_memory(vdp_fmu, tmp_path, capsys):
    rc = main(["identify", str(vdp_fmu), "--map", "u=u,x=x,v=v,a=a", "--duration", "1e6",
               "--quiet", "--out", str(tmp_path / "i.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "--duration 1e+06 s (1e+09 samples of 0.001 s) needs about 1 TB" in err
    assert list(tmp_path.iterdir()) == []
