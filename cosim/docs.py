"""The tables of the documentation, generated from the code that defines them.

The scenario keys, the solvers, the recorded signals and the run metrics each
have one home in the code; the Markdown files under ``docs/`` show them in
blocks between ``<!-- generated: NAME -->`` and ``<!-- end: NAME -->``, which
``python -m cosim.docs [DOCS_DIR]`` rewrites from :data:`TABLES` (and
``--check`` only reports, exit 1 when a block is stale, as the test suite does).
"""

from __future__ import annotations

import dataclasses
import re
import sys
import typing
from collections.abc import Callable
from pathlib import Path

__all__ = ["TABLES", "scenario_table", "solvers_table", "metrics_table", "claims_table",
           "controller_fmu_table", "render", "update"]


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _default(value) -> str:
    """A default as a TOML value (as a scenario file writes it)."""
    import tomli_w

    if value is None:
        return "not set"
    if isinstance(value, dict) and not value:
        return "`{}`"
    return "`" + tomli_w.dumps({"v": value}).partition("=")[2].strip() + "`"


def scenario_table() -> str:
    """Every scenario key with its default and meaning, one table per section
    (the solvers' sections from the registry as it is now)."""
    from .scenario import PAPER_SCENARIO, Scenario, legacy_keys, scenario_to_dict, solver_settings

    hints = typing.get_type_hints(Scenario)
    older = {new: old for old, new in legacy_keys().items()}
    out = []
    for section, values in scenario_to_dict(PAPER_SCENARIO).items():
        out += [f"#### `[{section}]`", "", "| key | default | meaning |", "|---|---|---|"]
        if section in hints:
            docs = {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(hints[section])}
        else:
            docs = {s.name: s.doc for s in solver_settings(section)}
        for name, default in values.items():
            key, doc = f"{section}.{name}", docs[name]
            if key in older:
                doc = f"{doc} (older scenario files: `{older[key]}`)"
            out.append(f"| `{key}` | {_cell(_default(default))} | {_cell(doc)} |")
        out.append("")
    return "\n".join(out).rstrip()


def solvers_table() -> str:
    """The registered horizon solvers."""
    from fpt_controller import SOLVERS

    rows = ["| `horizon.solver` | options class | what it does |", "|---|---|---|"]
    rows += [f"| `{name}` | `{cls.Options.__name__}` | {_cell(cls.summary)} |"
             for name, cls in SOLVERS.items()]
    return "\n".join(rows)


def metrics_table() -> str:
    """The run metrics (run.json's summary)."""
    from .metrics import METRICS

    rows = ["| key | unit | definition |", "|---|---|---|"]
    rows += [f"| `{m.name}` | {m.unit or '-'} | {_cell(m.definition)} |" for m in METRICS]
    return "\n".join(rows)


def claims_table() -> str:
    """The paper's claims the reproduction judges, with their criteria (thresholds
    formatted from ``cosim.reproduction.claims.THRESHOLDS``)."""
    from .reproduction.claims import CLAIMS, WELLPOSED_CLAIMS

    rows = ["| id | paper | the paper says | criterion | also on the well-posed variant |",
            "|---|---|---|---|---|"]
    rows += [f"| `{c.id}` | {_cell(c.figures)} | {_cell(c.statement)} | "
             f"{_cell(c.criterion_text())} | {'yes' if c.id in WELLPOSED_CLAIMS else '-'} |"
             for c in CLAIMS]
    return "\n".join(rows)


def controller_fmu_table() -> str:
    """The variables of the controller FMU (``fpt-cosim export-controller``), with
    their start values for the paper's scenario."""
    from .export.controller import controller_variables
    from .scenario import PAPER_SCENARIO

    rows = ["| name | causality | type | unit | start (paper's scenario) | meaning |",
            "|---|---|---|---|---|---|"]
    for v in controller_variables(PAPER_SCENARIO):
        start = v.get("start")
        start = "-" if start is None else (str(start).lower() if isinstance(start, bool)
                                           else repr(start))
        rows.append(f"| `{v['name']}` | {v['causality']} | {v.get('type', 'Real')} | "
                    f"{v.get('unit', '-')} | {start} | {_cell(v['description'])} |")
    return "\n".join(rows)


def status_codes_table() -> str:
    """The codes of horizons.csv's ``status`` column (run.json's legend)."""
    from .results import status_codes

    rows = ["| code | status |", "|---|---|"]
    rows += [f"| {code} | `{name}` |" for name, code in status_codes().items()]
    return "\n".join(rows)


def _signals(which: str) -> Callable[[], str]:
    def table() -> str:
        from . import signals

        return signals.markdown_table(getattr(signals, which))
    return table


#: Generated blocks by name.
TABLES: dict[str, Callable[[], str]] = {
    "scenario-keys": scenario_table,
    "solvers": solvers_table,
    "metrics": metrics_table,
    "claims": claims_table,
    "controller-fmu": controller_fmu_table,
    "step-columns": _signals("STEP_SIGNALS"),
    "horizon-columns": _signals("HORIZON_SIGNALS"),
    "horizon-status-codes": status_codes_table,
}

_BLOCK = re.compile(r"(<!-- generated: ([a-z-]+) -->\n)(.*?)(<!-- end: \2 -->)", re.S)


def render(text: str) -> str:
    """``text`` with every generated block filled from :data:`TABLES`."""
    def fill(m: re.Match) -> str:
        if m.group(2) not in TABLES:
            raise KeyError(f"no generated table named {m.group(2)!r}")
        return f"{m.group(1)}{TABLES[m.group(2)]()}\n{m.group(4)}"
    return _BLOCK.sub(fill, text)


def update(docs_dir: str | Path, write: bool = True) -> list[Path]:
    """The Markdown files under ``docs_dir`` whose generated blocks are stale
    (rewritten when ``write``)."""
    stale = []
    for path in sorted(Path(docs_dir).glob("*.md")):
        text = path.read_text(encoding="utf-8")
        new = render(text)
        if new != text:
            stale.append(path)
            if write:
                path.write_text(new, encoding="utf-8")
    return stale


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    check = "--check" in args
    args = [a for a in args if a != "--check"]
    docs = Path(args[0]) if args else Path("docs")
    stale = update(docs, write=not check)
    for path in stale:
        print(f"{path}: {'stale' if check else 'rewritten'}")
    return 1 if check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
