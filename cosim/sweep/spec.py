"""The ``[sweep]`` table of a sweep file and its expansion into runs.

A sweep file is a scenario file (the base of every run) with one more table::

    [sweep]
    seed = 7                       # random samples are a function of this seed
    keep = ["horizons.csv"]        # what each run's folder holds besides run.json (default: all)

    [sweep.grid]                   # every value of every field: one factor each
    "fpt.a_opt" = [-1e-5, -1e-3, -1e-2]
    "tracker.adaptive" = [true, false]

    [[sweep.zip]]                  # lists of one length that vary together
    "horizon.G" = [8, 10, 12]
    "horizon.replan_every" = [6, 8, 10]

    [sweep.random]                 # `samples` joint draws; one factor
    samples = 16
    "plant.parameters.k" = { around = 100.0, spread = 0.3 }   # +/- 30 %
    "plant.parameters.b" = { log_uniform = [0.5, 2.0] }
    "horizon.solver" = { choice = ["fpt", "newton"] }

The factors (each grid field, each zip group, each random group) are combined
as a Cartesian product in the order they appear, the last varying fastest.
Every run is a dict of dotted overrides of the base scenario; its id is a hash
of those overrides, so it does not depend on the run's position in the list and
stays the same when the sweep is extended.

Random samples are not drawn from a stateful generator: sample ``i`` of field
``f`` in random group ``g`` is a hash of ``(seed, g, f, i)`` mapped onto the
range, which gives the same numbers on every platform and library version, and
lets fields be added to a group without changing the samples of the others.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..errors import UserError

__all__ = [
    "Factor",
    "RunSpec",
    "SweepSpec",
    "parse_sweep_table",
    "expand",
    "run_id",
    "unit_sample",
    "grid_from_strings",
    "parse_value",
]

#: Length of a run id in hex digits (48 bits: collisions are not a concern
#: for sweeps of up to millions of runs; a collision is detected and reported).
RUN_ID_LENGTH = 12

_RANDOM_KINDS = ("uniform", "log_uniform", "around", "choice")
#: The most samples a random group draws (each drawn before the sweep starts).
MAX_SAMPLES = 10_000_000


@dataclass(frozen=True)
class Factor:
    """One factor of the product: ``fields`` take the values of ``rows[i]``
    together, for each ``i``."""

    kind: str
    """``"grid"``, ``"zip"`` or ``"random"``."""
    fields: tuple[str, ...]
    """Dotted scenario fields this factor sets."""
    rows: tuple[tuple[Any, ...], ...]
    """The values, one tuple per level, in the order of ``fields``."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep."""

    index: int
    """Position in the expanded list (0-based)."""
    run_id: str
    """Hash of ``overrides`` (see :func:`run_id`)."""
    overrides: dict[str, Any]
    """Dotted field -> value, in the order of :attr:`SweepSpec.fields`."""


@dataclass(frozen=True)
class SweepSpec:
    """A parsed ``[sweep]`` table."""

    factors: tuple[Factor, ...]
    """The factors of the product, in file order."""
    seed: int = 0
    """Seed of the random samples."""
    base: str | None = None
    """Optional path of the base scenario file (relative to the sweep file)."""
    keep: tuple[str, ...] | None = None
    """The files each run's folder keeps: run.json and names of
    :data:`cosim.results.RESULT_FILES`; None: all of them, empty: no run folders
    (only the journal and summary.csv)."""
    fields: tuple[str, ...] = field(init=False)
    """All swept fields, in the order of the factors."""

    def __post_init__(self) -> None:
        names: list[str] = []
        for factor in self.factors:
            for name in factor.fields:
                if name in names:
                    raise UserError(f"sweep: field {name!r} is swept more than once")
                names.append(name)
        object.__setattr__(self, "fields", tuple(names))

    def __len__(self) -> int:
        return math.prod(len(f.rows) for f in self.factors)


def run_id(overrides: Mapping[str, Any]) -> str:
    """The stable id of a run: a hash of its overrides (order-independent)."""
    text = json.dumps(dict(overrides), sort_keys=True, separators=(",", ":"),
                      allow_nan=False, default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:RUN_ID_LENGTH]


def _json_default(value: Any) -> Any:
    raise UserError(f"sweep: value {value!r} of type {type(value).__name__} "
                    "cannot be a swept value (use numbers, booleans, strings, lists "
                    "or tables)")


def unit_sample(seed: int, group: int, name: str, i: int) -> float:
    """A number in [0, 1) that is a fixed function of its arguments.

    53 bits of SHA-256 of ``"seed/group/name/i"``: uniform to double precision,
    and the same on every machine.
    """
    digest = hashlib.sha256(f"{seed}/{group}/{name}/{i}".encode()).digest()
    return (int.from_bytes(digest[:8], "big") >> 11) / float(1 << 53)


def _check_name(name: object, where: str) -> str:
    if not isinstance(name, str) or not name or any(not p for p in name.split(".")):
        raise UserError(f"sweep: {where}: {name!r} is not a dotted scenario field "
                        "such as \"fpt.a_opt\"")
    return name


def _check_list(name: str, values: object, where: str) -> list[Any]:
    if not isinstance(values, list) or not values:
        raise UserError(f"sweep: {where}: {name!r} needs a non-empty list of values, "
                        f"got {values!r}")
    for v in values:
        if not _finite_value(v):
            raise UserError(f"sweep: {where}: {name!r} takes {v!r}, which is not a finite "
                            "number (a run's id and its summary need finite values)")
    return values


def _finite_value(v: object) -> bool:
    """Whether ``v`` (a swept value: a number, string, list, table) holds no NaN or inf."""
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, (list, tuple)):
        return all(_finite_value(x) for x in v)
    if isinstance(v, Mapping):
        return all(_finite_value(x) for x in v.values())
    return True


def _number(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"sweep: {what} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise UserError(f"sweep: {what} must be finite, got {value!r}")
    return float(value)


def _pair(name: str, kind: str, value: object) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise UserError(f"sweep: random {name!r}: {kind} needs [low, high], got {value!r}")
    lo = _number(value[0], f"random {name!r}: {kind} low")
    hi = _number(value[1], f"random {name!r}: {kind} high")
    if not lo <= hi:
        raise UserError(f"sweep: random {name!r}: {kind} needs low <= high, got {value!r}")
    return lo, hi


def _sampler(name: str, spec: object):
    """A function ``u -> value`` for one random field (``u`` in [0, 1))."""
    if not isinstance(spec, Mapping):
        raise UserError(f"sweep: random {name!r} must be a table such as "
                        "{ uniform = [low, high] }, got " + repr(spec))
    kinds = [k for k in _RANDOM_KINDS if k in spec]
    extra = set(spec) - set(_RANDOM_KINDS) - {"spread"}
    if len(kinds) != 1 or extra or ("spread" in spec) != (kinds == ["around"]):
        raise UserError(
            f"sweep: random {name!r}: give exactly one of uniform = [lo, hi], "
            "log_uniform = [lo, hi], around = x with spread = fraction, or "
            f"choice = [values]; got {dict(spec)!r}")
    kind = kinds[0]
    if kind == "uniform":
        lo, hi = _pair(name, kind, spec[kind])
        return lambda u: lo + (hi - lo) * u
    if kind == "log_uniform":
        lo, hi = _pair(name, kind, spec[kind])
        if lo * hi <= 0.0:
            raise UserError(f"sweep: random {name!r}: log_uniform bounds must be "
                            f"non-zero and of one sign, got {spec[kind]!r}")
        sign = 1.0 if lo > 0 else -1.0
        a, b = math.log(abs(lo)), math.log(abs(hi))
        return lambda u: sign * math.exp(a + (b - a) * u)
    if kind == "around":
        centre = _number(spec["around"], f"random {name!r}: around")
        spread = _number(spec["spread"], f"random {name!r}: spread")
        if spread < 0:
            raise UserError(f"sweep: random {name!r}: spread must be >= 0")
        lo, hi = centre * (1.0 - spread), centre * (1.0 + spread)
        return lambda u: lo + (hi - lo) * u
    choices = _check_list(name, spec["choice"], "random")
    return lambda u: choices[min(int(u * len(choices)), len(choices) - 1)]


def _random_factor(table: object, group: int, seed: int) -> Factor:
    if not isinstance(table, Mapping):
        raise UserError(f"sweep: [sweep.random] must be a table, got {table!r}")
    samples = table.get("samples")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise UserError("sweep: [sweep.random] needs samples = a positive integer, "
                        f"got {samples!r}")
    if samples > MAX_SAMPLES:
        raise UserError(f"sweep: [sweep.random] samples = {samples}: at most {MAX_SAMPLES} "
                        "(every sample is drawn before the sweep starts)")
    names = [_check_name(k, "random") for k in table if k != "samples"]
    if not names:
        raise UserError("sweep: [sweep.random] names no fields to sample")
    samplers = [_sampler(n, table[n]) for n in names]
    rows = tuple(
        tuple(s(unit_sample(seed, group, n, i)) for n, s in zip(names, samplers))
        for i in range(samples))
    return Factor("random", tuple(names), rows)


def parse_sweep_table(table: Mapping[str, Any]) -> SweepSpec:
    """Parse the ``[sweep]`` table of a sweep file (as read by ``tomllib``)."""
    if not isinstance(table, Mapping):
        raise UserError("sweep: [sweep] must be a table")
    known = {"seed", "base", "keep", "grid", "zip", "random"}
    unknown = sorted(set(table) - known)
    if unknown:
        raise UserError(f"sweep: unknown key(s) {', '.join(unknown)} in [sweep] "
                        f"(known: {', '.join(sorted(known))})")
    seed = table.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise UserError(f"sweep: seed must be an integer, got {seed!r}")
    base = table.get("base")
    if base is not None and not isinstance(base, str):
        raise UserError(f"sweep: base must be a path, got {base!r}")

    factors: list[Factor] = []
    grid = table.get("grid", {})
    if not isinstance(grid, Mapping):
        raise UserError("sweep: [sweep.grid] must be a table of field = [values]")
    for name, values in grid.items():
        _check_name(name, "grid")
        values = _check_list(name, values, "grid")
        factors.append(Factor("grid", (name,), tuple((v,) for v in values)))

    zips = table.get("zip", [])
    if isinstance(zips, Mapping):
        zips = [zips]
    if not isinstance(zips, list):
        raise UserError("sweep: [[sweep.zip]] must be tables of field = [values]")
    for group in zips:
        if not isinstance(group, Mapping) or not group:
            raise UserError(f"sweep: a [[sweep.zip]] group must be a non-empty table, "
                            f"got {group!r}")
        names = [_check_name(k, "zip") for k in group]
        columns = [_check_list(n, group[n], "zip") for n in names]
        lengths = {n: len(c) for n, c in zip(names, columns)}
        if len(set(lengths.values())) != 1:
            raise UserError(f"sweep: zipped lists must have one length, got {lengths}")
        factors.append(Factor("zip", tuple(names), tuple(zip(*columns))))

    randoms = table.get("random", [])
    if isinstance(randoms, Mapping):
        randoms = [randoms]
    if not isinstance(randoms, list):
        raise UserError("sweep: [sweep.random] must be a table or array of tables")
    for group, rtable in enumerate(randoms):
        factors.append(_random_factor(rtable, group, seed))

    return SweepSpec(tuple(factors), seed=seed, base=base, keep=_keep(table.get("keep")))


def _keep(value: object) -> tuple[str, ...] | None:
    """``[sweep] keep``: the data files of each run's folder besides its run.json
    (always written: it marks the folder complete), or "all" (the default) or
    "none" (no run folders)."""
    from ..results import RESULT_FILES

    names = ("run.json",) + RESULT_FILES
    if value is None or value == "all":
        return None
    if value == "none":
        return ()
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise UserError(f'sweep: keep must be "all", "none" or a list of run folder files '
                        f"({', '.join(names)}), got {value!r}")
    unknown = [v for v in value if v not in names]
    if unknown:
        raise UserError(f"sweep: keep names no run folder file {', '.join(map(repr, unknown))} "
                        f"(files: {', '.join(names)})")
    return tuple(dict.fromkeys(["run.json"] + [v for v in value if v != "run.json"]))


def expand(spec: SweepSpec) -> list[RunSpec]:
    """All runs of a sweep, in a fixed order (a product of the factors, the last
    factor varying fastest). A sweep without factors is one run of the base."""
    runs: list[RunSpec] = []
    seen: dict[str, int] = {}
    for index, levels in enumerate(itertools.product(*(f.rows for f in spec.factors))):
        overrides: dict[str, Any] = {}
        for factor, row in zip(spec.factors, levels):
            overrides.update(zip(factor.fields, row))
        rid = run_id(overrides)
        if rid in seen:
            raise UserError(f"sweep: runs {seen[rid]} and {index} are the same "
                            f"({overrides}); remove the repeated value")
        seen[rid] = index
        runs.append(RunSpec(index, rid, overrides))
    return runs


def grid_from_strings(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["fpt.a_opt=-1e-5,-1e-2", ...]`` (``--grid`` flags) as a grid table."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not text.strip():
            raise UserError(f"--grid {item!r}: expected FIELD=V1,V2,...")
        _check_name(name, "--grid")
        if name in grid:
            raise UserError(f"--grid {name} is given twice: give its values once, "
                            f"--grid {name}=V1,V2,...")
        grid[name] = _check_list(name, [parse_value(v) for v in _split_top(text)], "--grid")
    return grid


def _split_top(text: str) -> list[str]:
    """Split at commas not inside brackets or quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts if p.strip()]


def parse_value(text: str) -> Any:
    """A value from the command line: a TOML value if it parses as one
    (numbers, true/false, "strings", [lists]), else the bare string."""
    import tomllib

    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return text
