"""Every metric of a run, computed in one place (:func:`run_metrics`).

The run.json ``summary``, the console summary of ``fpt-cosim run``, the sweeps'
``summary.csv``, the claims' verdicts and the reproduction report all read the
dict :func:`run_metrics` returns; :data:`METRICS` lists its keys with unit and
definition (in the order of the dict).

The NaN rule, the same for every metric:

* **Closed-loop signals** (the errors ``*_track_err``, ``*_plan_err``,
  ``*_nominal_err``, ``peak_force`` and ``rms_force``) are over the recorded steps; a
  non-finite sample (a diverged run) counts as infinitely large, so it makes
  their max and RMS ``inf``.
* **Statistics of diagnostics** (||grad Psi||, residuals, eigenvalues, planned
  controls and multipliers, roughness, solve and controller times) ignore the
  non-finite entries; they are NaN when no finite entry is left.
* **Nothing recorded** (no step, no horizon) gives NaN, except for counts,
  which are 0. Single recorded values (``grad_norm_*_h1``, ``t_end``) are as
  recorded.

The helpers :func:`abs_error`, :func:`peak`, :func:`rms` and
:func:`finite_stat` apply the rule; claims that need the same quantities over a
part of a run (after the tracker's switch-on, the second half) use them.

The same rule holds for the other quantities computed here: the cost of eq.
(10a) along a run or over a plan (:func:`closed_loop_cost`, :func:`plan_cost`;
a non-finite term makes it ``inf``, nothing recorded NaN) and the summary of a
run's comparison with the exact solution of its horizons
(:func:`comparison_metrics`, :data:`COMPARISON_METRICS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import numpy as np
from fpt_controller.layout import STATUSES as _STATUSES

__all__ = ["Metric", "METRICS", "UNITS", "run_metrics", "column", "abs_error", "peak", "rms",
           "finite_stat", "roughness", "executed", "COST_WEIGHTS", "horizon_cost",
           "closed_loop_cost", "plan_cost", "relative_difference", "COMPARISON_METRICS",
           "comparison_metrics"]


@dataclass(frozen=True)
class Metric:
    """One key of :func:`run_metrics`: its unit ("" for a pure number) and definition."""

    name: str
    unit: str
    definition: str


_ROUGH = "roughness RMS(diff s) / RMS(s - mean s) of "
_EXEC = " (the executed part, first replan_every entries, of each plan in time order)"

#: The metrics of a run, in the order :func:`run_metrics` returns them.
METRICS: tuple[Metric, ...] = (
    Metric("rms_track_err", "m", "RMS of x - x_opt over the recorded steps"),
    Metric("max_track_err", "m", "max |x - x_opt|"),
    Metric("rms_plan_err", "m", "RMS of x_opt - x_nom"),
    Metric("max_plan_err", "m", "max |x_opt - x_nom|"),
    Metric("rms_nominal_err", "m", "RMS of x - x_nom"),
    Metric("max_nominal_err", "m", "max |x - x_nom|"),
    Metric("peak_force", "N", "max |u| of the applied force"),
    Metric("rms_force", "N", "RMS of the applied force u"),
    Metric("peak_planned_u", "N", "max |u_j| over every planned control"),
    Metric("peak_lambda", "", "max |lambda_j| over every plan's multipliers"),
    Metric("saturated_steps", "", "number of steps whose force was clipped to the force limits"),
    Metric("roughness_force", "", _ROUGH + "the applied force u"),
    Metric("roughness_u_plan", "", _ROUGH + "the planned controls" + _EXEC),
    Metric("roughness_lambda_plan", "", _ROUGH + "the planned multipliers" + _EXEC),
    Metric("grad_norm_first_h1", "", "||grad Psi|| at iteration 0 of the first horizon"),
    Metric("grad_norm_last_h1", "", "||grad Psi|| at the last iteration of the first horizon"),
    Metric("grad_norm_first_median", "", "median over horizons of ||grad Psi|| at iteration 0"),
    Metric("grad_norm_last_median", "", "median over horizons of the final ||grad Psi||"),
    Metric("grad_first_max", "", "largest ||grad Psi|| at iteration 0 of any horizon"),
    Metric("grad_last_max", "", "largest final ||grad Psi|| of any horizon"),
    Metric("grad_ratio_median", "",
           "median over horizons of ||grad Psi||_end / ||grad Psi||_0 (horizons with "
           "||grad Psi||_0 > 0)"),
    Metric("grad_reduction_median", "",
           "median over horizons of ||grad Psi||_0 / ||grad Psi||_end (horizons with "
           "||grad Psi||_end > 0)"),
    Metric("residual_max", "m", "max |c_j| of the plans' dynamics residuals"),
    Metric("eig_min_min", "", "smallest eigenvalue of J^T J of any horizon"),
    Metric("eig_min_median", "", "median over horizons of the smallest eigenvalue of J^T J"),
    Metric("eig_max_max", "", "largest eigenvalue of J^T J of any horizon"),
    Metric("eig_rel_median", "",
           "median over horizons of eig_min / eig_max of J^T J (horizons with eig_max > 0)"),
    Metric("solve_time_median", "s", "median horizon solve time"),
    Metric("solve_time_max", "s", "largest horizon solve time"),
    Metric("controller_time_median", "s", "median controller time per step"),
    Metric("controller_time_p99", "s", "99th percentile of the controller time per step"),
    Metric("controller_time_max", "s", "largest controller time per step"),
    Metric("deadline_misses", "", "number of steps whose controller time exceeded dt"),
    Metric("real_time_factor", "", "simulated_time / wall_time"),
    Metric("lateness_median", "s",
           "median lateness of a step's start against its start time on the wall clock "
           "(master.realtime; NaN when not paced)"),
    Metric("lateness_p99", "s", "99th percentile of the lateness per step"),
    Metric("lateness_max", "s", "largest lateness of a step"),
    Metric("realtime_misses", "",
           "number of steps that started after their slot: later than the start time of the "
           "next step (lateness >= dt / master.realtime)"),
    Metric("wall_time", "s", "wall-clock time of the step loop (setup excluded)"),
    Metric("simulated_time", "s", "n_steps * dt"),
    Metric("t_end", "s", "time of the last recorded step"),
    Metric("dt", "s", "communication step"),
    Metric("n_steps", "", "number of recorded steps"),
    Metric("n_horizons", "", "number of planned horizons"),
    *(Metric(f"horizons_{s}", "", f"number of horizons with status {s}") for s in _STATUSES),
)

#: Unit of each metric by name.
UNITS: dict[str, str] = {m.name: m.unit for m in METRICS}


# ------------------------------------------------------------------ the NaN rule
def column(table: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    """Column ``name`` of ``table`` as floats (empty when absent)."""
    return np.asarray(table[name], dtype=float) if name in table else np.zeros(0)


def abs_error(a: np.ndarray, b: np.ndarray | float = 0.0) -> np.ndarray:
    """|a - b| with a non-finite entry (a diverged run) counted as infinite."""
    e = np.abs(np.asarray(a, dtype=float) - b)
    e[~np.isfinite(e)] = np.inf
    return e


def peak(e: np.ndarray) -> float:
    """max of ``e`` (from :func:`abs_error`); NaN when empty."""
    return float(np.max(e)) if e.size else math.nan


def rms(e: np.ndarray) -> float:
    """RMS of ``e`` (from :func:`abs_error`): inf if an entry is; NaN when empty."""
    return float(np.sqrt(np.mean(np.square(e)))) if e.size else math.nan


def finite_stat(f: Callable[[np.ndarray], float], a) -> float:
    """``f`` over the finite entries of ``a``; NaN when there is none."""
    a = np.asarray(a, dtype=float).reshape(-1)
    a = a[np.isfinite(a)]
    return float(f(a)) if a.size else math.nan


def roughness(s) -> float:
    """RMS of the step-to-step change over the RMS spread of the finite samples
    of ``s`` (0 for a constant signal, sqrt(2) for white noise); NaN for fewer
    than three."""
    s = np.asarray(s, dtype=float)
    s = s[np.isfinite(s)]
    if s.size < 3:
        return math.nan
    spread = float(np.sqrt(np.mean(np.square(s - s.mean()))))
    if spread == 0.0:
        return 0.0
    return float(np.sqrt(np.mean(np.square(np.diff(s))))) / spread


def executed(plans, replan_every: int | None) -> np.ndarray:
    """The executed part (first ``replan_every`` entries, all when None) of each
    planned horizon (rows of ``plans``), concatenated in time order."""
    arr = np.asarray(plans, dtype=float)
    if arr.ndim != 2 or arr.size == 0:
        return np.zeros(0)
    r = arr.shape[1] if replan_every is None else max(1, min(int(replan_every), arr.shape[1]))
    return arr[:, :r].reshape(-1)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den where den > 0, else NaN."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / den, np.nan)


# ------------------------------------------------------------------ long columns
#: Rows of a column taken at a time. A column of at most this many rows is one
#: block, and its metrics are the numpy reductions of the whole column; a
#: longer one (the columns of a long run, memory-mapped or read from a file)
#: is summed block by block (the sums of the blocks added exactly, math.fsum)
#: and its medians and percentiles are found exactly without holding it.
BLOCK = 65536


class _Series:
    """A sequence of samples read a block at a time, as often as asked:
    ``blocks()`` yields float arrays (every block of :data:`BLOCK` samples or
    fewer), ``single`` says whether there is one block at most."""

    def __init__(self, blocks: Callable[[], Iterator[np.ndarray]], single: bool):
        self.blocks, self.single = blocks, single

    def finite(self) -> Iterator[np.ndarray]:
        for b in self.blocks():
            yield b[np.isfinite(b)]


def _get(table: Mapping, name: str):
    """Column ``name`` of ``table``: an array (or anything sliced into arrays,
    such as a file-backed column), a list made an array; empty when absent."""
    if name not in table:
        return np.zeros(0)
    v = table[name]
    return np.asarray(v, dtype=float) if isinstance(v, (list, tuple)) else v


def _series(table: Mapping, *names: str, fn: Callable | None = None) -> _Series:
    """The rows of the columns ``names`` of ``table`` (``fn`` of their blocks,
    or the one column), :data:`BLOCK` rows at a time."""
    cols = [_get(table, n) for n in names]
    n = min(len(c) for c in cols)

    def blocks():
        for a in range(0, n, BLOCK):
            parts = [np.asarray(c[a:min(n, a + BLOCK)], dtype=float) for c in cols]
            yield fn(*parts) if fn is not None else parts[0]
    return _Series(blocks, n <= BLOCK)


def _executed(plans, replan_every: int | None) -> _Series:
    """:func:`executed` of ``plans`` (rows of plans, an array or file-backed) as a
    series: whole rows at a time, :data:`BLOCK` samples at most."""
    shape = getattr(plans, "shape", np.shape(plans))
    if len(shape) != 2 or not shape[0] or not shape[1]:
        return _Series(lambda: iter(()), True)
    r = shape[1] if replan_every is None else max(1, min(int(replan_every), shape[1]))
    rows = max(1, BLOCK // r)

    def blocks():
        for a in range(0, shape[0], rows):
            yield np.asarray(plans[a:min(shape[0], a + rows)], dtype=float)[:, :r].reshape(-1)
    return _Series(blocks, shape[0] <= rows)


def _flat(a) -> _Series:
    """Every entry of the array ``a`` (rows of a 2-D array a block at a time)."""
    shape = getattr(a, "shape", np.shape(a))
    width = max(1, math.prod(shape[1:]))
    rows = max(1, BLOCK // width)
    n = shape[0] if shape else 0

    def blocks():
        for i in range(0, n, rows):
            yield np.asarray(a[i:min(n, i + rows)], dtype=float).reshape(-1)
    return _Series(blocks, n <= rows)


def _error_stats(s: _Series) -> tuple[float, float]:
    """(RMS, max) of :func:`abs_error` of the samples (the NaN rule)."""
    if s.single:
        e = next(iter(s.blocks()), np.zeros(0))
        e = abs_error(e)
        return rms(e), peak(e)
    parts, top, n = [], -math.inf, 0
    for b in s.blocks():
        e = abs_error(b)
        parts.append(float(np.sum(np.square(e))))
        top = max(top, float(np.max(e)))
        n += e.size
    return (math.sqrt(math.fsum(parts) / n), top) if n else (math.nan, math.nan)


def _count(s: _Series, test: Callable[[np.ndarray], np.ndarray]) -> int:
    return int(sum(int(np.sum(test(b))) for b in s.blocks()))


def _sortable(v: np.ndarray) -> np.ndarray:
    """Keys of the finite floats ``v`` as unsigned integers in the order of the values."""
    u = (np.asarray(v, dtype=np.float64) + 0.0).view(np.uint64)   # -0.0 as 0.0
    top = np.uint64(1 << 63)
    return np.where(u & top, ~u, u | top)


def _kth(s: _Series, rank: int) -> float:
    """The ``rank``-th smallest (from 0) finite sample: the bits of its key found
    16 at a time, a histogram of the samples that agree so far per pass."""
    prefix = 0
    for shift in (48, 32, 16, 0):
        hist = np.zeros(1 << 16, dtype=np.int64)
        for b in s.finite():
            k = _sortable(b)
            if shift < 48:
                k = k[(k >> np.uint64(shift + 16)) == np.uint64(prefix)]
            hist += np.bincount(((k >> np.uint64(shift)) & np.uint64(0xFFFF)).astype(np.intp),
                                minlength=1 << 16)
        below = np.cumsum(hist)
        digit = int(np.searchsorted(below, rank, side="right"))
        rank -= int(below[digit - 1]) if digit else 0
        prefix = (prefix << 16) | digit
    top = 1 << 63
    bits = prefix ^ top if prefix & top else ~prefix & ((1 << 64) - 1)
    return float(np.array(bits, dtype=np.uint64).view(np.float64))


def _n_finite(s: _Series) -> int:
    return int(sum(int(np.sum(np.isfinite(b))) for b in s.blocks()))


def _median(s: _Series) -> float:
    """np.median of the finite samples (NaN when none), exact for any length."""
    if s.single:
        return finite_stat(np.median, next(iter(s.blocks()), np.zeros(0)))
    n = _n_finite(s)
    if not n:
        return math.nan
    if n % 2:
        return _kth(s, n // 2)
    return (_kth(s, n // 2 - 1) + _kth(s, n // 2)) / 2


def _percentile(s: _Series, q: float) -> float:
    """np.percentile(..., q) (linear) of the finite samples, exact for any length:
    the two order statistics around (n - 1) q / 100 and numpy's interpolation."""
    if s.single:
        return finite_stat(lambda a: np.percentile(a, q), next(iter(s.blocks()), np.zeros(0)))
    n = _n_finite(s)
    if not n:
        return math.nan
    at = (n - 1) * (q / 100)
    if at >= n - 1:
        return _kth(s, n - 1)
    below = math.floor(at)
    gamma = at - below
    a, b = _kth(s, below), _kth(s, below + 1)
    return b - (b - a) * (1 - gamma) if gamma >= 0.5 else a + (b - a) * gamma


def _extreme(s: _Series, f: Callable) -> float:
    """``f`` (np.max or np.min) of the finite samples; NaN when none."""
    best = [float(f(b)) for b in s.finite() if b.size]
    return float(f(best)) if best else math.nan


def _first(col) -> float:
    return float(np.asarray(col[0:1], dtype=float)[0]) if len(col) else math.nan


def _last(col) -> float:
    n = len(col)
    return float(np.asarray(col[n - 1:n], dtype=float)[0]) if n else math.nan


def _roughness(s: _Series) -> float:
    """:func:`roughness` of the samples, over blocks: the mean first, then the
    spread and the step-to-step change (across block boundaries too)."""
    if s.single:
        return roughness(next(iter(s.blocks()), np.zeros(0)))
    n = _n_finite(s)
    if n < 3:
        return math.nan
    mean = math.fsum(float(np.sum(b)) for b in s.finite()) / n
    spread_parts, diff_parts, last = [], [], None
    for b in s.finite():
        if not b.size:
            continue
        spread_parts.append(float(np.sum(np.square(b - mean))))
        d = np.diff(b) if last is None else np.diff(np.concatenate(([last], b)))
        diff_parts.append(float(np.sum(np.square(d))))
        last = b[-1]
    spread = math.sqrt(math.fsum(spread_parts) / n)
    if spread == 0.0:
        return 0.0
    return math.sqrt(math.fsum(diff_parts) / (n - 1)) / spread


def _statuses(horizons: Mapping) -> tuple[int, dict[str, int]]:
    """(the number of horizons, how many ended with each status)."""
    col = horizons.get("status", ())
    counts: dict[str, int] = {}
    n = len(col)
    for a in range(0, n, BLOCK):
        for v in (col[a:min(n, a + BLOCK)] if not isinstance(col, (list, tuple))
                  else col[a:a + BLOCK]):
            counts[str(v)] = counts.get(str(v), 0) + 1
    return n, counts


# ------------------------------------------------------------------ the metrics
def run_metrics(steps: Mapping[str, np.ndarray], horizons: Mapping[str, np.ndarray],
                detail: Mapping[str, np.ndarray], *, dt: float, wall_time: float = math.nan,
                replan_every: int | None = None, realtime: float = 0.0) -> dict:
    """Every metric of :data:`METRICS` of one run (NaN rule: module docstring).

    ``steps`` and ``horizons`` are the columns of steps.csv and horizons.csv
    (:class:`cosim.results.Recorder` or :func:`cosim.results.load_run`; arrays
    or file-backed columns, read :data:`BLOCK` rows at a time), ``detail`` the
    arrays of horizons_detail.npz; ``dt`` the communication step (s),
    ``wall_time`` the run's wall-clock time (s), ``replan_every`` the steps
    executed per plan (for the roughness of the planned signals), ``realtime``
    the run's ``master.realtime`` (0: not paced; the slot of a step is dt /
    realtime of wall-clock time).
    """
    # the samples of a diverging run overflow on squaring: inf, by the NaN rule
    with np.errstate(over="ignore", invalid="ignore"):
        return _run_metrics(steps, horizons, detail, dt, wall_time, replan_every, realtime)


def _closed_loop(steps: Mapping) -> dict:
    rms_t, max_t = _error_stats(_series(steps, "x", "x_opt", fn=np.subtract))
    rms_p, max_p = _error_stats(_series(steps, "x_opt", "x_nom", fn=np.subtract))
    rms_n, max_n = _error_stats(_series(steps, "x", "x_nom", fn=np.subtract))
    rms_u, peak_u = _error_stats(_series(steps, "u"))
    return {"rms_track_err": rms_t, "max_track_err": max_t, "rms_plan_err": rms_p,
            "max_plan_err": max_p, "rms_nominal_err": rms_n, "max_nominal_err": max_n,
            "peak_force": peak_u, "rms_force": rms_u}


def _plans(detail: Mapping, steps: Mapping, replan_every) -> dict:
    u_plan = detail.get("u", np.zeros((0, 0)))
    lam_plan = detail.get("lambda_", np.zeros((0, 0)))
    return {
        "peak_planned_u": _extreme(_series_abs(_flat(u_plan)), np.max),
        "peak_lambda": _extreme(_series_abs(_flat(lam_plan)), np.max),
        "saturated_steps": _count(_series(steps, "saturated"), lambda b: b > 0),
        "roughness_force": _roughness(_series(steps, "u")),
        "roughness_u_plan": _roughness(_executed(u_plan, replan_every)),
        "roughness_lambda_plan": _roughness(_executed(lam_plan, replan_every)),
    }


def _series_abs(s: _Series) -> _Series:
    return _Series(lambda: (np.abs(b) for b in s.blocks()), s.single)


def _optimiser(horizons: Mapping) -> dict:
    g0c, g1c = _get(horizons, "grad_norm_first"), _get(horizons, "grad_norm_last")
    g0, g1 = _series(horizons, "grad_norm_first"), _series(horizons, "grad_norm_last")
    eig_min, eig_max = _series(horizons, "eig_min"), _series(horizons, "eig_max")
    solve = _series(horizons, "solve_time")
    return {
        "grad_norm_first_h1": _first(g0c), "grad_norm_last_h1": _first(g1c),
        "grad_norm_first_median": _median(g0), "grad_norm_last_median": _median(g1),
        "grad_first_max": _extreme(g0, np.max), "grad_last_max": _extreme(g1, np.max),
        "grad_ratio_median": _median(_series(horizons, "grad_norm_last", "grad_norm_first",
                                             fn=_ratio)),
        "grad_reduction_median": _median(_series(horizons, "grad_norm_first", "grad_norm_last",
                                                 fn=_ratio)),
        "residual_max": _extreme(_series(horizons, "residual_max"), np.max),
        "eig_min_min": _extreme(eig_min, np.min), "eig_min_median": _median(eig_min),
        "eig_max_max": _extreme(eig_max, np.max),
        "eig_rel_median": _median(_series(horizons, "eig_min", "eig_max", fn=_ratio)),
        "solve_time_median": _median(solve), "solve_time_max": _extreme(solve, np.max),
    }


def _timing(steps: Mapping, dt: float, wall_time: float, realtime: float) -> dict:
    ct, late = _series(steps, "controller_time"), _series(steps, "lateness")
    slot = dt / realtime if realtime > 0 else math.inf
    n_steps = len(_get(steps, "x"))
    simulated = n_steps * dt
    return {
        "controller_time_median": _median(ct),
        "controller_time_p99": _percentile(ct, 99),
        "controller_time_max": _extreme(ct, np.max),
        "deadline_misses": _count(ct, lambda b: b > dt),
        "real_time_factor": simulated / wall_time if wall_time > 0 else math.nan,
        "lateness_median": _median(late),
        "lateness_p99": _percentile(late, 99),
        "lateness_max": _extreme(late, np.max),
        "realtime_misses": _count(late, lambda b: b >= slot),
        "wall_time": float(wall_time),
        "simulated_time": simulated,
        "t_end": _last(_get(steps, "time")),
        "dt": dt,
        "n_steps": n_steps,
    }


def _run_metrics(steps, horizons, detail, dt, wall_time, replan_every, realtime) -> dict:
    m = {**_closed_loop(steps), **_plans(detail, steps, replan_every), **_optimiser(horizons),
         **_timing(steps, dt, wall_time, realtime)}
    n, counts = _statuses(horizons)
    m["n_horizons"] = n
    for s in _STATUSES:
        m[f"horizons_{s}"] = counts.get(s, 0)
    return {k.name: m[k.name] for k in METRICS}


# ------------------------------------------------------------ the cost of eq. (10a)
#: The weights of the cost of eq. (10a) by their scenario names (``horizon.<name>``):
#: A_x (m), alpha_x, A_u (N), alpha_u, B_u.
COST_WEIGHTS = ("a_x", "alpha_x", "a_u", "alpha_u", "b_u")


def horizon_cost(x, x_nom, u, weights: Mapping[str, float]) -> float:
    """The tracking and control terms of eq. (10a),
    ``sum_j |(x^N_j - x_j)/A_x|^alpha_x + B_u sum_j |u_j/A_u|^alpha_u``
    (no multiplier term), with ``weights`` keyed by :data:`COST_WEIGHTS`;
    positions in m, forces in N. A non-finite term (a diverged sample) makes
    it inf; nothing to sum gives NaN."""
    x, x_nom, u = (np.asarray(a, dtype=float) for a in (x, x_nom, u))
    if x.size == 0 and u.size == 0:
        return math.nan
    with np.errstate(over="ignore", invalid="ignore"):
        track = np.abs((x_nom - x) / weights["a_x"]) ** weights["alpha_x"]
        force = np.abs(u / weights["a_u"]) ** weights["alpha_u"]
    if not (np.all(np.isfinite(track)) and np.all(np.isfinite(force))):
        return math.inf
    return float(np.sum(track) + weights["b_u"] * np.sum(force))


def closed_loop_cost(steps: Mapping[str, np.ndarray], weights: Mapping[str, float]) -> float:
    """The horizon cost of eq. (10a) summed along the realised trajectory:
    :func:`horizon_cost` of the recorded x, x_nom and applied u of every step
    (``weights`` may be another run's, so that runs planned with other weights
    compare on one scale). A run that stopped early counts the steps it made."""
    x, x_nom, u = column(steps, "x"), column(steps, "x_nom"), column(steps, "u")
    n = min(x.size, x_nom.size, u.size)
    return horizon_cost(x[:n], x_nom[:n], u[:n], weights)


def plan_cost(x_plan, u_plan, x_nom, weights: Mapping[str, float]) -> float:
    """The cost of eq. (10a) of one plan: :func:`horizon_cost` over its
    positions x_3..x_G against the nominal window (x_1, x_2 are given, not
    planned) and its controls u_1..u_{G-2}."""
    return horizon_cost(np.asarray(x_plan, dtype=float)[2:], np.asarray(x_nom, dtype=float)[2:],
                        u_plan, weights)


def relative_difference(a, b):
    """(a - b) / |b| elementwise (|b| floored at 1e-300, so b = 0 gives a huge
    number rather than a division by zero)."""
    return (np.asarray(a, dtype=float) - b) / np.maximum(np.abs(b), 1e-300)


# ------------------------------------------- the plans against the exact solution
#: The summary of a run's comparison with the exact solution of its horizons
#: (:func:`comparison_metrics`, from the columns of ``exact_comparison.csv``).
COMPARISON_METRICS: tuple[Metric, ...] = (
    Metric("optimality_gap", "",
           "sum |cost_plan - cost_exact| / sum |cost_exact| over the compared horizons (0 when "
           "both are 0, inf when only the exact cost is)"),
    Metric("optimality_gap_propagated", "",
           "sum (cost_propagated - cost_exact) / sum |cost_exact|: the excess cost of the "
           "trajectory the recorded controls give (0 when the exact costs sum to 0)"),
    Metric("plan_distance_median", "m", "median over compared horizons of max |x_plan - x_exact|"),
    Metric("plan_distance_max", "m", "largest max |x_plan - x_exact| of a compared horizon"),
    Metric("residual_plan_max", "m", "max |c_j| of the recorded plans compared"),
    Metric("residual_exact_max", "m", "max |c_j| of the exact solutions"),
    Metric("grad_plan_median", "", "median ||grad Psi|| of the recorded plans compared"),
    Metric("grad_exact_median", "", "median ||grad Psi|| of the exact solutions"),
    Metric("horizons_compared", "", "number of horizons compared"),
    Metric("nlp_horizons", "", "number of compared horizons also solved by the NLP solver"),
    Metric("nlp_cost_rel_diff_max", "",
           "largest |cost_nlp - cost_exact| / |cost_exact| of those horizons"),
    Metric("nlp_plan_distance_max", "m", "largest max |x_plan - x_nlp| of those horizons"),
)


def comparison_metrics(cmp: Mapping[str, np.ndarray]) -> dict[str, float | int]:
    """Every metric of :data:`COMPARISON_METRICS` of the comparison columns
    ``cmp`` (``cost_plan``, ``cost_exact``, ``cost_propagated``,
    ``plan_distance``, ``residual_*``, ``grad_*``, ``cost_nlp``,
    ``plan_distance_nlp``, one entry per compared horizon). The statistics
    ignore non-finite entries (the NaN rule of the diagnostics); the NLP
    columns are NaN on the horizons it did not solve."""
    plan, exact, prop = (column(cmp, c) for c in ("cost_plan", "cost_exact", "cost_propagated"))
    total = float(np.sum(np.abs(exact)))
    if total > 0:
        gap = float(np.sum(np.abs(plan - exact))) / total
        gap_prop = float(np.sum(prop - exact)) / total
    else:
        gap = 0.0 if np.allclose(plan, 0.0) else math.inf
        gap_prop = 0.0
    nlp = column(cmp, "cost_nlp")
    solved = np.isfinite(nlp)
    return {
        "optimality_gap": gap, "optimality_gap_propagated": gap_prop,
        "plan_distance_median": finite_stat(np.median, column(cmp, "plan_distance")),
        "plan_distance_max": finite_stat(np.max, column(cmp, "plan_distance")),
        "residual_plan_max": finite_stat(np.max, column(cmp, "residual_plan")),
        "residual_exact_max": finite_stat(np.max, column(cmp, "residual_exact")),
        "grad_plan_median": finite_stat(np.median, column(cmp, "grad_plan")),
        "grad_exact_median": finite_stat(np.median, column(cmp, "grad_exact")),
        "horizons_compared": int(exact.size),
        "nlp_horizons": int(np.sum(solved)),
        "nlp_cost_rel_diff_max": finite_stat(
            np.max, np.abs(relative_difference(nlp[solved], exact[solved]))),
        "nlp_plan_distance_max": finite_stat(np.max,
                                             column(cmp, "plan_distance_nlp")[solved]),
    }
