"""Faults around a run, end to end through the command line in a subprocess:
SIGINT once and twice, SIGTERM, kill -9, a full disk and a read-only output
folder. The run folder is always complete or recognisably incomplete, never a
CSV cut off mid-row."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from cosim.errors import UserError
from cosim.results import load_run

from _processes import wait_for_loop

ROOT = Path(__file__).resolve().parents[2]

#: A run that lasts long enough to be interrupted (the in-process plant: no FMU).
LONG_RUN = ["run", "--model-plant", "--t-end", "60", "--replan-every", "1", "--progress",
            "--no-plots"]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _start(args, tmp_path, prelude=""):
    """``fpt-cosim ARGS`` in a subprocess: ``python -m cosim``, or with a
    ``prelude`` run before the command line (to inject a fault)."""
    if prelude:
        code = textwrap.dedent(prelude) + "\nimport sys\nfrom cosim.cli import main\n" \
            "sys.exit(main(sys.argv[1:]))\n"
        cmd = [sys.executable, "-c", code, *args]
    else:
        cmd = [sys.executable, "-m", "cosim", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path,
                            env=_env())


def _finish(p, timeout=60):
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
    return out.decode(), err.decode()


def _no_part_files(folder: Path) -> bool:
    return not list(folder.glob(".*.part"))


def _meta(folder: Path) -> dict:
    return json.loads((folder / "run.json").read_text())


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("fpt-cosim: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_sigterm_ends_the_run_like_ctrl_c(tmp_path):
    out = tmp_path / "o"
    p = _start([*LONG_RUN, "--out", str(out)], tmp_path)
    wait_for_loop(p)
    p.send_signal(signal.SIGTERM)
    stdout, err = _finish(p)
    assert p.returncode == 143
    assert "interrupted (SIGTERM)" in _one_error_line(err)
    meta = _meta(out)
    assert meta["status"] == "interrupted" and "SIGTERM" in meta["message"]
    assert "incomplete" not in meta and _no_part_files(out)
    n = meta["summary"]["n_steps"]
    assert 0 < n < 60000 and len(pd.read_csv(out / "steps.csv")) == n
    assert len(load_run(out).steps["time"]) == n
    assert "status              interrupted" in stdout  # the summary of what was recorded


def test_kill_9_leaves_a_folder_marked_running(tmp_path):
    out = tmp_path / "o"
    p = _start([*LONG_RUN, "--out", str(out)], tmp_path)
    wait_for_loop(p)
    p.send_signal(signal.SIGKILL)
    _finish(p)
    assert p.returncode == -signal.SIGKILL
    meta = _meta(out)
    assert meta["status"] == "running" and meta["scenario"]["timing"]["t_end"] == 60
    assert not (out / "steps.csv").exists() and not (out / "horizons.csv").exists()
    with pytest.raises(UserError, match="incomplete run.*'running'"):
        load_run(out)
    r = subprocess.run([sys.executable, "-m", "cosim", "plot", str(out)], capture_output=True,
                       text=True, cwd=tmp_path, env=_env(), timeout=120)
    assert r.returncode == 2 and "incomplete run" in _one_error_line(r.stderr)


def test_a_new_run_removes_the_files_of_the_last_one_first(tmp_path):
    """A killed re-run cannot leave the old run's CSVs beside its own run.json."""
    out = tmp_path / "o"
    assert subprocess.run([sys.executable, "-m", "cosim", "run", "--model-plant", "--t-end",
                           "0.02", "--out", str(out), "--quiet"], env=_env(), cwd=tmp_path,
                          timeout=120).returncode == 0
    assert (out / "steps.csv").is_file() and (out / "fig2_trajectories.png").is_file()
    p = _start([*LONG_RUN, "--out", str(out)], tmp_path)
    wait_for_loop(p)
    p.send_signal(signal.SIGKILL)
    _finish(p)
    assert _meta(out)["status"] == "running"
    assert not [f.name for f in out.iterdir() if f.name != "run.json"]


#: Sends SIGINT to its own process while steps.csv is being written: a second
#: Ctrl-C after the first one ended the loop.
SECOND_SIGINT = """
    import os, signal, time
    import cosim.results as results
    write_rows = results._write_rows
    def interrupted_rows(f, table):
        write_rows(f, table[: len(table) // 2])
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)
        write_rows(f, table[len(table) // 2:])
    results._write_rows = interrupted_rows
"""


def test_second_ctrl_c_while_writing_leaves_a_folder_marked_incomplete(tmp_path):
    out = tmp_path / "o"
    p = _start([*LONG_RUN, "--out", str(out)], tmp_path, prelude=SECOND_SIGINT)
    wait_for_loop(p)
    p.send_signal(signal.SIGINT)
    stdout, err = _finish(p)
    assert p.returncode == 130
    assert "interrupted again while the run folder was written" in _one_error_line(err)
    meta = _meta(out)
    assert meta["status"] == "interrupted" and meta["incomplete"] is True
    # the half-written steps.csv never took its name
    assert not (out / "steps.csv").exists() and _no_part_files(out)
    with pytest.raises(UserError, match="incomplete run folder"):
        load_run(out)
    assert "status              interrupted" in stdout


#: Every write of a CSV's rows fails as on a full disk.
FULL_DISK = """
    import errno
    import cosim.results as results
    def full(f, table):
        f.write("0.1,0.2,")  # part of a row reached the disk
        raise OSError(errno.ENOSPC, "No space left on device")
    results._write_rows = full
"""


def test_full_disk_one_message_results_reported_folder_marked(tmp_path):
    out = tmp_path / "o"
    p = _start(["run", "--model-plant", "--t-end", "0.05", "--out", str(out)], tmp_path,
               prelude=FULL_DISK)
    stdout, err = _finish(p, timeout=180)
    assert p.returncode == 5
    line = _one_error_line(err)
    assert f"cannot write {str(out / 'steps.csv')!r}: No space left on device (the disk is " \
           "full)" in line and "ended with status ok" in line
    assert "status              output_error" in stdout and "50 steps" in stdout
    meta = _meta(out)
    assert meta["status"] == "output_error" and meta["incomplete"] is True
    assert meta["summary"]["n_steps"] == 50  # the results in memory went into run.json
    assert not (out / "steps.csv").exists() and _no_part_files(out)


#: The output folder refuses new files, as a read-only one does.
READ_ONLY = """
    import errno, os
    import cosim.results as results
    def refuse(path, *args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
    results.open = refuse
"""


@pytest.mark.parametrize("how", ["injected", "chmod"])
def test_read_only_output_folder_is_refused_before_the_run(how, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    prelude = READ_ONLY
    if how == "chmod":
        if os.geteuid() == 0:
            pytest.skip("root writes into a read-only folder")
        out.chmod(0o555)
        prelude = ""
    try:
        p = _start(["run", "--model-plant", "--t-end", "0.05", "--out", str(out)], tmp_path,
                   prelude=prelude)
        stdout, err = _finish(p, timeout=180)
    finally:
        out.chmod(0o755)
    assert p.returncode == 5
    line = _one_error_line(err)
    assert f"cannot write {str(out / 'run.json')!r}: Permission denied" in line
    assert list(out.iterdir()) == []


def test_load_run_refuses_a_csv_cut_mid_row(tmp_path):
    from cosim.cli import main

    out = tmp_path / "o"
    assert main(["run", "--model-plant", "--t-end", "0.02", "--out", str(out), "--quiet",
                 "--no-plots"]) == 0
    text = (out / "steps.csv").read_text()
    (out / "steps.csv").write_text(text[: len(text) - 7])
    with pytest.raises(UserError, match="a file is damaged"):
        load_run(out)

