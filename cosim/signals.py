"""The signals a run records: one table of names, units and meanings.

Each name is used unchanged as the column of ``steps.csv`` or ``horizons.csv``,
as the key of the recorder's arrays, as the local name in the master loop, and
in the plots, whose labels come from this table too. The column order of the
CSV files is the order of the tables; it is a contract (users' scripts read
these files), so new signals are appended, never inserted.

The roles of the plant mapping (``--map u=...,x=...,v=...,a=...``) are the
FMU's side of four of these signals: ``u``, ``x``, ``xd`` (role ``v``) and
``xdd`` (role ``a``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Signal",
    "STEP_SIGNALS",
    "HORIZON_SIGNALS",
    "STEP_COLUMNS",
    "HORIZON_COLUMNS",
    "STEP_DTYPE",
    "SIGNALS",
    "UNITS",
    "ROLE_SIGNALS",
    "ROLES",
    "plant_units",
    "markdown_table",
]


@dataclass(frozen=True)
class Signal:
    """One recorded signal.

    Attributes
    ----------
    name : str
        Column name in the CSV file and name in the code.
    unit : str
        SI unit ("1" for a dimensionless number, "" for a word).
    label : str
        Plot label (matplotlib mathtext).
    description : str
        What the value is, in one sentence.
    """

    name: str
    unit: str
    label: str
    description: str


#: One row of ``steps.csv`` per communication step ``k``.
STEP_SIGNALS: tuple[Signal, ...] = (
    Signal("time", "s", "$t$", "`t_k = t0 + k dt`"),
    Signal("x_nom", "m", "nominal $x^N$", "nominal position `x^N`"),
    Signal("x_opt", "m", "optimised $x^{opt}$", "planned (\"optimised\") position"),
    Signal("xd_opt", "m/s", r"planned $\dot x^{opt}$",
           "planned velocity (forward difference on the plan)"),
    Signal("xdd_opt", "m/s^2", r"planned $\ddot x^{opt}$",
           "planned acceleration (second difference on the plan)"),
    Signal("x", "m", "realised $x$", "realised (measured) position"),
    Signal("xd", "m/s", r"realised $\dot x$", "realised velocity (FMU output or estimate)"),
    Signal("xdd", "m/s^2", r"realised $\ddot x$",
           "realised acceleration in response to this step's force"),
    Signal("xdd_des", "m/s^2", r"desired $\ddot x^{des}$", "desired acceleration of the tracker"),
    Signal("r", "m/s^2", "deformed $r$", "deformed signal (equals `xdd_des` without adaptivity)"),
    Signal("u", "N", "applied force $u$", "force applied in this step"),
    Signal("controller_time", "s", "controller time",
           "the controller's compute time in this step (re-planning included)"),
    Signal("horizon", "1", "horizon", "index of the plan this step executes"),
    Signal("saturated", "1", "saturated",
           "1 when the force was clipped to the force limits (`[limits]`), else 0"),
    Signal("lateness", "s", "lateness",
           "how late the step started against the wall clock: its start minus "
           "`t_start + k dt / master.realtime` (NaN unless `master.realtime` paces the run)"),
)

#: One row of ``horizons.csv`` per planned horizon.
HORIZON_SIGNALS: tuple[Signal, ...] = (
    Signal("index", "1", "horizon", "horizon number from 0"),
    Signal("t_start", "s", "horizon start time", "time of the horizon's first grid point"),
    Signal("status", "1", "status",
           "solver status as a number: its code in run.json's `horizon_status_codes` "
           "(the table below)"),
    Signal("iterations", "1", "iterations", "iterations done"),
    Signal("grad_norm_first", "1", "first iteration", "`‖grad Psi‖` at the start"),
    Signal("grad_norm_last", "1", "last iteration", "`‖grad Psi‖` at the end"),
    Signal("residual_max", "m", r"$\max_j |c_j|$", "max `|c_j|` of the plan's dynamics residuals"),
    Signal("eig_min", "1", r"min eigenvalue of $J^TJ$",
           "smallest eigenvalue of `J^T J` over the iterations (NaN unless `horizon.eigenvalues`)"),
    Signal("eig_max", "1", r"max eigenvalue of $J^TJ$",
           "largest eigenvalue of `J^T J` over the iterations (NaN unless `horizon.eigenvalues`)"),
    Signal("solve_time", "s", "solve time", "wall time of the solve"),
    Signal("psi", "1", r"$\Psi$", "Psi at the solution"),
    Signal("lambda_max_abs", "1", r"$\max_j |\lambda_j|$", "max `|lambda_j|` of the plan"),
    Signal("u_max_abs", "N", r"$\max_j |u_j|$", "max `|u_j|` of the plan"),
)

STEP_COLUMNS: tuple[str, ...] = tuple(s.name for s in STEP_SIGNALS)
HORIZON_COLUMNS: tuple[str, ...] = tuple(s.name for s in HORIZON_SIGNALS)

#: The per-step record: a structured dtype with one float field per step signal,
#: in column order (the recorder's storage; a row is written from a tuple).
STEP_DTYPE = np.dtype([(name, np.float64) for name in STEP_COLUMNS])

#: Every signal by name.
SIGNALS: dict[str, Signal] = {s.name: s for s in STEP_SIGNALS + HORIZON_SIGNALS}
#: The unit of every CSV column (run.json's ``units``).
UNITS: dict[str, str] = {s.name: s.unit for s in STEP_SIGNALS + HORIZON_SIGNALS}


#: The roles of the plant mapping and the step signal each one carries; ``u``
#: is the plant's input, the others are its outputs in this order.
ROLE_SIGNALS: dict[str, str] = {"u": "u", "x": "x", "v": "xd", "a": "xdd"}
ROLES: tuple[str, ...] = tuple(ROLE_SIGNALS)


def plant_units(role_units: dict[str, str] | None) -> dict[str, str]:
    """:data:`UNITS` in the plant's own units.

    ``role_units`` maps roles (``u``, ``x``, ``v``, ``a``) to the units the
    plant declares for them (an FMU's variable units; empty or missing where
    it declares none). Every column in metres, metres per second, metres per
    second squared or newtons takes the unit of its role, a velocity or
    acceleration without one of its own that of the position per second or
    per second squared; the SI units of the table stand where the plant says
    nothing.
    """
    given = {r: u for r, u in (role_units or {}).items() if u}
    x = given.get("x", "m")
    units = {"m": x, "m/s": given.get("v", x + "/s"), "m/s^2": given.get("a", x + "/s^2"),
             "N": given.get("u", "N")}
    return {name: units.get(unit, unit) for name, unit in UNITS.items()}


def markdown_table(signals: tuple[Signal, ...]) -> str:
    """The signals as the Markdown table the docs show (column, unit, meaning)."""
    rows = ["| column | unit | meaning |", "|---|---|---|"]
    rows += [f"| `{s.name}` | {s.unit or '-'} | {s.description} |" for s in signals]
    return "\n".join(rows)
