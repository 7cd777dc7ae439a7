"""Robustness of the well-posed variant, adaptivity on against off, as one sweep.

Each case changes one thing against the well-posed variant (:data:`cases`):
a parameter of the controller's model scaled (model error), white noise on the
measured position and velocity (``[disturbance] noise_x, noise_v``), a step or a
sine force added to the plant's input that the controller does not see
(``force_step``, ``force_sine``), or force limits (``[limits] u_min, u_max``).
The cases are the rows of a zipped group of a sweep (every case sets every
field, the unperturbed value where it changes nothing), crossed with
``tracker.adaptive = [true, false]``, and run by :func:`cosim.sweep.run_sweep`:
on the local pool, or on a Dask cluster with ``scheduler``. Limits have no
unperturbed finite value (a sweep's values are finite numbers, and a finite
limit changes the Newton solver's problem), so the cases with limits form a
second sweep.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["Case", "cases", "make_sweeps", "run_robustness", "case_rows", "SUMMARY_DIR"]

#: The sweep folder, relative to the reproduction's output folder.
SUMMARY_DIR = "robustness"
#: Scale factors of each model parameter (full run; --quick: the stiffness k only).
MODEL_SCALES = (0.5, 1.5)
#: Standard deviations of the noise on x (m) and on v (m/s).
NOISE_LEVELS = (1e-4, 1e-3)
#: The step force (N), the fraction of the run at which it starts, and the sine (N, Hz).
FORCE_STEP = (50.0, 0.2)
FORCE_SINE = (50.0, 2.0)
#: The force limits (N, symmetric).
SATURATION = 60.0
#: Length (s) of each robustness run in the full reproduction (--quick: its own
#: t_end): the transient of the nominal and its approach to the plateau, at 36 runs.
T_END = 1.0


@dataclasses.dataclass(frozen=True)
class Case:
    """One robustness case: its name and the fields it changes."""

    name: str
    changes: dict[str, Any]


def _model_fields() -> dict[str, float]:
    from fpt_controller import VANDERPOL_PARAMETERS, preset

    base = dataclasses.asdict(preset("approx"))
    return {f"models.approx.{p}": float(base[p]) for p in VANDERPOL_PARAMETERS}


def _neutral() -> dict[str, Any]:
    return {**_model_fields(), "disturbance.noise_x": 0.0, "disturbance.noise_v": 0.0,
            "disturbance.force_step": 0.0, "disturbance.force_step_time": 0.0,
            "disturbance.force_sine": 0.0, "disturbance.force_sine_hz": 1.0}


def cases(t_end: float, quick: bool = False) -> list[Case]:
    """The robustness cases for runs of ``t_end`` seconds (fewer with ``quick``)."""
    model = _model_fields()
    params = ("k",) if quick else tuple(k.rsplit(".", 1)[1] for k in model)
    out = [Case("nominal", {})]
    for p in params:
        for f in MODEL_SCALES:
            key = f"models.approx.{p}"
            out.append(Case(f"model {p} x {f:g}", {key: model[key] * f}))
    for level in NOISE_LEVELS[-1:] if quick else NOISE_LEVELS:
        out.append(Case(f"noise {level:g}", {"disturbance.noise_x": level,
                                              "disturbance.noise_v": level}))
    out.append(Case(f"step {FORCE_STEP[0]:g} N", {
        "disturbance.force_step": FORCE_STEP[0],
        "disturbance.force_step_time": round(FORCE_STEP[1] * t_end, 6)}))
    out.append(Case(f"sine {FORCE_SINE[0]:g} N {FORCE_SINE[1]:g} Hz", {
        "disturbance.force_sine": FORCE_SINE[0], "disturbance.force_sine_hz": FORCE_SINE[1]}))
    out.append(Case(f"limits +/-{SATURATION:g} N", {"limits.u_min": -SATURATION,
                                                    "limits.u_max": SATURATION}))
    return out


def _groups(t_end: float, quick: bool) -> list[tuple[str, dict[str, Any], list[Case]]]:
    """(sub-folder, neutral values of its zipped fields, its cases)."""
    neutral = _neutral()
    groups = [("perturbations", neutral, []), ("limits", {}, [])]
    for c in cases(t_end, quick):
        (groups[0] if set(c.changes) <= set(neutral) else groups[1])[2].append(c)
    return [g for g in groups if g[2]]


def make_sweeps(base_overrides: Mapping[str, Any], t_end: float, quick: bool = False):
    """The sweeps (:class:`cosim.sweep.Sweep`) of every case, adaptivity on and off,
    on the scenario ``base_overrides`` give: [(sub-folder, sweep, case names)]."""
    from ..scenario import load_scenario
    from ..sweep.runner import Sweep
    from ..sweep.spec import expand, parse_sweep_table

    base = load_scenario(None, dict(base_overrides))
    out = []
    for name, neutral, group in _groups(t_end, quick):
        rows = [{**neutral, **c.changes} for c in group]
        keys = list(rows[0])
        table = {"grid": {"tracker.adaptive": [True, False]},
                 "zip": [{k: [r[k] for r in rows] for k in keys}]}
        spec = parse_sweep_table(table)
        out.append((name, Sweep(base, spec, tuple(expand(spec)), f"reproduce: {name}"),
                    [c.name for c in group]))
    return out


def run_robustness(out_dir: str | Path, base_overrides: Mapping[str, Any], t_end: float, *,
                   quick: bool = False, workers: int = 1,
                   scheduler: Any = None) -> list[dict[str, Any]]:
    """Run the robustness sweeps into sub-folders of ``out_dir``; returns one row
    per (case, adaptivity) (:func:`case_rows`), each with the sweep folder it is in."""
    from ..sweep.runner import run_sweep
    from ..sweep.store import read_summary

    rows = []
    for name, sweep, names in make_sweeps(base_overrides, t_end, quick):
        folder = Path(out_dir) / name
        run_sweep(sweep, folder, workers=workers, scheduler=scheduler, progress=False)
        rows += [{**r, "sweep": name} for r in case_rows(read_summary(folder), names)]
    return rows


def case_rows(summary: Sequence[Mapping[str, Any]], names: Sequence[str]) -> list[dict]:
    """One row per (case, adaptivity) from a sweep's summary rows: the sweep's
    run ``index`` is adaptivity-major (on first), the cases in ``names`` order."""
    n = len(names)
    out = []
    for r in sorted(summary, key=lambda r: int(r["index"])):
        i = int(r["index"])
        out.append({"case": names[i % n], "adaptive": i // n == 0,
                    "status": str(r.get("status", "")),
                    **{k: _num(r.get(k)) for k in ("rms_track_err", "rms_nominal_err",
                                                   "peak_force")}})
    return out


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan
