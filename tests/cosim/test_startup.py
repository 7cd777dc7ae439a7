"""What a command loads: the modules `run` imports (no numba, no plotting), and the
build cache (after `fpt-cosim warmup` a run in a new process compiles nothing: the
compiled core and the FMUs are found by the hash of their sources)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Run in a new process: a command, then what it imported and compiled, as JSON.
PROBE = """
import json, sys
from cosim.cli import main
rc = main(sys.argv[1:])
from plant_fmu.build import COMPILED
from fpt_controller import core
print(json.dumps({"rc": rc, "modules": sorted(sys.modules), "compiled": COMPILED,
                  "core": core.library.cache_info().currsize}))
"""


def _probe(*argv) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path))
    out = subprocess.run([sys.executable, "-c", PROBE, *map(str, argv)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _roots(modules) -> set[str]:
    return {m.split(".")[0] for m in modules}


@pytest.fixture(scope="module")
def warm():
    """`fpt-cosim warmup` once, in its own process (builds what is not cached yet)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path))
    out = subprocess.run([sys.executable, "-m", "cosim", "warmup"], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    assert "controller core" in out.stdout and "loop core" in out.stdout


def test_run_without_figures_imports_no_plotting_or_table_library(tmp_path, warm):
    r = _probe("run", "--t-end", "0.05", "--no-plots", "--quiet", "--out", tmp_path / "r")
    assert r["rc"] == 0
    roots = _roots(r["modules"])
    assert {"numpy", "fmpy", "fpt_controller", "cosim", "plant_fmu"} <= roots
    assert not roots & {"numba", "llvmlite", "matplotlib", "pandas", "dask", "distributed",
                        "tqdm", "PIL", "hypothesis", "pytest"}
    # only the modules of the command that runs
    assert not {"cosim.sweep", "cosim.reproduction", "cosim.identify", "cosim.plots"} \
        & set(r["modules"])


def test_run_draws_its_figures_in_another_process_and_without_pyplot(tmp_path, warm):
    r = _probe("run", "--model-plant", "--t-end", "0.05", "--quiet", "--out", tmp_path / "r")
    assert r["rc"] == 0
    assert len(list((tmp_path / "r").glob("fig*.png"))) == 6
    assert "matplotlib" not in _roots(r["modules"])     # drawn by the forked process
    code = ("import sys; from cosim.plots import plot_run; plot_run(sys.argv[1], sys.argv[2]); "
            "print('matplotlib.pyplot' in sys.modules, 'matplotlib.backends.backend_agg' in "
            "sys.modules)")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path))
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "r"), str(tmp_path / "f")],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]


@pytest.mark.parametrize("argv", [
    ["run", "--t-end", "0.05"],
    ["run", "--t-end", "0.05", "--fmi", "3", "--solver", "newton"],
    ["run", "--t-end", "0.05", "--set", "master.loop=python"],
    ["run", "--t-end", "0.05", "--solver", "newton", "--eigenvalues",
     "--set", "limits.u_min=-2000", "--set", "limits.u_max=2000"],
    ["run", "--t-end", "0.05", "--model-plant",
     "--set", 'models.approx={ f = { x = -80.0, v = -1.6, "x^2*v" = -0.5 }, g = { "1" = 2.0 } }'],
], ids=["fpt", "newton-fmi3", "python-loop", "newton-eigenvalues-limits", "family-model"])
def test_after_warmup_a_run_compiles_nothing(argv, tmp_path, warm):
    r = _probe(*argv, "--no-plots", "--quiet", "--out", tmp_path / "r")
    assert r["rc"] == 0
    assert r["compiled"] == []
    assert r["core"] == 1           # the core was loaded, from the build cache


def test_warmup_builds_the_core_into_an_empty_cache_and_then_nothing(tmp_path):
    """A new machine's first use: the two libraries of the compiled core are built from
    their sources into an empty cache (no FMU here), and a second warmup builds nothing."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path),
               FPT_COSIM_CACHE=str(tmp_path / "cache"))
    code = ("import sys; from cosim.cli import main; rc = main(['warmup', '--no-fmu']); "
            "from plant_fmu.build import COMPILED; print(sorted(n.split('-')[0] for n in COMPILED))")
    runs = [subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=300) for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr
    assert runs[0].stdout.strip().splitlines()[-1] == "['cosim_core', 'fptc']"
    assert runs[1].stdout.strip().splitlines()[-1] == "[]"
    assert len(list((tmp_path / "cache").glob("*.so"))) == 2


END = """
import atexit, sys, threading
atexit.register(lambda: print("exit handler ran", flush=True))

def late():  # still running when the command is done: it waits for the folder it writes
    import os, time
    for _ in range(600):
        if os.path.exists(sys.argv[-1] + "/steps.csv") or "bad.key=1" in sys.argv:
            break
        time.sleep(0.05)
    time.sleep(0.3)
    print("thread done", flush=True)


if sys.argv[1] == "thread":
    threading.Thread(target=late).start()
sys.argv = ["fpt-cosim", *sys.argv[2:]]
from cosim.cli import main
rc = main()
print("returned")      # only where a thread still runs: then the interpreter exits normally
sys.exit(rc)
"""


@pytest.mark.parametrize("thread", ["none", "thread"])
def test_the_program_ends_with_its_exit_code_output_and_exit_handlers(tmp_path, thread):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path))
    ok = subprocess.run([sys.executable, "-c", END, thread, "run", "--model-plant", "--t-end",
                         "0.02", "--no-plots", "--out", str(tmp_path / "r")], env=env,
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "status              ok: completed" in ok.stdout      # piped output is all there
    assert "exit handler ran" in ok.stdout
    assert ("returned" in ok.stdout) == (thread == "thread")
    bad = subprocess.run([sys.executable, "-c", END, thread, "run", "--set", "bad.key=1"],
                         env=env, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2
    assert "unknown setting 'bad.key'" in bad.stderr and "Traceback" not in bad.stderr
    assert "exit handler ran" in bad.stdout
    if thread == "thread":  # a running thread is waited for, as at a normal exit
        assert "thread done" in ok.stdout and "thread done" in bad.stdout


def test_warmup_writes_missing_bytecode(tmp_path, monkeypatch):
    import importlib.util

    from cosim.cli.warmup import _compile_bytecode

    module = ROOT / "cosim" / "errors.py"
    cached = Path(importlib.util.cache_from_source(str(module)))
    cached.unlink(missing_ok=True)
    assert _compile_bytecode() >= 1
    assert cached.is_file() and cached.stat().st_mtime >= module.stat().st_mtime
    assert _compile_bytecode() == 0
