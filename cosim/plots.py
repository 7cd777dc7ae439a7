"""The paper's Figs 2-7 from a run folder, as PNG (the only importer of matplotlib).

===========================  ==========================================================
file                         content
===========================  ==========================================================
fig2_trajectories.png        nominal, optimised and realised position over time
fig3_grad_norm.png           ||grad Psi|| at the start and end of each horizon, and the
                             iteration history of the first and a median horizon
fig4_realised_vs_optimised   realised against optimised position and their difference
                             (the adaptivity-off picture of the paper's Fig. 4)
fig5_accelerations.png       desired, realised and deformed second derivatives
fig6_eigenvalues.png         min / max eigenvalue of J^T J per horizon
fig7_multipliers_controls    planned Lagrange multipliers and controls, applied force
===========================  ==========================================================
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from .errors import UserError
from .results import FIGURE_FILES, RunData, load_run
from .signals import SIGNALS, UNITS, plant_units

__all__ = ["plot_run", "plot_tradeoff", "plot_exact_comparison", "plot_robustness", "plot_sweep",
           "sweep_figure", "plot_identification", "run_figure", "FIGURES", "FigureProcess",
           "decimate", "thin_dots"]

FIGURES = FIGURE_FILES


def _label(name: str) -> str:
    """The legend label of a recorded signal (:data:`cosim.signals.SIGNALS`)."""
    return SIGNALS[name].label


def _units(run: RunData) -> dict[str, str]:
    """The unit of every recorded signal in the run's plant units: run.json's
    ``units`` (:func:`cosim.signals.plant_units` of the FMU's role units), the
    table's SI units where a folder has none."""
    units = run.meta.get("units")
    if not isinstance(units, dict):
        units = plant_units((run.meta.get("fmu") or {}).get("units"))
    return {**UNITS, **units}


def _no_data(ax, reason: str) -> None:
    """An axes without data: no frame or ticks, the reason in its place."""
    ax.set_axis_off()
    ax.text(0.5, 0.5, reason, ha="center", va="center", fontsize=10, wrap=True,
            transform=ax.transAxes)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _title(run: RunData) -> str:
    from fpt_controller import SOLVERS

    from .scenario import canonical

    sc = canonical(run.meta.get("scenario", {}))
    h, tr = sc.get("horizon", {}), sc.get("tracker", {})
    parts = []
    if h:
        solver = h.get("solver", "?")
        shown = getattr(SOLVERS.get(solver), "title_options", ())
        options = sc.get(solver, {})
        named = "".join(f", {_symbol(solver, o)} = {options[o]:g}" for o in shown
                        if options.get(o) is not None)
        parts.append(f"{solver}{named}, G = {h.get('G')}")
    if tr:
        parts.append("adaptivity " + ("on" if tr.get("adaptive", True) else "off"))
    status = run.meta.get("status")
    if status and status != "ok":
        parts.append(f"status {status}")
    return "; ".join(parts)


def _symbol(solver: str, option: str) -> str:
    """How a figure title names a solver option (its ``symbol`` metadata, else its name)."""
    from fpt_controller import OPTIONS

    meta = {f.name: f.metadata for f in dataclasses.fields(OPTIONS[solver])}
    return meta.get(option, {}).get("symbol", option)


class PlanTimes:
    """Grid times of every planned point: (n_horizons x n) times for u/lambda,
    computed a block of horizons at a time."""

    def __init__(self, t_start, dt: float, n: int):
        self.t_start, self.dt, self.n = t_start, dt, n
        self.shape = (len(t_start), n)

    def __getitem__(self, key) -> np.ndarray:
        return np.asarray(self.t_start[key], dtype=float)[:, None] \
            + self.dt * np.arange(self.n)[None, :]

    def __array__(self, dtype=None, copy=None):
        return self[0:self.shape[0]]


def _plan_times(run: RunData) -> tuple[PlanTimes, np.ndarray]:
    """Grid times of every planned point, and the planned u."""
    t_start = run.horizons["t_start"]
    dt = float(run.meta.get("scenario", {}).get("timing", {}).get("dt", 1e-3))
    u = run.detail.get("u", np.empty((0, 0)))
    n = u.shape[1] if u.ndim == 2 else 0
    return PlanTimes(t_start, dt, n), u


#: Resolution of the run figures (dots per inch).
DPI = 110
#: Fixed margins of the run figures, in inches (no layout pass measuring the text):
#: left, right, bottom, top (room for the figure's title and an axes title).
_MARGINS = (0.85, 0.2, 0.55, 0.65)


def _figure(size, rows=1, cols=1, *, sharex=False):
    """A figure of ``size`` inches drawn by Agg alone (no pyplot, no GUI backend),
    with fixed margins, and its axes as a flat list."""
    from matplotlib.figure import Figure

    w, h = size
    left, right, bottom, top = _MARGINS
    fig = Figure(figsize=size, dpi=DPI)
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False).ravel().tolist()
    fig.subplots_adjust(left=left / w, right=1.0 - right / w, bottom=bottom / h,
                        top=1.0 - top / h, hspace=0.5 / (h / rows), wspace=0.9 / (w / cols))
    return fig, axes


#: Pixel columns :func:`decimate` handles at a time (its memory is theirs, not the line's).
DECIMATE_COLUMNS = 64


class Difference:
    """``a - b`` of two columns, computed a slice at a time (a line of the
    figures that is the difference of two recorded signals)."""

    def __init__(self, a, b):
        self.a, self.b = a, b
        self.size = min(len(a), len(b))

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, key):
        return np.asarray(self.a[key], dtype=float) - np.asarray(self.b[key], dtype=float)


def decimate(t: np.ndarray, y, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` thinned to at most 4 points per pixel column of a line ``columns``
    pixels wide: in each of ``columns`` equal runs of samples the first, the
    smallest, the largest and the last, in time order, so every peak and the
    line's extent in each column stay exactly where the full line puts them. A
    series short enough to draw whole (at most 4 ``columns`` points) is returned
    as it is; NaN samples are never chosen as a minimum or maximum unless a whole
    run is NaN. ``y`` may be a :class:`Difference`; the runs are read
    :data:`DECIMATE_COLUMNS` pixel columns at a time."""
    n = y.size
    if columns < 1 or n <= 4 * columns:
        return t, (y if isinstance(y, np.ndarray) else np.asarray(y[0:n], dtype=float))
    edges = np.linspace(0, n, columns + 1).astype(np.intp)
    picks = [_picks(y, edges[c:c + DECIMATE_COLUMNS + 1])
             for c in range(0, columns, DECIMATE_COLUMNS)]
    keep = np.concatenate(picks)
    keep = keep[np.concatenate(([True], keep[1:] != keep[:-1]))]
    return np.asarray(t[keep]), np.asarray(y[keep], dtype=float)


def _picks(y, edges: np.ndarray) -> np.ndarray:
    """The first, smallest, largest and last sample of each run between ``edges``
    (indices into ``y``, in order)."""
    start = int(edges[0])
    ys = np.asarray(y[start:int(edges[-1])], dtype=float)
    lengths = np.diff(edges)
    # every run has the same length (or one more): index into a padded block
    width = int(lengths.max())
    idx = (edges[:-1, None] - start) + np.minimum(np.arange(width)[None, :],
                                                  lengths[:, None] - 1)
    block = ys[idx]
    lo = np.where(np.isnan(block), np.inf, block).argmin(axis=1)
    hi = np.where(np.isnan(block), -np.inf, block).argmax(axis=1)
    rows = np.arange(len(lengths))
    pick = np.stack([idx[rows, 0], idx[rows, lo], idx[rows, hi], edges[1:] - 1 - start],
                    axis=1)
    pick.sort(axis=1)
    return pick.ravel() + start


#: Dots :func:`thin_dots` handles at a time.
DOT_BLOCK = 65536


def thin_dots(x, y, columns: int, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` of a cloud of dots (arrays of one shape, read by blocks of
    rows) thinned to one dot per pixel of a ``columns`` x ``rows`` pixel box
    spanning their finite extent: the first dot in each pixel, in their order,
    so every pixel the cloud covers keeps a dot (a dot moves by less than a
    pixel). A cloud of at most 4 ``columns`` dots, or a box without pixels, is
    returned as it is; dots that are not finite (which draw nothing) are left
    out."""
    n = int(np.size(y))
    if columns < 1 or rows < 1 or n <= 4 * columns:
        return np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    box = [[math.inf, -math.inf], [math.inf, -math.inf]]   # the finite extent, a first pass
    for bx, by in _dot_blocks(x, y):
        for v, e in ((bx, box[0]), (by, box[1])):
            if v.size:
                e[0], e[1] = min(e[0], float(v.min())), max(e[1], float(v.max()))
    if not box[0][0] <= box[0][1]:
        return np.zeros(0), np.zeros(0)
    seen = np.zeros(columns * rows, dtype=bool)
    kept_x, kept_y = [np.zeros(0)], [np.zeros(0)]
    for bx, by in _dot_blocks(x, y):
        cell = _cells(bx, box[0], columns) * rows + _cells(by, box[1], rows)
        _, first = np.unique(cell, return_index=True)
        first = first[~seen[cell[first]]]
        first.sort()
        seen[cell[first]] = True
        kept_x.append(bx[first])
        kept_y.append(by[first])
    return np.concatenate(kept_x), np.concatenate(kept_y)


def _dot_blocks(x, y):
    """The finite dots of ``(x, y)``, flattened, :data:`DOT_BLOCK` dots at a time
    (whole rows of 2-D arrays)."""
    shape = np.shape(y)
    width = max(1, int(np.prod(shape[1:]))) if len(shape) > 1 else 1
    step = max(1, DOT_BLOCK // width)
    for i in range(0, shape[0] if shape else 0, step):
        bx = np.asarray(x[i:i + step], dtype=float).ravel()
        by = np.asarray(y[i:i + step], dtype=float).ravel()
        keep = np.isfinite(bx) & np.isfinite(by)
        yield bx[keep], by[keep]


def _cells(v: np.ndarray, extent: tuple[float, float], n: int) -> np.ndarray:
    lo, hi = extent
    span = hi - lo if hi > lo else 1.0
    return np.minimum(((v - lo) / span * n).astype(np.int64), n - 1)


def _dots(ax, x, y, *args, **kwargs):
    """``ax.plot`` of a cloud of dots (linear axes), thinned to the axes' pixels."""
    fig = ax.figure
    pos = ax.get_position()
    w = int(pos.width * fig.get_figwidth() * fig.dpi)
    h = int(pos.height * fig.get_figheight() * fig.dpi)
    return ax.plot(*thin_dots(x, y, w, h), *args, **kwargs)


def _line(ax, t, y, *args, **kwargs):
    """``ax.plot`` of a time series (``y`` an array or a :class:`Difference`),
    decimated to the axes' width in pixels."""
    from .results import release

    w = ax.get_position().width * ax.figure.get_figwidth() * ax.figure.dpi
    if not isinstance(y, Difference):
        y = np.asarray(y)
    lines = ax.plot(*decimate(np.asarray(t), y, int(w)), *args, **kwargs)
    for a in (t, y, getattr(y, "a", None), getattr(y, "b", None)):
        release(a)      # a long run's pages read for this line, given back
    return lines


def plot_run(run: str | Path | RunData, out_dir: str | Path | None = None, *,
             jobs: int = 1) -> list[Path]:
    """Draw Figs 2-7 of ``run`` (a run folder or :class:`RunData`) into ``out_dir``
    (default: the run folder) and return the PNG paths.

    ``jobs=2`` draws half of the figures in a forked process at the same time
    (where ``fork`` exists; a figure that process did not write is drawn here
    afterwards, so the outcome is the same either way)."""
    from .errors import output_folder

    if out_dir is not None:
        output_folder(out_dir, "the figures into")
    data = run if isinstance(run, RunData) else load_run(run)
    if not len(data.steps.get("time", ())):
        raise UserError(f"{str(data.path)!r} holds no recorded step (status "
                        f"{data.meta.get('status', 'unknown')}: {data.meta.get('message', '')}): "
                        "nothing to plot")
    out = Path(out_dir) if out_dir is not None else data.path
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot write the figures into {str(out)!r}: "
                        f"{exc.strerror or exc}") from None
    title = _title(data)
    paths = [out / name for name in FIGURES]
    todo = list(range(len(FIGURES)))
    child = None
    if jobs > 1:
        child, todo = _draw_forked(data, paths, title, _SPLIT)
    for i in todo:
        _save(_DRAW[i](data), paths[i], title, data)
    if child is not None:
        child.join()
        for i in _SPLIT:  # what the other process did not finish
            if child.exitcode != 0 or not paths[i].is_file():
                _save(_DRAW[i](data), paths[i], title, data)
    return paths


class FigureProcess:
    """A forked process that imports matplotlib (and loads its fonts) as soon as it
    starts, then draws a run's figures when :meth:`draw` hands it the run: a run
    started meanwhile hides that import. :meth:`start` gives None where ``fork``
    does not exist. Whatever goes wrong in the process, :meth:`draw` draws here
    instead, so it returns or raises as :func:`plot_run` does."""

    def __init__(self, context) -> None:
        self._conn, child = context.Pipe()
        # not a daemon: it forks a process of its own to draw half of the figures
        self._proc = context.Process(target=_figure_process, args=(child,))
        self._proc.start()
        child.close()

    @classmethod
    def start(cls) -> "FigureProcess | None":
        import multiprocessing

        if "fork" not in multiprocessing.get_all_start_methods():
            return None
        return cls(multiprocessing.get_context("fork"))

    def draw(self, data: RunData, out_dir: str | Path, *, jobs: int = 2) -> list[Path]:
        reply = None
        try:
            self._conn.send((data, str(out_dir), jobs))
            reply = self._conn.recv()
        except (OSError, EOFError, ValueError):
            pass
        finally:
            self.close()
        if isinstance(reply, list):
            return [Path(p) for p in reply]
        return plot_run(data, out_dir, jobs=jobs)

    def close(self, kill: bool = False) -> None:
        """End the process (without drawing, if it has not drawn); with ``kill``,
        at once, with the process it forked to draw (a signal stops the run)."""
        if self._conn.closed and not kill:
            return
        if not self._conn.closed:
            try:
                if not kill:
                    self._conn.send(None)
            except (OSError, ValueError):
                pass
            self._conn.close()
        if kill:
            _kill_group(self._proc.pid)
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()


def _kill_group(pid: int | None) -> None:
    """Kill the process group ``pid`` leads (a figure process and the process
    it forked)."""
    import os
    import signal

    if pid is None or not hasattr(os, "killpg"):
        return
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:
        pass


def _figure_process(conn) -> None:
    import os

    try:
        if hasattr(os, "setpgid"):
            os.setpgid(0, 0)   # its own group: killed with the process it forks
        from matplotlib.figure import Figure

        fig = Figure(figsize=(2, 2), dpi=DPI)   # fonts and the mathtext parser, loaded now
        ax = fig.subplots()
        ax.set_ylabel(r"$x^{opt} - x^N$ (m/s$^2$)")
        ax.semilogy([1.0, 2.0], [1e-3, 1.0])
        fig.canvas.draw()
        job = conn.recv()
        if job is not None:
            data, out, jobs = job
            conn.send([str(p) for p in plot_run(data, out, jobs=jobs)])
    except BaseException:  # the parent draws the figures itself, and reports its own error
        pass
    finally:
        os._exit(0)


#: The figures a second process draws (about half of the drawing time).
_SPLIT = (2, 3, 5)


def _draw_forked(data: RunData, paths: list[Path], title: str, which) -> tuple:
    """Start a forked process drawing the figures ``which``; ``(process, the
    rest)``, or ``(None, all)`` where processes cannot be forked."""
    import multiprocessing

    if "fork" not in multiprocessing.get_all_start_methods():
        return None, list(range(len(paths)))
    import matplotlib.figure  # noqa: F401 - imported once, before the fork
    from matplotlib.backends import backend_agg  # noqa: F401

    for i in which:
        paths[i].unlink(missing_ok=True)
    proc = multiprocessing.get_context("fork").Process(
        target=_draw_some, args=(data, [(i, paths[i]) for i in which], title), daemon=True)
    proc.start()
    return proc, [i for i in range(len(paths)) if i not in which]


def _draw_some(data: RunData, jobs, title: str) -> None:
    try:
        for i, path in jobs:
            _save(_DRAW[i](data), path, title, data)
    except BaseException:  # the parent draws what is missing, and reports its own error
        import os

        os._exit(1)


def _save(fig, path: Path, title: str, data: RunData | None = None) -> Path:
    """Save ``fig`` as ``path``, whole or not at all (written beside it, then renamed);
    the memory-mapped pages of ``data`` the figure read are given back."""
    import os

    fig.suptitle(title, fontsize=9)
    tmp = path.with_name(f".{path.name}.part")
    try:
        try:
            # zlib level 1: a third of the default level's time for files about 20 % larger
            fig.savefig(tmp, dpi=DPI, format="png", pil_kwargs={"compress_level": 1})
            os.replace(tmp, path)
        except BaseException:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
            raise
    except OSError as exc:
        raise UserError(f"cannot write the figure {str(path)!r}: {exc.strerror or exc}") \
            from None
    if data is not None:
        data.release()
    return path


def _write_figure(fig, path: Path, dpi: int) -> None:
    """``fig`` saved as ``path`` (its format from the name's suffix, PNG without
    one), the folders above it made; a UserError naming the cause otherwise."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=dpi, format=None if path.suffix else "png")
    except (OSError, ValueError) as exc:
        raise UserError(f"cannot write the figure {str(path)!r}: "
                        f"{getattr(exc, 'strerror', None) or exc}") from None


def _axes_title(ax, text: str) -> None:
    # at a fixed height: a title placed automatically measures every tick label first
    ax.set_title(text, fontsize=10, y=1.0, pad=6.0)


def _no_minor_ticks(*axes) -> None:
    """No minor ticks on the log axes of ``axes`` (each is a tick line and a label
    to lay out; the decades carry the reading)."""
    from matplotlib.ticker import NullLocator

    for ax in axes:
        ax.yaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_minor_formatter("")


def _legend(ax):
    # "best" tests its candidate places against every point drawn: cheap on decimated lines
    ax.legend(loc="best", fontsize=8)


def _fig2(data: RunData):
    """Fig. 2: trajectories."""
    st, units = data.steps, _units(data)
    t = st["time"]
    fig, (ax1, ax2) = _figure((8, 6), 2, 1, sharex=True)
    _line(ax1, t, st["x_nom"], "k--", lw=1.2, label=_label("x_nom"))
    _line(ax1, t, st["x_opt"], "b-", lw=1.0, label=_label("x_opt"))
    _line(ax1, t, st["x"], "r:", lw=1.2, label=_label("x"))
    ax1.set_ylabel(f"position ({units['x']})")
    _legend(ax1)
    _axes_title(ax1, "Fig. 2/3: nominal, optimised and realised trajectories")
    _line(ax2, t, Difference(st["x_opt"], st["x_nom"]), "b-", lw=1.0, label="$x^{opt} - x^N$")
    _line(ax2, t, Difference(st["x"], st["x_opt"]), "r-", lw=1.0, label="$x - x^{opt}$")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel(f"error ({units['x']})")
    _legend(ax2)
    return fig


def _fig3(data: RunData):
    """Fig. 3: ||grad Psi|| per horizon and the iteration history."""
    hz, det = data.horizons, data.detail
    fig, (ax1, ax2) = _figure((10, 4), 1, 2)
    ts = hz["t_start"]
    ax1.semilogy(ts, np.abs(hz["grad_norm_first"]), "k.", ms=3, label=_label("grad_norm_first"))
    ax1.semilogy(ts, np.abs(hz["grad_norm_last"]), "b.", ms=3, label=_label("grad_norm_last"))
    ax1.set_xlabel("horizon start time (s)")
    ax1.set_ylabel(r"$\|\nabla\Psi\|$ (1)")
    _legend(ax1)
    _axes_title(ax1, r"Fig. 2/3: $\|\nabla\Psi\|$ per horizon")
    gn = det.get("grad_norm", np.empty((0, 0)))
    if gn.size:
        it = np.arange(gn.shape[1])
        ax2.semilogy(it, np.abs(gn[0]), "k-", label="horizon 1")
        med = int(np.argsort(np.nan_to_num(hz["grad_norm_last"]))[len(hz["grad_norm_last"]) // 2])
        ax2.semilogy(it, np.abs(gn[med]), "b-", label=f"horizon {med + 1} (median final)")
        _legend(ax2)
        ax2.set_xlabel("iteration (1)")
        ax2.set_ylabel(r"$\|\nabla\Psi\|$ (1)")
        _axes_title(ax2, "iteration history")
    else:
        _no_data(ax2, "no iteration history:\nthe run folder has no\nhorizons_detail.npz")
    _no_minor_ticks(ax1, ax2)
    return fig


def _fig4(data: RunData):
    """Fig. 4: realised against optimised position."""
    st, units = data.steps, _units(data)
    t = st["time"]
    fig, (ax1, ax2) = _figure((8, 6), 2, 1, sharex=True)
    _line(ax1, t, st["x_opt"], "b-", lw=1.0, label=_label("x_opt"))
    _line(ax1, t, st["x"], "r:", lw=1.2, label=_label("x"))
    ax1.set_ylabel(f"position ({units['x']})")
    _legend(ax1)
    _axes_title(ax1, "Fig. 4: realised vs optimised trajectory")
    _line(ax2, t, Difference(st["x"], st["x_opt"]), "r-", lw=1.0)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel(f"$x - x^{{opt}}$ ({units['x']})")
    return fig


def _fig5(data: RunData):
    """Fig. 5: accelerations."""
    st, units = data.steps, _units(data)
    t = st["time"]
    fig, (ax,) = _figure((8, 4.5))
    _line(ax, t, st["xdd_des"], "k-", lw=1.0, label=_label("xdd_des"))
    _line(ax, t, st["xdd"], "r:", lw=1.2, label=_label("xdd"))
    _line(ax, t, st["r"], "g-", lw=0.8, alpha=0.8, label=_label("r"))
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"acceleration ({units['xdd']})")
    _legend(ax)
    _axes_title(ax, "Fig. 5: desired, realised and deformed second derivatives")
    return fig


def _fig6(data: RunData):
    """Fig. 6: eigenvalues of J^T J (a run that did not compute them says so in
    place of the panel)."""
    hz = data.horizons
    ts = hz["t_start"]
    fig, (ax,) = _figure((8, 4.5))
    lo, hi = hz["eig_min"], hz["eig_max"]
    _axes_title(ax, r"Fig. 6: extreme eigenvalues of $J^TJ$ per horizon (over its iterations)")
    if not (np.isfinite(lo).any() or np.isfinite(hi).any()):
        _no_data(ax, "This run did not compute the eigenvalues of $J^TJ$ (they cost a dense\n"
                 "eigen-decomposition per iteration). Run it again with --eigenvalues\n"
                 "(horizon.eigenvalues = true) to draw this figure.")
        return fig
    ax.plot(ts, lo, "b.", ms=3, label=_label("eig_min"))
    ax.plot(ts, hi, "r.", ms=3, label=_label("eig_max"))
    if np.nanmin(np.where(np.isfinite(lo), lo, np.nan)) > 0:
        ax.set_yscale("log")
        _no_minor_ticks(ax)
    else:
        ax.set_yscale("symlog", linthresh=1e-12)
    _legend(ax)
    ax.set_xlabel("horizon start time (s)")
    ax.set_ylabel("eigenvalue (1)")
    return fig


def _fig7(data: RunData):
    """Fig. 7: multipliers and controls."""
    st, det, units = data.steps, data.detail, _units(data)
    fig, (ax1, ax2, ax3) = _figure((8, 8), 3, 1, sharex=True)
    tp, u = _plan_times(data)
    lam = det.get("lambda_", np.empty((0, 0)))
    _axes_title(ax1, "Fig. 7: Lagrange multipliers and control signals")
    if u.size:
        _dots(ax1, tp, lam, "m.", ms=2)
        _dots(ax2, tp, u, "b.", ms=2)
        ax1.set_ylabel(r"$\lambda_j$ (1)")
        ax2.set_ylabel(f"planned $u_j$ ({units['u']})")
    else:
        for ax in (ax1, ax2):
            _no_data(ax, "no planned multipliers and controls: the run folder has no "
                     "horizons_detail.npz")
    _line(ax3, st["time"], st["u"], "r-", lw=0.8)
    ax3.set_ylabel(f"{_label('u')} ({units['u']})")
    ax3.set_xlabel("time (s)")
    return fig


#: The drawing function of each of :data:`FIGURES`, in order.
_DRAW = (_fig2, _fig3, _fig4, _fig5, _fig6, _fig7)


def run_figure(run: RunData, name: str):
    """The figure ``name`` (one of :data:`FIGURES`) of ``run`` as a matplotlib
    ``Figure``, titled as :func:`plot_run` saves it, not saved."""
    if name not in FIGURES:
        raise UserError(f"no run figure {name!r}; the figures are {', '.join(FIGURES)}")
    fig = _DRAW[FIGURES.index(name)](run)
    fig.suptitle(_title(run), fontsize=9)
    return fig


def _place_labels(fig, ax, labels, avoid=()) -> list:
    """Annotate points without overlapping text: each label (x, y, text, colour)
    takes the first of a few offsets around its point whose box overlaps no label
    placed before it nor a box of ``avoid`` (the legend) and stays inside the
    axes, else the least overlapping one. Returns the labels' boxes (display
    coordinates)."""
    offsets = [(6, 6), (6, -12), (-6, 6), (-6, -12), (10, 16), (10, -22), (-10, 16),
               (-10, -22), (0, 26), (0, -32)]
    renderer = fig.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    placed, others = [], list(avoid)
    for x, y, text, colour in labels:
        best = None
        for dx, dy in offsets:
            ann = ax.annotate(text, (x, y), textcoords="offset points", xytext=(dx, dy),
                              fontsize=7, color=colour,
                              ha="left" if dx >= 0 else "right")
            box = ann.get_window_extent(renderer)
            overlap = sum(max(0.0, min(box.x1, b.x1) - max(box.x0, b.x0))
                          * max(0.0, min(box.y1, b.y1) - max(box.y0, b.y0))
                          for b in placed + others)
            outside = box.x0 < frame.x0 or box.x1 > frame.x1 or box.y0 < frame.y0 \
                or box.y1 > frame.y1
            score = overlap + (1e6 if outside else 0.0)
            if best is None or score < best[0]:
                if best is not None:
                    best[1].remove()
                best = (score, ann, box)
            else:
                ann.remove()
            if score == 0.0:
                break
        placed.append(best[2])
    return placed


def plot_tradeoff(series, out_path, xlabel: str, ylabel: str, title: str,
                  reference=None, logx: bool = False, logy: bool = False) -> Path:
    """A scatter of one metric against another, one joined series per key of
    ``series`` (a mapping of label to ``[(x, y, point_label), ...]``), as PNG.
    ``reference``: points ``[(x, y, label), ...]`` drawn as stars and named in the
    legend (e.g. another controller's operating point). Point labels do not overlap."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    labels = []
    for name, points in series.items():
        pts = [(x, y, lab) for x, y, lab in points if np.isfinite(x) and np.isfinite(y)]
        if not pts:
            continue
        line, = ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=name)
        labels += [(x, y, lab, line.get_color()) for x, y, lab in pts if lab]
    for x, y, lab in reference or ():
        if np.isfinite(x) and np.isfinite(y):
            ax.plot([x], [y], "k*", ms=12, label=lab)
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    legend = ax.legend(fontsize=8) if ax.get_legend_handles_labels()[0] else None
    fig.tight_layout()
    renderer = fig.canvas.get_renderer()
    _place_labels(fig, ax, labels, [legend.get_window_extent(renderer)] if legend else [])
    out_path = Path(out_path)
    _write_figure(fig, out_path, 110)
    plt.close(fig)
    return out_path


def plot_exact_comparison(series, out_path) -> Path:
    """Recorded plans against the exact solution of the same horizons (PNG): four
    panels over the horizon start time -- Psi, ||grad Psi||, max |c_j| and the
    distance of the plan from the exact one. ``series`` maps a label to a dict of
    arrays ``t_start``, ``psi_plan``, ``psi_exact``, ``grad_plan``,
    ``grad_exact``, ``residual_plan``, ``residual_exact``, ``plan_distance``
    (:func:`cosim.reproduction.exact.read_comparison`)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    panels = (("psi", "|Psi|"), ("grad", "||grad Psi||"),
              ("residual", "max |c_j| (m)"), (None, "max |x_plan - x_exact| (m)"))
    floor = 1e-18     # zeros drawn at the floor of the log axes
    for i, (name, cols) in enumerate(series.items()):
        colour = f"C{i}"
        t = np.asarray(cols["t_start"], dtype=float)
        for ax, (key, ylabel) in zip(axes.flat, panels):
            if key is None:
                ax.plot(t, np.maximum(np.abs(cols["plan_distance"]), floor), "-", color=colour,
                        lw=1, label=name)
            else:
                ax.plot(t, np.maximum(np.abs(cols[f"{key}_plan"]), floor), "-", color=colour,
                        lw=1, label=f"{name}: plan")
                ax.plot(t, np.maximum(np.abs(cols[f"{key}_exact"]), floor), ":", color=colour,
                        lw=1.5, label=f"{name}: exact")
            ax.set_yscale("log")
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("horizon start (s)")
    axes[0, 0].legend(fontsize=7)
    axes[1, 1].legend(fontsize=7)
    fig.suptitle("Recorded plans (solid) against the exact solution of the same horizons "
                 "(dotted)", fontsize=10)
    fig.tight_layout()
    out_path = Path(out_path)
    _write_figure(fig, out_path, 100)
    plt.close(fig)
    return out_path


def plot_robustness(rows, out_path) -> Path:
    """RMS tracking error and peak force per robustness case, adaptivity on and off
    (two bar panels, PNG). ``rows``: dicts with ``case``, ``adaptive`` (bool),
    ``rms_track_err``, ``peak_force``; a case that failed is drawn as a hatched bar
    at the panel's top."""
    plt = _pyplot()
    cases = list(dict.fromkeys(r["case"] for r in rows))
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    width = 0.4
    for ax, key, ylabel in ((axes[0], "rms_track_err", "RMS |x - x_opt| (m)"),
                            (axes[1], "peak_force", "peak |u| (N)")):
        vals = [float(r[key]) for r in rows if np.isfinite(float(r[key]))]
        top = max(vals) * 3 if vals else 1.0
        for j, adaptive in enumerate((True, False)):
            ys, bad = [], []
            for c in cases:
                r = next((r for r in rows if r["case"] == c and bool(r["adaptive"]) == adaptive),
                         None)
                y = float(r[key]) if r is not None else float("nan")
                failed = r is None or r.get("status", "ok") != "ok" or not np.isfinite(y)
                ys.append(top if failed else y)
                bad.append(failed)
            xs = np.arange(len(cases)) + (j - 0.5) * width
            bars = ax.bar(xs, ys, width, label="adaptivity " + ("on" if adaptive else "off"),
                          color="C0" if adaptive else "C1")
            for b, failed in zip(bars, bad):
                if failed:
                    b.set_hatch("//")
                    b.set_alpha(0.4)
        ax.set_yscale("log")
        ax.set_ylabel(ylabel)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xticks(np.arange(len(cases)))
    axes[1].set_xticklabels(cases, rotation=30, ha="right", fontsize=8)
    fig.suptitle("Robustness: adaptivity on against off (hatched: the run did not complete)",
                 fontsize=10)
    fig.tight_layout()
    out_path = Path(out_path)
    _write_figure(fig, out_path, 100)
    plt.close(fig)
    return out_path


# --- sweeps (fpt-cosim plot-sweep) ------------------------------------------------
#: How a failed run is marked in a sweep's figure (matplotlib marker).
FAILED_MARKER = "x"


def plot_sweep(rows, *, metric, x, by=None, y=None, out_path, logx=False, logy=False):
    """A summary metric of a sweep against one or two swept fields (one PNG):
    :func:`sweep_figure` written to ``out_path``; returns the path written."""
    out_path = Path(out_path)
    fig = sweep_figure(rows, metric=metric, x=x, by=by, y=y, logx=logx, logy=logy)
    _write_figure(fig, out_path, 120)
    return out_path


def _finite(v) -> bool:
    import math

    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def sweep_figure(rows, *, metric, x, by=None, y=None, logx=False, logy=False):
    """The figure of a summary metric of a sweep against one or two swept fields.

    Parameters
    ----------
    rows : list of dict
        Rows of a sweep's ``summary.csv`` (:func:`cosim.sweep.store.read_summary`).
    metric : str
        Column to plot (e.g. ``"rms_track_err"``).
    x : str
        Swept field on the horizontal axis.
    by : str, optional
        One line per value of this field.
    y : str, optional
        Second field: a colour map of the metric over the (x, y) grid instead
        of lines (median where several runs share a cell).
    logx, logy : bool
        Logarithmic axes; a field whose values are all negative is plotted as
        its magnitude.

    With lines, the runs that completed are joined (the median where several
    share an x) and a failed run (status not ``ok``) is marked by
    :data:`FAILED_MARKER` at the value it recorded up to its failure, in its
    group's colour; every group is in the legend, one whose runs all failed
    too. The colour map shows completed runs only. Runs without a finite value
    are counted in the title.
    """
    from matplotlib.figure import Figure

    valued = [r for r in rows if _finite(r.get(metric))]
    good = [r for r in valued if r.get("status") == "ok"]
    failed = [r for r in valued if r.get("status") != "ok"]
    shown = valued if y is None else good

    def axis(name):
        """Numbers for a field's values, tick labels when categorical, and the label."""
        values = [r.get(name) for r in shown]
        if all(_finite(v) for v in values):
            negative = bool(values) and all(v < 0 for v in values)
            return (lambda v: abs(v) if negative else v), None, (f"|{name}|" if negative else name)
        levels = sorted({str(v) for v in values})
        return (lambda v: levels.index(str(v))), levels, name

    fig = Figure(figsize=(6.8, 4.6), layout="constrained")
    ax = fig.add_subplot()
    fx, xlevels, xlabel = axis(x)
    if y is None:
        _sweep_lines(ax, good, failed, metric, x, by, fx)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(metric)
        if logx and xlevels is None:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        if xlevels is not None:
            ax.set_xticks(range(len(xlevels)), xlevels)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    else:
        _sweep_map(fig, ax, good, metric, x, y, fx, xlevels, xlabel, axis, logy)
    title = f"{metric}: {len(good)} runs ok"
    if failed:
        title += f", {len(failed)} failed" + (f" (marked {FAILED_MARKER})" if y is None
                                              else " (not shown)")
    if len(rows) > len(valued):
        title += f"; {len(rows) - len(valued)} without a value, not shown"
    ax.set_title(title, fontsize=10)
    return fig


def _sweep_lines(ax, good, failed, metric, x, by, fx) -> None:
    """One line per group of ``by`` through its completed runs, failed runs marked."""
    groups: dict = {}
    for r in good:
        groups.setdefault(r.get(by) if by else None, ([], []))[0].append(r)
    for r in failed:
        groups.setdefault(r.get(by) if by else None, ([], []))[1].append(r)
    for i, key in enumerate(sorted(groups, key=str)):
        ok, bad = groups[key]
        label = f"{by} = {str(key).lower() if isinstance(key, bool) else key}" if by else None
        colour = f"C{i % 10}"
        if ok:
            pts = sorted((fx(r[x]), float(r[metric])) for r in ok)
            xs = np.array([p[0] for p in pts], dtype=float)
            ms = np.array([p[1] for p in pts])
            ux = np.unique(xs)
            med = np.array([np.median(ms[xs == u]) for u in ux])
            ax.plot(ux, med, marker="o", color=colour, label=label)
            if len(ux) < len(xs):  # several runs per x: show them all
                ax.scatter(xs, ms, s=10, alpha=0.4, color=colour)
        if bad:
            ax.scatter([fx(r[x]) for r in bad], [float(r[metric]) for r in bad], s=40,
                       marker=FAILED_MARKER, color=colour,
                       label=f"{label}: failed" if ok and label else
                       f"{label} (all failed)" if label else "failed")


def _sweep_map(fig, ax, good, metric, x, y, fx, xlevels, xlabel, axis, logy) -> None:
    """The metric of the completed runs as a colour map over (x, y)."""
    fy, ylevels, ylabel = axis(y)
    ux = sorted({fx(r[x]) for r in good})
    uy = sorted({fy(r[y]) for r in good})
    grid = np.full((len(uy), len(ux)), np.nan)
    cells: dict = {}
    for r in good:
        cells.setdefault((uy.index(fy(r[y])), ux.index(fx(r[x]))), []).append(float(r[metric]))
    for (i, j), vals in cells.items():
        grid[i, j] = np.median(vals)
    data = np.log10(grid) if logy else grid
    image = ax.imshow(data, origin="lower", aspect="auto", cmap="viridis")
    fig.colorbar(image, ax=ax, label=f"log10 {metric}" if logy else metric)
    ax.set_xticks(range(len(ux)), xlevels if xlevels is not None else [f"{v:.3g}" for v in ux])
    ax.set_yticks(range(len(uy)), ylevels if ylevels is not None else [f"{v:.3g}" for v in uy])
    for (i, j), vals in cells.items():
        ax.text(j, i, f"{np.median(vals):.3g}", ha="center", va="center", fontsize=8, color="w")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)


def plot_identification(t, a_measured, a_model, x_measured, x_free, out_path, title: str = "",
                        units=None) -> Path:
    """The fit of ``fpt-cosim identify`` (cosim.identify): measured against
    model acceleration, and measured position against a free run of the
    model driven by the recorded force, over time (one experiment). ``units``:
    the plant's units by role (``x``, ``v``, ``a``; :func:`cosim.signals.plant_units`),
    SI where it declares none. The legends sit to the right of the axes, off the data."""
    from matplotlib.figure import Figure

    u = plant_units(units)
    out_path = Path(out_path)
    fig = Figure(figsize=(10, 6), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, a_measured, lw=1.0, label="measured")
    ax1.plot(t, a_model, lw=0.8, ls="--", label="model")
    ax1.set_ylabel(f"acceleration xdd ({u['xdd']})")
    ax2.plot(t, x_measured, lw=1.0, label="measured")
    ax2.plot(t, x_free, lw=0.8, ls="--", label="model, free run\n(the recorded force)")
    ax2.set_ylabel(f"position x ({u['x']})")
    ax2.set_xlabel("time (s)")
    for ax in (ax1, ax2):
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=9)
        ax.grid(True, alpha=0.3)
    if title:
        ax1.set_title(title)
    _write_figure(fig, out_path, 110)
    return out_path
