"""How ``fpt-cosim reproduce`` stops and refuses: a signal at a named point of a
stage (sent by the process to itself, cosim.reproduction.driver.SIGNAL_AT) ends
it with 128 + the signal's number, one message, the stages done on disk and
marked, and no process left; an output folder it cannot write into is one
message before anything runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from _processes import wait_for_group_gone

from cosim.cli import main
from cosim.reproduction import cases, report
from cosim.reproduction.driver import MANIFEST, SIGNAL_AT

#: (signal, point, --jobs, the stages done before the point): a signal while the
#: pool's workers run the G study, and one while runs go on in this process.
INTERRUPTIONS = [
    ("SIGTERM", "g_study:result", 2, ["plant_fmu", "paper"]),
    ("SIGINT", "tradeoff:result", 1, ["plant_fmu", "paper", "g_study", "stability",
                                      "choice_of_G", "exact_comparison", "probe",
                                      "verification"]),
]


@pytest.mark.parametrize("signame, point, jobs, done", INTERRUPTIONS,
                         ids=[f"{s}@{p}" for s, p, _, _ in INTERRUPTIONS])
def test_a_signal_ends_reproduce_with_the_stages_done_marked(tmp_path, signame, point, jobs,
                                                             done):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "cosim", "reproduce", "--quick", "--out",
                          str(out), "--jobs", str(jobs)],
                         env={**os.environ, SIGNAL_AT: f"{signame}@{point}"},
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        _, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    # every child (pool workers, the fork server, the resource tracker) ends with it
    wait_for_group_gone(p.pid, "a child process of reproduce")
    assert p.returncode == 128 + signal.Signals[signame], err
    assert "Traceback" not in err
    messages = [line for line in err.splitlines() if line.startswith("fpt-cosim:")]
    stage = point.split(":")[0]
    assert len(messages) == 1, err
    assert f"interrupted by {signame} during stage" in messages[0]
    assert f"({stage})" in messages[0] and str(out) in messages[0]
    # the folder says what it holds
    man = json.loads((out / MANIFEST).read_text())
    assert man["status"] == "interrupted" and man["stopped_in"] == stage
    assert [s["name"] for s in man["stages"]] == done
    assert man["message"] == messages[0].removeprefix("fpt-cosim: ")
    for case in man["cases"].values():          # the runs of the stages done are complete
        meta = json.loads((out / case["dir"] / "run.json").read_text())
        assert meta["status"] not in ("running", "interrupted"), case
        assert (out / case["dir"] / "steps.csv").is_file()
    assert not any((out / name).exists() for name in report.FILES)


def test_the_test_hook_names_a_signal_and_a_point(tmp_path, capsys, monkeypatch):
    for spec, cause in (("SIGNOPE@paper:start", "'SIGNOPE' is not a signal"),
                        ("SIGTERM@no_such_stage:start", "no point 'no_such_stage:start'")):
        monkeypatch.setenv(SIGNAL_AT, spec)
        assert main(["reproduce", "--quick", "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert cause in err and err.count("\n") == 1
        assert not (tmp_path / "x").exists()             # refused before anything is written
    assert f"{cases.STAGES[0].name}:start" in err        # the message lists the points


def _read_only_place(tmp_path: Path) -> Path:
    """A folder nothing can be written into (a read-only folder; for root, who
    writes into those anyway, /sys)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        (ro / "probe").touch()
    except OSError:
        return ro
    (ro / "probe").unlink()
    if not Path("/sys").is_dir():
        pytest.skip("no read-only place for this user")
    return Path("/sys")


@pytest.mark.parametrize("where, cause", [
    ("file", "it is a file, not a folder"),
    ("missing_parent", "does not exist"),
    ("read_only", "cannot write the reproduction into"),      # and the system's reason
])
def test_an_output_folder_it_cannot_write_is_one_message(tmp_path, capsys, where, cause):
    target = {"file": lambda: tmp_path / "a_file",
              "missing_parent": lambda: tmp_path / "no" / "such" / "out",
              "read_only": lambda: _read_only_place(tmp_path) / "out"}[where]()
    if where == "file":
        target.write_text("keep me")
    assert main(["reproduce", "--quick", "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fpt-cosim: error: ") and err.count("\n") == 1, err
    assert cause in err, err
    if where == "read_only":
        assert err.rstrip().rsplit(": ", 1)[1] in ("Permission denied", "Operation not permitted",
                                                   "Read-only file system"), err
    if where == "file":
        assert target.read_text() == "keep me"
    if where == "missing_parent":
        assert not (tmp_path / "no").exists()


def test_an_empty_output_folder_is_refused(tmp_path, capsys):
    """By the command line (its usage, exit 2), and by the library for a caller that
    passes one."""
    from cosim.errors import UserError
    from cosim.reproduction.cases import reproduce

    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "--quick", "--out", ""])
    assert exit_info.value.code == 2 and "must not be empty" in capsys.readouterr().err
    with pytest.raises(UserError, match="the output folder is empty"):
        reproduce("", quick=True)
