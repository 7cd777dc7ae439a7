"""The one-screen summary of a run (cosim.summary): the optimiser's lines say how
the horizons ended (a fixed budget as one), the force line why applied and planned
differ, the deadline line what dt was and what a miss means. Runs of the in-process
model (the lines are about the controller; the FMU plant is not involved)."""

import dataclasses

import numpy as np
import pytest

from cosim.master import run
from cosim.scenario import load_scenario
from cosim.summary import FORCE_AGREEMENT, format_summary

SHORT = ["plant.kind=model", "timing.t_end=0.2", "output.progress=off", "output.plots=false"]


@pytest.fixture(scope="module")
def fpt_run():
    return run(load_scenario(None, SHORT))


@pytest.fixture(scope="module")
def newton_run():
    return run(load_scenario(None, SHORT + ["horizon.solver=newton"]))


def _line(text: str, start: str) -> str:
    return next(line for line in text.splitlines() if line.startswith(start))


def test_fpt_with_its_fixed_budget_says_so_and_how_far_the_gradient_fell(fpt_run):
    hz = fpt_run.horizons
    n = len(hz["status"])
    assert set(hz["status"]) == {"max_iter"} and set(hz["iterations"]) == {100}
    reduction = float(np.median(hz["grad_norm_first"] / hz["grad_norm_last"]))
    line = _line(format_summary(fpt_run), "optimiser (fpt)")
    assert line == (f"optimiser (fpt)     100 iterations per horizon (fixed), ||grad Psi|| "
                    f"reduced {reduction:.3g}-fold (median over {n} horizons)")
    assert "converged" not in line and "max_iter" not in line


def test_fpt_with_a_tolerance_counts_its_converged_horizons():
    r = run(load_scenario(None, SHORT + ["fpt.tol=0.03"]))
    st = list(r.horizons["status"])
    assert 0 < st.count("converged") < len(st)
    line = _line(format_summary(r), "optimiser (fpt)")
    assert line.startswith(f"optimiser (fpt)     converged {st.count('converged')} of {len(st)} "
                           "horizons in median")
    for other in ("max_iter", "diverged"):
        assert (f"{other} {st.count(other)}" in line) == (other in st)


def test_newton_says_how_many_horizons_converged(newton_run):
    hz = newton_run.horizons
    n, done = len(hz["status"]), int(np.sum(hz["status"] == "converged"))
    line = _line(format_summary(newton_run), "optimiser (newton)")
    assert line.startswith(f"optimiser (newton)  converged {done} of {n} horizons in median "
                           f"{np.median(hz['iterations']):g} iterations (max {hz['iterations'].max():g})")
    assert done == n


def test_newton_names_the_horizons_that_ended_otherwise():
    r = run(load_scenario(None, SHORT + ["horizon.solver=newton", "newton.max_iter=1"]))
    hz = r.horizons
    n, done = len(hz["status"]), int(np.sum(hz["status"] == "converged"))
    stopped = int(np.sum(hz["status"] == "max_iter"))
    assert stopped > 0
    line = _line(format_summary(r), "optimiser (newton)")
    assert f"converged {done} of {n} horizons" in line and line.endswith(f"; max_iter {stopped}")


def _with(r, **summary):
    return dataclasses.replace(r, summary={**r.summary, **summary})


@pytest.mark.parametrize("applied, planned, saturated, reason", [
    (1491.0, 3.9e-8, 0, "the tracker's correction"),
    (100.0, 100.0 * (1 - FORCE_AGREEMENT) + 1e-9, 0, None),     # within the agreement
    (80.0, 100.0, 12, "clipped the applied force to the limits"),
    (80.0, 100.0, 0, "the tracker's correction"),
])
def test_the_force_line_gives_applied_and_planned_and_why_they_differ(
        fpt_run, applied, planned, saturated, reason):
    r = _with(fpt_run, peak_force=applied, peak_planned_u=planned, saturated_steps=saturated)
    line = _line(format_summary(r), "force ")
    assert line.startswith(f"force               peak |u| applied {applied:.4g} N, planned "
                           f"{planned:.4g} N")
    assert (reason in line) if reason else line.endswith("N")


def test_the_force_line_of_the_paper_run_names_the_tracker(fpt_run):
    line = _line(format_summary(fpt_run), "force ")
    assert fpt_run.summary["peak_force"] > 10 * fpt_run.summary["peak_planned_u"]
    assert "the tracker's correction" in line


@pytest.mark.parametrize("misses, realtime, meaning", [
    (0, 0.0, None),
    (3, 0.0, "simulated time waits for the controller in a co-simulation, so a miss changes "
             "no result"),
    (3, 1.0, "paced to the wall clock, so a miss delays the steps after it"),
])
def test_the_deadline_line_says_what_dt_was_and_what_a_miss_means(fpt_run, misses, realtime,
                                                                  meaning):
    r = _with(fpt_run, deadline_misses=misses)
    r = dataclasses.replace(r, scenario=dataclasses.replace(
        r.scenario, master=dataclasses.replace(r.scenario.master, realtime=realtime)))
    text = format_summary(r)
    assert _line(text, "controller time").endswith("per step of dt = 1 ms")
    line = _line(text, "deadline misses")
    n = r.summary["n_steps"]
    assert line.startswith(f"deadline misses     {misses} of {n} steps took longer than dt")
    assert (meaning in line) if meaning else line.endswith("than dt")
