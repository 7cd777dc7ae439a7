"""Expansion of the [sweep] table: grids, zips, seeded random samples."""

from __future__ import annotations

import math
import tomllib

import pytest

from cosim.errors import UserError
from cosim.sweep.spec import (
    expand,
    grid_from_strings,
    parse_sweep_table,
    parse_value,
    run_id,
    unit_sample,
)


def spec_of(text: str):
    return parse_sweep_table(tomllib.loads(text)["sweep"])


def test_grid_is_a_product_last_field_fastest():
    spec = spec_of("""
        [sweep.grid]
        "fpt.a_opt" = [-1e-5, -1e-3, -1e-2]
        "tracker.adaptive" = [true, false]
    """)
    runs = expand(spec)
    assert spec.fields == ("fpt.a_opt", "tracker.adaptive")
    assert [r.overrides for r in runs] == [
        {"fpt.a_opt": a, "tracker.adaptive": b}
        for a in (-1e-5, -1e-3, -1e-2) for b in (True, False)]
    assert [r.index for r in runs] == list(range(6))
    assert len({r.run_id for r in runs}) == 6


def test_zip_varies_together_and_multiplies_with_grid():
    spec = spec_of("""
        [sweep.grid]
        "tracker.adaptive" = [true, false]
        [[sweep.zip]]
        "horizon.G" = [8, 10, 12]
        "horizon.replan_every" = [6, 8, 10]
    """)
    runs = expand(spec)
    assert len(runs) == 6
    pairs = {(r.overrides["horizon.G"], r.overrides["horizon.replan_every"]) for r in runs}
    assert pairs == {(8, 6), (10, 8), (12, 10)}
    assert runs[0].overrides == {"tracker.adaptive": True, "horizon.G": 8,
                                 "horizon.replan_every": 6}
    assert runs[3].overrides == {"tracker.adaptive": False, "horizon.G": 8,
                                 "horizon.replan_every": 6}


def test_zip_lengths_must_match():
    with pytest.raises(UserError, match="one length"):
        spec_of("""
            [[sweep.zip]]
            "horizon.G" = [8, 10]
            "horizon.replan_every" = [6]
        """)


RANDOM = """
    [sweep]
    seed = {seed}
    [sweep.random]
    samples = 50
    "plant.parameters.k" = {{ around = 100.0, spread = 0.3 }}
    "plant.parameters.b" = {{ log_uniform = [0.5, 2.0] }}
    "fpt.a_opt" = {{ log_uniform = [-1e-2, -1e-5] }}
    "horizon.alpha_x" = {{ uniform = [4.0, 8.0] }}
    "horizon.solver" = {{ choice = ["fpt", "newton"] }}
"""


def test_random_samples_are_in_range_and_seeded():
    runs = expand(spec_of(RANDOM.format(seed=7)))
    assert len(runs) == 50
    k = [r.overrides["plant.parameters.k"] for r in runs]
    b = [r.overrides["plant.parameters.b"] for r in runs]
    a = [r.overrides["fpt.a_opt"] for r in runs]
    alpha = [r.overrides["horizon.alpha_x"] for r in runs]
    assert all(70.0 <= v <= 130.0 for v in k)
    assert all(0.5 <= v <= 2.0 for v in b)
    assert all(-1e-2 <= v <= -1e-5 for v in a)
    assert all(4.0 <= v <= 8.0 for v in alpha)
    assert {r.overrides["horizon.solver"] for r in runs} == {"fpt", "newton"}
    # log-uniform: about half the samples below the geometric mean
    below = sum(v < math.sqrt(0.5 * 2.0) for v in b)
    assert 15 <= below <= 35
    # deterministic for a seed, different for another
    again = expand(spec_of(RANDOM.format(seed=7)))
    assert [r.overrides for r in again] == [r.overrides for r in runs]
    assert [r.run_id for r in again] == [r.run_id for r in runs]
    other = expand(spec_of(RANDOM.format(seed=8)))
    assert [r.overrides for r in other] != [r.overrides for r in runs]


def test_random_samples_are_fixed_numbers():
    """Pinned values: the expansion must not change between versions."""
    assert unit_sample(0, 0, "x", 0) == pytest.approx(
        (int.from_bytes(__import__("hashlib").sha256(b"0/0/x/0").digest()[:8], "big")
         >> 11) / 2.0**53, abs=0)
    runs = expand(spec_of("""
        [sweep]
        seed = 1
        [sweep.random]
        samples = 2
        "horizon.alpha_x" = { uniform = [0.0, 1.0] }
    """))
    assert [r.overrides["horizon.alpha_x"] for r in runs] == [
        unit_sample(1, 0, "horizon.alpha_x", 0), unit_sample(1, 0, "horizon.alpha_x", 1)]


def test_adding_a_random_field_keeps_the_others_samples():
    one = expand(spec_of("""
        [sweep.random]
        samples = 5
        "plant.parameters.k" = { uniform = [70.0, 130.0] }
    """))
    two = expand(spec_of("""
        [sweep.random]
        samples = 5
        "plant.parameters.k" = { uniform = [70.0, 130.0] }
        "plant.parameters.m" = { uniform = [0.7, 1.3] }
    """))
    assert [r.overrides["plant.parameters.k"] for r in one] == \
        [r.overrides["plant.parameters.k"] for r in two]


def test_random_factor_combines_with_grid():
    runs = expand(spec_of("""
        [sweep]
        seed = 3
        [sweep.grid]
        "tracker.adaptive" = [true, false]
        [sweep.random]
        samples = 4
        "plant.parameters.k" = { uniform = [70.0, 130.0] }
    """))
    assert len(runs) == 8
    ks_on = [r.overrides["plant.parameters.k"] for r in runs if r.overrides["tracker.adaptive"]]
    ks_off = [r.overrides["plant.parameters.k"] for r in runs
              if not r.overrides["tracker.adaptive"]]
    assert ks_on == ks_off and len(set(ks_on)) == 4


def test_run_id_depends_on_overrides_only():
    assert run_id({"a.b": 1, "c.d": True}) == run_id({"c.d": True, "a.b": 1})
    assert run_id({"a.b": 1}) != run_id({"a.b": 1.0})
    assert run_id({"a.b": 1}) != run_id({"a.b": 2})
    # a run keeps its id when the sweep grows around it
    small = expand(spec_of('[sweep.grid]\n"fpt.a_opt" = [-1e-3]\n'
                           '"tracker.adaptive" = [true]'))
    big = expand(spec_of('[sweep.grid]\n"fpt.a_opt" = [-1e-5, -1e-3]\n'
                         '"tracker.adaptive" = [true, false]'))
    assert small[0].run_id in {r.run_id for r in big}
    assert small[0].index == 0 and big[2].run_id == small[0].run_id


def test_no_factors_is_one_run_of_the_base():
    runs = expand(parse_sweep_table({}))
    assert len(runs) == 1 and runs[0].overrides == {}


@pytest.mark.parametrize("text, message", [
    ('[sweep.grid]\n"fpt.a_opt" = []', "non-empty list"),
    ('[sweep.grid]\n"fpt.a_opt" = -1e-3', "non-empty list"),
    ('[sweep]\ncolour = 1', "unknown key"),
    ('[sweep.grid]\n"a.b" = [1, 1]', "same"),
    ('[sweep.grid]\n"a.b" = [1]\n[[sweep.zip]]\n"a.b" = [2]', "more than once"),
    ('[sweep.random]\n"a.b" = { uniform = [0, 1] }', "samples"),
    ('[sweep.random]\nsamples = 2\n"a.b" = { uniform = [1, 0] }', "low <= high"),
    ('[sweep.random]\nsamples = 2\n"a.b" = { log_uniform = [-1, 1] }', "one sign"),
    ('[sweep.random]\nsamples = 2\n"a.b" = { normal = [0, 1] }', "exactly one"),
    ('[sweep.random]\nsamples = 2\n"a.b" = { around = 1.0 }', "exactly one"),
    ('[sweep.grid]\n"bad..name" = [1]', "dotted"),
    ('[sweep.grid]\n"a.b" = [1.0, nan]', "not a finite number"),
    ('[sweep.grid]\n"a.b" = [[1.0, inf]]', "not a finite number"),
    ('[[sweep.zip]]\n"a.b" = [-inf]', "not a finite number"),
    ('[sweep.random]\nsamples = 100000000\n"a.b" = { uniform = [0, 1] }', "at most"),
])
def test_bad_tables_are_user_errors(text, message):
    with pytest.raises(UserError, match=message):
        expand(spec_of("[sweep]\n" + text if not text.startswith("[sweep]") else text))


def test_command_line_grid_values():
    assert grid_from_strings(["fpt.a_opt=-1e-5,-1e-2", "tracker.adaptive=true,false",
                              "horizon.solver=fpt,newton", "x.y=[1,2],[3]"]) == {
        "fpt.a_opt": [-1e-5, -1e-2],
        "tracker.adaptive": [True, False],
        "horizon.solver": ["fpt", "newton"],
        "x.y": [[1, 2], [3]],
    }
    assert parse_value("10") == 10 and parse_value("1e-3") == 1e-3
    with pytest.raises(UserError):
        grid_from_strings(["fpt.a_opt"])


@pytest.mark.parametrize("items, message", [
    (["fpt.a_opt=-1e-2,-1e-3", "fpt.a_opt=-1e-4"], "is given twice"),
    (["fpt.a_opt=nan,1"], "not a finite number"),
    (["fpt.a_opt=inf"], "not a finite number"),
    (["fpt.a_opt=" + "[" * 3000], None),                 # too deep for TOML: a plain string
])
def test_command_line_grids_that_are_refused(items, message):
    if message is None:
        assert grid_from_strings(items) == {"fpt.a_opt": ["[" * 3000]}
        return
    with pytest.raises(UserError, match=message):
        grid_from_strings(items)
