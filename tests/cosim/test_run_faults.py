"""Faults around a run, end to end through the command line in a subprocess:
a signal in every phase of a run (setup, loop, a flush of the rows, the final
write, the figures), raised by the process itself at a named point
(cosim.errors.SIGNAL_AT, no sleeps), two signals, kill -9, a real SIGTERM, a
full disk and a read-only output folder. The run folder is always complete
or recognisably incomplete, never a CSV cut off mid-row, and a folder that
is not a run's is not written into without --force."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from cosim.errors import SIGNAL_AT, UserError
from cosim.results import FIGURE_FILES, STEP_ROWS, load_run

from _processes import wait_for_group_gone, wait_for_loop

ROOT = Path(__file__).resolve().parents[2]

#: A run that lasts long enough to be interrupted (the in-process plant: no FMU).
LONG_RUN = ["run", "--model-plant", "--t-end", "60", "--replan-every", "1", "--progress",
            "--no-plots"]
#: A short run of more steps than the recorder holds (its rows go out mid-run).
STREAMED = ["run", "--model-plant", "--t-end", str(2 * STEP_ROWS / 1000), "--quiet"]


def _env(**extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop(SIGNAL_AT, None)
    env.update(extra)
    return env


def _start(args, tmp_path, prelude="", signal_at=""):
    """``fpt-cosim ARGS`` in a subprocess (its own session: its children are
    found by its group): ``python -m cosim``, or with a ``prelude`` run before
    the command line (to inject a fault); ``signal_at`` sets the hook."""
    if prelude:
        code = textwrap.dedent(prelude) + "\nimport sys\nfrom cosim.cli import main\n" \
            "sys.exit(main(sys.argv[1:]))\n"
        cmd = [sys.executable, "-c", code, *args]
    else:
        cmd = [sys.executable, "-m", "cosim", *args]
    env = _env(**({SIGNAL_AT: signal_at} if signal_at else {}))
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path,
                            env=env, start_new_session=True)


def _finish(p, timeout=120):
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    return out.decode(), err.decode()


def _no_part_files(folder: Path) -> bool:
    return not list(folder.glob(".*.part")) and not (folder / ".spool").exists()


def _meta(folder: Path) -> dict:
    return json.loads((folder / "run.json").read_text())


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("fpt-cosim: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _files(folder: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in folder.iterdir()}


def _rows(folder: Path, name: str = "steps.csv") -> int:
    return len(pd.read_csv(folder / name))


# --- a signal in each phase of a run -------------------------------------------------

@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_during_the_setup_changes_nothing(signame, tmp_path):
    out = tmp_path / "o"
    assert _finish(_start(["run", "--model-plant", "--t-end", "0.05", "--out", str(out),
                           "--quiet"], tmp_path))[1] == ""
    earlier = _files(out)
    p = _start([*STREAMED, "--out", str(out)], tmp_path, signal_at=f"{signame}@run:setup")
    _, err = _finish(p)
    assert p.returncode == 128 + signal.Signals[signame]
    line = _one_error_line(err)
    assert "during setup: nothing was written" in line and "status interrupted" in line
    assert _files(out) == earlier              # the earlier run, byte for byte
    wait_for_group_gone(p.pid, "a child process of run")


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_in_the_loop_ends_the_run_with_its_folder_complete(signame, tmp_path):
    out = tmp_path / "o"
    p = _start([*STREAMED, "--no-plots", "--out", str(out)], tmp_path,
               signal_at=f"{signame}@run:loop")
    _, err = _finish(p)
    assert p.returncode == 128 + signal.Signals[signame]
    how = "Ctrl-C" if signame == "SIGINT" else "SIGTERM"
    assert f"interrupted ({how}) at t = 0.256 s after 257 steps" in _one_error_line(err)
    meta = _meta(out)
    assert meta["status"] == "interrupted" and "incomplete" not in meta
    assert meta["summary"]["n_steps"] == 257 == _rows(out) and _no_part_files(out)
    assert len(load_run(out).steps["time"]) == 257


def test_kill_9_after_rows_went_out_leaves_them_and_a_folder_marked_running(tmp_path):
    """The rows of a long run go to disk as it runs: killed after the first
    buffer went out, the folder holds those steps, whole, and says "running"."""
    out = tmp_path / "o"
    p = _start([*STREAMED, "--no-plots", "--out", str(out)], tmp_path,
               signal_at="SIGKILL@run:flush")
    _finish(p)
    assert p.returncode == -signal.SIGKILL
    assert _meta(out)["status"] == "running"
    steps = pd.read_csv(out / "steps.csv")
    assert len(steps) == STEP_ROWS and steps["time"].iloc[-1] == pytest.approx(
        (STEP_ROWS - 1) * 1e-3, abs=1e-12)
    with pytest.raises(UserError, match="incomplete run.*'running'"):
        load_run(out)
    r = subprocess.run([sys.executable, "-m", "cosim", "plot", str(out)], capture_output=True,
                       text=True, cwd=tmp_path, env=_env(), timeout=120)
    assert r.returncode == 2 and "incomplete run" in _one_error_line(r.stderr)
    # the next run there replaces it, the spool of the killed one included
    assert _finish(_start(["run", "--model-plant", "--t-end", "0.02", "--quiet", "--no-plots",
                           "--out", str(out)], tmp_path))[1] == ""
    assert _meta(out)["status"] == "ok" and _rows(out) == 20 and _no_part_files(out)


@pytest.mark.parametrize("point", ["run:flush", "run:write"])
def test_a_signal_while_the_folder_is_written_waits_for_it_to_be_complete(point, tmp_path):
    """The first signal after the last step (the rows going out, the other files)
    lets the writing end: a complete folder, status interrupted, exit 130."""
    out = tmp_path / "o"
    args = ["run", "--model-plant", "--t-end", "0.5", "--no-plots", "--out", str(out)]
    p = _start(args, tmp_path, signal_at=f"SIGINT@{point}")
    _, err = _finish(p)
    assert p.returncode == 130
    assert "then was interrupted (Ctrl-C) while its folder was written; the folder is " \
           "complete" in _one_error_line(err)
    meta = _meta(out)
    assert meta["status"] == "interrupted" and "incomplete" not in meta
    assert meta["summary"]["n_steps"] == 500 == _rows(out) and _no_part_files(out)
    assert {"horizons.csv", "horizons_detail.npz", "scenario.toml"} <= set(os.listdir(out))
    assert load_run(out).meta["status"] == "interrupted"


def test_a_second_signal_stops_the_writing_and_marks_the_folder_incomplete(tmp_path):
    out = tmp_path / "o"
    p = _start([*STREAMED, "--no-plots", "--out", str(out)], tmp_path,
               signal_at="SIGINT@run:loop,SIGTERM@run:write")
    _, err = _finish(p)
    assert p.returncode == 130                  # the first signal's
    line = _one_error_line(err)
    assert "interrupted (Ctrl-C) at t = 0.256 s after 257 steps; interrupted again (SIGTERM) " \
           "while the run folder was written: the folder is incomplete" in line
    meta = _meta(out)
    assert meta["status"] == "interrupted" and meta["incomplete"] is True
    assert _rows(out) == 257 and _no_part_files(out)   # every step recorded, whole rows
    with pytest.raises(UserError, match="incomplete run folder"):
        load_run(out)


def test_a_signal_while_the_figures_are_drawn_kills_their_processes(tmp_path):
    out = tmp_path / "o"
    p = _start(["run", "--model-plant", "--t-end", "0.3", "--out", str(out)], tmp_path,
               signal_at="SIGTERM@run:figures")
    _, err = _finish(p)
    assert p.returncode == 143
    assert "interrupted (SIGTERM) while the figures were drawn: the run folder" in \
        _one_error_line(err)
    wait_for_group_gone(p.pid, "a figure process")
    assert _meta(out)["status"] == "ok" and _no_part_files(out)   # the run is complete
    assert not [f for f in out.iterdir() if f.name.startswith(".")]
    assert load_run(out).summary["n_steps"] == 300


def test_the_hook_names_a_point_of_the_command(tmp_path):
    p = _start(["run", "--model-plant", "--t-end", "0.05", "--out", str(tmp_path / "o")],
               tmp_path, signal_at="SIGINT@run:nowhere")
    _, err = _finish(p)
    assert p.returncode == 2 and "no point 'run:nowhere'; the points are run:setup" in err
    assert not (tmp_path / "o").exists()


def test_a_real_sigterm_ends_the_run_like_ctrl_c(tmp_path):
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
    assert 0 < n < 60000 and _rows(out) == n
    assert len(load_run(out).steps["time"]) == n
    assert "status              interrupted" in stdout  # the summary of what was recorded


# --- what a run writes into, and a disk that refuses ------------------------------------

def test_a_folder_holding_other_files_is_refused_unless_forced(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    for name in ("steps.csv", "notes.txt"):
        (out / name).write_text("keep me")
    args = ["run", "--model-plant", "--t-end", "0.02", "--no-plots", "--out", str(out)]
    p = _start(args, tmp_path)
    _, err = _finish(p)
    assert p.returncode == 2
    assert "holds files that are not a run's (notes.txt)" in _one_error_line(err)
    assert (out / "steps.csv").read_text() == "keep me"
    (out / "notes.txt").unlink()        # a steps.csv without a run.json is not a run either
    p = _start(args, tmp_path)
    _, err = _finish(p)
    assert p.returncode == 2 and "no run.json of a run" in _one_error_line(err)
    (out / "notes.txt").write_text("keep me")
    p = _start([*args, "--force"], tmp_path)
    _finish(p)
    assert p.returncode == 0 and (out / "notes.txt").read_text() == "keep me"
    assert _rows(out) == 20


#: Every write of a CSV's rows fails as on a full disk, after part of a row.
FULL_DISK = """
    import errno
    import cosim.results as results
    def full(f, table):
        f.write("0.1,0.2,")  # part of a row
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
    assert meta["summary"]["n_steps"] == 50  # the summary covers what was recorded
    assert (out / "steps.csv").read_text().count("\n") == 1   # the header; no row cut off
    assert _no_part_files(out)


#: The output folder refuses new files, as a read-only one does.
READ_ONLY = """
    import errno, os
    import cosim.results as results
    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
    results.tempfile.TemporaryFile = refuse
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


def test_no_figure_of_an_earlier_run_stays(tmp_path):
    out = tmp_path / "o"
    assert _finish(_start(["run", "--model-plant", "--t-end", "0.02", "--quiet", "--out",
                           str(out)], tmp_path))[1] == ""
    assert all((out / f).is_file() for f in FIGURE_FILES)
    p = _start([*STREAMED, "--no-plots", "--out", str(out)], tmp_path,
               signal_at="SIGKILL@run:flush")
    _finish(p)
    assert _meta(out)["status"] == "running"
    assert sorted(f.name for f in out.iterdir() if not f.name.startswith(".")) == \
        ["horizons.csv", "run.json", "steps.csv"]


#: SIGINT arrives while the compiled core generates the nominal (in C, through
#: ctypes): the signal is handled when the call returns, in the setup.
SIGNAL_IN_THE_GENERATOR = """
    import os, signal, threading
    from fpt_controller import core
    generate = core.vdp_positions
    def interrupted(*args, **kwargs):
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
        return generate(*args, **kwargs)
    core.vdp_positions = interrupted
"""


def test_a_signal_while_the_core_generates_the_nominal_is_a_setup_interruption(tmp_path):
    """The generator runs in C for a long run (3000 s: 3 million points, about a
    second): Ctrl-C then ends the command as in any other part of the setup."""
    out = tmp_path / "o"
    p = _start(["run", "--t-end", "3000", "--no-plots", "--out", str(out)], tmp_path,
               prelude=SIGNAL_IN_THE_GENERATOR)
    _, err = _finish(p)
    assert p.returncode == 130
    assert "interrupted (Ctrl-C) during setup: nothing was written" in _one_error_line(err)
    assert not out.exists()
