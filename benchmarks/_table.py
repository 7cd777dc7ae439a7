"""The rows every benchmark module returns, and the one table they make.

A benchmark module exposes ``rows(quick: bool = False) -> list[Row]``;
``python -m benchmarks`` calls each and prints them as one table. A row is
one measured figure, the same-process baseline it is read against, and the
target, so a reader sees at once whether it passes::

    Row("paper run 0.5 s, no figures", value=1.1, unit="s",
        baseline=0.55, baseline_name="import numpy, scipy.linalg, fmpy",
        target=2.0, goal="<=")                       # target on value / baseline

    Row("sweep, 1 worker", value=112.0, unit="runs/s", target=100.0, goal=">=", on="value")

``on="ratio"`` (the default) compares ``value / baseline`` with the target;
``on="value"`` compares the value itself. ``goal`` says which side passes.
A row without a target is information only (its ``passed`` is None).
``before`` is the same figure as recorded for an earlier version of the code
(text, as it was measured; not measured in this run, so never the baseline).
``cpu`` is the figure by CPU time where the wall time is noisy (the same unit;
the target is read on the wall-time value).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path


@dataclass
class Row:
    figure: str
    value: float
    unit: str
    target: float | None = None
    baseline: float | None = None
    baseline_name: str = ""
    goal: str = "<="          # "<=" or ">=": the side of the target that passes
    on: str = "ratio"         # "ratio" (value / baseline) or "value"
    note: str = ""
    before: str = ""          # the figure recorded for an earlier version (text)
    cpu: float | None = None  # the same figure by CPU time (same unit), where measured
    group: str = field(default="", compare=False)   # the module; set by the collector

    def __post_init__(self) -> None:
        if self.goal not in ("<=", ">="):
            raise ValueError(f"goal must be '<=' or '>=', not {self.goal!r}")
        if self.on not in ("ratio", "value"):
            raise ValueError(f"on must be 'ratio' or 'value', not {self.on!r}")

    @property
    def ratio(self) -> float | None:
        if self.baseline is None or not self.baseline:
            return None
        return self.value / self.baseline

    @property
    def passed(self) -> bool | None:
        if self.target is None:
            return None
        measured = self.ratio if self.on == "ratio" else self.value
        if measured is None or not math.isfinite(measured):
            return False
        return measured <= self.target if self.goal == "<=" else measured >= self.target

    @property
    def target_text(self) -> str:
        if self.target is None:
            return "-"
        return f"{self.goal} {self.target:g}{'x' if self.on == 'ratio' else ' ' + self.unit}"

    def as_dict(self) -> dict:
        d = asdict(self)
        d.update(ratio=self.ratio, passed=self.passed, target_text=self.target_text)
        return d


def verdict(row: Row) -> str:
    return {True: "pass", False: "short", None: ""}[row.passed]


def format_table(rows: list[Row]) -> str:
    """One fixed-width table: figure, value, target, ratio to the baseline, pass/short,
    and the figure before (where a row records one)."""
    head = ("group", "figure", "value", "cpu", "unit", "target", "ratio", "baseline", "result",
            "before")
    body = []
    for r in rows:
        ratio = "-" if r.ratio is None else f"{r.ratio:.2f}x"
        base = "-" if r.baseline is None else f"{_num(r.baseline)} {r.unit}"
        if r.baseline_name:
            base += f" ({r.baseline_name})"
        cpu = "-" if r.cpu is None else _num(r.cpu)
        body.append((r.group, r.figure, _num(r.value), cpu, r.unit, r.target_text, ratio, base,
                     verdict(r), r.before))
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h)
              for i, h in enumerate(head)]
    right = {2, 3, 6}

    def line(cells):
        return "  ".join(c.rjust(w) if i in right else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    out = [line(head), line(["-" * w for w in widths])]
    out += [line(b) for b in body]
    return "\n".join(out)


def _num(x: float) -> str:
    if x is None or not math.isfinite(x):
        return str(x)
    a = abs(x)
    if a == 0 or 0.01 <= a < 1e5:
        return f"{x:.3g}" if a < 10 else f"{x:.1f}"
    return f"{x:.3e}"


def write_json(rows: list[Row], path: Path, **meta) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({**meta, "rows": [r.as_dict() for r in rows]}, indent=2) + "\n")
    return path
