"""Any text a user can give the parsers ends in a result or in one UserError
naming the problem, never in another exception (property-based, hypothesis)."""

import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.errors import UserError
from cosim.scenario import PAPER_SCENARIO, apply_overrides, load_scenario, parse_map, \
    scenario_from_dict
from cosim.sweep.spec import expand, grid_from_strings, parse_sweep_table

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
KEYS = st.sampled_from(["horizon.G", "fpt.a_opt", "tracker.adaptive", "plant.map.u",
                        "models.approx", "models.approx.k", "limits.u_max", "nominal.shape",
                        "timing.dt", "output.progress", "horizon.a_opt", "nope.x", "horizon"])
VALUES = st.one_of(st.text(max_size=20), st.integers(), st.floats(allow_nan=True),
                   st.booleans(), st.lists(st.integers(), max_size=3),
                   st.dictionaries(st.text(max_size=5), st.integers(), max_size=2))


def _user_error_or_result(fn, *args):
    try:
        return fn(*args)
    except UserError as exc:
        assert str(exc)                     # one message
        return None


@SETTINGS
@given(st.text(max_size=60))
def test_override_and_map_text(text):
    _user_error_or_result(lambda: apply_overrides(PAPER_SCENARIO, [text]))
    _user_error_or_result(parse_map, text)


@SETTINGS
@given(KEYS, VALUES)
def test_override_values_of_any_type(key, value):
    _user_error_or_result(apply_overrides, PAPER_SCENARIO, {key: value})


@SETTINGS
@given(st.dictionaries(st.sampled_from(["plant", "horizon", "fpt", "limits", "models", "x"]),
                       st.dictionaries(st.text(max_size=8), VALUES, max_size=3), max_size=3))
def test_scenario_tables(data):
    _user_error_or_result(scenario_from_dict, data)


@SETTINGS
@given(st.text(max_size=200))
def test_scenario_files(tmp_path_factory, text):
    f = tmp_path_factory.mktemp("s") / "s.toml"
    f.write_text(text)
    _user_error_or_result(load_scenario, f)


@SETTINGS
@given(st.lists(st.text(max_size=30), max_size=3))
def test_grid_flags(items):
    _user_error_or_result(grid_from_strings, items)


@SETTINGS
@given(st.text(max_size=200))
def test_sweep_tables(text):
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    spec = _user_error_or_result(parse_sweep_table, data.get("sweep", data))
    if spec is not None:
        _user_error_or_result(expand, spec)


@pytest.mark.parametrize("text", ["horizon.G=", "=3", "horizon.G=[1,2", 'plant.map={u=}',
                                  "limits.u_max=nan", "fpt.a_opt=inf"])
def test_examples_end_in_a_user_error(text):
    with pytest.raises(UserError):
        apply_overrides(PAPER_SCENARIO, [text])


@pytest.fixture(scope="module")
def fmu_bytes(build_fmu):
    return build_fmu("vanderpol", 2).read_bytes()


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0),
                                                          st.integers(1, 255)), max_size=4))
def test_truncated_or_corrupted_fmu_archives(fmu_bytes, tmp_path_factory, cut, flips):
    """A cut-off or damaged FMU file gives a UserError from inspect's reader and
    from the plant (it may also still be a working FMU), never another error."""
    from cosim.plants import FMUPlant, describe_fmu

    data = bytearray(fmu_bytes[: max(1, int(cut * len(fmu_bytes)))])
    for where, xor in flips:
        data[min(len(data) - 1, int(where * len(data)))] ^= xor
    f = tmp_path_factory.mktemp("bad") / "plant.fmu"
    f.write_bytes(bytes(data))
    _user_error_or_result(describe_fmu, f)
    plant = _user_error_or_result(FMUPlant, f)
    if plant is not None:
        plant.close()
