"""``fpt-cosim run --plant FMU --map ...`` of a plant the controller has no model
of (real FMUs of tests/models through FMPy): the run identifies one first, says
so in one line, caches it by the FMU's sha256, the map, the parameters and the
force range, and applies the user's own settings on top; a plant that cannot be
identified is refused before the first step (docs/identify.md, "run --plant")."""

from __future__ import annotations

import json

import pytest

from cosim.cli import main
from cosim.identify import CACHE_FOLDER, DEFAULT_U_RANGE, HORIZONS
from fpt_controller import AffineModel

#: The swing test model: der(w) = -19.62 sin(phi) - 0.4 w + 8 tau.
SWING_MAP = "u=tau,x=phi,v=w"
SWING = ({"sin(x)": -19.62, "v": -0.4}, {"1": 8.0})
#: The identified coefficients are within this of the true ones (relative).
COEF_TOL = 0.01


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty build cache for the test (plant_fmu.default_cache_dir reads it)."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("FPT_COSIM_CACHE", str(folder))
    return folder


def _run(fmu, mapping, out, *extra):
    return main(["run", "--plant", str(fmu), "--map", mapping, "--t-end", "1", "--no-plots",
                 "--no-progress", "--out", str(out), *extra])


def _lines(err: str, needle: str) -> list[str]:
    return [line for line in err.splitlines() if needle in line]


def test_an_unidentified_plant_is_identified_first_then_taken_from_the_cache(
        build_fmu, tmp_path, cache, capsys):
    fmu = build_fmu("swing", 3)
    assert _run(fmu, SWING_MAP, tmp_path / "first") == 0
    err = capsys.readouterr().err
    said = _lines(err, f"identified a model of {fmu.name} for this run")
    assert len(said) == 1 and f"force range [{DEFAULT_U_RANGE[0]:g}, {DEFAULT_U_RANGE[1]:g}]" \
        in said[0], err
    meta = json.loads((tmp_path / "first" / "run.json").read_text())
    assert meta["status"] == "ok" and meta["summary"]["n_steps"] == 1000    # to the end
    s = meta["scenario"]
    model_file = s["models"]["approx"]
    assert model_file.startswith(str(cache / CACHE_FOLDER))
    model = AffineModel.from_toml(model_file)
    f, g = SWING
    assert set(model.f_terms) == set(f) and set(model.g_terms) == set(g)
    for got, want in ((model.f_terms, f), (model.g_terms, g)):
        for term, c in want.items():
            assert got[term] == pytest.approx(c, rel=COEF_TOL), term
    assert (s["limits"]["u_min"], s["limits"]["u_max"]) == DEFAULT_U_RANGE
    assert s["horizon"]["G"] in HORIZONS and s["nominal"]["join"] > 0
    assert s["timing"]["t_end"] == 1.0                 # the user's --t-end on top
    assert not (cache / CACHE_FOLDER / "first").exists()

    # the same FMU, map, parameters and range, from a scenario file: the cache, and
    # the file's entries on top
    config = tmp_path / "mine.toml"
    config.write_text(f'[plant]\nfmu = "{fmu}"\n[plant.map]\nu = "tau"\nx = "phi"\nv = "w"\n'
                      '[horizon]\nreplan_every = 5\n[timing]\nt_end = 1.0\n')
    assert main(["run", "--config", str(config), "--no-plots", "--no-progress", "--out",
                 str(tmp_path / "second")]) == 0
    err = capsys.readouterr().err
    assert len(_lines(err, f"using the model of {fmu.name} identified before")) == 1, err
    again = json.loads((tmp_path / "second" / "run.json").read_text())
    assert again["status"] == "ok" and again["scenario"]["models"]["approx"] == model_file
    assert again["scenario"]["horizon"]["replan_every"] == 5
    assert again["scenario"]["horizon"]["G"] == s["horizon"]["G"]
    # another force range is another identification (--set on top)
    assert _run(fmu, SWING_MAP, tmp_path / "third", "--set", "limits.u_min=-0.5",
                "--set", "limits.u_max=0.5", "-q") == 0
    third = json.loads((tmp_path / "third" / "run.json").read_text())["scenario"]
    assert third["models"]["approx"] != model_file and third["limits"]["u_max"] == 0.5
    assert len(list((cache / CACHE_FOLDER).iterdir())) == 2


def test_a_plant_the_default_range_cannot_identify_gets_the_range_the_refusal_names(
        build_fmu, tmp_path, cache, capsys):
    """The stiff spring without its damper (16 Hz, from 0.5 m): +-1 N is lost in
    its free motion, which never dies down; the probe names the range that
    makes the force visible, the nominal's join a wider one; the run then
    goes to the end with that range as its limits."""
    fmu = build_fmu("stiff_spring", 2)
    rc = main(["run", "--plant", str(fmu), "--map", "u=f,x=mass.s", "--param", "damper.d=0",
               "--no-plots", "--no-progress", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    said = _lines(err, f"identified a model of {fmu.name}")
    assert rc == 0 and len(said) == 1 and "refused with the default force range [-1, 1]" \
        in said[0], err
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    lim = meta["scenario"]["limits"]
    assert meta["status"] == "ok" and lim["u_max"] > DEFAULT_U_RANGE[1]
    assert f"identified with [{lim['u_min']:.4g}, {lim['u_max']:.4g}], the range the last " \
        "refusal named" in said[0]
    assert meta["scenario"]["plant"]["parameters"] == {"damper.d": 0}


def test_a_plant_that_cannot_be_identified_is_refused_before_the_first_step(
        build_fmu, tmp_path, cache, capsys):
    """firstorder's position follows the force through a first-order lag: no
    model of the family, one message naming why, no run folder."""
    out = tmp_path / "run"
    assert _run(build_fmu("firstorder", 2), "u=V_in,x=q,v=", out) == 2
    err = capsys.readouterr().err
    assert err.count("fpt-cosim: error:") == 1 and "Traceback" not in err
    assert "may be of first order" in err and "the force range [-1, 1] (the default)" in err
    assert not out.exists()


def test_a_cache_that_cannot_be_written_is_one_message(build_fmu, tmp_path, cache, capsys):
    cache.mkdir()
    (cache / CACHE_FOLDER).write_text("a file where the cache's folder goes")
    out = tmp_path / "run"
    assert _run(build_fmu("swing", 2), SWING_MAP, out) == 2
    err = capsys.readouterr().err
    assert err.count("fpt-cosim: error:") == 1 and "Traceback" not in err
    assert "cannot make the identification cache" in err and "FPT_COSIM_CACHE" in err
    assert not out.exists()
