"""fpt-cosim identify on real FMUs (tests/models, built by plant_fmu, and one
made by pythonfmu): the fit finds exactly the plant's terms with and without
velocity and acceleration outputs, the scenario it writes runs as is and
tracks, and its horizon settings are those of the trials it timed
(docs/identify.md)."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim.cli import main
from cosim.identify import (CONVERGED_SHARE, ERROR_TIE, HORIZONS, MISS_SHARE, REPLAN_EVERY,
                            TRIAL_TIME, Trial, budget_key, choose_trial, identify,
                            replan_interval)
from cosim.results import load_run
from cosim.scenario import load_scenario, scenario_to_toml
from fpt_controller import AffineModel, preset

#: The identified coefficients are within this of the true ones (relative).
COEF_TOL = 0.01
#: The written scenario's run: RMS(x - x_opt) <= TRACK_TARGET range(x_opt),
#: RMS(x - x_nom) <= NOMINAL_TARGET range(x_nom), CONVERGED_SHARE of the horizons
#: converged (also the share the sizing prefers in its trials).
TRACK_TARGET = 0.02
NOMINAL_TARGET = 0.05
#: Total excitation time of the tests' identifications (s; 4 experiments of 2 s).
DURATION = "8"

#: A mass on a hardening spring, integrated by RK4 sub-steps in Python (pythonfmu):
#: der(v) = -25 x - 4 x^3 - 0.6 v + 2 F.
HARD_SPRING = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class HardSpring(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.F, self.x, self.v = 0.0, 0.0, 0.0
        self.m, self.k, self.k3, self.c = 0.5, 12.5, 2.0, 0.3
        self.register_variable(Real("F", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        self.register_variable(Real("v", causality=Fmi2Causality.output))
        for name in ("m", "k", "k3", "c"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def _acc(self, x, v):
        return (self.F - self.k * x - self.k3 * x ** 3 - self.c * v) / self.m

    def do_step(self, current_time, step_size):
        h = step_size / 4
        x, v = self.x, self.v
        for _ in range(4):
            a1 = self._acc(x, v)
            a2 = self._acc(x + 0.5 * h * v, v + 0.5 * h * a1)
            a3 = self._acc(x + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2)
            a4 = self._acc(x + h * (v + 0.5 * h * a2), v + h * a3)
            x += h / 6 * (v + 2 * (v + 0.5 * h * a1) + 2 * (v + 0.5 * h * a2) + (v + h * a3))
            v += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.x, self.v = x, v
        return True
'''

STIFF = ({"x": -1e4, "v": -10.0}, {"1": 1.0})
SWING = ({"sin(x)": -19.62, "v": -0.4}, {"1": 8.0})
ROTOR = ({"v": -0.5}, {"1": 500.0})
MOVING = ({"x": -50.0, "v": -2.0}, {"1": 1.0})
HARD = ({"x": -25.0, "x^3": -4.0, "v": -0.6}, {"1": 2.0})

#: kind -> (FMU: test model and FMI version, or "pythonfmu"), --map, --u-range, (f, g), options
KINDS = {
    "stiff spring, position only, 1 N": (("stiff_spring", 2), "u=f,x=mass.s", "-1,1", STIFF, ()),
    "stiff spring, position only, 20 kN": (("stiff_spring", 3), "u=f,x=mass.s", "-20000,20000",
                                           STIFF, ()),
    "pendulum, angle and velocity": (("swing", 3), "u=tau,x=phi,v=w", "-0.5,0.5", SWING, ()),
    "pendulum, angle only": (("swing", 2), "u=tau,x=phi", "-0.5,0.5", SWING, ()),
    "inertia in rad and N.m, all outputs": (("rotor", 2), "u=torque.tau,x=inertia.phi,"
                                            "v=inertia.w,a=inertia.a", "-0.01,0.01", ROTOR, ()),
    "inertia, angle only, Model Exchange": (("rotor", 3), "u=torque.tau,x=inertia.phi",
                                            "-0.01,0.01", ROTOR, ("--fmi-interface", "me")),
    "moving start off equilibrium": (("moving_mass", 2), "u=F,x=mass.s,v=mass.v", "-1,1", MOVING,
                                     ()),
    "moving start, position only": (("moving_mass", 3), "u=F,x=mass.s", "-1,1", MOVING, ()),
    "pythonfmu, position only": ("pythonfmu", "u=F,x=x,v=", "-5,5", HARD, ("--isolate",)),
}

#: The kinds whose written scenario is run here. Every kind is identified with
#: the fixed horizon settings (--no-sizing): the sized ones follow CPU times
#: measured on the machine, so a run's convergence would follow its load (the
#: sizing itself: test_the_written_horizon_settings_are_those_of_the_trial_chosen).
RUN = ("pendulum, angle and velocity", "stiff spring, position only, 20 kN",
       "pythonfmu, position only", "moving start off equilibrium")


@pytest.fixture(scope="module")
def pythonfmu_fmu(tmp_path_factory):
    pytest.importorskip("pythonfmu")
    d = tmp_path_factory.mktemp("pythonfmu")
    script = d / "HardSpring.py"
    script.write_text(textwrap.dedent(HARD_SPRING))
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(d)],
                   check=True, capture_output=True, cwd=d)
    return d / "HardSpring.fmu"


@pytest.fixture(scope="module")
def identified(tmp_path_factory, build_fmu, request):
    """kind -> (the written scenario, the identified model, the report), once per kind."""
    done = {}

    def get(kind):
        if kind not in done:
            fmu, mapping, u_range, _, extra = KINDS[kind]
            path = request.getfixturevalue("pythonfmu_fmu") if fmu == "pythonfmu" \
                else build_fmu(*fmu)
            out = tmp_path_factory.mktemp("identify") / "ident.toml"
            code = main(["identify", str(path), "--map", mapping, "--out", str(out),
                         f"--u-range={u_range}", "--duration", DURATION, "--no-plots", *extra,
                         "--no-sizing"])
            assert code == 0
            done[kind] = (out, AffineModel.from_toml(out.with_name("ident_model.toml")))
        return done[kind]
    return get


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_identify_finds_exactly_the_true_terms(kind, identified):
    out, model = identified(kind)
    f, g = KINDS[kind][3]
    assert set(model.f_terms) == set(f) and set(model.g_terms) == set(g), \
        (dict(model.f_terms), dict(model.g_terms))
    for got, want in ((model.f_terms, f), (model.g_terms, g)):
        for term, c in want.items():
            assert got[term] == pytest.approx(c, rel=COEF_TOL), term
    s = load_scenario(out)
    assert (s.nominal.hold, s.nominal.join > 0, s.nominal.offset_from_plant) == (True, True, True)


@pytest.fixture(scope="module")
def ran(identified):
    done = {}

    def get(kind):
        if kind not in done:
            out, _ = identified(kind)
            s = load_scenario(out)
            assert main(["run", "--config", str(out), "--no-plots", "--no-progress"]) == 0
            done[kind] = (s, load_run(s.output.dir))
        return done[kind]
    return get


def _ratio(a, b):
    return math.sqrt(float(np.mean((a - b) ** 2))) / float(np.ptp(b))


@pytest.mark.parametrize("kind", RUN)
def test_the_written_scenario_tracks(kind, ran):
    s, run = ran(kind)
    steps = run.steps
    u, x = steps["u"], steps["x"]
    assert np.all(u >= s.limits.u_min) and np.all(u <= s.limits.u_max)
    assert steps["x_nom"][0] == x[0]                  # the nominal starts where the plant is
    track, nominal = _ratio(x, steps["x_opt"]), _ratio(x, steps["x_nom"])
    print(f"{kind}: tracking {track:.3g} (target {TRACK_TARGET}), nominal {nominal:.3g}")
    assert track <= TRACK_TARGET
    assert nominal <= NOMINAL_TARGET


@pytest.mark.parametrize("kind", RUN)
def test_the_written_scenarios_horizons_converge(kind, ran):
    _, run = ran(kind)
    meta = run.meta["summary"]
    assert meta["horizons_converged"] >= CONVERGED_SHARE * meta["n_horizons"]


def test_the_plants_units_reach_the_run(ran):
    s, run = ran("pendulum, angle and velocity")
    assert run.meta["units"]["x"] == "rad" and run.meta["units"]["u"] == "N.m"


def test_the_built_in_plant_gives_table1_exact(build_fmu, tmp_path, capsys):
    out = tmp_path / "ident.toml"
    assert main(["identify", str(build_fmu("vanderpol", 2)), "--map", "u=u,x=x,v=v,a=a",
                 "--out", str(out), "--u-range=-400,400", "--duration", DURATION,
                 "--no-plots"]) == 0
    model = AffineModel.from_toml(tmp_path / "ident_model.toml")
    exact = preset("exact").as_affine()
    assert set(model.f_terms) == set(exact.f_terms) and set(model.g_terms) == set(exact.g_terms)
    for got, want in ((model.f_terms, exact.f_terms), (model.g_terms, exact.g_terms)):
        for term, c in want.items():
            assert got[term] == pytest.approx(c, rel=1e-9), term
    text = capsys.readouterr().out
    assert "probe: gain" in text and "x^2*v -1.2" in text and str(out) in text


def test_the_written_scenario_round_trips(identified, tmp_path):
    out, _ = identified("moving start off equilibrium")
    s = load_scenario(out)
    assert scenario_to_toml(s) == out.read_text().split("\n", 1)[1]
    assert s.models.approx == str(out.with_name("ident_model.toml"))
    assert (s.limits.u_min, s.limits.u_max) == (-1.0, 1.0)


def test_without_a_velocity_output_the_scenario_starts_the_estimate_at_the_plants_velocity(
        identified):
    """moving_mass starts at 1 m/s; mapped without mass.v, the controller's
    velocity estimate starts from the velocity the free run fitted to the positions."""
    out, _ = identified("moving start, position only")
    assert load_scenario(out).plant.v0 == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("fmu, args, message", [
    # the free motion of an undamped stiff spring from 0.5 m never dies down: 1 N is lost in it
    (("stiff_spring", 2), ["--map", "u=f,x=mass.s", "--u-range=-1,1", "--param", "damper.d=0"],
     r"the force range \[-1, 1\] reaches .*does not die down.*--u-range=-\d"),
    # relative degree 1: the position follows the force through a first-order lag
    (("firstorder", 2), ["--map", "u=V_in,x=q,v=", "--u-range=-5,5"], "may be of first order"),
    # direct feedthrough of the force into the position
    (("feedthrough", 2), ["--map", "u=F_in,x=y,v=,a=", "--u-range=-5,5"],
     "may not be second order"),
])
def test_a_plant_that_gives_no_good_model_is_refused_with_what_to_try(build_fmu, tmp_path, capsys,
                                                                       fmu, args, message):
    out = tmp_path / "i.toml"
    assert main(["identify", str(build_fmu(*fmu)), *args, "--out", str(out), "--duration",
                 DURATION, "--no-plots"]) != 0
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "Traceback" not in err
    assert re.search(message, err), err
    assert not out.exists()


@pytest.mark.parametrize("args, message", [
    (["missing.fmu", "--map", "u=F,x=pos"], "does not exist"),
    (["{duffing}", "--map", "u=F,x=nope"], "no variable 'nope'"),
    (["{duffing}", "--map", "u=F,x=pos", "--u-range=3,1"], "LO < HI"),
    (["{duffing}", "--map", "u=F,x=pos", "--u-range=abc"], "is not LO,HI"),
    (["{duffing}", "--map", "u=F,x=pos", "--duration", "0"], "--duration"),
])
def test_bad_inputs_are_refused(build_fmu, tmp_path, capsys, args, message):
    args = [a.replace("{duffing}", str(build_fmu("duffing", 2))) for a in args]
    assert main(["identify", *args, "--out", str(tmp_path / "i.toml")]) != 0
    assert message in capsys.readouterr().err
    assert not (tmp_path / "i.toml").exists()


# --- real time by construction --------------------------------------------------------------

def _trial(G, cpu_p99, error, budget=10, over_step=0.0, converged=1.0):
    return Trial(G, REPLAN_EVERY, budget, 125, cpu_p99, cpu_p99, cpu_p99 / budget, over_step,
                 converged, budget, error)


LIMIT = 5e-4


@pytest.mark.parametrize("trials, chosen, says", [
    # the longest of those within ERROR_TIE of the best nominal error that fit
    ([_trial(100, 4e-4, 1e-3), _trial(50, 3e-4, 1.05e-3), _trial(25, 2e-4, 2e-3)], 100,
     "within 0.5 ms"),
    ([_trial(100, 4e-4, 1e-2), _trial(50, 3e-4, 1e-3), _trial(25, 2e-4, 0.99e-3 / ERROR_TIE)],
     25, "within"),
    # one that does not fit, or whose trial failed, is not chosen however good
    ([_trial(100, 6e-4, 1e-4), _trial(50, 3e-4, math.inf), _trial(25, 2e-4, 1e-2)], 25,
     "within"),
    # one whose horizons converge is preferred to a better one whose do not
    ([_trial(100, 4e-4, 1e-3, converged=0.9), _trial(50, 3e-4, 2e-3)], 50, "within"),
    ([_trial(100, 4e-4, 1e-3, converged=0.9), _trial(50, 3e-4, 2e-3, converged=0.5)], 100,
     "within"),
    # of those that follow the nominal alike, the one that converges most often
    ([_trial(100, 4e-4, 1e-3, converged=0.5), _trial(25, 2e-4, 1.05e-3, converged=0.8)], 25,
     "within"),
    # none fits: the fastest, and the sentence says so
    ([_trial(100, 9e-4, 1e-4, budget=1), _trial(50, 7e-4, 1e-4, budget=1)], 50,
     "no horizon length fits"),
])
def test_the_horizon_is_chosen_among_the_trials_that_fit(trials, chosen, says):
    trial, note = choose_trial(trials, LIMIT)
    assert trial.G == chosen and says in note


@pytest.mark.parametrize("over_step, G, R", [
    (0.0, 100, REPLAN_EVERY),
    (0.5 * REPLAN_EVERY * MISS_SHARE, 100, REPLAN_EVERY),
    (20 * MISS_SHARE, 100, 20),              # 2 % of the re-plans too slow: re-plan less often
    (1.0, 25, 23),                           # at most G - 2
])
def test_the_replanning_interval_keeps_the_misses_within_their_share(over_step, G, R):
    assert replan_interval(_trial(G, 1e-4, 1e-3, over_step=over_step)) == R


def test_the_written_horizon_settings_are_those_of_the_trial_chosen(build_fmu, tmp_path):
    """The inertia (rad, N.m) with all outputs: the trials timed on its model, one
    per horizon length, and the scenario written with the chosen one's."""
    out = tmp_path / "ident.toml"
    result = identify(build_fmu("rotor", 2), {"u": "torque.tau", "x": "inertia.phi",
                                              "v": "inertia.w", "a": "inertia.a"},
                      out=out, u_range=(-0.01, 0.01), duration=float(DURATION), plot=False)
    sizing, s = result.sizing, load_scenario(out)
    assert [t.G for t in sizing.trials] == list(HORIZONS) and sizing.chosen in sizing.trials
    assert (s.horizon.G, s.horizon.replan_every) == (sizing.chosen.G,
                                                     replan_interval(sizing.chosen))
    key = budget_key(s.horizon.solver)
    assert sizing.settings == {"horizon.G": s.horizon.G,
                               "horizon.replan_every": s.horizon.replan_every,
                               key: s.solvers[s.horizon.solver][key.split(".")[1]]}
    assert (sizing.chosen, sizing.note) == choose_trial(sizing.trials, sizing.limit)
    for t in sizing.trials:
        assert t.budget >= 1 and t.iterations_max <= t.budget
        assert t.replans == math.ceil(round(TRIAL_TIME / s.timing.dt) / t.R)
        assert 0.0 <= t.converged <= 1.0 and t.nominal_error > 0.0


def test_without_sizing_the_settings_are_the_fixed_ones(identified):
    out, _ = identified("inertia in rad and N.m, all outputs")
    s = load_scenario(out)
    key = budget_key(s.horizon.solver).split(".")[1]
    assert (s.horizon.G, s.horizon.replan_every) == (max(HORIZONS), REPLAN_EVERY)
    assert s.solvers[s.horizon.solver][key] == load_scenario(None).solvers[s.horizon.solver][key]
