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
from pathlib import Path

import numpy as np

from .errors import UserError
from .results import FIGURE_FILES, RunData, load_run
from .signals import SIGNALS

__all__ = ["plot_run", "plot_tradeoff", "plot_exact_comparison", "plot_robustness", "plot_sweep",
           "plot_identification", "FIGURES"]

FIGURES = FIGURE_FILES


def _label(name: str) -> str:
    """The legend label of a recorded signal (:data:`cosim.signals.SIGNALS`)."""
    return SIGNALS[name].label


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


def _plan_times(run: RunData) -> tuple[np.ndarray, np.ndarray]:
    """Grid times of every planned point: (n_horizons x n) times for u/lambda."""
    t_start = run.horizons["t_start"]
    dt = float(run.meta.get("scenario", {}).get("timing", {}).get("dt", 1e-3))
    u = run.detail.get("u", np.empty((0, 0)))
    n = u.shape[1] if u.ndim == 2 else 0
    return t_start[:, None] + dt * np.arange(n)[None, :], u


def plot_run(run: str | Path | RunData, out_dir: str | Path | None = None) -> list[Path]:
    """Draw Figs 2-7 of ``run`` (a run folder or :class:`RunData`) into ``out_dir``
    (default: the run folder) and return the PNG paths."""
    data = run if isinstance(run, RunData) else load_run(run)
    if not data.steps.get("time", np.empty(0)).size:
        raise UserError(f"{str(data.path)!r} holds no recorded step (status "
                        f"{data.meta.get('status', 'unknown')}: {data.meta.get('message', '')}): "
                        "nothing to plot")
    out = Path(out_dir) if out_dir is not None else data.path
    out.mkdir(parents=True, exist_ok=True)
    plt = _pyplot()
    st, hz, det = data.steps, data.horizons, data.detail
    t = st["time"]
    title = _title(data)
    paths = []

    def save(fig, name):
        fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    # Fig. 2: trajectories
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(t, st["x_nom"], "k--", lw=1.2, label=_label("x_nom"))
    ax1.plot(t, st["x_opt"], "b-", lw=1.0, label=_label("x_opt"))
    ax1.plot(t, st["x"], "r:", lw=1.2, label=_label("x"))
    ax1.set_ylabel("position (m)")
    ax1.legend(loc="best", fontsize=8)
    ax1.set_title("Fig. 2/3: nominal, optimised and realised trajectories", fontsize=10)
    ax2.plot(t, st["x_opt"] - st["x_nom"], "b-", lw=1.0, label="$x^{opt} - x^N$")
    ax2.plot(t, st["x"] - st["x_opt"], "r-", lw=1.0, label="$x - x^{opt}$")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("error (m)")
    ax2.legend(loc="best", fontsize=8)
    save(fig, FIGURES[0])

    # Fig. 3: ||grad Psi||
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    ts = hz["t_start"]
    ax1.semilogy(ts, np.abs(hz["grad_norm_first"]), "k.", ms=3, label=_label("grad_norm_first"))
    ax1.semilogy(ts, np.abs(hz["grad_norm_last"]), "b.", ms=3, label=_label("grad_norm_last"))
    ax1.set_xlabel("horizon start time (s)")
    ax1.set_ylabel(r"$\|\nabla\Psi\|$ (1)")
    ax1.legend(loc="best", fontsize=8)
    ax1.set_title("per horizon", fontsize=10)
    gn = det.get("grad_norm", np.empty((0, 0)))
    if gn.size:
        it = np.arange(gn.shape[1])
        ax2.semilogy(it, np.abs(gn[0]), "k-", label="horizon 1")
        med = int(np.argsort(np.nan_to_num(hz["grad_norm_last"]))[len(hz["grad_norm_last"]) // 2])
        ax2.semilogy(it, np.abs(gn[med]), "b-", label=f"horizon {med + 1} (median final)")
        ax2.legend(loc="best", fontsize=8)
    ax2.set_xlabel("iteration (1)")
    ax2.set_ylabel(r"$\|\nabla\Psi\|$ (1)")
    ax2.set_title("iteration history", fontsize=10)
    save(fig, FIGURES[1])

    # Fig. 4: realised vs optimised
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(t, st["x_opt"], "b-", lw=1.0, label=_label("x_opt"))
    ax1.plot(t, st["x"], "r:", lw=1.2, label=_label("x"))
    ax1.set_ylabel("position (m)")
    ax1.legend(loc="best", fontsize=8)
    ax1.set_title("Fig. 4: realised vs optimised trajectory", fontsize=10)
    ax2.plot(t, st["x"] - st["x_opt"], "r-", lw=1.0)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("$x - x^{opt}$ (m)")
    save(fig, FIGURES[2])

    # Fig. 5: accelerations
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, st["xdd_des"], "k-", lw=1.0, label=_label("xdd_des"))
    ax.plot(t, st["xdd"], "r:", lw=1.2, label=_label("xdd"))
    ax.plot(t, st["r"], "g-", lw=0.8, alpha=0.8, label=_label("r"))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("acceleration (m/s$^2$)")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Fig. 5: desired, realised and deformed second derivatives", fontsize=10)
    save(fig, FIGURES[3])

    # Fig. 6: eigenvalues of J^T J
    fig, ax = plt.subplots(figsize=(8, 4.5))
    lo, hi = hz["eig_min"], hz["eig_max"]
    if np.isfinite(lo).any() or np.isfinite(hi).any():
        ax.plot(ts, lo, "b.", ms=3, label=_label("eig_min"))
        ax.plot(ts, hi, "r.", ms=3, label=_label("eig_max"))
        if np.nanmin(np.where(np.isfinite(lo), lo, np.nan)) > 0:
            ax.set_yscale("log")
        else:
            ax.set_yscale("symlog", linthresh=1e-12)
        ax.legend(loc="best", fontsize=8)
    else:
        ax.text(0.5, 0.5, "eigenvalues not computed\n(run with --eigenvalues)",
                ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("horizon start time (s)")
    ax.set_ylabel("eigenvalue (1)")
    ax.set_title(r"Fig. 6: extreme eigenvalues of $J^TJ$ per horizon (over its iterations)",
                 fontsize=10)
    save(fig, FIGURES[4])

    # Fig. 7: multipliers and controls
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    tp, u = _plan_times(data)
    lam = det.get("lambda_", np.empty((0, 0)))
    if u.size:
        ax1.plot(tp.ravel(), lam.ravel(), "m.", ms=2)
        ax2.plot(tp.ravel(), u.ravel(), "b.", ms=2)
    ax1.set_ylabel(r"$\lambda_j$ (1)")
    ax1.set_title("Fig. 7: Lagrange multipliers and control signals", fontsize=10)
    ax2.set_ylabel("planned $u_j$ (N)")
    ax3.plot(t, st["u"], "r-", lw=0.8)
    ax3.set_ylabel(f"{_label('u')} ({SIGNALS['u'].unit})")
    ax3.set_xlabel("time (s)")
    save(fig, FIGURES[5])
    return paths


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
    fig.savefig(out_path, dpi=110)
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
    fig.savefig(out_path, dpi=100)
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
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return out_path


# --- sweeps (fpt-cosim plot-sweep) ------------------------------------------------
def plot_sweep(rows, *, metric, x, by=None, y=None, out_path, logx=False, logy=False):
    """A summary metric of a sweep against one or two swept fields (one PNG).

    Parameters
    ----------
    rows : list of dict
        Rows of a sweep's ``summary.csv`` (:func:`cosim.sweep_store.read_summary`).
    metric : str
        Column to plot (e.g. ``"rms_track_err"``).
    x : str
        Swept field on the horizontal axis.
    by : str, optional
        One line per value of this field.
    y : str, optional
        Second field: a colour map of the metric over the (x, y) grid instead
        of lines (median where several runs share a cell).
    out_path : path
        The image to write.
    logx, logy : bool
        Logarithmic axes; a field whose values are all negative is plotted as
        its magnitude.

    Runs whose status is not ``ok`` or whose metric is not a finite number are
    left out and counted in the title. Returns the path written.
    """
    import math

    from matplotlib.figure import Figure

    out_path = Path(out_path)

    def finite(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    good = [r for r in rows if r.get("status") == "ok" and finite(r.get(metric))]
    left_out = len(rows) - len(good)

    def axis(name):
        """Numbers for a field's values, tick labels when categorical, and the label."""
        values = [r.get(name) for r in good]
        numeric = all(finite(v) for v in values)
        if numeric:
            negative = bool(values) and all(v < 0 for v in values)
            return (lambda v: abs(v) if negative else v), None, (f"|{name}|" if negative else name)
        levels = sorted({str(v) for v in values})
        return (lambda v: levels.index(str(v))), levels, name

    fig = Figure(figsize=(6.4, 4.4), layout="constrained")
    ax = fig.add_subplot()
    fx, xlevels, xlabel = axis(x)
    if y is None:
        groups = {}
        for r in good:
            groups.setdefault(r.get(by) if by else None, []).append(r)
        for key in sorted(groups, key=str):
            pts = sorted(((fx(r[x]), float(r[metric])) for r in groups[key]))
            xs = np.array([p[0] for p in pts], dtype=float)
            ms = np.array([p[1] for p in pts])
            ux = np.unique(xs)
            med = np.array([np.median(ms[xs == u]) for u in ux])
            label = f"{by} = {key}" if by else None
            line, = ax.plot(ux, med, marker="o", label=label)
            if len(ux) < len(xs):  # several runs per x: show them all
                ax.scatter(xs, ms, s=10, alpha=0.4, color=line.get_color())
        ax.set_xlabel(xlabel)
        ax.set_ylabel(metric)
        if logx and xlevels is None:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        if xlevels is not None:
            ax.set_xticks(range(len(xlevels)), xlevels)
        if by:
            ax.legend()
        ax.grid(True, alpha=0.3)
    else:
        fy, ylevels, ylabel = axis(y)
        ux = sorted({fx(r[x]) for r in good})
        uy = sorted({fy(r[y]) for r in good})
        grid = np.full((len(uy), len(ux)), np.nan)
        cells = {}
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
            ax.text(j, i, f"{np.median(vals):.3g}", ha="center", va="center",
                    fontsize=8, color="w")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
    title = f"{metric}: {len(good)} runs"
    if left_out:
        title += f" ({left_out} failed or without a value, not shown)"
    ax.set_title(title, fontsize=10)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=120)
    return out_path


def plot_identification(t, a_measured, a_model, x_measured, x_free, out_path, title: str = "") -> Path:
    """The fit of ``fpt-cosim identify`` (cosim.identify): measured against
    model acceleration, and measured position against a free run of the
    model driven by the recorded force, over time (one experiment)."""
    plt = _pyplot()
    out_path = Path(out_path)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t, a_measured, lw=1.0, label="measured")
    ax1.plot(t, a_model, lw=0.8, ls="--", label="model")
    ax1.set_ylabel("acceleration xdd")
    ax1.legend(loc="upper right")
    ax2.plot(t, x_measured, lw=1.0, label="measured")
    ax2.plot(t, x_free, lw=0.8, ls="--", label="model, free run")
    ax2.set_ylabel("position x")
    ax2.set_xlabel("t (s)")
    ax2.legend(loc="upper right")
    if title:
        ax1.set_title(title)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return out_path
