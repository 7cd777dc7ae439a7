"""What the run figures say: the paper's figure number on each, the plant's own
units on the axes (the same table as the summary, cosim.signals.plant_units), and
a panel without data replaced by the reason."""

from __future__ import annotations

import re

import pytest

from cosim.cli import main
from cosim.plots import FIGURES, run_figure
from cosim.results import load_run
from cosim.signals import plant_units

PENDULUM = ["--map", "u=tau,x=phi,v=omega,a=alpha", "-s", "nominal.shape=sine",
            "-s", "nominal.amplitude=0.1", "-s", "nominal.period=2",
            "-s", 'models.approx={f={v=-0.4,"sin(x)"=-23.544},g={"1"=20.0}}',
            "-s", "horizon.a_x=0.01", "-s", "horizon.a_u=0.5"]


def _texts(fig) -> list[str]:
    out = [fig._suptitle.get_text()] if fig._suptitle else []
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        out += [t.get_text() for t in ax.texts]
    return out


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "run"
    assert main(["run", "--model-plant", "--t-end", "0.1", "-o", str(out), "-q", "--no-plots"]) == 0
    return load_run(out)


@pytest.fixture(scope="module")
def pendulum_run(build_fmu, tmp_path_factory):
    out = tmp_path_factory.mktemp("pendulum") / "run"
    assert main(["run", "--plant", str(build_fmu("pendulum", 2)), *PENDULUM, "--t-end", "0.1",
                 "-o", str(out), "-q", "--no-plots"]) == 0
    return load_run(out)


@pytest.mark.parametrize("name", FIGURES)
def test_every_figure_carries_its_paper_number(paper_run, name):
    number = re.match(r"fig(\d)_", name).group(1)
    titles = [ax.get_title() for ax in run_figure(paper_run, name).axes]
    assert any(re.search(rf"\bFig\. (\d/)?{number}\b", t) for t in titles), titles


def test_a_run_without_eigenvalues_says_why_in_place_of_fig6(paper_run):
    fig = run_figure(paper_run, "fig6_eigenvalues.png")
    (ax,) = fig.axes
    assert not ax.axison and not ax.lines
    assert any("--eigenvalues" in t.get_text() for t in ax.texts)


def test_a_run_with_eigenvalues_draws_them(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--model-plant", "--t-end", "0.05", "-o", str(out), "-q", "--no-plots",
                 "--eigenvalues"]) == 0
    (ax,) = run_figure(load_run(out), "fig6_eigenvalues.png").axes
    assert ax.axison and len(ax.lines) == 2 and not ax.texts


def test_panels_without_plans_say_why(paper_run):
    data = type(paper_run)(paper_run.path, paper_run.steps, paper_run.horizons, {},
                           paper_run.meta)
    fig = run_figure(data, "fig7_multipliers_controls.png")
    empty = [ax for ax in fig.axes if not ax.axison]
    assert len(empty) == 2 and all("horizons_detail.npz" in ax.texts[0].get_text()
                                   for ax in empty)
    history = run_figure(data, "fig3_grad_norm.png").axes[1]
    assert not history.axison and "horizons_detail.npz" in history.texts[0].get_text()


@pytest.mark.parametrize("name, label, role", [
    ("fig2_trajectories.png", "position", "x"),
    ("fig2_trajectories.png", "error", "x"),
    ("fig4_realised_vs_optimised.png", "x - x^{opt}", "x"),
    ("fig5_accelerations.png", "acceleration", "xdd"),
    ("fig7_multipliers_controls.png", "planned $u_j$", "u"),
    ("fig7_multipliers_controls.png", "applied force", "u"),
])
def test_the_axes_carry_the_plants_units(pendulum_run, paper_run, name, label, role):
    units = plant_units(pendulum_run.meta["fmu"]["units"])
    assert pendulum_run.meta["units"] == units and units["x"] == "rad" and units["u"] == "N.m"
    for run, unit in ((pendulum_run, units[role]), (paper_run, plant_units(None)[role])):
        labels = [t for t in _texts(run_figure(run, name)) if label in t]
        assert labels and all(t.endswith(f"({unit})") for t in labels), labels
