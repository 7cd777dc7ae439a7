"""What the compiled core (``csrc/``) and Python share, read from its one table,
``csrc/layout.toml`` (:mod:`plant_fmu.layout`): the model family's terms, the
solver statuses, the codes of the core's lists and the ctypes structs. The C
header is generated from the same table when the core is built
(:func:`fpt_controller.core.library`). Imports nothing of the package."""

from __future__ import annotations

from pathlib import Path

from plant_fmu.layout import load_layout

__all__ = ["CSRC_DIR", "LAYOUT", "TERMS", "STATUS_NAMES", "STATUSES", "reported_status", "code"]

CSRC_DIR = Path(__file__).resolve().parent / "csrc"
#: The one table of what C and Python share.
LAYOUT = load_layout(CSRC_DIR / "layout.toml")
#: The terms of the model family, in the order of their coefficients.
TERMS: tuple[str, ...] = LAYOUT.names("term")
#: The solver status of each code the core returns (code = position).
STATUS_NAMES: tuple[str, ...] = LAYOUT.names("status")
#: What a result reports for each code ("floor" is reported as "converged").
_REPORTED: tuple[str, ...] = tuple(e.extra["reported"] for e in LAYOUT.entries("status"))
#: The statuses a horizon result can have, in code order, each once.
STATUSES: tuple[str, ...] = tuple(dict.fromkeys(_REPORTED))


def reported_status(status_code: int) -> str:
    """The status a result reports for a status code of the core."""
    return _REPORTED[status_code]


def code(list_name: str, name: str) -> int:
    """The C code of an entry of one of the layout's lists (``code("solver", "newton")``)."""
    return LAYOUT.code(list_name, name)
