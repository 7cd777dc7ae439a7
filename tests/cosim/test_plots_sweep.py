"""plot-sweep's figure (cosim.plots.sweep_figure): every group in the legend, the
failed runs marked where their value lies, the counts in the title."""

from __future__ import annotations

import pytest

from cosim.plots import FAILED_MARKER, sweep_figure


def _rows(failed_when):
    """Rows as summary.csv gives them: a grid of fpt.a_opt x tracker.adaptive."""
    rows = []
    for a_opt in (-1e-5, -1e-4, -1e-3, -1e-2):
        for adaptive in (True, False):
            bad = failed_when(a_opt, adaptive)
            rows.append({"fpt.a_opt": a_opt, "tracker.adaptive": adaptive,
                         "status": "fmu_error" if bad else "ok",
                         "rms_track_err": 15.0 if bad else 0.01 + abs(a_opt)})
    return rows


def _markers(ax):
    """The failed runs' points: the scatter collections drawn with the marker."""
    return [c for c in ax.collections if c.get_label().endswith("failed")
            or c.get_label().endswith("(all failed)")]


@pytest.mark.parametrize("failed_when, labels, n_failed", [
    (lambda a, adaptive: not adaptive,
     ["tracker.adaptive = false (all failed)", "tracker.adaptive = true"], 4),
    (lambda a, adaptive: not adaptive and a < -1e-3,
     ["tracker.adaptive = false", "tracker.adaptive = false: failed",
      "tracker.adaptive = true"], 1),
    (lambda a, adaptive: False, ["tracker.adaptive = false", "tracker.adaptive = true"], 0),
])
def test_both_groups_are_drawn_and_the_failed_runs_marked(failed_when, labels, n_failed):
    rows = _rows(failed_when)
    fig = sweep_figure(rows, metric="rms_track_err", x="fpt.a_opt", by="tracker.adaptive",
                       logx=True, logy=True)
    (ax,) = fig.axes
    assert sorted(t.get_text() for t in ax.get_legend().get_texts()) == sorted(labels)
    marked = _markers(ax)
    assert sum(len(c.get_offsets()) for c in marked) == n_failed
    for c in marked:
        assert all(y == 15.0 for _, y in c.get_offsets())   # at the value it recorded
    title = ax.get_title()
    assert title.startswith(f"rms_track_err: {len(rows) - n_failed} runs ok")
    assert (f"{n_failed} failed (marked {FAILED_MARKER})" in title) == bool(n_failed)


def test_runs_without_a_value_are_counted_not_drawn():
    rows = _rows(lambda a, adaptive: not adaptive)
    rows[1]["rms_track_err"] = float("nan")
    rows[3]["rms_track_err"] = ""
    (ax,) = sweep_figure(rows, metric="rms_track_err", x="fpt.a_opt",
                         by="tracker.adaptive").axes
    assert sum(len(c.get_offsets()) for c in _markers(ax)) == 2
    assert ax.get_title().endswith("2 without a value, not shown")
