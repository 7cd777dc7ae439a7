"""A sweep writes only inside its output folder, whatever a hostile sweep file,
journal or worker names: swept paths, field names, run ids and file names
with "..", "/" or absolute paths."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.errors import UserError
from cosim.sweep.store import SweepStore, read_summary

ROOT = Path(__file__).resolve().parents[3]


def _cli(*args, cwd):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def _files(folder: Path) -> set[Path]:
    return set(folder.rglob("*"))


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def test_swept_output_paths_do_not_move_the_runs_out_of_the_sweep(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    outside = tmp_path / "abs-escape"
    (work / "sweep.toml").write_text(f"""
[plant]
kind = "model"
[timing]
t_end = 0.01
[output]
plots = false
[sweep.grid]
"output.dir" = ["../escaped", "{outside}", "runs/../../../up"]
""")
    before = _files(tmp_path)
    p = _cli("sweep", "sweep.toml", "--out", "out", "--jobs", "0", "--quiet", cwd=work)
    assert p.returncode == 0, p.stderr
    rows = read_summary(work / "out")
    assert len(rows) == 3 and {r["status"] for r in rows} == {"ok"}
    new = _files(tmp_path) - before
    assert new and all(_inside(f, work / "out") for f in new), sorted(map(str, new))
    for r in rows:  # each run in its own folder, named by its id
        assert (work / "out" / "runs" / r["run_id"] / "steps.csv").is_file()
        assert "/" not in r["run_id"] and ".." not in r["run_id"]


@pytest.mark.parametrize("field", ["../timing.t_end", "/etc.passwd", "timing/../x.y",
                                   "timing..t_end"])
def test_field_names_with_path_parts_are_refused_before_anything_is_written(field, tmp_path):
    (tmp_path / "sweep.toml").write_text(f'[sweep.grid]\n"{field}" = [1, 2]\n')
    p = _cli("sweep", "sweep.toml", "--out", "out", "--jobs", "0", cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.startswith("fpt-cosim: error:") and p.stderr.count("\n") == 1
    assert not (tmp_path / "out").exists()


def _store(folder: Path) -> tuple[SweepStore, str]:
    from cosim.sweep.spec import expand, parse_sweep_table

    runs = expand(parse_sweep_table({"grid": {"fpt.a_opt": [1.0]}}))
    manifest = {"fields": ["fpt.a_opt"], "base": {},
                "runs": [{"index": r.index, "run_id": r.run_id, "overrides": r.overrides}
                         for r in runs]}
    return SweepStore(folder, manifest, resume=True), runs[0].run_id


def _record(rid: str) -> dict:
    return {"run_id": rid, "index": 0, "overrides": {"fpt.a_opt": 1.0}, "status": "ok",
            "message": "", "summary": {}, "task_time": 0.0, "worker": "w"}


@pytest.mark.parametrize("rid", ["../../evil", "/tmp/evil-run", "..", "runs/../x", ""])
def test_a_run_id_that_is_not_the_sweeps_is_refused(rid, tmp_path):
    out = tmp_path / "out"
    store, _ = _store(out)
    before = _files(tmp_path)
    try:
        with pytest.raises(UserError, match="not a run of the sweep"):
            store.add(_record(rid), {"run.json": b"{}"})
    finally:
        store.close()
    assert _files(tmp_path) - before <= {out / "runs"}
    assert not Path("/tmp/evil-run").exists()


@pytest.mark.parametrize("name", ["../evil.txt", "../../evil.txt", "/tmp/evil-file.txt",
                                  "sub/../../evil.txt", "", "."])
def test_a_file_name_that_leaves_the_run_folder_is_refused(name, tmp_path):
    out = tmp_path / "out"
    store, rid = _store(out)
    before = _files(tmp_path)
    try:
        with pytest.raises(UserError, match="leaves the run folder"):
            store.add(_record(rid), {"run.json": b"{}", name: b"x"})
    finally:
        store.close()
    assert _files(tmp_path) - before <= {out / "runs"}
    assert not Path("/tmp/evil-file.txt").exists()
    assert not (out / "runs" / rid).exists()  # nothing half-stored either


def test_a_hostile_journal_on_resume_writes_nothing_outside(tmp_path):
    out = tmp_path / "out"
    store, rid = _store(out)
    store.close()
    evil = ["../../evil", str(tmp_path / "abs-evil"), "runs/../../x"]
    with open(out / "results.jsonl", "a") as fh:
        for bad in evil:
            fh.write(json.dumps({**_record(bad), "status": "crashed"}) + "\n")
    before = _files(tmp_path)
    store, _ = _store(out)
    try:
        store.clean_stages()
        store.add(_record(rid), {"run.json": b"{}"})
        store.write_summary()
    finally:
        store.close()
    new = _files(tmp_path) - before
    assert all(_inside(f, out) for f in new), sorted(map(str, new))
    assert (out / "runs" / rid / "run.json").is_file()
    assert not (tmp_path / "abs-evil").exists() and not (tmp_path / "evil").exists()


def test_the_files_a_worker_returns_land_in_the_run_folder_also_in_subfolders(tmp_path):
    out = tmp_path / "out"
    store, rid = _store(out)
    try:
        assert store.add(_record(rid), {"run.json": b"{}", "sub/deeper/data.txt": b"x",
                                        "./plain.txt": b"y"})
    finally:
        store.close()
    folder = out / "runs" / rid
    assert (folder / "sub" / "deeper" / "data.txt").read_bytes() == b"x"
    assert (folder / "plain.txt").read_bytes() == b"y" and (folder / "run.json").is_file()
