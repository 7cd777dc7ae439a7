"""The run folders a reproduction reads: the scenario settings of a run and a
view of its data (:class:`RunView`), shared by the claims, the comparison with
the exact solver and the report.

Every read of a scenario setting in the reproduction goes through
:func:`scenario_setting`, so that a run folder written by an older version
(which lacks a key, or names it by its older name) reads as the paper's
scenario where it is silent.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError
from ..metrics import COST_WEIGHTS, run_metrics
from ..scenario import PAPER_SCENARIO, Scenario, canonical, legacy_keys, scenario_to_dict

__all__ = ["RunView", "open_run", "scenario_setting", "case_metrics", "cost_weights",
           "paper_weights"]


@functools.lru_cache(maxsize=1)
def _paper_settings() -> dict:
    return scenario_to_dict(PAPER_SCENARIO)


_MISSING = object()


def scenario_setting(scenario: Mapping | Scenario, dotted: str):
    """The value of the dotted key (``"horizon.a_x"``) in a resolved scenario
    (its dict, as in run.json, or a :class:`cosim.scenario.Scenario`); where the
    scenario lacks the key, the paper scenario's value
    (:data:`cosim.scenario.PAPER_SCENARIO`), as
    :func:`cosim.scenario.scenario_from_dict` fills it."""
    if isinstance(scenario, Scenario):
        scenario = scenario_to_dict(scenario)
    # a run folder of an older version names solver settings by their older keys
    scenario = canonical(scenario)
    dotted = legacy_keys().get(dotted, dotted)
    for source in (scenario, _paper_settings()):
        node = source
        for part in dotted.split("."):
            node = node.get(part, _MISSING) if isinstance(node, Mapping) else _MISSING
        if node is not _MISSING:
            return node
    raise KeyError(f"no scenario setting {dotted!r}")


def cost_weights(setting: Callable[[str], Any]) -> dict[str, float]:
    """The weights of eq. (10a) (:data:`cosim.metrics.COST_WEIGHTS`: A_x in m,
    alpha_x, A_u in N, alpha_u, B_u) as ``setting`` reads them (``horizon.<name>``)."""
    return {k: float(setting(f"horizon.{k}")) for k in COST_WEIGHTS}


def paper_weights() -> dict[str, float]:
    """The paper's weights of eq. (10a), on which the report compares every run's
    closed-loop cost."""
    return cost_weights(functools.partial(scenario_setting, PAPER_SCENARIO))


@dataclass
class RunView:
    """The parts of a run folder the reproduction reads (plain arrays and dicts)."""

    path: Path | None
    """The run folder (None for a view built in memory)."""
    steps: dict[str, np.ndarray]
    """The columns of steps.csv."""
    horizons: dict[str, np.ndarray]
    """The columns of horizons.csv."""
    detail: dict[str, np.ndarray]
    """The arrays of horizons_detail.npz (plans, controls, multipliers)."""
    meta: dict
    """run.json."""

    @property
    def scenario(self) -> dict:
        return self.meta.get("scenario", {}) or {}

    @property
    def status(self) -> str:
        """The run's status word from run.json ("" when absent)."""
        return str(self.meta.get("status", ""))

    @functools.cached_property
    def metrics(self) -> dict[str, float | int]:
        """:func:`cosim.metrics.run_metrics` of this run's data (computed once)."""
        summary = self.meta.get("summary") or {}
        return run_metrics(self.steps, self.horizons, self.detail,
                           dt=float(self.setting("timing.dt")),
                           wall_time=float(summary.get("wall_time", math.nan)),
                           replan_every=int(self.setting("horizon.replan_every")),
                           realtime=float(self.setting("master.realtime")))

    def setting(self, dotted: str):
        """The run's scenario value by dotted key (``"horizon.a_x"``), the paper
        scenario's where the run's lacks it (:func:`scenario_setting`)."""
        return scenario_setting(self.scenario, dotted)


def open_run(run: str | Path | RunView) -> RunView:
    """A run folder read by :func:`cosim.results.load_run` (or a view as it is)."""
    if isinstance(run, RunView):
        return run
    from ..results import load_run

    path = Path(run)
    if not (path / "run.json").is_file():
        raise UserError(f"{str(path)!r} is not a run folder (no run.json)")
    data = load_run(path)
    return RunView(path, dict(data.steps), dict(data.horizons), dict(data.detail),
                   dict(data.meta))


def case_metrics(run: str | Path | RunView) -> dict[str, float | int]:
    """The metrics of one run (:func:`cosim.metrics.run_metrics` of its CSV/npz
    data, see :data:`cosim.metrics.METRICS`)."""
    return dict(open_run(run).metrics)
