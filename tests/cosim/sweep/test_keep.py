"""``[sweep] keep``: each run's folder holds only the files the sweep asks for, on
the local pool, in process and on Dask; the summary is the same as with every file."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from cosim.errors import UserError
from cosim.sweep import load_sweep, run_sweep
from cosim.sweep.spec import parse_sweep_table
from cosim.sweep.store import read_summary

SWEEP = """
[timing]
t_end = 0.1

[plant]
kind = "model"

[sweep]
{keep}

[sweep.grid]
"fpt.a_opt" = [-1e-3, -1e-2]
"""


def _sweep(tmp_path: Path, keep: str):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP.format(keep=keep))
    return load_sweep(path)


def _metrics(out: Path) -> list[dict]:
    skip = {"worker", "task_time", "task_cpu", "wall_time"}
    return [{k: v for k, v in r.items() if k not in skip and "time" not in k
             and k != "real_time_factor" and k != "deadline_misses"} for r in read_summary(out)]


def _untimed(path: Path) -> list[dict]:
    """The rows of a horizons.csv without its timing column."""
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k != "solve_time"} for row in csv.DictReader(f)]


def _same(a, b):
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for k in ra:
            if isinstance(ra[k], float) and math.isnan(ra[k]):
                assert isinstance(rb[k], float) and math.isnan(rb[k]), k
            else:
                assert ra[k] == rb[k], k


@pytest.mark.parametrize("workers", [0, 2], ids=["in-process", "local-pool"])
def test_keep_writes_only_the_named_files(tmp_path, workers):
    full = tmp_path / "full"
    run_sweep(_sweep(tmp_path, ""), full, workers=workers, progress=False)
    kept = tmp_path / "kept"
    run_sweep(_sweep(tmp_path, 'keep = ["run.json", "horizons.csv"]'), kept, workers=workers,
              progress=False)
    full_runs = sorted((full / "runs").iterdir())
    kept_runs = sorted((kept / "runs").iterdir())
    assert [p.name for p in full_runs] == [p.name for p in kept_runs] and len(kept_runs) == 2
    for f, k in zip(full_runs, kept_runs):
        assert {p.name for p in f.iterdir()} == {"run.json", "steps.csv", "horizons.csv",
                                                 "horizons_detail.npz", "scenario.toml"}
        assert {p.name for p in k.iterdir()} == {"run.json", "horizons.csv"}
        assert _untimed(k / "horizons.csv") == _untimed(f / "horizons.csv")
    _same(_metrics(full), _metrics(kept))


def test_keep_none_writes_no_run_folders(tmp_path):
    out = tmp_path / "none"
    outcome = run_sweep(_sweep(tmp_path, 'keep = "none"'), out, workers=0, progress=False)
    assert outcome.failed == 0
    assert not (out / "runs").exists() or not any((out / "runs").iterdir())
    assert len(read_summary(out)) == 2


def test_keep_on_dask(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        out = tmp_path / "dask"
        run_sweep(_sweep(tmp_path, 'keep = ["run.json"]'), out, scheduler=client,
                  progress=False)
    runs = sorted((out / "runs").iterdir())
    assert len(runs) == 2 and all({p.name for p in r.iterdir()} == {"run.json"} for r in runs)


@pytest.mark.parametrize("keep, message", [
    (["steps.csv", "fig2_trajectories.png"], "names no run folder file 'fig2_trajectories.png'"),
    ("some", 'keep must be "all", "none" or a list'),
    ([1], 'keep must be "all", "none" or a list'),
])
def test_bad_keep_is_one_clear_message(keep, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(")):
        parse_sweep_table({"keep": keep, "grid": {"fpt.a_opt": [-1e-3]}})


def test_keep_values():
    assert parse_sweep_table({"keep": "all"}).keep is None
    assert parse_sweep_table({}).keep is None
    assert parse_sweep_table({"keep": "none"}).keep == ()
    assert parse_sweep_table({"keep": ["run.json", "run.json"]}).keep == ("run.json",)
    assert parse_sweep_table({"keep": []}).keep == ("run.json",)       # run.json: always
    assert parse_sweep_table({"keep": ["steps.csv"]}).keep == ("run.json", "steps.csv")
