"""A solver added as one file plus one registry line reaches every part of the
program: scenario, command line, master, recorder, figures, docs tables."""

import json


from cosim.cli import build_parser, main
from cosim.docs import scenario_table, solvers_table
from cosim.scenario import PAPER_SCENARIO, load_scenario, scenario_to_toml



def test_a_registered_solver_runs_through_fpt_cosim_run(toy, tmp_path):
    out = tmp_path / "run"
    code = main(["run", "--model-plant", "--t-end", "0.03", "--solver", "toy",
                 "--set", "toy.step=0.25", "--set", "toy.iterations=2", "--out", str(out),
                 "--quiet"])
    assert code == 0
    meta = json.loads((out / "run.json").read_text())
    assert meta["scenario"]["horizon"]["solver"] == "toy"
    assert meta["scenario"]["toy"] == {"step": 0.25, "iterations": 2}
    header, *rows = (out / "horizons.csv").read_text().splitlines()
    assert len(rows) == 4                                   # 30 steps, a plan every 8
    assert all(r.split(",")[header.split(",").index("iterations")] == "2" for r in rows)
    assert meta["summary"]["n_horizons"] == 4
    # the figures name the option the solver declares for titles
    assert (out / "fig2_trajectories.png").is_file()
    from cosim.plots import _title
    from cosim.results import load_run
    assert _title(load_run(out)).startswith("toy, step = 0.25, G = 10")
    # the resolved scenario file reruns as it is
    again = load_scenario(out / "scenario.toml")
    assert again.horizon.solver == "toy" and again.solvers["toy"]["step"] == 0.25


def test_a_registered_solver_is_offered_by_the_cli_and_documented(toy):
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    solver_flag = next(a for a in run._actions if a.dest == "horizon.solver")
    assert "toy" in solver_flag.choices and "a few plain gradient steps" in solver_flag.help
    assert "| `toy` | `ToyOptions` |" in solvers_table()
    assert "#### `[toy]`" in scenario_table() and "| `toy.step` | `0.5` |" in scenario_table()
    assert "[toy]" in scenario_to_toml(PAPER_SCENARIO)


def test_unknown_solver_and_unknown_option_are_clear_errors(toy, capsys):
    assert main(["run", "--model-plant", "--set", "horizon.solver=nope", "--quiet"]) == 2
    assert "'horizon.solver' must be one of 'fpt', 'newton', 'projected', 'toy'" in capsys.readouterr().err
    assert main(["run", "--model-plant", "--set", "toy.speed=1", "--quiet"]) == 2
    assert "unknown setting 'toy.speed' (known in toy: iterations, step)" in capsys.readouterr().err
