"""Every command of the README does what the README says.

The commands are read from the README's code blocks and run in their order in
one folder, as a reader following it would (``fpt-cosim`` as ``python -m
cosim``, in its own process). A few are shortened by a flag the README shows
(``--t-end``, ``--set timing.t_end=...``); ``my.fmu`` is a real FMU with the
variables the README names (the Duffing test model: force ``F``, outputs
``pos``, ``vel``, ``acc``); ``tcp://HOST:8786`` is a Dask scheduler started here
as the README's sweep section says. Each command's exit code and what it says
it did are checked. The commands not run are listed with the reason
(installing, the test suite itself, the benchmarks: measurements that want a
quiet machine and minutes each); a command added to the README without an
entry here fails the first test.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def readme_commands() -> list[str]:
    """The commands of the README's bash blocks, in order: comments dropped,
    continued lines joined, ``a && b`` as two commands."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", README.read_text(encoding="utf-8"), re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"(^|\s)#.*$", "", line).strip()
            out += [part.strip() for part in line.split("&&") if part.strip()]
    return out


def readme_python() -> list[str]:
    """The README's Python snippets, in order."""
    return re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


@dataclass(frozen=True)
class Step:
    """One README command as the test runs it and what it must say."""

    command: str
    """The command as the README writes it."""
    extra: tuple[str, ...] = ()
    """Arguments added to shorten it (a flag the README shows)."""
    rc: int = 0
    """The exit code it must end with."""
    says: tuple[str, ...] = ()
    """What its output (stdout and stderr) must contain."""
    env: dict = field(default_factory=dict)


#: Run in this order (the later ones read what the earlier ones wrote).
STEPS = (
    Step("fpt-cosim run --out results/paper", says=("status              ok: completed",
                                                    "figures             6 PNG files")),
    Step("fpt-cosim run --set fpt.a_opt=-1e-5 --out results/slow", ("--t-end", "1"),
         says=("status              ok",)),
    Step("fpt-cosim run --no-adaptive --out results/off", rc=3,
         says=("status              fmu_error", "no longer finite (diverged)",
               "the partial run is in results/off")),
    Step("fpt-cosim plot results/off", says=("results/off/fig2_trajectories.png",
                                            "results/off/fig7_multipliers_controls.png")),
    Step("fpt-cosim run --config results/slow/scenario.toml --t-end 2 --out results/mine",
         says=("status              ok", "simulated           2.000 s")),
    Step("fpt-cosim run --realtime --out results/rt", ("--t-end", "0.5"),
         says=("status              ok", "pacing (1x)")),
    Step("fpt-cosim inspect my.fmu",
         says=("suggested mapping (check it): --map u=F,x=pos,v=vel,a=acc",)),
    Step("fpt-cosim run --plant my.fmu --map u=F,x=pos,v=vel,a=acc --out results/my",
         says=("status              ok", "model of my.fmu")),
    Step("fpt-cosim identify my.fmu --map u=F,x=pos,v=vel,a=acc --u-range=-20,20 --out ident.toml",
         says=("wrote scenario: ident.toml", "wrote figure: ident_fit.png")),
    Step("fpt-cosim run --config ident.toml", ("--t-end", "1"), says=("status              ok",)),
    Step("fpt-cosim export-ssp --out system.ssp", says=("wrote system.ssp",)),
    Step("fpt-cosim export-ssp --config ident.toml --out my_system.ssp",
         says=("wrote my_system.ssp",)),
    Step("fpt-cosim run --ssp system.ssp --out results/ssp", says=("status              ok",)),
    Step("fpt-cosim build-plant --fmi 2 -o plant.fmu", says=("plant.fmu",)),
    Step("python -m fmpy simulate plant.fmu --start-values u 300 --output-file plant.csv"),
    Step("fpt-cosim export-controller --out controller.fmu",
         says=("controller FMU (FMI 2.0)  controller.fmu",)),
    Step("fpt-cosim export-controller --config ident.toml --fmi 3 --out ctrl.fmu "
         "--set horizon.G=50", says=("controller FMU (FMI 3.0)  ctrl.fmu",)),
    Step("fpt-cosim sweep examples/sweep_a_opt.toml --out results/a_opt", rc=1,
         says=("8 run(s) finished, 0 already done, 4 failed of 8",
               "exactly the runs with tracker.adaptive = false")),
    Step("fpt-cosim plot-sweep results/a_opt --metric rms_track_err --x fpt.a_opt "
         "--by tracker.adaptive --logx --logy", says=("results/a_opt/rms_track_err.png",)),
    Step("fpt-cosim sweep examples/sweep_model_error.toml --out results/model_error "
         "--scheduler tcp://HOST:8786", ("--set", "timing.t_end=1.0"), rc=1,
         says=("40 failed of 80; results/model_error/summary.csv",
               "exactly the runs with tracker.adaptive = false")),
    Step("fpt-cosim sweep examples/sweep_a_opt.toml --out results/a_opt --resume", rc=1,
         says=("0 run(s) finished, 8 already done, 4 failed of 8",)),
)

#: The reproduction, run once for the suite by the ``repro`` fixture (conftest.py):
#: the quick command of the README, the full one shortened by the same --quick.
REPRODUCE = ("fpt-cosim reproduce --out reproduction",
             "fpt-cosim reproduce --quick --out /tmp/repro")

#: README commands not run here, and why.
NOT_RUN = {
    "python -m pip install -e .": "installs the package (the suite runs installed)",
    'python -m pip install -e ".[test,distributed]"': "installs the package",
    "python -m pytest": "the test suite itself",
    "python -m pytest tests/cosim/export/test_ssp.py": "part of the test suite",
    "python -m benchmarks [--quick] [--out DIR]": "benchmarks: minutes, a quiet machine",
}
#: Benchmark modules (measurements, not claims a test can check on a busy machine).
BENCHMARK = re.compile(r"^python benchmarks/bench_\w+\.py$")


def test_every_readme_command_is_run_or_listed_with_a_reason():
    known = {s.command for s in STEPS} | set(REPRODUCE) | set(NOT_RUN)
    missing = [c for c in readme_commands() if c not in known and not BENCHMARK.match(c)]
    assert missing == []
    assert [c for c in readme_commands() if c in {s.command for s in STEPS}] == \
        [s.command for s in STEPS]                      # in the README's order
    assert len(readme_python()) == 2


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _argv(command: str, address: str) -> list[str]:
    words = command.replace("tcp://HOST:8786", address).split()
    if words[0] == "fpt-cosim":
        return [sys.executable, "-m", "cosim", *words[1:]]
    if words[0] == "python":
        return [sys.executable, *words[1:]]
    raise AssertionError(f"no rule to run {command!r}")


class _Scheduler:
    """``dask scheduler`` and one ``dask worker --nthreads 1``, as the README's
    sweep section starts them (on this machine)."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.procs = folder, []

    def __enter__(self) -> str:
        sched_file = self.folder / "scheduler.json"
        common = dict(env=_env(), cwd=self.folder, stdout=subprocess.DEVNULL,
                      stderr=subprocess.DEVNULL, start_new_session=True)
        self.procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--scheduler-file", str(sched_file), "--no-dashboard"], **common))
        deadline = time.monotonic() + 60
        address = None
        while address is None and time.monotonic() < deadline:
            try:        # the file appears before the scheduler has written it whole
                address = json.loads(sched_file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.05)
        assert address, "the dask scheduler did not start within 60 s"
        self.procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1",
             "--no-dashboard", "--local-directory", str(self.folder)], **common))
        return address

    def __exit__(self, *exc) -> None:
        for proc in reversed(self.procs):
            os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


@pytest.fixture(scope="module")
def followed(build_fmu, tmp_path_factory):
    """The README followed in a fresh folder: {command: completed process}."""
    work = tmp_path_factory.mktemp("readme")
    shutil.copyfile(build_fmu("duffing", 2), work / "my.fmu")
    shutil.copytree(ROOT / "examples", work / "examples")
    done = {}
    snippets = readme_python()
    with _Scheduler(tmp_path_factory.mktemp("dask")) as address:
        for step in STEPS:
            done[step.command] = subprocess.run(
                _argv(step.command, address) + list(step.extra), cwd=work, env=_env(),
                capture_output=True, text=True, timeout=600)
            if step.command == "fpt-cosim run --out results/paper":
                done["read_csv"] = _python(snippets[0], work)
            if step.command == "fpt-cosim export-controller --out controller.fmu":
                done["fmpy loop"] = _python(snippets[1], work)
    return work, done


def _python(code: str, work: Path):
    (work / "snippet.py").write_text(code, encoding="utf-8")
    return subprocess.run([sys.executable, "snippet.py"], cwd=work, env=_env(),
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("step", STEPS, ids=[s.command for s in STEPS])
def test_the_command_ends_as_the_readme_says(followed, step):
    _, done = followed
    p = done[step.command]
    text = p.stdout + p.stderr
    assert p.returncode == step.rc, text
    assert "Traceback" not in text, text
    for claim in step.says:
        assert claim in text, text


def test_the_paper_run_leaves_its_files(followed):
    work, _ = followed
    out = work / "results" / "paper"
    from cosim.plots import FIGURES

    for name in ("steps.csv", "horizons.csv", "run.json", *FIGURES):
        assert (out / name).is_file(), name


def test_the_read_csv_snippet_prints_what_the_file_holds(followed):
    work, done = followed
    p = done["read_csv"]
    steps = pd.read_csv(work / "results" / "paper" / "steps.csv")
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == f"{len(steps)} steps, peak |u| = {steps['u'].abs().max():.0f} N"
    assert len(steps) == 5000


def test_the_run_without_adaptivity_diverges_at_about_0_3_s(followed):
    work, _ = followed
    meta = json.loads((work / "results" / "off" / "run.json").read_text())
    assert meta["status"] == "fmu_error"
    assert 0.2 < meta["summary"]["simulated_time"] < 0.4


def test_the_ssp_run_gives_the_paper_runs_steps_bit_for_bit(followed):
    work, _ = followed
    a = pd.read_csv(work / "results" / "paper" / "steps.csv")
    b = pd.read_csv(work / "results" / "ssp" / "steps.csv")
    for c in ("x_nom", "x_opt", "x", "xd", "u"):
        np.testing.assert_array_equal(a[c].to_numpy(), b[c].to_numpy())


def test_the_fmpy_loop_moves_the_plant_as_run_does(followed):
    work, done = followed
    p = done["fmpy loop"]
    assert p.returncode == 0, p.stderr
    last = (work / "results" / "paper" / "steps.csv").read_text().splitlines()[-1].split(",")
    header = (work / "results" / "paper" / "steps.csv").read_text().splitlines()[0].split(",")
    x = float(last[header.index("x")])
    assert p.stdout.strip() == f"x = {x!r} m at t = 4.999 s"


def test_the_built_plant_simulates_in_fmpy(followed):
    work, _ = followed
    out = pd.read_csv(work / "plant.csv")
    assert {"time", "x", "v"} <= set(out.columns) and len(out) > 10


def test_the_sweep_plot_and_the_cluster_sweep(followed):
    from cosim.sweep.store import read_summary

    work, _ = followed
    assert (work / "results" / "a_opt" / "rms_track_err.png").stat().st_size > 5000
    rows = read_summary(work / "results" / "model_error")
    assert len(rows) == 80 and all(r["worker"].startswith("tcp://") for r in rows)
    assert {r["status"] for r in rows if r["tracker.adaptive"]} == {"ok"}


def test_the_quick_reproduction_writes_its_report(repro):
    """``fpt-cosim reproduce --quick`` (the suite's one run of it, conftest.py's repro fixture, --jobs 2)."""
    md = (repro / "report.md").read_text()
    assert "QUICK RUN" in md
    assert (repro / "report.html").is_file() and (repro / "claims.json").is_file()
