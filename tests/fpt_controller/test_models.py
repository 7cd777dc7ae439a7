"""Van der Pol model of eq. (9): partials against finite differences, inverse, presets."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fpt_controller import (
    PRESETS, VANDERPOL_PARAMETERS, SecondOrderModel, VanDerPol, model_derivatives, preset,
)

RNG = np.random.default_rng(1)
POINTS = [(0.0, 0.0, 0.0), (0.3, -1.2, 40.0), (-1.7, 2.5, -120.0), (2.2, 0.0, 300.0)]

FIRST = {"f_x": 0, "f_xd": 1, "f_u": 2}
SECOND = {  # name: (derivative of which first partial, by which variable)
    "f_xx": ("f_x", 0), "f_xxd": ("f_x", 1), "f_xu": ("f_x", 2),
    "f_xdxd": ("f_xd", 1), "f_xdu": ("f_xd", 2), "f_uu": ("f_u", 2),
}


def central(fun, p, i, h=1e-6):
    lo, hi = list(p), list(p)
    lo[i] -= h
    hi[i] += h
    return (fun(*hi) - fun(*lo)) / (2 * h)


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("point", POINTS)
@pytest.mark.parametrize("partial", sorted(FIRST))
def test_first_partials_match_central_differences(name, point, partial):
    model = PRESETS[name]
    fd = central(model.f, point, FIRST[partial])
    np.testing.assert_allclose(getattr(model, partial)(*point), fd, rtol=1e-7, atol=1e-6)


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("point", POINTS)
@pytest.mark.parametrize("partial", sorted(SECOND))
def test_second_partials_match_central_differences(name, point, partial):
    model = PRESETS[name]
    first, var = SECOND[partial]
    fd = central(getattr(model, first), point, var)
    np.testing.assert_allclose(getattr(model, partial)(*point), fd, rtol=1e-7, atol=1e-6)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_derivatives_bundle_equals_the_methods(name):
    model = PRESETS[name]
    x, xd, u = RNG.normal(size=(3, 7)) * [[1.0], [2.0], [100.0]]
    names = ["f", "f_x", "f_xd", "f_u", "f_xx", "f_xxd", "f_xu", "f_xdxd", "f_xdu", "f_uu"]
    for value, meth in zip(model_derivatives(model, x, xd, u), names):
        np.testing.assert_allclose(value, np.broadcast_to(getattr(model, meth)(x, xd, u), x.shape),
                                   rtol=1e-15, atol=0)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_inverse_dynamics_round_trip(name):
    model = PRESETS[name]
    x, xd, xdd = RNG.normal(size=(3, 20)) * [[1.5], [3.0], [50.0]]
    u = model.inverse(x, xd, xdd)
    np.testing.assert_allclose(model.f(x, xd, u), xdd, rtol=1e-12, atol=1e-10)


def test_table_1_values_and_protocol():
    assert preset("exact") == VanDerPol(1.0, 100.0, 1.2, 1.0, 0.5, 2.0)
    assert preset("approx") == VanDerPol(2.0, 130.0, 1.5, 1.3, 0.8, 1.5)
    assert preset("generator") == VanDerPol(3.0, 140.0, 2.0, 3.0, 0.6, 1.0)
    assert all(isinstance(m, SecondOrderModel) for m in PRESETS.values())
    # eq. (9) by hand at one point
    m = preset("exact")
    assert m.f(0.5, 2.0, 10.0) == pytest.approx((-100 * 0.5 - 1.2 * (0.25 - 1.0) * 2.0 - 0.5 * 0.125 + 20.0))


def test_parameter_names_follow_the_dataclass_and_params():
    assert VANDERPOL_PARAMETERS == ("m", "k", "b", "d", "c", "e")
    model = preset("approx")
    assert model.params == tuple(getattr(model, name) for name in VANDERPOL_PARAMETERS)


def test_presets_come_from_the_table_1_file_without_fmpy(tmp_path):
    """fpt_controller reads Table 1 itself, and knows nothing of FMUs: importing it
    loads no FMPy (of plant_fmu it uses the C build step and the layout reader)."""
    import plant_fmu
    from fpt_controller import models

    assert models._table1_path() == plant_fmu.VANDERPOL_DIR / "table1.toml"
    assert {name: dict(zip(VANDERPOL_PARAMETERS, model.params)) for name, model in PRESETS.items()} \
        == plant_fmu.PARAMETER_SETS
    code = ("import sys, fpt_controller as f; "
            "assert 'fmpy' not in sys.modules; "
            "print(f.preset('approx').k)")
    env = {**os.environ, "PYTHONPATH": str(Path(models.__file__).parents[1])}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "130.0", out.stderr


def test_a_missing_or_malformed_table_1_is_a_clear_error(monkeypatch, tmp_path):
    from fpt_controller import models

    monkeypatch.setattr(models, "_TABLE1", ("models", "vanderpol", "no-such-table.toml"))
    with pytest.raises(FileNotFoundError, match="Table 1.*no-such-table.toml"):
        models._table1_path()
    bad = tmp_path / "table1.toml"
    bad.write_text("[exact]\nm = 1.0\nk = 2.0\n")
    with pytest.raises(ValueError, match=r"table1.toml: \[exact\] must give exactly m, k, b, d, c, e"):
        models._read_presets(bad)
    bad.write_text("[exact]\nm = 0.0\nk = 1.0\nb = 1.0\nd = 1.0\nc = 1.0\ne = 1.0\n")
    with pytest.raises(ValueError, match=r"\[exact\].*\bm\b"):
        models._read_presets(bad)


def test_unknown_preset_is_named():
    with pytest.raises(ValueError, match="'bogus'"):
        preset("bogus")


@pytest.mark.parametrize("field, value", [("m", 0.0), ("e", 0.0), ("k", float("nan")),
                                          ("b", float("inf"))])
def test_bad_model_parameters(field, value):
    params = dict(m=1.0, k=1.0, b=1.0, d=1.0, c=1.0, e=1.0)
    params[field] = value
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        VanDerPol(**params)
