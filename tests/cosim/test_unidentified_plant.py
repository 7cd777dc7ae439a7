"""cosim.master.run of a user plant FMU with the paper's default model: refused
before the first step (UserError, status setup_error) with the exact
``fpt-cosim identify`` command, which then identifies the plant (real FMUs of
tests/models through FMPy)."""

from __future__ import annotations

import shlex

import pytest

from cosim.cli import main
from cosim.errors import UserError
from cosim.master import run, unidentified_plant
from cosim.scenario import load_scenario

ROTOR_MAP = {"u": "torque.tau", "x": "inertia.phi", "v": "inertia.w", "a": "inertia.a"}


def _scenario(fmu, *overrides, mapping=ROTOR_MAP):
    return load_scenario(None, [f"plant.fmu={fmu}", ("plant.map", mapping), "timing.t_end=0.05",
                                "output.progress=off", *overrides])


def test_the_run_refuses_before_the_first_step_with_the_identify_command(build_fmu, tmp_path,
                                                                         monkeypatch):
    fmu = build_fmu("rotor", 2)
    out = tmp_path / "run"
    with pytest.raises(UserError) as refused:
        run(_scenario(fmu, "limits.u_min=-0.01", "limits.u_max=0.01"), out_dir=out)
    message = str(refused.value)
    assert not out.exists()                     # a refusal before the first step writes nothing
    command = message.split("identify one first, ", 1)[1].split(", then run", 1)[0]
    words = shlex.split(command)
    assert words[:3] == ["fpt-cosim", "identify", str(fmu.resolve())]
    assert "--map" in words and words[words.index("--map") + 1] == \
        "u=torque.tau,x=inertia.phi,v=inertia.w,a=inertia.a"
    assert "--u-range=-0.01,0.01" in words
    # the command as given (a shorter excitation and no figure, for the suite's time)
    monkeypatch.chdir(tmp_path)
    assert main(words[1:] + ["--duration", "8", "--no-plots"]) == 0
    written = words[words.index("--out") + 1]
    assert f"fpt-cosim run --config {written}" in message
    assert main(["run", "--config", written, "--t-end", "0.5", "--no-plots", "--quiet"]) == 0


@pytest.mark.parametrize("overrides, says", [
    ((), ""),                                             # with the map alone
    (('plant.parameters={"damper.d"=0.002}',), "--param=damper.d=0.002"),
    (("plant.interface=me", "plant.isolate=true"), "--fmi-interface me --isolate"),
])
def test_the_command_carries_the_plants_settings(build_fmu, overrides, says):
    fmu = build_fmu("rotor", 3)
    s = _scenario(fmu, *overrides)
    message = unidentified_plant(s, {"path": str(fmu), "model_name": "rotor"})
    assert message.startswith("the controller's model is the paper's van der Pol set 'approx'")
    assert says in message and "--u-range" not in message          # no limits: the default
    assert f"--out {fmu.stem}.toml" in message


@pytest.mark.parametrize("case", ["a model named", "a model file", "the in-process model",
                                  "the built-in plant"])
def test_a_plant_with_a_model_is_not_refused(build_fmu, tmp_path, case):
    """Only the paper's default model for a user FMU that is not a build of the
    built-in plant is refused."""
    import plant_fmu

    fmu = build_fmu("rotor", 2)
    model = tmp_path / "rotor_model.toml"
    model.write_text('[model]\nname = "rotor"\n[model.f]\n"v" = -0.5\n[model.g]\n"1" = 500.0\n')
    s = {"a model named": lambda: _scenario(fmu, "models.approx=exact"),
         "a model file": lambda: _scenario(fmu, f"models.approx={model}"),
         "the in-process model": lambda: _scenario(fmu, "plant.kind=model"),
         "the built-in plant": lambda: _scenario(plant_fmu.build(2), mapping={})}[case]()
    info = {"path": s.plant.fmu, "model_name": "vanderpol" if case == "the built-in plant" else
            "rotor", "generation_tool": "fpt-cosim plant_fmu"}
    assert unidentified_plant(s, info) == ""
