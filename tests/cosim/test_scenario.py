"""The scenario tree: paper defaults, TOML loading, overrides, errors naming the key."""

import dataclasses

import pytest

from cosim.errors import UserError
from cosim.scenario import (PAPER_SCENARIO, apply_overrides, load_scenario, parse_override,
                            scenario_from_dict, scenario_to_dict, scenario_to_toml)


def test_paper_defaults():
    s = PAPER_SCENARIO
    assert (s.horizon.G, s.solvers["fpt"]["iterations"], s.solvers["fpt"]["a_opt"]) == (10, 100, -1e-2)
    assert s.solvers["newton"]["tol"] == 1e-9 and s.solvers["fpt"]["tol"] is None
    assert s.horizon.replan_every == s.horizon.G - 2 and s.horizon.start == "chained"
    assert (s.horizon.a_x, s.horizon.alpha_x, s.horizon.a_u, s.horizon.alpha_u, s.horizon.b_u) \
        == (0.5, 6.1, 100.0, 8.0, 100.0)
    assert (s.tracker.lambda_, s.tracker.a_dc, s.tracker.adaptive) == (2.0, -0.5, True)
    assert (s.timing.dt, s.timing.t_end, s.nominal.force) == (1e-3, 5.0, 300.0)
    assert (s.models.plant, s.models.approx, s.models.generator) == ("exact", "approx", "generator")
    assert s.n_steps == 5000
    assert load_scenario() == PAPER_SCENARIO


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER_SCENARIO.horizon.G = 3


def test_toml_file_partial_and_round_trip(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[horizon]\nG = 12\n[fpt]\na_opt = -1e-5\n[plant]\nmap = { u = "F", x = "pos" }\n'
                 '[models]\nplant = { preset = "exact", k = 120 }\n')
    s = load_scenario(f)
    assert s.solvers["fpt"]["a_opt"] == -1e-5 and s.horizon.G == 12
    assert s.solvers["fpt"]["iterations"] == 100
    assert s.plant.map == {"u": "F", "x": "pos"}
    assert s.models.plant == {"preset": "exact", "k": 120}
    g = tmp_path / "back.toml"
    g.write_text(scenario_to_toml(s))
    assert load_scenario(g) == s
    assert scenario_from_dict(scenario_to_dict(s)) == s


@pytest.mark.parametrize("text, key, value", [
    ("fpt.a_opt=-1e-5", "fpt.a_opt", -1e-5),
    ("tracker.adaptive=false", "tracker.adaptive", False),
    ("plant.fmu=my plant.fmu", "plant.fmu", "my plant.fmu"),
    ("horizon.solver=newton", "horizon.solver", "newton"),
    ('plant.fmu="/a/b.fmu"', "plant.fmu", "/a/b.fmu"),
])
def test_parse_override(text, key, value):
    assert parse_override(text) == (key, value)


def test_overrides_strings_and_mapping():
    s = load_scenario(None, ["horizon.G=20", "horizon.replan_every=18", "plant.map.u=F",
                             "models.approx.k=150", "timing.t_end=1"])
    assert s.horizon.G == 20 and s.horizon.replan_every == 18
    assert s.plant.map == {"u": "F"}
    assert s.models.approx == {"preset": "approx", "k": 150}
    assert s.timing.t_end == 1.0 and isinstance(s.timing.t_end, float)
    s2 = apply_overrides(s, {"horizon.start": "measured", "tracker.a_dc": -0.3})
    assert s2.horizon.start == "measured" and s2.tracker.a_dc == -0.3 and s2.horizon.G == 20


@pytest.mark.parametrize("override, needle", [
    ("horizon.nope=1", "'horizon.nope'"),
    ("nope.G=1", "'nope.G'"),
    ("horizon.G=abc", "'horizon.G' must be an integer"),
    ("horizon.G=2.5", "'horizon.G' must be an integer"),
    ("fpt.a_opt=fast", "'fpt.a_opt' must be a number"),
    ("horizon.a_opt=fast", "'fpt.a_opt' must be a number"),      # the older key, named now
    ("fpt.preconditioner=lu", "'fpt.preconditioner' must be one of"),
    ("fpt.nope=1", "'fpt.nope'"),
    ("fpt.iterations=-1", "solver 'fpt': iterations must be an integer >= 0"),
    ("tracker.adaptive=3", "'tracker.adaptive' must be true or false"),
    ("horizon.solver=lbfgs", "'horizon.solver' must be one of"),
    ("horizon.replan_every=9", "'horizon.replan_every'"),
    ("timing.dt=0", "'timing.dt'"),
    ("plant.map.q=z", "'plant.map.q'"),
    ("models.plant.zz=1", "'models.plant.zz'"),
    ("horizon", "KEY=VALUE"),
])
def test_bad_overrides_name_the_key(override, needle):
    with pytest.raises(UserError, match=None) as exc:
        load_scenario(None, [override])
    assert needle in str(exc.value)


def test_bad_toml_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[horizon]\nG = 'ten'\n")
    with pytest.raises(UserError, match="'horizon.G' must be an integer"):
        load_scenario(f)
    f.write_text("[tracker]\nspeed = 1\n")
    with pytest.raises(UserError, match="'tracker.speed'"):
        load_scenario(f)
    f.write_text("[horizon\n")
    with pytest.raises(UserError, match="not valid TOML"):
        load_scenario(f)
    with pytest.raises(UserError, match="does not exist"):
        load_scenario(tmp_path / "missing.toml")


def test_numpy_scalars_are_accepted():
    import numpy as np

    s = apply_overrides(PAPER_SCENARIO, {"horizon.G": np.int64(12), "fpt.a_opt": np.float64(-1e-3),
                                         "tracker.adaptive": np.bool_(False)})
    assert (s.horizon.G, s.solvers["fpt"]["a_opt"], s.tracker.adaptive) == (12, -1e-3, False)
    assert type(s.horizon.G) is int and type(s.tracker.adaptive) is bool


def test_relative_paths_in_a_file_are_relative_to_it(tmp_path):
    (tmp_path / "sub").mkdir()
    f = tmp_path / "sub" / "s.toml"
    f.write_text('[plant]\nfmu = "plants/my.fmu"\n[nominal]\nfile = "/abs/x.csv"\n')
    s = load_scenario(f)
    assert s.plant.fmu == str((tmp_path / "sub" / "plants" / "my.fmu").resolve())
    assert s.nominal.file == "/abs/x.csv"
    assert load_scenario(f, ["plant.fmu=rel.fmu"]).plant.fmu == "rel.fmu"


def test_older_keys_of_solver_settings_are_read_under_their_names_now(tmp_path):
    f = tmp_path / "old.toml"
    f.write_text("[horizon]\na_opt = -1e-5\niterations = 50\nxi_star = 0.8\nnewton_tol = 1e-7\n"
                 "preconditioner = 'identity'\n")
    s = load_scenario(f)
    assert s.solvers["fpt"] == {**PAPER_SCENARIO.solvers["fpt"], "a_opt": -1e-5, "iterations": 50,
                                "xi_star": 0.8, "preconditioner": "identity"}
    assert s.solvers["newton"]["tol"] == 1e-7
    assert load_scenario(None, ["horizon.a_opt=-1e-3"]) == load_scenario(None, ["fpt.a_opt=-1e-3"])
    f.write_text("[horizon]\na_opt = -1e-5\n[fpt]\na_opt = -1e-3\n")
    with pytest.raises(UserError, match="older name of 'fpt.a_opt'"):
        load_scenario(f)


def test_solver_options_and_phi_derived_from_xi_star():
    s = load_scenario(None, ["fpt.xi_star=0.8", "fpt.iterations=7"])
    opts = s.solver_options()
    assert opts.iterations == 7 and opts.phi.fixed_point == pytest.approx(0.8)
    assert s.solver_options("newton").tol == 1e-9


def test_written_scenario_has_one_section_per_solver_and_reads_back(tmp_path):
    import tomllib

    s = load_scenario(None, ["fpt.tol=1e-6", "newton.max_iter=20"])
    text = scenario_to_toml(s)
    data = tomllib.loads(text)
    assert list(data)[3:6] == ["horizon", "fpt", "newton"] and "a_opt" not in data["horizon"]
    assert data["fpt"]["tol"] == 1e-6 and data["newton"]["max_iter"] == 20
    assert "tol" not in tomllib.loads(scenario_to_toml(PAPER_SCENARIO))["fpt"]   # not set
    assert scenario_from_dict(data) == s


def test_models_of_the_family_from_a_table_a_file_or_an_entry_point(tmp_path):
    from cosim.scenario import resolve_model
    from fpt_controller import AffineModel, VanDerPol

    (tmp_path / "sub").mkdir()
    model = AffineModel({"x": -30.0, "v": -0.5, "x^3": -2.0}, {"1": 1.0}, name="duffing")
    (tmp_path / "sub" / "duffing.toml").write_text(model.to_toml())
    f = tmp_path / "s.toml"
    f.write_text('[models]\napprox = "sub/duffing.toml"\n'
                 'generator = { f = { x = -10.0 }, g = { "1" = 1.0 } }\n')
    s = load_scenario(f)
    assert s.models.approx == str(tmp_path / "sub" / "duffing.toml")   # relative to the file
    assert resolve_model(s.models.approx, "approx") == model
    gen = resolve_model(s.models.generator, "generator")
    assert isinstance(gen, AffineModel) and gen.f_terms == {"x": -10.0}
    assert isinstance(resolve_model({"preset": "approx", "k": 120}, "approx"), VanDerPol)
    with pytest.raises(UserError, match="unknown term 'zz'"):
        load_scenario(None, ['models.approx={f={zz=1.0},g={"1"=1.0}}'])
    with pytest.raises(UserError, match="the model file of models.approx 'missing.toml' does "
                       "not exist"):
        load_scenario(None, ['models.approx="missing.toml"'])
    with pytest.raises(UserError, match="cannot import"):
        load_scenario(None, ['models.approx="no_such_module:Model"'])
    with pytest.raises(UserError, match="built-in FMU its parameters"):
        load_scenario(None, ['models.plant="sub/duffing.toml"'.replace("sub", str(tmp_path / "sub"))])


def test_any_value_a_scenario_holds_is_written_and_read_back(tmp_path):
    s = load_scenario(None, ['models.approx={f={x=-1.0,"x^3"=-0.5},g={"1"=2.0},x_range=[-2.0,2.0],'
                             'v_range=[-9.0,9.0]}', 'plant.map={u="F x",x="pos"}',
                             "limits.u_max=inf", "limits.u_min=-50"])
    f = tmp_path / "s.toml"
    f.write_text(scenario_to_toml(s))
    assert load_scenario(f) == s


def test_scenario_to_dict_is_made_once_per_scenario_and_each_call_gets_a_copy():
    from cosim.scenario import _as_dict

    s = apply_overrides(PAPER_SCENARIO, {"plant.map.u": "F", "models.plant.k": 120.0})
    first = scenario_to_dict(s)
    assert first == _as_dict(s)                   # the same dict a fresh conversion gives
    first["plant"]["map"]["u"] = "changed"        # the caller's copy is its own
    first["fpt"]["a_opt"] = 1.0
    again = scenario_to_dict(s)
    assert again == _as_dict(s) and again["plant"]["map"]["u"] == "F"
    assert again is not first and again["plant"] is not first["plant"]
    assert scenario_from_dict(scenario_to_dict(s)) == s


def test_a_pickled_scenario_leaves_the_conversion_behind_and_equals_the_original():
    import pickle

    s = apply_overrides(PAPER_SCENARIO, {"fpt.a_opt": -1e-3})
    bare = len(pickle.dumps(s))
    scenario_to_dict(s)
    assert "_as_dict" in s.__dict__
    data = pickle.dumps(s)
    assert len(data) == bare
    back = pickle.loads(data)
    assert back == s and "_as_dict" not in back.__dict__
    assert scenario_to_dict(back) == scenario_to_dict(s)


def test_a_solver_registered_after_the_conversion_gets_its_section():
    """The conversion kept on a scenario follows the solver registry."""
    from _toy_solver import ToySolver
    from fpt_controller import SOLVERS, register_solver

    s = dataclasses.replace(PAPER_SCENARIO)
    assert "toy" not in scenario_to_dict(s)
    register_solver(ToySolver)
    try:
        assert scenario_to_dict(s)["toy"] == {"step": 0.5, "iterations": 3}
    finally:
        del SOLVERS["toy"]
    assert "toy" not in scenario_to_dict(s)
