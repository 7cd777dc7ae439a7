"""The trade-off figure: point labels that do not overlap, and a reference point."""

import numpy as np

from cosim import plots


def _overlap(a, b) -> float:
    return max(0.0, min(a.x1, b.x1) - max(a.x0, b.x0)) * max(0.0, min(a.y1, b.y1) - max(a.y0, b.y0))


def test_labels_of_crowded_points_do_not_overlap():
    plt = plots._pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    # points of two series close together, as the trade-off study gives at small A_x
    pts = [(80.0 + 2 * i, 1.0 + 0.01 * i, f"A_u={50 * (i + 1)}") for i in range(5)]
    pts += [(81.0 + 2 * i, 1.005 + 0.01 * i, f"A_u={50 * (i + 1)}") for i in range(5)]
    ax.plot([p[0] for p in pts], [p[1] for p in pts], "o")
    ax.set_xlim(70, 100)
    ax.set_ylim(0.9, 1.2)
    fig.tight_layout()
    boxes = plots._place_labels(fig, ax, [(x, y, t, "k") for x, y, t in pts])
    plt.close(fig)
    assert len(boxes) == len(pts)
    worst = max(_overlap(a, b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    assert worst == 0.0


def test_tradeoff_with_reference_point(tmp_path):
    series = {"A_x = 0.5 m": [(50.0, 1.2, "A_u=50"), (90.0, 1.0, "A_u=100"),
                              (np.nan, 0.5, "dropped")]}
    out = plots.plot_tradeoff(series, tmp_path / "t.png", "peak", "rms", "title",
                              reference=[(1491.0, 0.13, "paper")], logx=True, logy=True)
    assert out.is_file() and out.stat().st_size > 1000
