"""The recorder of a run and the run folder it writes (the only writer of result files).

A run folder holds:

``steps.csv``
    one row per communication step, first column ``time`` (s); the columns
    are :data:`cosim.signals.STEP_SIGNALS`. Plain comma-separated floats with one header line, so
    ``fmpy.util.read_csv`` and ``pandas.read_csv`` both read it.
``horizons.csv``
    one row per planned horizon; the columns are :data:`cosim.signals.HORIZON_SIGNALS`,
    every cell a number (so ``fmpy.util.read_csv`` reads it too): the solver's
    ``status`` as its code, the position of the status in
    :data:`fpt_controller.STATUSES` (:func:`status_codes`), with the legend in
    run.json's ``horizon_status_codes``.
``horizons_detail.npz``
    per horizon the planned ``u`` and ``lambda_`` (n_horizons x G-2), ``x_plan``
    (n_horizons x G), ``residuals`` (n_horizons x G-2, the plan's dynamics
    residuals c_j), ``grad_norm``, ``eig_min``, ``eig_max`` (n_horizons x
    iterations+1, NaN where not computed or after an early stop).
``run.json``
    the resolved scenario, status and message, the FMU, package versions and the
    summary metrics (:func:`cosim.metrics.run_metrics`).
``scenario.toml``
    the resolved scenario, readable by ``fpt-cosim run --config``.
``outputs.csv``
    with ``output.variables`` only: one row per row of steps.csv, first column
    ``time``, then one column per recorded FMU variable, named as the variable
    (``pos[2]`` for an array element): its value at that time, the same
    instant as the row's ``x`` (read after initialisation for the first row,
    after the step to that time for the others). Units: run.json's
    ``outputs.units``.
``run.mat``
    with ``output.format`` "mat" (in place of steps.csv, horizons.csv and
    outputs.csv) or "both" (besides them): the columns of steps.csv and
    horizons.csv as MATLAB variables of the same names (``status`` a cell array
    of strings), ``units`` a struct of their units, and with recorded variables
    ``outputs``, a struct with one field per variable (its name with every
    character that MATLAB does not allow in a name replaced by ``_``, made
    unique by a number),
    ``output_names`` (the names as in outputs.csv, in the same order) and
    ``output_units`` (a struct of their units). MAT version 5, as
    ``scipy.io.savemat`` writes it (and reads it back).

Streaming
---------
The recorder holds at most :data:`STEP_ROWS` steps and :data:`HORIZON_ROWS`
horizons in memory. When a buffer is full its rows go out: appended to the
CSV files of the run folder (whole rows, a chunk at a time; a chunk that
cannot be written whole is cut off again) and, for a run longer than the
buffers, into the *spool*, binary files preallocated to the run's length in
the hidden folder ``.spool`` of the run folder (or a temporary folder for a
run without one), each row written at its place. What is computed after the
loop (the metrics, ``horizons_detail.npz``, ``run.mat``) reads the spool a
block at a time; the arrays a :class:`~cosim.master.RunResult` of a long run
gives are memory-mapped from it. run.json says "running" from the start until
every other file is in place, so a folder cut short at any moment says so.
"""

from __future__ import annotations

import csv
import errno
import functools
import io
import itertools
import json
import math
import os
import platform
import re
import shutil
import struct
import tempfile
import time
import warnings
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UserError, checkpoint, held, named
from .signals import HORIZON_COLUMNS, STEP_COLUMNS, STEP_DTYPE, UNITS

__all__ = [
    "STEP_COLUMNS",
    "HORIZON_COLUMNS",
    "FIGURE_FILES",
    "Recorder",
    "RunFolder",
    "RunData",
    "write_run",
    "write_meta",
    "write_whole",
    "start_run_folder",
    "check_run_folder",
    "RunFolderError",
    "RESULT_FILES",
    "load_run",
    "package_versions",
    "STEP_ROWS",
    "HORIZON_ROWS",
]

#: The figures :mod:`cosim.plots` draws into a run folder (removed when a run
#: starts there, so a folder never shows figures of an earlier run).
FIGURE_FILES = (
    "fig2_trajectories.png", "fig3_grad_norm.png", "fig4_realised_vs_optimised.png",
    "fig5_accelerations.png", "fig6_eigenvalues.png", "fig7_multipliers_controls.png",
)

#: The data files a run folder holds besides run.json, in the order written.
RESULT_FILES = ("steps.csv", "horizons.csv", "horizons_detail.npz", "scenario.toml",
                "outputs.csv", "run.mat")

#: The choices of ``output.format`` that add run.mat.
MAT_FORMATS = ("mat", "both")
#: The files that ``output.format = "mat"`` writes as run.mat instead.
CSV_FILES = ("steps.csv", "horizons.csv", "outputs.csv")

#: run.json's status while the run that writes the folder has not finished.
RUNNING = "running"
#: run.json's key of the legend of horizons.csv's status codes ({"0": "converged", ...}).
STATUS_LEGEND = "horizon_status_codes"
#: The points of :data:`cosim.errors.SIGNAL_AT` in a run (:mod:`cosim.master`): in
#: its setup (the plant made and reset), in its loop (after the first 256 steps),
#: after the first rows went out to the run folder, and in its final write
#: (after the rows, before the other files).
RUN_POINTS = ("run:setup", "run:loop", "run:flush", "run:write")
SETUP_POINT, LOOP_POINT, FLUSH_POINT, WRITE_POINT = RUN_POINTS

#: The hidden folder of a run folder holding the spool of a long run.
SPOOL = ".spool"

#: Steps the recorder holds in memory (15 doubles each); a longer run streams them out.
STEP_ROWS = 8192
#: Horizons the recorder holds in memory at most (each with its plan and ||grad Psi||
#: history), and the bytes their rows may take (fewer rows for long horizons).
HORIZON_ROWS = 256
HORIZON_BYTES = 16 << 20
#: Rows read at a time from the spool or a long file (for metrics and the final files).
BLOCK_ROWS = 65536

#: The arrays of horizons_detail.npz, in order, and the width of a row of each
#: (from G and the solver's history length).
DETAIL_ARRAYS = ("u", "lambda_", "x_plan", "grad_norm", "eig_min", "eig_max", "residuals")


def _detail_widths(G: int, history_length: int) -> dict[str, int]:
    return {"u": G - 2, "lambda_": G - 2, "x_plan": G, "grad_norm": history_length,
            "eig_min": history_length, "eig_max": history_length, "residuals": G - 2}


def status_codes(statuses=()) -> dict[str, int]:
    """The code horizons.csv gives each horizon status: its position in the
    solver registry's :data:`fpt_controller.STATUSES`; a status a solver of one's
    own returns besides those (among ``statuses``) takes the next free code."""
    from fpt_controller import STATUSES

    names = list(STATUSES) + [s for s in dict.fromkeys(statuses) if s not in STATUSES]
    return {name: code for code, name in enumerate(names)}


# ------------------------------------------------------------------ files of numbers
def _pread(fd: int, n: int, offset: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        data = os.pread(fd, n - got, offset + got)
        if not data:
            raise OSError(errno.EIO, "the spool file is shorter than the run")
        chunks.append(data)
        got += len(data)
    return b"".join(chunks)


def _pwrite(fd: int, data: bytes, offset: int) -> None:
    view = memoryview(data)
    while view:
        n = os.pwrite(fd, view, offset)
        view, offset = view[n:], offset + n


class _Rows:
    """What an array read by slices of rows tells of its ``shape``."""

    shape: tuple[int, ...]

    def __len__(self) -> int:
        return self.shape[0]

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def size(self) -> int:
        return math.prod(self.shape)


class FileArray(_Rows):
    """A float64 array (n rows, and a row of ``shape[1:]``) in a region of a
    file, read and written a block of rows at a time at their places
    (``os.pread``/``os.pwrite``): none of it is held in memory, and reading it
    maps nothing into the process. ``a[i:j]`` gives those rows as an array."""

    def __init__(self, fd: int, path: Path, offset: int, shape: tuple[int, ...]):
        self.fd, self.path, self.offset, self.shape = fd, path, offset, tuple(shape)
        self.row_bytes = 8 * math.prod(self.shape[1:])

    def head(self, n: int) -> "FileArray":
        """The first ``n`` rows."""
        return FileArray(self.fd, self.path, self.offset, (min(n, self.shape[0]),) + self.shape[1:])

    def __getitem__(self, key) -> np.ndarray:
        if not isinstance(key, slice) or key.step not in (None, 1):
            raise TypeError("a FileArray is read by contiguous slices of rows")
        start, stop, _ = key.indices(self.shape[0])
        n = max(0, stop - start)
        data = _pread(self.fd, n * self.row_bytes, self.offset + start * self.row_bytes)
        return np.frombuffer(data, dtype=np.float64).reshape((n,) + self.shape[1:])

    def write(self, start: int, rows: np.ndarray) -> None:
        block = np.ascontiguousarray(rows, dtype=np.float64)
        _pwrite(self.fd, block.tobytes(), self.offset + start * self.row_bytes)

    def memmap(self) -> np.ndarray:
        """The array memory-mapped (read-only; pages read on first touch)."""
        if not self.size:
            return np.empty(self.shape)
        return np.memmap(self.path, dtype=np.float64, mode="r", offset=self.offset,
                         shape=self.shape)


class _NaNArray(_Rows):
    """An array of NaN of a fixed shape, read by slices of rows like a
    :class:`FileArray` (the eigenvalues of a run that computed none)."""

    def __init__(self, shape: tuple[int, ...]):
        self.shape = tuple(shape)

    def __getitem__(self, key) -> np.ndarray:
        start, stop, _ = key.indices(self.shape[0])
        return np.full((max(0, stop - start),) + self.shape[1:], np.nan)

    def memmap(self) -> np.ndarray:
        return np.broadcast_to(np.float64(np.nan), self.shape)


class _StatusColumn:
    """horizons' ``status`` column of the spool: codes, read as names."""

    def __init__(self, codes: FileArray, names: Mapping[int, str]):
        self.codes, self.names = codes, dict(names)

    def __len__(self) -> int:
        return len(self.codes)

    def __getitem__(self, key) -> np.ndarray:
        return np.array([self.names[int(c)] for c in self.codes[key]], dtype=str)

    def __iter__(self):
        for start in range(0, len(self), BLOCK_ROWS):
            yield from self[start:start + BLOCK_ROWS].tolist()

    def memmap(self) -> np.ndarray:
        return self[0:len(self)]


def _blocks(a, n: int | None = None, rows: int = BLOCK_ROWS) -> Iterator[np.ndarray]:
    """The first ``n`` rows of ``a`` (an array, a :class:`FileArray`), a block at a time."""
    n = len(a) if n is None else n
    for start in range(0, n, rows):
        yield np.asarray(a[start:min(n, start + rows)])


class _Spool:
    """The rows of a run too long for the recorder's buffers: one file per
    table in ``folder``, preallocated (sparse) to the run's length, every row
    written at its place. Steps and horizon columns are stored column after
    column, the detail arrays row after row."""

    def __init__(self, folder: Path, rec: "Recorder"):
        self.folder = folder
        self._fds: list[int] = []
        self._paths: list[Path] = []
        folder.mkdir(parents=True, exist_ok=True)
        self.steps = self._columns("steps", STEP_COLUMNS, rec.n_steps)
        self.horizons = self._columns("horizons", HORIZON_COLUMNS, rec.n_horizons)
        self.outputs = self._columns("outputs", list(rec.output_units), rec.n_steps + 1) \
            if rec.output_units else {}
        widths = _detail_widths(rec.G, rec.history_length)
        self.detail = {name: self._file(name, (rec.n_horizons, widths[name]))
                       for name in DETAIL_ARRAYS if not name.startswith("eig")}
        self._rec = rec

    def _file(self, name: str, shape: tuple[int, ...]) -> FileArray:
        path = self.folder / f"{name}.f64"
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        self._fds.append(fd)
        self._paths.append(path)
        os.ftruncate(fd, 8 * math.prod(shape))
        return FileArray(fd, path, 0, shape)

    def _columns(self, name: str, names, n: int) -> dict[str, FileArray]:
        whole = self._file(name, (len(names), n))
        return {c: FileArray(whole.fd, whole.path, 8 * n * i, (n,)) for i, c in enumerate(names)}

    def eig(self, name: str, before: int) -> FileArray:
        """The spool file of the eigenvalue array ``name``, made on first use
        with NaN in the ``before`` rows recorded before it."""
        if name not in self.detail:
            rec = self._rec
            a = self.detail[name] = self._file(name, (rec.n_horizons, rec.history_length))
            for start in range(0, before, BLOCK_ROWS):
                stop = min(before, start + BLOCK_ROWS)
                a.write(start, np.full((stop - start, rec.history_length), np.nan))
        return self.detail[name]

    def close(self) -> None:
        """Remove the spool (arrays memory-mapped from it before stay readable
        where the system allows it)."""
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds = []
        for path in self._paths:
            try:
                path.unlink(missing_ok=True)
            except OSError:
                pass
        try:
            self.folder.rmdir()
        except OSError:
            pass


# ------------------------------------------------------------------ the recorder
class Recorder:
    """Buffers for every per-step and per-horizon signal of one run.

    The master writes step ``k`` with :meth:`step` (the compiled loop writes
    the rows of :attr:`steps` itself) and horizon ``h`` with :meth:`horizon`.
    Row ``i`` of the step buffers holds step ``k0 + i``, row ``j`` of the
    horizon buffers horizon ``h0 + j``. A full buffer is written out
    (:meth:`flush_steps`, :meth:`flush_horizons`): to the run folder's CSV
    files (:meth:`stream_to`) and, for a run longer than the buffers, to the
    spool; then the buffer starts again. A run that fits the buffers keeps it
    all in memory. The views :meth:`step_columns`, :meth:`horizon_columns`,
    :meth:`detail` and :meth:`output_columns` give every row recorded, after
    :meth:`flush`.
    """

    def __init__(self, n_steps: int, n_horizons: int, G: int, history_length: int, *,
                 step_rows: int | None = None, horizon_rows: int | None = None):
        self.n_steps = n_steps
        self.n_horizons = n_horizons
        self.G = G
        self.history_length = history_length
        self.step_rows = max(1, min(n_steps, STEP_ROWS if step_rows is None else step_rows))
        row_bytes = 8 * (4 * G + 3 * history_length + 6)
        self.horizon_rows = max(1, min(n_horizons, HORIZON_ROWS if horizon_rows is None
                                       else horizon_rows, HORIZON_BYTES // row_bytes))
        rows, hrows = self.step_rows, self.horizon_rows
        self.steps = np.full(rows, np.nan, dtype=STEP_DTYPE)
        self.h_scalars = np.full((hrows, 4), np.nan)  # t_start, iterations, solve_time, psi
        self.h_status = [""] * hrows
        self.n_grad = np.zeros(hrows, dtype=np.int64)
        self.residuals = np.full((hrows, G - 2), np.nan)
        self.u = np.full((hrows, G - 2), np.nan)
        self.lambda_ = np.full((hrows, G - 2), np.nan)
        self.x_plan = np.full((hrows, G), np.nan)
        self.grad_norm = np.full((hrows, history_length), np.nan)
        # eigenvalue histories only when the solver reports them (they are large)
        self._eig_shape = (hrows, history_length)
        self.eig_min: np.ndarray | None = None
        self.eig_max: np.ndarray | None = None
        self.k = 0   # steps recorded
        self.h = 0   # horizons recorded
        self.k0 = 0  # the step of row 0 of the step buffers
        self.h0 = 0  # the horizon of row 0 of the horizon buffers
        # recorded FMU variables (output.variables): row k at t_k, as the step's x
        self.output_units: dict[str, str] = {}
        self.outputs = np.full((rows + 1, 0), np.nan)
        self.codes = status_codes()
        """The status codes given so far (:func:`status_codes` of the statuses seen)."""
        self.flush_time = 0.0
        """Seconds spent writing rows out (not the loop's time)."""
        self.spool: _Spool | None = None
        self._spool_dir: Path | None = None
        self._sent_k = 0  # steps written out (to the sink and the spool)
        self._sent_h = 0  # horizons written out
        self._sink: "RunFolder | None" = None

    @property
    def streamed(self) -> bool:
        """Whether the run is longer than the buffers (its rows go to the spool)."""
        return self.n_steps > self.step_rows or self.n_horizons > self.horizon_rows

    def record_outputs(self, units: Mapping[str, str]) -> None:
        """Keep a column per recorded FMU variable (name -> unit), each row
        filled by the master: row ``k - k0`` holds the values at ``t_k``."""
        self.output_units = dict(units)
        self.outputs = np.full((self.step_rows + 1, len(units)), np.nan)

    def stream_to(self, sink: "RunFolder | None", spool_dir: Path | None = None) -> None:
        """Write full buffers to ``sink`` (a run folder's CSV files) and, when
        the run is longer than the buffers, to a spool in ``spool_dir`` (default:
        a temporary folder)."""
        self._sink = sink
        self._spool_dir = spool_dir

    # --- recording --------------------------------------------------------------
    def step(self, row: tuple) -> None:
        """Record the next step: ``row`` holds the values of the fields of
        :data:`~cosim.signals.STEP_DTYPE`, in order (a plain tuple: the fastest
        way to fill a structured row)."""
        i = self.k - self.k0
        self.steps[i] = row
        self.k += 1
        if i + 1 == self.step_rows and self.k < self.n_steps:
            self.flush_steps()

    def horizon(self, t_start: float, result: Any, solve_time: float) -> None:
        """Record the next horizon from a ``fpt_controller.HorizonResult``.

        Only copies (this runs once per re-plan inside the controller's time);
        the derived columns of horizons.csv are computed when the rows go out.
        """
        j = self.h - self.h0
        gn = result.grad_norm
        n = min(len(gn), self.grad_norm.shape[1])
        self.grad_norm[j, :n] = gn[:n]
        self.n_grad[j] = n
        if result.eig_min is not None:
            if self.eig_min is None:
                self.eig_min = np.full(self._eig_shape, np.nan)
            e = result.eig_min[: self._eig_shape[1]]
            self.eig_min[j, : len(e)] = e
        if result.eig_max is not None:
            if self.eig_max is None:
                self.eig_max = np.full(self._eig_shape, np.nan)
            e = result.eig_max[: self._eig_shape[1]]
            self.eig_max[j, : len(e)] = e
        self.u[j] = result.u
        self.lambda_[j] = result.lambda_
        self.x_plan[j] = result.x
        self.residuals[j] = result.residuals
        self.h_scalars[j] = (t_start, result.iterations, solve_time, result.psi)
        self.h_status[j] = result.status
        self.h += 1
        if j + 1 == self.horizon_rows and self.h < self.n_horizons:
            self.flush_horizons()

    # --- writing out ------------------------------------------------------------
    def _ensure_spool(self) -> None:
        if self.spool is not None or not self.streamed:
            return
        folder = self._spool_dir
        if folder is None:
            folder = Path(tempfile.mkdtemp(prefix="fpt-cosim-spool-"))
        try:
            self.spool = _Spool(folder, self)
        except OSError as exc:
            raise RunFolderError(folder, exc) from None

    def flush_steps(self) -> None:
        """Write out the buffered steps not written yet. A run longer than the
        buffers then starts the buffer again (row 0 the next step); one that
        fits keeps them (they are its result). A failed write raises
        :class:`RunFolderError` and keeps the rows: writing again is safe."""
        n, start = self.k - self.k0, self._sent_k - self.k0
        if n == start:
            return
        started = time.perf_counter()
        try:
            with held():   # rows written and counted, or neither
                self._flush_steps(n, start)
        finally:
            self.flush_time += time.perf_counter() - started
        checkpoint(FLUSH_POINT)

    def _flush_steps(self, n: int, start: int) -> None:
        self._ensure_spool()
        block = self.steps[start:n]
        outputs = self.outputs[start:n]
        if self.spool is not None:
            try:
                for c in STEP_COLUMNS:
                    self.spool.steps[c].write(self._sent_k, block[c])
                for i, c in enumerate(self.output_units):
                    self.spool.outputs[c].write(self._sent_k, outputs[:, i])
            except OSError as exc:
                raise RunFolderError(self.spool.folder / "steps.f64", exc) from None
        if self._sink is not None:
            self._sink.write_steps(self._sent_k, block, outputs)
        self._sent_k = self.k
        if self.streamed:
            self.k0 = self.k
            self.steps.fill(np.nan)
            if self.output_units:
                last = self.outputs[n].copy()
                self.outputs.fill(np.nan)
                self.outputs[0] = last

    def flush_horizons(self) -> None:
        """Write out the buffered horizons not written yet (as :meth:`flush_steps`)."""
        n, start = self.h - self.h0, self._sent_h - self.h0
        if n == start:
            return
        started = time.perf_counter()
        try:
            with held():   # rows written and counted, or neither
                self._flush_horizons(n, start)
        finally:
            self.flush_time += time.perf_counter() - started

    def _flush_horizons(self, n: int, start: int) -> None:
        self._ensure_spool()
        for status in self.h_status[start:n]:
            if status not in self.codes:
                self.codes[status] = len(self.codes)
        table = {c: v[start:] for c, v in _horizon_table(self, n).items()}
        if self.spool is not None:
            self._spool_horizons(table, start, n)
        if self._sink is not None:
            self._sink.write_horizons(self._sent_h, table, n - start)
        self._sent_h = self.h
        if self.streamed:
            self.h0 = self.h
            for a in (self.h_scalars, self.residuals, self.u, self.lambda_, self.x_plan,
                      self.grad_norm, self.eig_min, self.eig_max):
                if a is not None:
                    a.fill(np.nan)
            self.n_grad.fill(0)
            self.h_status[:] = [""] * self.horizon_rows

    def _spool_horizons(self, table: Mapping[str, np.ndarray], start: int, n: int) -> None:
        spool, at = self.spool, self._sent_h
        try:
            for c in HORIZON_COLUMNS:
                spool.horizons[c].write(at, table[c])
            arrays = {"u": self.u, "lambda_": self.lambda_, "x_plan": self.x_plan,
                      "grad_norm": self.grad_norm, "residuals": self.residuals}
            for name, a in arrays.items():
                spool.detail[name].write(at, a[start:n])
            for name in ("eig_min", "eig_max"):
                a = getattr(self, name)
                if a is not None:
                    spool.eig(name, at).write(at, a[start:n])
        except OSError as exc:
            raise RunFolderError(spool.folder / "horizons.f64", exc) from None

    def flush(self) -> None:
        """Write out whatever the buffers hold (at the end of a run)."""
        self.flush_steps()
        self.flush_horizons()

    def close(self) -> None:
        """Remove the spool, if any (call when the run's arrays are no longer
        read through :meth:`step_columns` and the others; memory-mapped ones
        from :meth:`mapped` stay readable where the system allows it)."""
        if self.spool is not None:
            self.spool.close()
            self.spool = None

    # --- views of what was recorded -------------------------------------------
    def _from_spool(self) -> bool:
        return self.spool is not None

    def step_columns(self) -> dict[str, Any]:
        """Every step recorded, column by column (arrays, or :class:`FileArray`
        of the spool for a long run: call :meth:`flush` first)."""
        if self._from_spool():
            return {c: self.spool.steps[c].head(self.k) for c in STEP_COLUMNS}
        return {c: self.steps[c][: self.k] for c in STEP_COLUMNS}

    def output_columns(self) -> dict[str, Any]:
        """``time`` and one column per recorded FMU variable ({} when none)."""
        if not self.output_units:
            return {}
        if self._from_spool():
            cols = {"time": self.spool.steps["time"].head(self.k)}
            cols.update((n, self.spool.outputs[n].head(self.k)) for n in self.output_units)
            return cols
        cols = {"time": self.steps["time"][: self.k]}
        cols.update((n, self.outputs[: self.k, i]) for i, n in enumerate(self.output_units))
        return cols

    def horizon_columns(self) -> dict[str, Any]:
        """Every horizon recorded, the columns of horizons.csv (``status`` as names)."""
        if self._from_spool():
            names = {code: name for name, code in self.codes.items()}
            cols = {c: self.spool.horizons[c].head(self.h) for c in HORIZON_COLUMNS}
            cols["status"] = _StatusColumn(cols["status"], names)
            return cols
        table = _horizon_table(self, self.h)
        table["status"] = np.array(self.h_status[: self.h], dtype=str)
        return table

    def detail(self) -> dict[str, Any]:
        """The arrays of horizons_detail.npz, every horizon recorded."""
        h = self.h
        if self._from_spool():
            return {name: (self.spool.detail[name].head(h) if name in self.spool.detail
                           else _NaNArray((h, self.history_length))) for name in DETAIL_ARRAYS}

        def eig(a):
            return a[:h] if a is not None else np.full((h, self._eig_shape[1]), np.nan)
        return {"u": self.u[:h], "lambda_": self.lambda_[:h], "x_plan": self.x_plan[:h],
                "grad_norm": self.grad_norm[:h], "eig_min": eig(self.eig_min),
                "eig_max": eig(self.eig_max), "residuals": self.residuals[:h]}

    def status_legend(self) -> dict[str, int]:
        """The codes of the statuses recorded (the registry's first, then the
        others in the order they first came)."""
        codes = dict(self.codes)
        for s in self.h_status[self._sent_h - self.h0: self.h - self.h0]:
            if s not in codes:
                codes[s] = len(codes)
        return codes


def mapped(columns: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """``columns`` (of :meth:`Recorder.step_columns` and the others) as arrays:
    those of the spool memory-mapped, the others as they are."""
    return {c: (v.memmap() if hasattr(v, "memmap") else v) for c, v in columns.items()}


def _rowmax(a: np.ndarray) -> np.ndarray:
    return np.max(np.abs(a), axis=1) if a.size else np.full(a.shape[0], np.nan)


def _horizon_table(rec: Recorder, n: int) -> dict[str, np.ndarray]:
    """The columns of horizons.csv of the first ``n`` rows of the recorder's
    horizon buffers (``status`` as its code, a float)."""
    sc = rec.h_scalars[:n]
    gn = rec.grad_norm[:n]
    last = np.maximum(rec.n_grad[:n] - 1, 0)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        eig_lo = np.nanmin(rec.eig_min[:n], axis=1) if n and rec.eig_min is not None \
            else np.full(n, np.nan)
        eig_hi = np.nanmax(rec.eig_max[:n], axis=1) if n and rec.eig_max is not None \
            else np.full(n, np.nan)
    codes = rec.codes
    cols = {
        "index": rec.h0 + np.arange(n, dtype=float), "t_start": sc[:, 0],
        "status": np.array([codes.get(s, -1) for s in rec.h_status[:n]], dtype=float),
        "iterations": sc[:, 1],
        "grad_norm_first": gn[:, 0] if n else np.empty(0),
        "grad_norm_last": gn[np.arange(n), last] if n else np.empty(0),
        "residual_max": _rowmax(rec.residuals[:n]), "eig_min": eig_lo, "eig_max": eig_hi,
        "solve_time": sc[:, 2], "psi": sc[:, 3],
        "lambda_max_abs": _rowmax(rec.lambda_[:n]), "u_max_abs": _rowmax(rec.u[:n]),
    }
    return {c: cols[c] for c in HORIZON_COLUMNS}


@functools.lru_cache(maxsize=1)
def _package_versions() -> tuple[tuple[str, str], ...]:
    from importlib import metadata

    out = [("python", platform.python_version())]
    for name in ("fpt-cosim", "numpy", "scipy", "fmpy", "matplotlib"):
        try:
            out.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.append((name, "not installed"))
    return tuple(out)


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a run depends on (looked up once
    per process: a sweep's worker asks for every run)."""
    return dict(_package_versions())


# ------------------------------------------------------------------ the run folder
class _Csv:
    """A CSV file of a run folder written as the run goes: the header first,
    then whole chunks of rows appended; a chunk that cannot be written whole
    (a full disk, a signal) is cut off again, so the file never ends mid-row."""

    def __init__(self, path: Path, names):
        self.path = path
        head = io.StringIO()
        csv.writer(head, lineterminator="\n").writerow(names)  # "table[1,2]" quoted
        self.size = 0
        self.rows = 0
        """Rows the file holds (the header not counted)."""
        try:
            self.f = open(path, "wb")
        except OSError as exc:
            raise RunFolderError(path, exc) from None
        self.append(head.getvalue(), 0)

    def append(self, text: str, rows: int) -> None:
        """Append ``text``, ``rows`` whole lines."""
        data = text.encode("utf-8")
        try:
            try:
                self.f.write(data)
                self.f.flush()
            except BaseException:
                self._cut()
                raise
        except OSError as exc:
            raise RunFolderError(self.path, exc) from None
        self.size += len(data)
        self.rows += rows

    def _cut(self) -> None:
        try:
            self.f.close()
        except OSError:
            pass
        try:
            os.truncate(self.path, self.size)
            self.f = open(self.path, "ab")
        except OSError:
            pass

    def close(self) -> None:
        try:
            self.f.close()
        except OSError as exc:
            raise RunFolderError(self.path, exc) from None


def _run_file(name: str) -> bool:
    """Whether ``name`` is one of the files a run folder holds."""
    return name in ("run.json", *RESULT_FILES, *FIGURE_FILES, SPOOL) or \
        (name.startswith(".") and name.endswith(".part"))


def _is_run_folder(p: Path) -> bool:
    """Whether ``p`` holds a run: a run.json that is a run's (a JSON object
    with a status)."""
    try:
        meta = json.loads((p / "run.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(meta, dict) and "status" in meta


def check_run_folder(out_dir: str | Path, *, force: bool = False) -> Path:
    """``out_dir`` checked as the folder of a run, before the run sets up:
    nothing is made or changed. It may be new (then the nearest folder above it
    must be writable), or a folder holding an earlier run (its run.json: the
    run replaces it) or, with ``force``, any folder (the run's files replace
    those of the same names, the other files stay). A folder holding other
    files is a UserError naming them; a folder that cannot be written a
    :class:`RunFolderError`."""
    p = named(out_dir, "the run folder", "folder")
    if p.exists() and not p.is_dir():
        raise RunFolderError(p, OSError(errno.EEXIST, "it is a file, not a folder"))
    if p.is_dir():
        if not force:
            try:
                names = sorted(os.listdir(p))
            except OSError as exc:
                raise RunFolderError(p, exc) from None
            others = [n for n in names if not _run_file(n)]
            if others:
                shown = ", ".join(others[:5]) + (f" and {len(others) - 5} more"
                                                 if len(others) > 5 else "")
                raise UserError(f"the run folder {str(p)!r} holds files that are not a run's "
                                f"({shown}): choose another folder, or pass --force to "
                                "write the run beside them")
            if names and not _is_run_folder(p):
                raise UserError(f"the run folder {str(p)!r} holds {', '.join(names[:5])} but "
                                "no run.json of a run: choose another folder, or pass --force "
                                "to replace them")
        folder = p
    else:
        folder = p.absolute().parent
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        if not folder.is_dir():
            raise RunFolderError(p, OSError(errno.ENOTDIR, f"{str(folder)!r} is not a folder"))
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise RunFolderError(folder / "run.json" if folder == p else p, exc) from None
    return p


class RunFolder:
    """The folder of one run, from its start to its end: :meth:`start` marks it
    (run.json "running"), removes the files of an earlier run and opens the
    CSV files the recorder streams its rows into; :meth:`finish` writes the
    rest and run.json last. ``fmt`` is ``output.format``; ``keep`` (names of
    :data:`RESULT_FILES`; None for all) the data files to write (a sweep that
    needs no more than each run's summary saves the time of the others);
    run.json, which marks the folder complete, is always written."""

    def __init__(self, out_dir: str | Path, fmt: str = "csv", keep=None):
        self.path = Path(out_dir)
        self.fmt = fmt
        keep = RESULT_FILES if keep is None else tuple(keep)
        if fmt == "mat":
            keep = tuple(name for name in keep if name not in CSV_FILES)
        self.keep = keep
        self._csv: dict[str, _Csv] = {}
        self._codes: dict[str, int] = {}

    def start(self, meta: Mapping[str, Any], recorder: Recorder | None = None) -> None:
        """Mark the folder as the folder of a run that has started (see
        :func:`start_run_folder`) and, with ``recorder``, stream its rows here."""
        start_run_folder(self.path, meta)
        if recorder is not None:
            self.attach(recorder)

    def attach(self, recorder: Recorder) -> None:
        """Open the CSV files and have ``recorder`` stream into them (and into
        the spool in this folder, for a long run)."""
        if "steps.csv" in self.keep:
            self._csv["steps.csv"] = _Csv(self.path / "steps.csv", STEP_COLUMNS)
        if "horizons.csv" in self.keep:
            self._csv["horizons.csv"] = _Csv(self.path / "horizons.csv", HORIZON_COLUMNS)
        if recorder.output_units and "outputs.csv" in self.keep:
            self._csv["outputs.csv"] = _Csv(self.path / "outputs.csv",
                                            ["time", *recorder.output_units])
        recorder.stream_to(self, self.path / SPOOL)

    def write_steps(self, k: int, block: np.ndarray, outputs: np.ndarray) -> None:
        """Append the step rows ``block`` (steps ``k``, ``k + 1``, ...; with their
        recorded outputs) to the CSV files, those a file holds already left out."""
        table = None
        for name in ("steps.csv", "outputs.csv"):
            f = self._csv.get(name)
            skip = 0 if f is None else f.rows - k
            if f is None or skip >= len(block):
                continue
            if table is None:
                table = np.column_stack([block[c] for c in STEP_COLUMNS])
            buf = io.StringIO()
            try:
                _write_rows(buf, table[skip:] if name == "steps.csv" else
                            np.column_stack([block["time"], outputs])[skip:])
            except OSError as exc:
                raise RunFolderError(f.path, exc) from None
            f.append(buf.getvalue(), len(block) - skip)

    def write_horizons(self, h: int, table: Mapping[str, np.ndarray], n: int) -> None:
        """Append ``n`` horizon rows (horizons ``h``, ...; ``table`` as
        :func:`_horizon_table` gives them), those the file holds already left out."""
        f = self._csv.get("horizons.csv")
        skip = 0 if f is None else f.rows - h
        if f is None or skip >= n:
            return
        buf = io.StringIO()
        _write_horizons(buf, n, table, skip)
        f.append(buf.getvalue(), n - skip)

    def close_streams(self) -> None:
        for f in self._csv.values():
            f.close()

    def finish_files(self, recorder: Recorder, meta: Mapping[str, Any],
                     scenario_toml: str | None = None) -> dict[str, Any]:
        """Write the files not streamed (after :meth:`Recorder.flush`): the
        detail, scenario.toml, run.mat; return ``meta`` with the legend of the
        status codes, to be written as run.json last (:func:`write_meta`)."""
        out = self.path
        self.close_streams()
        codes = recorder.status_legend()
        meta = {**meta, STATUS_LEGEND: {str(code): name for name, code in codes.items()}}
        if "horizons_detail.npz" in self.keep:
            detail = recorder.detail()
            write_whole(out / "horizons_detail.npz",
                        lambda f: _write_npz(f, detail, recorder.h))
        if scenario_toml is not None and "scenario.toml" in self.keep:
            write_whole(out / "scenario.toml", lambda f: f.write(scenario_toml), text=True)
        if not (recorder.output_units and "outputs.csv" in self.keep):
            _guarded(out / "outputs.csv", lambda p: p.unlink(missing_ok=True))
        if self.fmt in MAT_FORMATS and "run.mat" in self.keep:
            steps, outputs = recorder.step_columns(), recorder.output_columns()
            hz = recorder.horizon_columns()
            write_whole(out / "run.mat", lambda f: _write_mat(
                f, steps, hz, outputs, recorder, meta.get("units") or {}))
        return meta

    def finish(self, recorder: Recorder, meta: Mapping[str, Any],
               scenario_toml: str | None = None) -> Path:
        """:meth:`finish_files`, then run.json; the folder's path."""
        write_meta(self.path, self.finish_files(recorder, meta, scenario_toml))
        return self.path


def write_run(out_dir: str | Path, recorder: Recorder, meta: Mapping[str, Any],
              scenario_toml: str | None = None, fmt: str = "csv", *, keep=None) -> Path:
    """Write the whole run folder of a recorder filled in memory (see the
    module docstring) and return its path.

    ``meta`` becomes run.json; it should hold the keys ``scenario``, ``status``,
    ``message``, ``fmu``, ``versions`` and ``summary``. ``fmt`` is
    ``output.format``: "mat" writes run.mat in place of the CSV files, "both"
    writes it besides them. ``keep`` as :class:`RunFolder`'s.
    """
    folder = RunFolder(out_dir, fmt, keep)
    _make_folder(folder.path)
    for name in (*RESULT_FILES, *FIGURE_FILES):
        _guarded(folder.path / name, lambda p: p.unlink(missing_ok=True))
    folder.attach(recorder)
    recorder.flush()
    return folder.finish(recorder, meta, scenario_toml)


def _write_horizons(f, n: int, hz: Mapping[str, np.ndarray], skip: int = 0) -> None:
    """Rows ``skip`` to ``n`` of the horizon columns ``hz`` (status as its code)
    as lines of horizons.csv: ``status``, ``index`` and ``iterations`` as
    integers ("nan" when not finite), the others as ``repr`` of the float
    (formatted column by column)."""
    cells = []
    for c in HORIZON_COLUMNS:
        values = np.asarray(hz[c][skip:n], dtype=float).tolist()
        if c in ("status", "index", "iterations"):
            cells.append([str(int(v)) if math.isfinite(v) else "nan" for v in values])
        else:
            cells.append([repr(v) for v in values])
    f.write("".join(",".join(row) + "\n" for row in zip(*cells)))


#: Rows of steps.csv formatted by one ``%`` operation (see :func:`_write_rows`).
_CSV_BLOCK = 256


def _write_columns(f, columns: Mapping[str, np.ndarray]) -> None:
    """``columns`` as CSV: a header line of their names, then rows of floats."""
    names = list(columns)
    n = len(next(iter(columns.values())))
    csv.writer(f, lineterminator="\n").writerow(names)  # "table[1,2]" quoted
    if n:
        _write_rows(f, np.column_stack([np.asarray(columns[c], dtype=float) for c in names]))


def _write_rows(f, table: np.ndarray) -> None:
    """The rows of the 2-D float array ``table`` as lines of ``%.17g`` numbers
    separated by commas: the text ``np.savetxt(f, table, delimiter=",",
    fmt="%.17g")`` writes, formatted a block of rows per ``%`` operation instead
    of row by row (about a third faster; the float formatting itself is most
    of what is left)."""
    n, width = table.shape
    if not n:
        return
    flat = table.ravel().tolist()
    row = ",".join(["%.17g"] * width) + "\n"
    for start in range(0, n, _CSV_BLOCK):
        stop = min(n, start + _CSV_BLOCK)
        f.write((row * (stop - start)) % tuple(flat[start * width:stop * width]))


# ------------------------------------------------------------------ horizons_detail.npz
#: zlib level of horizons_detail.npz (1: the 300 s of a paper run interrupted half
#: way wrote it in about half the default level's time, 35.07 MB against 34.81; the
#: archive np.load reads either way).
NPZ_LEVEL = 1

def _write_npz(f, arrays: Mapping[str, Any], rows: int) -> None:
    """``arrays`` (their first ``rows`` rows) as a compressed ``.npz`` archive into
    the binary file ``f``, each member written a block of rows at a time (the
    archive ``np.savez_compressed`` writes and ``np.load`` reads)."""
    with zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED, allowZip64=True,
                         compresslevel=NPZ_LEVEL) as zf:
        for name, a in arrays.items():
            shape = (rows,) + tuple(a.shape[1:])
            with zf.open(name + ".npy", "w", force_zip64=True) as member:
                np.lib.format.write_array_header_1_0(
                    member, {"descr": "<f8", "fortran_order": False, "shape": shape})
                for block in _blocks(a, rows, max(1, BLOCK_ROWS // max(1, shape[-1]))):
                    member.write(np.ascontiguousarray(block, dtype="<f8").tobytes())


# ------------------------------------------------------------------ run.mat
def mat_name(name: str) -> str:
    """``name`` as a MATLAB field name: letters, digits and ``_``, starting with
    a letter (``pos[2]`` -> ``pos_2_``, ``der(z)`` -> ``der_z_``)."""
    out = re.sub(r"\W", "_", name, flags=re.ASCII)
    return out if out[:1].isalpha() else "v" + out


#: MAT-file level 5 data types and array classes (the ones run.mat uses).
_MI_INT8, _MI_INT32, _MI_UINT32, _MI_DOUBLE, _MI_MATRIX, _MI_UTF8 = 1, 5, 6, 9, 14, 16
_MX_CELL, _MX_STRUCT, _MX_CHAR, _MX_DOUBLE = 1, 2, 4, 6


def _mat_element(kind: int, data: bytes) -> bytes:
    """One data element: the small format for 1 to 4 bytes, else tag, data, padding."""
    n = len(data)
    if 0 < n <= 4:
        return struct.pack("<HH", kind, n) + data + b"\0" * (4 - n)
    return struct.pack("<II", kind, n) + data + b"\0" * (-n % 8)


def _mat_head(name: str, cls: int, dims: tuple[int, ...]) -> bytes:
    """Array flags, dimensions and name of a matrix element."""
    return (_mat_element(_MI_UINT32, struct.pack("<II", cls, 0))
            + _mat_element(_MI_INT32, struct.pack(f"<{len(dims)}i", *dims))
            + _mat_element(_MI_INT8, name.encode("ascii")))


def _mat_char(text: str, name: str = "") -> bytes:
    """A char row vector (an element of a cell array or a struct's field)."""
    body = _mat_head(name, _MX_CHAR, (1, len(text)) if text else (0, 0)) \
        + _mat_element(_MI_UTF8, text.encode("utf-8"))
    return struct.pack("<II", _MI_MATRIX, len(body)) + body


def _mat_column(f, name: str, column, n: int) -> None:
    """The first ``n`` values of ``column`` as a double column vector ``name``,
    written a block at a time."""
    head = _mat_head(name, _MX_DOUBLE, (n, 1))
    f.write(struct.pack("<II", _MI_MATRIX, len(head) + 8 + 8 * n) + head)
    f.write(struct.pack("<II", _MI_DOUBLE, 8 * n))
    for block in _blocks(column, n):
        f.write(np.ascontiguousarray(block, dtype="<f8").tobytes())


def _mat_status(f, statuses, n: int) -> None:
    """The horizons' statuses as the cell array ``status`` (n x 1) of strings."""
    cells: dict[str, bytes] = {}
    size = 0
    for block in _blocks(statuses, n):
        for s in block.tolist():
            if s not in cells:
                cells[s] = _mat_char(s)
            size += len(cells[s])
    head = _mat_head("status", _MX_CELL, (n, 1))
    f.write(struct.pack("<II", _MI_MATRIX, len(head) + size) + head)
    for block in _blocks(statuses, n):
        f.write(b"".join(cells[s] for s in block.tolist()))


def _mat_struct_of_columns(f, name: str, fields: list[str], columns: list, n: int) -> None:
    """A 1 x 1 struct ``name`` whose fields are double column vectors of ``n`` values."""
    width = 64
    names = b"".join(fname.encode("ascii")[:width - 1].ljust(width, b"\0") for fname in fields)
    head = _mat_head(name, _MX_STRUCT, (1, 1)) + _mat_element(
        _MI_INT32, struct.pack("<i", width)) + _mat_element(_MI_INT8, names)
    one = len(_mat_head("", _MX_DOUBLE, (n, 1))) + 8 + 8 * n + 8
    f.write(struct.pack("<II", _MI_MATRIX, len(head) + one * len(fields)) + head)
    for column in columns:
        _mat_column(f, "", column, n)


def _write_mat(f, steps: Mapping[str, Any], horizons: Mapping[str, Any],
               outputs: Mapping[str, Any], recorder: Recorder,
               units: Mapping[str, str]) -> None:
    """run.mat (see the module docstring) into the binary file ``f``: the small
    variables by ``scipy.io.savemat``, the columns after them a block at a time."""
    from scipy.io import savemat

    small: dict[str, Any] = {"units": {c: units.get(c, UNITS[c])
                                       for c in (*STEP_COLUMNS, *HORIZON_COLUMNS)}}
    names = list(recorder.output_units)
    fields = _unique([mat_name(n) for n in names])
    if outputs:
        small["output_names"] = np.array(names, dtype=object).reshape(-1, 1)
        small["output_units"] = {m: recorder.output_units[n] for m, n in zip(fields, names)}
    savemat(f, small, format="5", oned_as="column", long_field_names=True)
    n = recorder.k
    for c in STEP_COLUMNS:
        _mat_column(f, c, steps[c], n)
    for c in HORIZON_COLUMNS:
        if c == "status":
            _mat_status(f, horizons[c], recorder.h)
        else:
            _mat_column(f, c, horizons[c], recorder.h)
    if outputs:
        _mat_struct_of_columns(f, "outputs", fields, [outputs[n] for n in names], n)


def _unique(fields: list[str]) -> list[str]:
    """``fields`` cut to MATLAB's 63 characters, a later one equal to an earlier
    one (``a.b`` and ``a_b``) numbered: ``a_b_2``."""
    out: list[str] = []
    for base in fields:
        name, n = base[:63], 1
        while name in out:
            n += 1
            name = f"{base[:63 - len(str(n)) - 1]}_{n}"
        out.append(name)
    return out


# ------------------------------------------------------------------ run.json and the folder
def write_meta(out_dir: str | Path, meta: Mapping[str, Any], *, indent: int | None = 2) -> Path:
    """Write ``meta`` as the run.json of the existing folder ``out_dir`` (also
    for a run that failed before its folder was complete) and return
    its path. Strict JSON: a value that is not available (NaN, inf) is null.
    ``indent`` None writes it on one line (json's C encoder: several times
    faster than an indented one, for the marker every run writes first)."""
    path = Path(out_dir) / "run.json"
    text = json.dumps(_strict(dict(meta)), indent=indent, default=_json_default,
                      allow_nan=False)
    write_whole(path, lambda f: f.write(text + "\n"), text=True)
    return path


class RunFolderError(UserError):
    """A file of a run folder could not be written (a full disk, a read-only
    folder, ...): the message names the file and the cause."""

    exit_code = 5

    def __init__(self, path: Path, exc: OSError):
        self.path, self.errno = Path(path), exc.errno
        cause = exc.strerror or str(exc)
        if exc.errno == errno.ENOSPC:
            cause += " (the disk is full)"
        super().__init__(f"cannot write {str(self.path)!r}: {cause}")


def start_run_folder(out_dir: str | Path, meta: Mapping[str, Any]) -> Path:
    """Mark ``out_dir`` as the folder of a run that has started: remove the data
    files and figures of an earlier run there (and a spool left by a killed
    one) and write a run.json whose status is "running" (``meta`` with that
    status). The end of the run replaces it; a folder still marked so was left
    by a run that was killed, and :func:`load_run` refuses it. The marker is
    written on one line (it is replaced at the end of every run). Raises
    :class:`RunFolderError`."""
    out = Path(out_dir)
    _make_folder(out)
    for name in (*RESULT_FILES, *FIGURE_FILES):
        _guarded(out / name, lambda p: p.unlink(missing_ok=True))
    for part in out.glob(".*.part"):  # left by a run killed while writing
        _guarded(part, lambda p: p.unlink(missing_ok=True))
    if (out / SPOOL).is_dir():
        shutil.rmtree(out / SPOOL, ignore_errors=True)
    return write_meta(out, {**meta, "status": RUNNING}, indent=None)


def _make_folder(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunFolderError(out, exc) from None


def _guarded(path: Path, action) -> None:
    """``action(path)``, an OSError raised as RunFolderError."""
    try:
        action(path)
    except OSError as exc:
        raise RunFolderError(path, exc) from None


def write_whole(path: Path, write, text: bool = False) -> None:
    """Write ``path`` whole or not at all: ``write(f)`` fills a temporary file
    next to it (``.NAME.part``), which then replaces ``path`` in one rename. A
    reader never sees a file cut off mid-row, whatever stops the writing (a
    full disk, a signal, a killed process)."""
    tmp = path.with_name(f".{path.name}.part")
    try:
        try:
            with (open(tmp, "w", encoding="utf-8", newline="\n") if text else open(tmp, "wb")) as f:
                write(f)
            os.replace(tmp, path)
        except BaseException:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
            raise
    except OSError as exc:
        raise RunFolderError(path, exc) from None


def _strict(o: Any) -> Any:
    """``o`` with every non-finite float replaced by None (JSON null)."""
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _strict(v) for k, v in o.items()}
    if isinstance(o, np.ndarray):
        o = o.tolist()
    if isinstance(o, (list, tuple)):
        return [_strict(v) for v in o]
    return o


def _json_default(o: Any):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


# ------------------------------------------------------------------ reading a run folder
@dataclass
class RunData:
    """A run folder read back: ``steps`` and ``horizons`` as dicts of column
    arrays (horizons' ``status`` as strings), ``detail`` the npz arrays, ``meta``
    the run.json dict. The columns of a long run are memory-mapped from a
    temporary copy of its numbers, and the detail arrays are read from the npz
    on first use."""

    path: Path
    steps: Mapping[str, np.ndarray]
    horizons: Mapping[str, np.ndarray]
    detail: Mapping[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    outputs: Mapping[str, np.ndarray] = field(default_factory=dict)
    """outputs.csv's columns (``time`` and the recorded FMU variables; {} when
    the run recorded none)."""

    @property
    def summary(self) -> dict[str, Any]:
        return self.meta.get("summary", {})

    def release(self) -> None:
        """Give back the pages of the memory-mapped columns read so far (they are
        read again from the file when next used): a long run drawn figure by
        figure holds one figure's columns at a time."""
        tables = (self.steps, self.horizons, self.outputs,
                  getattr(self.detail, "_cache", self.detail))
        for table in tables:
            for a in table.values():
                release(a)


def release(a) -> None:
    """Drop the resident pages of the memory map under the array ``a`` (none: nothing)."""
    import mmap

    m = getattr(a, "_mmap", None)
    if m is not None and hasattr(m, "madvise") and hasattr(mmap, "MADV_DONTNEED"):
        try:
            m.madvise(mmap.MADV_DONTNEED)
        except (OSError, ValueError):
            pass


#: Errors that say a file of a run folder is damaged.
_DAMAGED = (OSError, ValueError, IndexError, KeyError, TypeError, EOFError,
            zipfile.BadZipFile, UnicodeDecodeError)


def load_run(path: str | Path) -> RunData:
    """Read the run folder ``path`` written by a run; a folder whose run never
    finished writing it raises UserError."""
    p = Path(path)
    if not p.is_dir():
        raise UserError(f"{str(p)!r} is not a run folder: "
                        + ("it does not exist" if not p.exists() else "it is not a folder"))
    meta = _read_meta(p)
    if meta.get("status") == RUNNING:
        raise UserError(f"{str(p)!r} holds an incomplete run: run.json still says status "
                        f"'running' (the run was killed, or is still going)")
    if meta.get("incomplete"):
        raise UserError(f"{str(p)!r} holds an incomplete run folder (status "
                        f"{meta.get('status')}: {meta.get('message')})")
    from_mat = not (p / "steps.csv").is_file() and (p / "run.mat").is_file()
    if not from_mat and not (p / "steps.csv").is_file():
        raise UserError(f"{str(p)!r} is not a run folder (no steps.csv or run.mat)")
    try:
        if from_mat:
            steps, horizons, outputs = _read_mat(p / "run.mat")
        else:
            steps = _columns_of(_read_numeric_csv(p / "steps.csv"), STEP_COLUMNS, "steps.csv")
            horizons: dict[str, np.ndarray] = {c: np.empty(0) for c in HORIZON_COLUMNS}
            horizons["status"] = np.empty(0, dtype=str)
            if (p / "horizons.csv").is_file():
                horizons = _columns_of(_read_horizons(p / "horizons.csv",
                                                      meta.get(STATUS_LEGEND)),
                                       HORIZON_COLUMNS, "horizons.csv")
            outputs = _read_numeric_csv(p / "outputs.csv") if (p / "outputs.csv").is_file() \
                else {}
        detail: Mapping[str, np.ndarray] = {}
        if (p / "horizons_detail.npz").is_file():
            detail = _Npz(p / "horizons_detail.npz")
    except _DAMAGED as exc:
        raise UserError(f"cannot read the run folder {str(p)!r}: a file is damaged ({exc})") \
            from None
    summary = meta.get("summary")
    if isinstance(summary, dict):  # null = not available: NaN again for arithmetic
        meta["summary"] = {k: math.nan if v is None else v for k, v in summary.items()}
    return RunData(p, steps, horizons, detail, meta, outputs)


def _columns_of(table: dict[str, np.ndarray], names, what: str) -> dict[str, np.ndarray]:
    """``table`` with every column of ``names``: its first one must be there (else
    the file is damaged); the others a folder written before they existed lacks
    are NaN ("" for a status)."""
    if names[0] not in table:
        raise ValueError(f"{what} has no column {names[0]!r} (its header: "
                         f"{', '.join(map(str, table)) or 'none'})")
    n = len(table[names[0]])
    for c in names:
        if c not in table:
            table[c] = np.full(n, "", dtype=str) if c == "status" else np.full(n, np.nan)
    return table


def _read_meta(p: Path) -> dict[str, Any]:
    """run.json of the folder ``p`` ({} when there is none)."""
    if not (p / "run.json").is_file():
        return {}
    try:
        meta = json.loads((p / "run.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise UserError(f"cannot read {str(p / 'run.json')!r}: {exc}") from None
    if not isinstance(meta, dict):
        raise UserError(f"{str(p / 'run.json')!r} is not a run.json (not a JSON object)")
    return meta


def _count_lines(path: Path) -> int:
    n = 0
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            n += chunk.count(b"\n")
    return n


def _numbers(lines, width: int) -> np.ndarray:
    """Rows of comma-separated numbers (``lines``: an iterable of text lines)."""
    data = np.loadtxt(lines, delimiter=",", ndmin=2, dtype=float)
    if data.size and data.shape[1] != width:
        raise ValueError(f"rows of {data.shape[1]} values under a header of {width} names")
    return data


def _read_numeric_csv(path: Path) -> dict[str, np.ndarray]:
    """The columns of a CSV file of numbers with one header line: in memory for
    a short file; for one longer than :data:`STEP_ROWS` rows memory-mapped from a
    temporary file filled a block of rows at a time."""
    rows = _count_lines(path) - 1
    with open(path, encoding="utf-8") as f:
        names = next(csv.reader([f.readline().strip()]), [])
        if rows <= STEP_ROWS:
            body = f.read()
            data = _numbers(body.splitlines(), len(names)) if body.strip() else \
                np.empty((0, len(names)))
            return {n: data[:, i].copy() for i, n in enumerate(names)}
        return _mapped_columns(f, names, rows)


def _mapped_columns(f, names: list[str], rows: int) -> dict[str, np.ndarray]:
    """The ``rows`` rows of numbers that follow in the text file ``f``, column by
    column, memory-mapped from an unnamed temporary file."""
    tmp = tempfile.TemporaryFile()
    try:
        tmp.truncate(8 * rows * len(names))
        whole = FileArray(tmp.fileno(), None, 0, (len(names) * rows,))
        at = 0
        while True:
            lines = [line for line in itertools.islice(f, STEP_ROWS) if line.strip()]
            if not lines:
                break
            data = _numbers(lines, len(names))
            if at + len(data) > rows:
                raise ValueError("more rows than lines")
            for i in range(len(names)):
                whole.write(i * rows + at, data[:, i])
            at += len(data)
        mm = np.memmap(tmp, dtype=np.float64, mode="r", shape=(len(names), rows))
    finally:
        tmp.close()
    return {n: mm[i, :at] for i, n in enumerate(names)}


class _Npz(Mapping):
    """The arrays of a run's horizons_detail.npz, each read when first asked for
    (a large one into an unnamed temporary file, memory-mapped)."""

    def __init__(self, path: Path):
        self.path = path
        with zipfile.ZipFile(path) as z:
            self._members = {n[:-4]: z.getinfo(n) for n in z.namelist() if n.endswith(".npy")}
        self._cache: dict[str, np.ndarray] = {}

    def __iter__(self):
        return iter(self._members)

    def __len__(self) -> int:
        return len(self._members)

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._cache:
            if name not in self._members:
                raise KeyError(name)
            self._cache[name] = self._load(name)
        return self._cache[name]

    def _load(self, name: str) -> np.ndarray:
        try:
            with zipfile.ZipFile(self.path) as z, z.open(self._members[name]) as member:
                if self._members[name].file_size <= 8 * STEP_ROWS * 64:
                    return np.load(io.BytesIO(member.read()))
                fmt = np.lib.format
                version = fmt.read_magic(member)
                read = fmt.read_array_header_1_0 if version == (1, 0) else \
                    fmt.read_array_header_2_0
                shape, fortran, dtype = read(member)
                tmp = tempfile.TemporaryFile()
                try:
                    shutil.copyfileobj(member, tmp, 1 << 20)
                    tmp.flush()
                    return np.memmap(tmp, dtype=dtype, mode="r", shape=shape,
                                     order="F" if fortran else "C")
                finally:
                    tmp.close()
        except _DAMAGED as exc:
            raise UserError(f"cannot read {str(self.path)!r}: the file is damaged ({exc})") \
                from None

    def __reduce__(self):
        return (_Npz, (self.path,))


def _read_mat(path: Path) -> tuple[dict, dict, dict]:
    """The steps, horizon and output columns of run.mat (as :func:`_write_mat` writes
    them), the same arrays as the CSV files give."""
    from scipy.io import loadmat

    mat = loadmat(path, simplify_cells=True)

    def column(v, dtype=float) -> np.ndarray:
        return np.asarray([v] if isinstance(v, str) else v, dtype=dtype).reshape(-1)

    steps = {c: column(mat[c]) for c in STEP_COLUMNS}
    horizons = {c: column(mat[c], str if c == "status" else float) for c in HORIZON_COLUMNS}
    outputs = {}
    if "output_names" in mat:
        names = list(column(mat["output_names"], str))
        fields = _unique([mat_name(n) for n in names])
        outputs = {"time": steps["time"]}   # outputs.csv's first column
        outputs.update((n, column(mat["outputs"][f])) for n, f in zip(names, fields))
    return steps, horizons, outputs


def _read_horizons(path: Path, legend: Mapping[str, str] | None = None) -> dict[str, np.ndarray]:
    """horizons.csv's columns, the status as its name again: a code through
    ``legend`` (run.json's; :func:`status_codes` when absent), a name (a folder
    written before the status was a code) as it is."""
    if legend is None:
        legend = {str(code): name for name, code in status_codes().items()}
    try:
        out = _read_numeric_csv(path)
    except ValueError:   # a status written as its name (a folder written before the code)
        with open(path, encoding="ascii") as f:
            names = f.readline().strip().split(",")
            return _read_horizon_cells(names, f.read(), legend)
    if "status" in out:
        out["status"] = np.array([legend.get(str(int(v)) if math.isfinite(v) else "nan",
                                             str(v)) for v in out["status"].tolist()], dtype=str)
    return out


def _read_horizon_cells(names: list[str], body: str, legend: Mapping[str, str]) -> dict:
    rows = [line.split(",") for line in body.splitlines() if line.strip()]
    out = {}
    for i, n in enumerate(names):
        col = [r[i] for r in rows]
        out[n] = np.array([legend.get(v, v) for v in col], dtype=str) if n == "status" \
            else np.array(col, dtype=float)
    return out
