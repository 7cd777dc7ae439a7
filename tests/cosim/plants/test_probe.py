"""Plants this controller cannot drive are refused before the first step (real
FMUs through FMPy), and the response measurement on in-process plants."""

import json
import math

import pytest

from cosim.cli import main
from cosim.plants import ModelPlant
from cosim.plants.probe import DEGREE_2_RATIO, Response, check_drivable, measure_response
from cosim.errors import UserError
from fpt_controller import preset


def test_a_second_order_plant_answers_with_ratio_four():
    r = measure_response(ModelPlant(preset("exact")), 0.0, 1e-3, 1.0)
    assert r.d0 == 0.0 and r.ratio == pytest.approx(4.0, rel=1e-2)
    assert r.d1 == pytest.approx(preset("exact").e / preset("exact").m * 1e-6 / 2, rel=1e-2)
    check_drivable(r, 1.0, "x", "u")                       # accepted


@pytest.mark.parametrize("response, needle", [
    (Response(1.0, 0.0, 1e-6, 2e-6, 1.0), "relative degree 1"),
    (Response(1.0, 1e-3, 1e-3, 1e-3, 1.0), "direct feedthrough"),
    (Response(1.0, 0.0, 0.0, 0.0, 1.0), "does not respond"),
    (Response(1.0, 0.0, -1e-6, -4e-6, 1.0), "moves against the force"),
    (Response(1.0, 0.0, math.nan, 1.0, 1.0), "not finite"),
])
def test_what_is_refused(response, needle):
    with pytest.raises(UserError, match=needle):
        check_drivable(response, 1.0, "x", "u")
    assert DEGREE_2_RATIO < 4.0


#: A model named for the user FMUs here (the paper's default model is refused for
#: one, and run --plant would identify one first): the probe runs before either.
NAMED = ("--set", "models.approx=exact")


def _run(fmu, mapping, tmp_path, *extra):
    out = tmp_path / "run"
    code = main(["run", "--plant", str(fmu), "--map", mapping, "--t-end", "0.05", "--no-plots",
                 "--quiet", "--out", str(out), *extra])
    return code, out


@pytest.mark.parametrize("model, mapping, needle", [
    ("firstorder", "u=V_in,x=q,v=q_dot", "'q' (force input 'V_in') responds to the force with "
                                         "relative degree 1"),
    ("feedthrough", "u=F_in,x=y", "'y' (force input 'F_in') changes with the force before any "
                                  "step (direct feedthrough)"),
])
def test_undrivable_fmus_are_refused_before_the_first_step(model, mapping, needle, build_fmu,
                                                           fmi_version, tmp_path, capsys):
    code, out = _run(build_fmu(model, fmi_version), mapping, tmp_path, *NAMED)
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err
    assert not out.exists()        # refused in the setup: nothing written


def test_drivable_fmus_pass(build_fmu, tmp_path):
    code, out = _run(build_fmu("feedthrough", 2), "u=F_in,x=z,v=z_dot,a=z_ddot", tmp_path, *NAMED)
    assert code == 0 and json.loads((out / "run.json").read_text())["status"] == "ok"
    code, _ = _run(build_fmu("msd", 3), "u=F_act,x=s,v=s_dot,a=s_ddot", tmp_path, *NAMED)
    assert code == 0


@pytest.mark.parametrize("version", [2, 3])
def test_the_built_in_plant_given_as_a_file_is_not_called_a_plant_of_another_model(
        version, tmp_path, capsys):
    """The paper's model is the built-in plant's own, wherever its FMU comes from (a
    --plant path, an SSP's copy): no advice to identify a model of it."""
    import plant_fmu

    code, out = _run(plant_fmu.build(version), "u=u,x=x,v=v,a=a", tmp_path)
    assert code == 0 and "van der Pol set" not in capsys.readouterr().err
    fmu = json.loads((out / "run.json").read_text())["fmu"]
    assert fmu["generation_tool"] == "fpt-cosim plant_fmu" and fmu["model_name"] == "vanderpol"


def test_a_plant_that_moves_against_the_model_is_refused(build_fmu, tmp_path, capsys):
    code, _ = _run(build_fmu("msd", 2), "u=F_act,x=s,v=s_dot,a=s_ddot", tmp_path,
                   "--set", "models.approx.e=-1.5")
    assert code == 2 and "moves against the force" in capsys.readouterr().err
    code, _ = _run(build_fmu("msd", 2), "u=F_act,x=s,v=s_dot,a=s_ddot", tmp_path,
                   "--set", "models.approx.e=-1.5", "--set", "plant.probe=false")
    assert code != 2                                     # not refused (it may well diverge)
