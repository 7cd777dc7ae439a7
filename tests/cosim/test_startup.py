"""What a command loads: the modules `run` imports, and numba's on-disk cache
(after `fpt-cosim warmup` a run in a new process compiles no kernel)."""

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
from fpt_controller.solvers.warmup import compile_counts
loaded, compiled = compile_counts()
print(json.dumps({"rc": rc, "modules": sorted(sys.modules), "loaded": loaded,
                  "compiled": compiled}))
"""


def _probe(*argv) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path))
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", PROBE, *map(str, argv)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _roots(modules) -> set[str]:
    return {m.split(".")[0] for m in modules}


@pytest.fixture(scope="module")
def warm():
    """`fpt-cosim warmup` once, in its own process (compiles what is not cached yet)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path))
    out = subprocess.run([sys.executable, "-m", "cosim", "warmup", "--no-fmu"], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    assert "controller kernels" in out.stdout


def test_run_without_figures_imports_no_plotting_or_table_library(tmp_path, warm):
    r = _probe("run", "--t-end", "0.05", "--no-plots", "--quiet", "--out", tmp_path / "r")
    assert r["rc"] == 0
    roots = _roots(r["modules"])
    assert {"numpy", "fmpy", "numba", "fpt_controller", "cosim", "plant_fmu"} <= roots
    assert not roots & {"matplotlib", "pandas", "dask", "distributed", "tqdm", "PIL",
                        "hypothesis", "pytest"}
    # only the modules of the command that runs
    assert not {"cosim.sweep", "cosim.reproduction", "cosim.identify", "cosim.plots"} \
        & set(r["modules"])


def test_run_with_figures_draws_without_pyplot(tmp_path, warm):
    r = _probe("run", "--model-plant", "--t-end", "0.05", "--quiet", "--out", tmp_path / "r")
    assert r["rc"] == 0
    assert "matplotlib.backends.backend_agg" in r["modules"]
    assert "matplotlib.pyplot" not in r["modules"]
    assert len(list((tmp_path / "r").glob("fig*.png"))) == 6


@pytest.mark.parametrize("argv", [
    ["run", "--t-end", "0.05"],
    ["run", "--t-end", "0.05", "--solver", "newton", "--eigenvalues",
     "--set", "limits.u_min=-2000", "--set", "limits.u_max=2000"],
    ["run", "--t-end", "0.05", "--model-plant",
     "--set", 'models.approx={ f = { x = -80.0, v = -1.6, "x^2*v" = -0.5 }, g = { "1" = 2.0 } }'],
], ids=["fpt", "newton-eigenvalues-limits", "family-model"])
def test_after_warmup_a_run_compiles_nothing(argv, tmp_path, warm):
    r = _probe(*argv, "--no-plots", "--quiet", "--out", tmp_path / "r")
    assert r["rc"] == 0
    assert r["compiled"] == 0
    assert r["loaded"] > 0          # the kernels came from the on-disk cache


def test_warmup_refuses_bad_jobs(capsys):
    from cosim.cli import main

    assert main(["warmup", "--jobs", "0", "--no-fmu"]) == 2
    err = capsys.readouterr().err
    assert "--jobs must be at least 1" in err and "Traceback" not in err


def test_cached_tells_an_empty_cache_from_a_warm_one(tmp_path, warm):
    code = ("from fpt_controller.solvers.warmup import cached; "
            "print(cached('fpt'), cached('newton'))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path))
    warm_out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=True).stdout.split()
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "empty")
    cold_out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=True).stdout.split()
    assert warm_out == ["True", "True"] and cold_out == ["False", "False"]
