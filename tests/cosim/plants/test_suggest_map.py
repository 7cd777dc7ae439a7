"""The --map that inspect suggests (cosim.plants.description.suggest_map): from the
variables' causality, names and units, a position output and the outputs in its unit
per second and per second squared."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from cosim.plants.description import VariableInfo, suggest_map


def _var(name, causality="output", unit="", derivative="", type="Real"):
    return VariableInfo(name=name, causality=causality, variability="continuous", type=type,
                        unit=unit, start="", description="", value_reference=0,
                        derivative=derivative)


def _unit(name, **exponents):
    base = SimpleNamespace(**{b: exponents.get(b, 0) for b in
                              ("kg", "m", "s", "A", "K", "mol", "cd", "rad")})
    return SimpleNamespace(name=name, baseUnit=base)


CASES = {
    # a Modelica rotational inertia: names no rule knows, units that say it all
    "inertia": ([_var("M_A", "input", "N.m"), _var("phi", unit="rad"), _var("w", unit="rad/s"),
                 _var("a_rel", unit="rad/s2")], (), "u=M_A,x=phi,v=w,a=a_rel"),
    # the same with the units defined in the model description (no symbol to read)
    "defined units": ([_var("tau", "input", "Torque"), _var("angle", unit="Angle"),
                       _var("speed", unit="AngularVelocity"), _var("acc", unit="AngAcc")],
                      [_unit("Torque", kg=1, m=2, s=-2), _unit("Angle", rad=1),
                       _unit("AngularVelocity", rad=1, s=-1), _unit("AngAcc", rad=1, s=-2)],
                      "u=tau,x=angle,v=speed,a=acc"),
    # known names keep working
    "names": ([_var("F", "input", "N"), _var("pos", unit="m"), _var("vel", unit="m/s"),
               _var("acc", unit="m/s2")], (), "u=F,x=pos,v=vel,a=acc"),
    # a position without a velocity output: the map names what there is
    "position only": ([_var("F", "input", "N"), _var("T_coil", unit="K"),
                       _var("s_meas", unit="mm")], (), "u=F,x=s_meas"),
    # the state's derivative attribute decides between two outputs in rad/s
    "derivative": ([_var("tau", "input", "N.m"), _var("q", unit="rad"),
                    _var("w_ref", unit="rad/s"), _var("w", unit="rad/s", derivative="q")], (),
                   "u=tau,x=q,v=w"),
    # a velocity-like name in the wrong unit is not the position's velocity
    "wrong unit": ([_var("u", "input", "N"), _var("x", unit="m"), _var("v", unit="V"),
                    _var("xdot", unit="m/s")], (), "u=u,x=x,v=xdot"),
    # no position at all: the force alone, and inspect says so
    "no position": ([_var("V_in", "input", "V"), _var("i", unit="A")], (), "u=V_in"),
    "no input": ([_var("x", unit="m")], (), ""),
}


@pytest.mark.parametrize("case", CASES)
def test_suggested_map(case):
    variables, units, expected = CASES[case]
    assert suggest_map(variables, units) == expected


def test_inspect_suggests_the_complete_map_of_a_plant_in_rad(build_fmu, capsys):
    """The pendulum FMU (phi rad, omega rad/s, alpha rad/s2): no name rule knows them."""
    from cosim.cli import main

    assert main(["inspect", str(build_fmu("pendulum", 2))]) == 0
    out = capsys.readouterr().out
    assert "suggested mapping (check it): --map u=tau,x=phi,v=omega,a=alpha" in out


def test_inspect_says_when_no_output_is_a_position(build_fmu, tmp_path, capsys):
    """The built-in FMU's model description with its position renamed and in kelvin."""
    from _fmu_files import rezip
    from cosim.cli import main

    fmu = rezip(build_fmu("vanderpol", 2), tmp_path / "renamed.fmu",
                replace=lambda xml: xml.replace('name="x"', 'name="temp"')
                .replace('unit="m"', 'unit="K"'))
    assert main(["inspect", str(fmu)]) == 0
    out = capsys.readouterr().out
    assert "--map u=u\n" in out
    assert "no output looks like a position (by its name or unit): name it with x=" in out
