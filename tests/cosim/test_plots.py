"""The run figures: min/max decimation of long lines, and drawing in two processes."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.cli import main
from cosim.plots import FIGURES, decimate, plot_run
from cosim.results import load_run


def _columns(t, y, edges):
    """min and max of y within each pixel column [edges[i], edges[i+1])."""
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (t >= a) & (t < b)
        out.append((np.nanmin(y[sel]), np.nanmax(y[sel])) if sel.any() else None)
    return out


def test_decimation_keeps_every_column_extent_and_the_ends():
    rng = np.random.default_rng(3)
    n, columns = 50_003, 300
    t = np.arange(n) * 1e-3
    y = np.cumsum(rng.normal(size=n))
    y[12_345] = 1e3          # a single-sample peak
    y[40_000] = -1e3
    td, yd = decimate(t, y, columns)
    assert td.size <= 4 * columns < n
    assert np.all(np.diff(td) > 0)                       # time order, no repeats
    assert (td[0], yd[0], td[-1], yd[-1]) == (t[0], y[0], t[-1], y[-1])
    assert yd.max() == 1e3 and yd.min() == -1e3
    # every kept sample is an original sample
    idx = np.searchsorted(t, td)
    assert np.array_equal(y[idx], yd)
    # per pixel column (the same split as the decimation) the extent is unchanged
    edges = np.linspace(0, n, columns + 1).astype(int)
    for i in range(columns):
        a, b = edges[i], edges[i + 1]
        sel = (idx >= a) & (idx < b)
        assert yd[sel].min() == y[a:b].min() and yd[sel].max() == y[a:b].max()


def test_short_series_and_nan_samples():
    t = np.arange(100.0)
    y = np.sin(t)
    td, yd = decimate(t, y, 30)
    assert td is t and yd is y                            # 100 <= 4 * 30: drawn whole
    y = np.sin(np.arange(10_000.0))
    y[5000:5100] = np.nan
    td, yd = decimate(np.arange(10_000.0), y, 100)
    assert np.nanmax(yd) == np.nanmax(y) and np.nanmin(yd) == np.nanmin(y)
    assert np.isfinite(yd).sum() > 300


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("plots") / "run"
    assert main(["run", "--model-plant", "--t-end", "0.3", "--out", str(out), "--quiet",
                 "--no-plots"]) == 0
    return out


def test_two_processes_draw_the_same_figures_as_one(run_folder, tmp_path):
    data = load_run(run_folder)
    one = plot_run(data, tmp_path / "one", jobs=1)
    two = plot_run(data, tmp_path / "two", jobs=2)
    assert [p.name for p in one] == [p.name for p in two] == list(FIGURES)
    for a, b in zip(one, two):
        assert a.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert a.read_bytes() == b.read_bytes(), a.name


def test_run_draws_its_figures_from_memory_as_plot_does_from_the_folder(run_folder, tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--model-plant", "--t-end", "0.3", "--out", str(out), "--quiet"]) == 0
    assert main(["plot", str(out), "-o", str(tmp_path / "again")]) == 0
    for name in FIGURES:
        assert (out / name).read_bytes() == (tmp_path / "again" / name).read_bytes(), name


def test_figure_process_draws_what_plot_run_draws(run_folder, tmp_path):
    from cosim.plots import FigureProcess

    data = load_run(run_folder)
    here = plot_run(data, tmp_path / "here", jobs=1)
    proc = FigureProcess.start()
    assert proc is not None                      # Linux: fork exists
    there = proc.draw(data, tmp_path / "there")
    assert [p.name for p in there] == [p.name for p in here]
    for a, b in zip(here, there):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert not proc._proc.is_alive() and proc._proc.exitcode == 0


def test_figure_process_ends_without_drawing_and_its_loss_is_drawn_here(run_folder, tmp_path):
    from cosim.plots import FigureProcess

    idle = FigureProcess.start()
    idle.close()
    assert not idle._proc.is_alive()
    idle.close()                                  # twice is harmless
    lost = FigureProcess.start()
    lost._proc.kill()
    lost._proc.join()
    paths = lost.draw(load_run(run_folder), tmp_path / "fallback")
    assert [p.name for p in paths] == list(FIGURES) and all(p.is_file() for p in paths)


@pytest.mark.parametrize("n, columns", [(50_003, 300), (10_000, 64), (200_000, 700)])
def test_decimation_by_groups_of_columns_picks_what_the_whole_line_picks(n, columns):
    """A line read a group of pixel columns at a time (and a difference of two
    columns computed a slice at a time) keeps exactly the samples of one pass
    over the whole line."""
    from cosim.plots import Difference, _picks

    rng = np.random.default_rng(n)
    t = np.arange(n) * 1e-3
    a, b = np.cumsum(rng.normal(size=n)), rng.normal(size=n)
    a[rng.integers(0, n, 20)] = np.nan
    edges = np.linspace(0, n, columns + 1).astype(np.intp)
    whole = _picks(a - b, edges)
    whole = whole[np.concatenate(([True], whole[1:] != whole[:-1]))]
    td, yd = decimate(t, Difference(a, b), columns)
    np.testing.assert_array_equal(td, t[whole])
    np.testing.assert_array_equal(yd, (a - b)[whole])
    np.testing.assert_array_equal(decimate(t, a - b, columns)[1], yd)


def test_a_cloud_of_dots_keeps_one_dot_per_pixel_it_covers():
    from cosim.plots import thin_dots

    rng = np.random.default_rng(7)
    x = rng.random((20_000, 8)) * 10
    y = np.sin(x) + 0.01 * rng.normal(size=x.shape)
    y[3, 4] = np.nan
    columns, rows = 300, 200
    xd, yd = thin_dots(x, y, columns, rows)
    finite = np.isfinite(y.ravel())
    fx, fy = x.ravel()[finite], y.ravel()[finite]

    def cells(u, v):
        cx = np.minimum(((u - fx.min()) / (fx.max() - fx.min()) * columns).astype(int),
                        columns - 1)
        cy = np.minimum(((v - fy.min()) / (fy.max() - fy.min()) * rows).astype(int), rows - 1)
        return set(zip(cx.tolist(), cy.tolist()))

    assert cells(xd, yd) == cells(fx, fy)           # every covered pixel, once
    assert len(xd) == len(cells(fx, fy)) < fx.size
    small = thin_dots(x[:10], y[:10], columns, rows)
    assert small[0].size == 80                      # few dots: drawn whole
