"""fpt-cosim identify on real FMUs: the fit recovers the plant's equation, and
the scenario it writes runs as is and tracks (docs/identify.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.cli import main
from cosim.results import load_run
from cosim.scenario import load_scenario, scenario_to_toml
from fpt_controller import AffineModel, TERMS, preset
from fpt_controller.identify import differentiate, excitation, fit_affine, free_run, nrmse, stlsq
from fpt_controller.models import term_matrix

#: newton's figure on the built-in plant (RMS(x - x_opt)/range(x_opt) = 0.19 %), doubled
TRACK_TARGET = 0.0038
NOMINAL_TARGET = 0.05


def _identify(tmp_path, fmu, mapping, u_range, *extra):
    out = tmp_path / "ident.toml"
    code = main(["identify", str(fmu), "--map", mapping, "--out", str(out),
                 f"--u-range={u_range}", "--duration", "8", "--no-plots", *extra])
    assert code == 0
    return out


def test_the_built_in_plant_gives_table1_exact(build_fmu, tmp_path, capsys):
    out = _identify(tmp_path, build_fmu("vanderpol", 2), "u=u,x=x,v=v,a=a", "-400,400")
    model = AffineModel.from_toml(tmp_path / "ident_model.toml")
    exact = preset("exact").as_affine()
    assert set(model.f_terms) == set(exact.f_terms) and set(model.g_terms) == set(exact.g_terms)
    for got, want in ((model.f_terms, exact.f_terms), (model.g_terms, exact.g_terms)):
        for term, c in want.items():
            assert got[term] == pytest.approx(c, rel=1e-3), term
    text = capsys.readouterr().out
    assert "NRMSE of xdd" in text and "x^2*v -1.2" in text and str(out) in text


@pytest.mark.parametrize("name, version, mapping, u_range, extra", [
    ("msd", 2, "u=F_act,x=s,v=s_dot,a=s_ddot", "-10,10", ["--fmi-interface", "me"]),
    ("duffing", 2, "u=F,x=pos,v=vel,a=acc", "-20,20", []),
    ("pendulum", 3, "u=tau,x=phi,v=omega,a=alpha", "-0.5,0.5", []),
])
def test_identify_then_run_tracks(build_fmu, tmp_path, capsys, name, version, mapping, u_range,
                                  extra):
    out = _identify(tmp_path, build_fmu(name, version), mapping, u_range, *extra)
    s = load_scenario(out)
    assert s.horizon.solver == "newton"
    assert main(["run", "--config", str(out), "--no-plots", "--no-progress"]) == 0
    summary = capsys.readouterr().out
    run = load_run(s.output.dir)
    steps = run.steps
    if name == "pendulum":   # the plant's own units, not the paper's metres and newtons
        assert run.meta["units"]["x"] == "rad" and run.meta["units"]["u"] == "N.m"
        assert "tracking (rad)" in summary and "N.m" in summary
    u, x, x_opt, x_nom = steps["u"], steps["x"], steps["x_opt"], steps["x_nom"]
    assert np.all(u >= s.limits.u_min) and np.all(u <= s.limits.u_max)
    track = math.sqrt(np.mean((x - x_opt) ** 2)) / np.ptp(x_opt)
    nominal = math.sqrt(np.mean((x - x_nom) ** 2)) / np.ptp(x_nom)
    print(f"{name}: tracking {track:.3g} (target {TRACK_TARGET}), nominal {nominal:.3g}")
    assert track <= TRACK_TARGET
    assert nominal <= NOMINAL_TARGET


def test_the_written_scenario_round_trips(build_fmu, tmp_path):
    out = _identify(tmp_path, build_fmu("duffing", 2), "u=F,x=pos,v=vel,a=acc", "-20,20")
    s = load_scenario(out)
    body = out.read_text().split("\n", 1)[1]
    assert scenario_to_toml(s) == body
    assert load_scenario(out) == s
    assert s.models.approx == str(tmp_path / "ident_model.toml")
    assert (s.limits.u_min, s.limits.u_max) == (-20.0, 20.0)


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


def test_a_fit_without_a_usable_force_term_is_refused():
    """No force term survives, or g changes sign in the data's range: IdentificationError."""
    from fpt_controller.identify import IdentificationError

    rng = np.random.default_rng(0)
    x, v, u = rng.uniform(-1, 1, (3, 500))
    with pytest.raises(IdentificationError, match="no force term"):
        fit_affine(x, v, -10.0 * x - v, u)
    with pytest.raises(IdentificationError, match="g vanishes or changes sign"):
        fit_affine(x, v, -10.0 * x + x * u, u)


# --- the fit alone (fpt_controller.identify) ---------------------------------------------

def _simulate(model, u, dt):
    x, v, a = np.zeros(u.size), np.zeros(u.size), np.zeros(u.size)
    xn, vn = 0.0, 0.0
    from fpt_controller.models import rk4
    for k, uk in enumerate(u):
        x[k], v[k], a[k] = xn, vn, model.f(xn, vn, float(uk))
        xn, vn = rk4(model.f, xn, vn, float(uk), dt / 4, 4)
    return x, v, a


def test_excitation_is_seeded_and_within_the_range():
    u = excitation(3000, 1e-3, -2.0, 5.0, seed=3, level=0.8)
    assert np.array_equal(u, excitation(3000, 1e-3, -2.0, 5.0, seed=3, level=0.8))
    assert not np.array_equal(u, excitation(3000, 1e-3, -2.0, 5.0, seed=4, level=0.8))
    assert u.min() >= 1.5 - 0.8 * 3.5 - 1e-12 and u.max() <= 1.5 + 0.8 * 3.5 + 1e-12
    with pytest.raises(ValueError):
        excitation(10, 1e-3, 1.0, 1.0)


def test_stlsq_prunes_and_recovers_a_pendulum_from_exact_data():
    true = AffineModel({"v": -0.4, "sin(x)": -23.5}, {"1": 20.0})
    u = excitation(4000, 1e-3, -0.5, 0.5, seed=1)
    x, v, a = _simulate(true, u, 1e-3)
    model = fit_affine(x, v, a, u)
    assert set(model.f_terms) == {"v", "sin(x)"} and set(model.g_terms) == {"1"}
    assert model.f_terms["sin(x)"] == pytest.approx(-23.5, rel=1e-9)
    assert model.x_range[0] < x.min() and model.x_range[1] > x.max()
    xr = free_run(model, 0.0, 0.0, u, 1e-3, substeps=4)
    assert nrmse(x, xr[:-1]) < 1e-9


def test_estimated_derivatives_keep_the_dominant_terms():
    """Savitzky-Golay derivatives of noisy positions: the linear plant's terms within 2 %."""
    true = AffineModel({"x": -80.0, "v": -1.6}, {"1": 2.0})
    dt = 1e-3
    u = excitation(8000, dt, -10.0, 10.0, seed=2)
    x, _, a = _simulate(true, u, dt)
    x = x + 1e-6 * np.random.default_rng(0).standard_normal(x.size)
    v_est, a_est = differentiate(x, dt)
    assert nrmse(a, a_est) < 0.02
    coef = stlsq(np.column_stack([x, v_est, u]), a_est)
    np.testing.assert_allclose(coef, [-80.0, -1.6, 2.0], rtol=0.02)


def test_term_matrix_matches_the_model():
    x, v = np.linspace(-1, 1, 7), np.linspace(2, -2, 7)
    m = AffineModel({t: float(i + 1) for i, t in enumerate(TERMS)}, {"1": 1.0})
    np.testing.assert_allclose(term_matrix(TERMS, x, v) @ np.arange(1, 14), m.f(x, v, 0.0),
                               rtol=1e-13)
    with pytest.raises(ValueError, match="unknown term 'x\\^4'"):
        term_matrix(["x^4"], x, v)
