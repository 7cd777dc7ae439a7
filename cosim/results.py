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
    ``output_units`` (a struct of their units). Written by
    ``scipy.io.savemat`` (MAT version 5).
"""

from __future__ import annotations

import csv
import errno
import functools
import json
import math
import os
import platform
import re
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import UserError
from .signals import HORIZON_COLUMNS, STEP_COLUMNS, STEP_DTYPE, UNITS

__all__ = [
    "STEP_COLUMNS",
    "HORIZON_COLUMNS",
    "FIGURE_FILES",
    "Recorder",
    "RunData",
    "write_run",
    "write_meta",
    "start_run_folder",
    "RunFolderError",
    "RESULT_FILES",
    "load_run",
    "package_versions",
]

#: The figures :mod:`cosim.plots` draws into a run folder (removed by
#: :func:`write_run`, so a folder never shows figures of an earlier run).
FIGURE_FILES = (
    "fig2_trajectories.png", "fig3_grad_norm.png", "fig4_realised_vs_optimised.png",
    "fig5_accelerations.png", "fig6_eigenvalues.png", "fig7_multipliers_controls.png",
)

#: The data files :func:`write_run` writes besides run.json, in the order written.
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


def status_codes(statuses=()) -> dict[str, int]:
    """The code horizons.csv gives each horizon status: its position in the
    solver registry's :data:`fpt_controller.STATUSES`; a status a solver of one's
    own returns besides those (among ``statuses``) takes the next free code."""
    from fpt_controller import STATUSES

    names = list(STATUSES) + [s for s in dict.fromkeys(statuses) if s not in STATUSES]
    return {name: code for code, name in enumerate(names)}



class Recorder:
    """Preallocated arrays for every per-step and per-horizon signal of one run.

    The master writes step ``k`` with :meth:`step` and horizon ``h`` with
    :meth:`horizon`; only the rows written so far are exported.
    """

    def __init__(self, n_steps: int, n_horizons: int, G: int, history_length: int):
        self.n_steps = n_steps
        self.n_horizons = n_horizons
        self.G = G
        self.steps = np.full(n_steps, np.nan, dtype=STEP_DTYPE)
        self.h_scalars = np.full((n_horizons, 4), np.nan)  # t_start, iterations, solve_time, psi
        self.h_status = [""] * n_horizons
        self.n_grad = np.zeros(n_horizons, dtype=int)
        self.residuals = np.full((n_horizons, G - 2), np.nan)
        self.u = np.full((n_horizons, G - 2), np.nan)
        self.lambda_ = np.full((n_horizons, G - 2), np.nan)
        self.x_plan = np.full((n_horizons, G), np.nan)
        self.grad_norm = np.full((n_horizons, history_length), np.nan)
        # eigenvalue histories only when the solver reports them (they are large)
        self._eig_shape = (n_horizons, history_length)
        self.eig_min: np.ndarray | None = None
        self.eig_max: np.ndarray | None = None
        self.k = 0  # steps recorded
        self.h = 0  # horizons recorded
        # recorded FMU variables (output.variables): row k at t_k, as the step's x
        self.output_units: dict[str, str] = {}
        self.outputs = np.full((n_steps + 1, 0), np.nan)

    def record_outputs(self, units: Mapping[str, str]) -> None:
        """Keep a column per recorded FMU variable (name -> unit), each row
        filled by the master: row ``k`` holds the values at ``t_k``."""
        self.output_units = dict(units)
        self.outputs = np.full((self.n_steps + 1, len(units)), np.nan)

    def step(self, row: tuple) -> None:
        """Record the next step: ``row`` holds the values of the fields of
        :data:`~cosim.signals.STEP_DTYPE`, in order (a plain tuple: the fastest
        way to fill a structured row)."""
        self.steps[self.k] = row
        self.k += 1

    def horizon(self, t_start: float, result: Any, solve_time: float) -> None:
        """Record the next horizon from a ``fpt_controller.HorizonResult``.

        Only copies (this runs once per re-plan inside the controller's time);
        the derived columns of horizons.csv are computed on export.
        """
        h = self.h
        gn = result.grad_norm
        n = min(len(gn), self.grad_norm.shape[1])
        self.grad_norm[h, :n] = gn[:n]
        self.n_grad[h] = n
        if result.eig_min is not None:
            if self.eig_min is None:
                self.eig_min = np.full(self._eig_shape, np.nan)
            e = result.eig_min[: self._eig_shape[1]]
            self.eig_min[h, : len(e)] = e
        if result.eig_max is not None:
            if self.eig_max is None:
                self.eig_max = np.full(self._eig_shape, np.nan)
            e = result.eig_max[: self._eig_shape[1]]
            self.eig_max[h, : len(e)] = e
        self.u[h] = result.u
        self.lambda_[h] = result.lambda_
        self.x_plan[h] = result.x
        self.residuals[h] = result.residuals
        self.h_scalars[h] = (t_start, result.iterations, solve_time, result.psi)
        self.h_status[h] = result.status
        self.h += 1

    # --- views of what was recorded ------------------------------------------

    def step_columns(self) -> dict[str, np.ndarray]:
        return {c: self.steps[c][: self.k] for c in STEP_COLUMNS}

    def output_columns(self) -> dict[str, np.ndarray]:
        """``time`` and one column per recorded FMU variable ({} when none)."""
        if not self.output_units:
            return {}
        cols = {"time": self.steps["time"][: self.k]}
        cols.update((n, self.outputs[: self.k, i]) for i, n in enumerate(self.output_units))
        return cols

    def horizon_columns(self) -> dict[str, np.ndarray]:
        h = self.h
        sc = self.h_scalars[:h]
        gn = self.grad_norm[:h]
        last = np.maximum(self.n_grad[:h] - 1, 0)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            eig_lo = np.nanmin(self.eig_min[:h], axis=1) if h and self.eig_min is not None \
                else np.full(h, np.nan)
            eig_hi = np.nanmax(self.eig_max[:h], axis=1) if h and self.eig_max is not None \
                else np.full(h, np.nan)
        cols = {
            "index": np.arange(h, dtype=float), "t_start": sc[:, 0],
            "status": np.array(self.h_status[:h], dtype=str), "iterations": sc[:, 1],
            "grad_norm_first": gn[:, 0] if h else np.empty(0),
            "grad_norm_last": gn[np.arange(h), last] if h else np.empty(0),
            "residual_max": _rowmax(self.residuals[:h]), "eig_min": eig_lo, "eig_max": eig_hi,
            "solve_time": sc[:, 2], "psi": sc[:, 3],
            "lambda_max_abs": _rowmax(self.lambda_[:h]), "u_max_abs": _rowmax(self.u[:h]),
        }
        return {c: cols[c] for c in HORIZON_COLUMNS}

    def detail(self) -> dict[str, np.ndarray]:
        h = self.h
        def eig(a):
            return a[:h] if a is not None else np.full((h, self._eig_shape[1]), np.nan)
        return {"u": self.u[:h], "lambda_": self.lambda_[:h], "x_plan": self.x_plan[:h],
                "grad_norm": self.grad_norm[:h], "eig_min": eig(self.eig_min),
                "eig_max": eig(self.eig_max), "residuals": self.residuals[:h]}


def _rowmax(a: np.ndarray) -> np.ndarray:
    return np.max(np.abs(a), axis=1) if a.size else np.full(a.shape[0], np.nan)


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


def write_run(out_dir: str | Path, recorder: Recorder, meta: Mapping[str, Any],
              scenario_toml: str | None = None, fmt: str = "csv", *, keep=None) -> Path:
    """Write the run folder (see the module docstring) and return its path.

    ``meta`` becomes run.json; it should hold the keys ``scenario``, ``status``,
    ``message``, ``fmu``, ``versions`` and ``summary``. ``fmt`` is
    ``output.format``: "mat" writes run.mat in place of the CSV files, "both"
    writes it besides them. ``keep`` (names of
    :data:`RESULT_FILES`; None for all) writes only those data files (a sweep
    that needs no more than each run's summary saves the time of the others);
    run.json, which marks the folder complete, is always written.
    """
    out = Path(out_dir)
    _make_folder(out)
    for name in FIGURE_FILES:
        _guarded(out / name, lambda p: p.unlink(missing_ok=True))
    keep = RESULT_FILES if keep is None else tuple(keep)
    if fmt == "mat":
        keep = tuple(name for name in keep if name not in CSV_FILES)
        for name in CSV_FILES:
            _guarded(out / name, lambda p: p.unlink(missing_ok=True))
    steps = recorder.step_columns()
    hz = recorder.horizon_columns()
    if "steps.csv" in keep:
        _replace(out / "steps.csv", lambda f: _write_columns(f, steps), text=True)
    codes = status_codes(hz["status"][:recorder.h].tolist())
    meta = {**meta, STATUS_LEGEND: {str(code): name for name, code in codes.items()}}
    if "horizons.csv" in keep:
        _replace(out / "horizons.csv", lambda f: _write_horizons(f, recorder.h, hz, codes),
                 text=True)
    if "horizons_detail.npz" in keep:
        detail = recorder.detail()
        _replace(out / "horizons_detail.npz", lambda f: np.savez_compressed(f, **detail))
    if scenario_toml is not None and "scenario.toml" in keep:
        _replace(out / "scenario.toml", lambda f: f.write(scenario_toml), text=True)
    outputs = recorder.output_columns()
    if outputs and "outputs.csv" in keep:
        _replace(out / "outputs.csv", lambda f: _write_columns(f, outputs), text=True)
    else:
        _guarded(out / "outputs.csv", lambda p: p.unlink(missing_ok=True))
    if fmt in MAT_FORMATS and "run.mat" in keep:
        _replace(out / "run.mat", lambda f: _write_mat(f, steps, hz, outputs, recorder,
                                                        meta.get("units") or {}))
    else:
        _guarded(out / "run.mat", lambda p: p.unlink(missing_ok=True))
    write_meta(out, meta)
    return out


def _write_horizons(f, n: int, hz: Mapping[str, np.ndarray], codes: Mapping[str, int]) -> None:
    """The first ``n`` rows of the horizon columns ``hz`` as horizons.csv: the
    status as its code in ``codes``, ``index`` and ``iterations`` as integers
    ("nan" when not finite), the others as ``repr`` of the float (formatted column
    by column)."""
    cells = []
    for c in HORIZON_COLUMNS:
        if c == "status":
            cells.append([str(codes[v]) for v in hz[c][:n].tolist()])
        elif c in ("index", "iterations"):
            cells.append([str(int(v)) if math.isfinite(v) else "nan"
                          for v in np.asarray(hz[c][:n], dtype=float).tolist()])
        else:
            cells.append([repr(v) for v in np.asarray(hz[c][:n], dtype=float).tolist()])
    f.write(",".join(HORIZON_COLUMNS) + "\n")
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
    flat = table.ravel().tolist()
    row = ",".join(["%.17g"] * width) + "\n"
    for start in range(0, n, _CSV_BLOCK):
        stop = min(n, start + _CSV_BLOCK)
        f.write((row * (stop - start)) % tuple(flat[start * width:stop * width]))


def mat_name(name: str) -> str:
    """``name`` as a MATLAB field name: letters, digits and ``_``, starting with
    a letter (``pos[2]`` -> ``pos_2_``, ``der(z)`` -> ``der_z_``)."""
    out = re.sub(r"\W", "_", name, flags=re.ASCII)
    return out if out[:1].isalpha() else "v" + out


def _write_mat(f, steps: Mapping[str, np.ndarray], horizons: Mapping[str, np.ndarray],
               outputs: Mapping[str, np.ndarray], recorder: Recorder,
               units: Mapping[str, str]) -> None:
    """run.mat (see the module docstring) into the binary file ``f``."""
    from scipy.io import savemat

    data: dict[str, Any] = {c: np.asarray(steps[c], dtype=float).reshape(-1, 1)
                            for c in STEP_COLUMNS}
    for c in HORIZON_COLUMNS:
        v = horizons[c]
        data[c] = np.array(list(v), dtype=object).reshape(-1, 1) if c == "status" else \
            np.asarray(v, dtype=float).reshape(-1, 1)
    data["units"] = {c: units.get(c, UNITS[c]) for c in (*STEP_COLUMNS, *HORIZON_COLUMNS)}
    if outputs:
        names = list(recorder.output_units)
        fields = _unique([mat_name(n) for n in names])
        data["outputs"] = {m: outputs[n].reshape(-1, 1) for m, n in zip(fields, names)}
        data["output_names"] = np.array(names, dtype=object).reshape(-1, 1)
        data["output_units"] = {m: recorder.output_units[n] for m, n in zip(fields, names)}
    savemat(f, data, format="5", oned_as="column", long_field_names=True)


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


def write_meta(out_dir: str | Path, meta: Mapping[str, Any], *, indent: int | None = 2) -> Path:
    """Write ``meta`` as the run.json of the existing folder ``out_dir`` (also
    for a run that failed before :func:`write_run` could be called) and return
    its path. Strict JSON: a value that is not available (NaN, inf) is null.
    ``indent`` None writes it on one line (json's C encoder: several times
    faster than an indented one, for the marker every run writes first)."""
    path = Path(out_dir) / "run.json"
    text = json.dumps(_strict(dict(meta)), indent=indent, default=_json_default,
                      allow_nan=False)
    _replace(path, lambda f: f.write(text + "\n"), text=True)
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
    files and figures of an earlier run there and write a run.json whose status
    is "running" (``meta`` with that status). :func:`write_run` replaces it when
    the run ends; a folder still marked so was left by a run that was killed,
    and :func:`load_run` refuses it. The marker is written on one line (it is
    replaced at the end of every run). Raises :class:`RunFolderError`."""
    out = Path(out_dir)
    _make_folder(out)
    for name in (*RESULT_FILES, *FIGURE_FILES):
        _guarded(out / name, lambda p: p.unlink(missing_ok=True))
    for part in out.glob(".*.part"):  # left by a run killed while writing
        _guarded(part, lambda p: p.unlink(missing_ok=True))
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


def _replace(path: Path, write, text: bool = False) -> None:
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


@dataclass
class RunData:
    """A run folder read back: ``steps`` and ``horizons`` as dicts of column
    arrays (horizons' ``status`` as strings), ``detail`` the npz arrays, ``meta``
    the run.json dict."""

    path: Path
    steps: dict[str, np.ndarray]
    horizons: dict[str, np.ndarray]
    detail: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, np.ndarray] = field(default_factory=dict)
    """outputs.csv's columns (``time`` and the recorded FMU variables; {} when
    the run recorded none)."""

    @property
    def summary(self) -> dict[str, Any]:
        return self.meta.get("summary", {})


def load_run(path: str | Path) -> RunData:
    """Read the run folder ``path`` written by :func:`write_run`; a folder
    whose run never finished writing it raises UserError."""
    p = Path(path)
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
            steps = _read_numeric_csv(p / "steps.csv")
            horizons: dict[str, np.ndarray] = {c: np.empty(0) for c in HORIZON_COLUMNS}
            if (p / "horizons.csv").is_file():
                horizons = _read_horizons(p / "horizons.csv", meta.get(STATUS_LEGEND))
            outputs = _read_numeric_csv(p / "outputs.csv") if (p / "outputs.csv").is_file() \
                else {}
        detail = {}
        if (p / "horizons_detail.npz").is_file():
            with np.load(p / "horizons_detail.npz") as z:
                detail = {k: z[k] for k in z.files}
    except (OSError, ValueError, IndexError, KeyError, TypeError, EOFError,
            zipfile.BadZipFile) as exc:
        raise UserError(f"cannot read the run folder {str(p)!r}: a file is damaged ({exc})") \
            from None
    summary = meta.get("summary")
    if isinstance(summary, dict):  # null = not available: NaN again for arithmetic
        meta["summary"] = {k: math.nan if v is None else v for k, v in summary.items()}
    return RunData(p, steps, horizons, detail, meta, outputs)


def _read_meta(p: Path) -> dict[str, Any]:
    """run.json of the folder ``p`` ({} when there is none)."""
    if not (p / "run.json").is_file():
        return {}
    try:
        meta = json.loads((p / "run.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"cannot read {str(p / 'run.json')!r}: {exc}") from None
    if not isinstance(meta, dict):
        raise UserError(f"{str(p / 'run.json')!r} is not a run.json (not a JSON object)")
    return meta


def _read_numeric_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, encoding="utf-8") as f:
        names = next(csv.reader([f.readline().strip()]), [])
        body = f.read()
    if body.strip():
        data = np.loadtxt(body.splitlines(), delimiter=",", ndmin=2)
    else:
        data = np.empty((0, len(names)))
    return {n: data[:, i].copy() for i, n in enumerate(names)}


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
    with open(path, encoding="ascii") as f:
        names = f.readline().strip().split(",")
        rows = [line.rstrip("\n").split(",") for line in f if line.strip()]
    if legend is None:
        legend = {str(code): name for name, code in status_codes().items()}
    out = {}
    for i, n in enumerate(names):
        col = [r[i] for r in rows]
        out[n] = np.array([legend.get(v, v) for v in col], dtype=str) if n == "status" \
            else np.array(col, dtype=float)
    return out
