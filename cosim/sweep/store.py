"""The output folder of a sweep: a journal of finished runs, run folders and
``summary.csv``.

Layout of ``DIR``::

    sweep.json       what was swept: fields, base scenario, the expanded runs
    results.jsonl    one JSON record per finished run, appended, never rewritten
    summary.csv      one row per run, regenerated from the journal
    runs/<run_id>/   the run's own folder (steps.csv, horizons.csv, run.json, ...)

The journal is the source of truth. Each record is appended with a single
``write`` on a file opened for appending, after the run's folder is complete,
so a sweep killed at any moment leaves whole records (at worst one torn last
line, which is ignored) and every recorded run has its folder. Records are
deduplicated on read by run id (the last one wins), so a run delivered twice
(a task re-run after a worker loss, a retried failure) appears once.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any

from ..errors import UserError

__all__ = ["SweepStore", "FIXED_COLUMNS", "read_summary"]

MANIFEST = "sweep.json"
JOURNAL = "results.jsonl"
SUMMARY = "summary.csv"
RUNS = "runs"

#: Columns of summary.csv around the swept fields: ``run_id, index, <fields>,
#: status, message, worker, task_time, task_cpu, <summary metrics>``.
FIXED_COLUMNS = ("run_id", "index")
STATUS_COLUMNS = ("status", "message", "worker", "task_time", "task_cpu")


class SweepStore:
    """Reads and writes one sweep folder.

    Parameters
    ----------
    out_dir
        The folder (created if missing).
    manifest
        What this sweep is (``fields``, ``base``, ``runs``...), written to
        ``sweep.json``. With ``resume``, the stored manifest's ``base`` must
        match.
    resume
        Continue a sweep already in ``out_dir``; without it, a folder holding
        results is refused.
    """

    def __init__(self, out_dir: str | Path, manifest: Mapping[str, Any], *,
                 resume: bool = False) -> None:
        self.out_dir = Path(out_dir)
        self.journal_path = self.out_dir / JOURNAL
        self.summary_path = self.out_dir / SUMMARY
        self.runs_dir = self.out_dir / RUNS
        self.fields: tuple[str, ...] = tuple(manifest["fields"])
        self._order = {r["run_id"]: r["index"] for r in manifest["runs"]}
        self._overrides = {r["run_id"]: r["overrides"] for r in manifest["runs"]}

        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot write the sweep {str(self.out_dir)!r}: "
                            f"{exc.strerror or exc}") from None
        self._manifest = dict(manifest)
        self.records: dict[str, dict[str, Any]] = {}
        self._added: set[str] = set()
        self._fd = -1
        self._lock = _lock_folder(self.out_dir)
        try:
            self._open(manifest, resume)
        except BaseException:
            self.close()
            raise

    def _open(self, manifest: Mapping[str, Any], resume: bool) -> None:
        old_manifest = self.out_dir / MANIFEST
        if old_manifest.exists() or self.journal_path.exists():
            if not resume:
                raise UserError(f"{self.out_dir} already holds a sweep; pass --resume "
                                "to continue it or choose another --out")
            if old_manifest.exists():
                try:
                    old = json.loads(old_manifest.read_text())
                except (OSError, ValueError) as exc:
                    raise UserError(f"cannot read {old_manifest}: {exc}") from None
                if _canonical(old.get("base")) != _canonical(manifest.get("base")):
                    raise UserError(
                        f"the base scenario differs from the one {self.out_dir} was "
                        "started with; resume with the same file or use another --out")
        for record in self.read_journal():
            self.records[record["run_id"]] = record
        _atomic_write(old_manifest, json.dumps(manifest, indent=1, allow_nan=True))
        self._repair_journal_tail()
        self._fd = os.open(self.journal_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)

    def set_status(self, status: str, message: str = "") -> None:
        """sweep.json's ``status`` (and ``message``): "running", "done", "interrupted"."""
        self._manifest.update(status=status, message=message)
        _atomic_write(self.out_dir / MANIFEST, json.dumps(self._manifest, indent=1,
                                                          allow_nan=True))


    # -- journal -----------------------------------------------------------
    def read_journal(self) -> list[dict[str, Any]]:
        """Every whole record of the journal, in the order written."""
        if not self.journal_path.exists():
            return []
        out = []
        with open(self.journal_path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if not line.endswith("\n"):
                    break  # a torn last line from a killed sweep
                try:
                    record = json.loads(line)
                except ValueError:
                    continue
                if isinstance(record, dict) and "run_id" in record:
                    out.append(record)
        return out

    def _repair_journal_tail(self) -> None:
        """End a torn last line so the next record starts on its own line."""
        if not self.journal_path.exists() or self.journal_path.stat().st_size == 0:
            return
        with open(self.journal_path, "rb+") as fh:
            fh.seek(-1, os.SEEK_END)
            if fh.read(1) != b"\n":
                fh.write(b"\n")

    def done(self, *, retry_failed: bool = False) -> set[str]:
        """Run ids that need not run again: every recorded run except those
        whose worker died (``crashed``), and, with ``retry_failed``, except
        every failed one."""
        return {rid for rid, r in self.records.items()
                if r.get("status") != "crashed"
                and not (retry_failed and r.get("status") != "ok")}

    def stage_dir(self, rid: str) -> Path:
        """Where a worker sharing this file system writes run ``rid``'s folder
        before :meth:`add` moves it into place."""
        return self.runs_dir / f".stage-{rid}"

    def add(self, record: Mapping[str, Any], files: Mapping[str, bytes] | None = None) -> bool:
        """Store one finished run: its folder (from ``files``, or moved from
        :meth:`stage_dir` when a worker wrote it there), then its journal
        record. Returns False (and writes nothing) if this exact delivery was
        already stored in this session."""
        rid = record["run_id"]
        if rid not in self._order:  # a run id names a folder: only the sweep's own
            raise UserError(f"a worker returned a result for {rid!r}, which is not a run "
                            f"of the sweep in {self.out_dir}")
        if rid in self._added:
            return False
        if files:
            self._write_run_folder(rid, files)
        elif self.stage_dir(rid).is_dir():
            self._move_into_place(rid, self.stage_dir(rid))
        stored = dict(record)
        line = json.dumps(stored, allow_nan=True, separators=(",", ":"), default=str) + "\n"
        os.write(self._fd, line.encode("utf-8"))
        self._added.add(rid)
        self.records[rid] = stored
        return True

    def _write_run_folder(self, rid: str, files: Mapping[str, bytes]) -> None:
        for name in files:  # checked before anything is written
            if not _inside(name):
                raise UserError(f"run {rid}: a worker returned a file named {name!r}, "
                                "which leaves the run folder")
        self.runs_dir.mkdir(exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{rid}-", dir=self.runs_dir))
        try:
            os.chmod(tmp, 0o777 & ~_umask())     # a run folder, not a private temporary one
            for name, data in files.items():
                target = tmp / name
                if target.parent != tmp:
                    target.parent.mkdir(parents=True, exist_ok=True)
                with open(target, "wb") as fh:
                    fh.write(data)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self._move_into_place(rid, tmp)

    def _move_into_place(self, rid: str, folder: Path) -> None:
        final = self.runs_dir / rid
        if final.exists():
            shutil.rmtree(final)  # left by an attempt that never reached the journal
        os.rename(folder, final)

    def clean_stages(self) -> None:
        """Remove folders of runs that never finished (a killed sweep)."""
        if self.runs_dir.is_dir():
            for path in self.runs_dir.glob(".stage-*"):
                shutil.rmtree(path, ignore_errors=True)
            for path in self.runs_dir.glob(".*-*"):
                if path.is_dir():
                    shutil.rmtree(path, ignore_errors=True)

    def close(self) -> None:
        if getattr(self, "_fd", -1) >= 0:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = -1
        if self._lock is not None:
            self._lock.close()  # releases the lock
            self._lock = None

    # -- summary -----------------------------------------------------------
    def rows(self) -> list[dict[str, Any]]:
        """One row per run of this sweep that has a record, in run order."""
        rows = []
        for rid, record in self.records.items():
            if rid not in self._order:
                continue  # from an earlier, larger version of the sweep file
            rows.append(record)
        rows.sort(key=lambda r: self._order[r["run_id"]])
        return rows

    def write_summary(self) -> Path:
        """(Re)write summary.csv atomically from the records."""
        rows = self.rows()
        metrics: list[str] = []
        seen = set(FIXED_COLUMNS) | set(self.fields) | set(STATUS_COLUMNS)
        for r in rows:
            for key in (r.get("summary") or {}):
                if key not in seen:
                    seen.add(key)
                    metrics.append(key)
        columns = [*FIXED_COLUMNS, *self.fields, *STATUS_COLUMNS, *metrics]
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(columns)
        for r in rows:
            overrides = self._overrides.get(r["run_id"], r.get("overrides", {}))
            summary = r.get("summary") or {}
            values = [r["run_id"], self._order[r["run_id"]]]
            values += [_cell(overrides.get(f, "")) for f in self.fields]
            values += [_cell(r.get(c, "")) for c in STATUS_COLUMNS]
            values += [_cell(summary.get(m, "")) for m in metrics]
            writer.writerow(values)
        _atomic_write(self.summary_path, buf.getvalue())
        return self.summary_path


def _lock_folder(out_dir: Path):
    """An exclusive lock on ``out_dir`` for as long as the returned file is
    open (released by the system when the process dies): two sweeps never
    write to one folder at once."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    fh = open(out_dir / ".lock", "a")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise UserError(f"another sweep is writing to {out_dir}; wait for it or stop it "
                        "first") from None
    return fh


def _inside(name: str) -> bool:
    """Whether the file name a worker returned stays inside the run folder, read
    as written: relative, with no ``..`` and no empty name (the folder is new and
    holds only what is written from these names, so no link can lead out)."""
    path = PurePath(name)
    return bool(name) and not path.is_absolute() and not path.drive and bool(path.parts) \
        and ".." not in path.parts


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, (list, dict)):
        return json.dumps(value, separators=(",", ":"))
    if value is None:
        return ""
    return str(value)


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, allow_nan=True, default=str)


def _atomic_write(path: Path, text: str) -> None:
    """``path`` written whole or not at all (beside it, then renamed), with the
    mode a new file gets (the umask's, not the temporary file's 0600)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def read_summary(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a summary.csv, with numbers and booleans converted back."""
    from ..errors import input_file

    path = Path(path)
    if path.is_dir():
        path = path / SUMMARY
    if not path.exists():
        raise UserError(f"{path} does not exist (is it a sweep folder?)")
    input_file(path, "the sweep's summary")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return [{k: _parse_cell(v if isinstance(v, str) else "") for k, v in row.items()
                     if k is not None} for row in csv.DictReader(fh)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"cannot read {str(path)!r}: it is not a sweep's summary ({exc})") \
            from None


def _parse_cell(text: str) -> Any:
    if text == "true":
        return True
    if text == "false":
        return False
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text

