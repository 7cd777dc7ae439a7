"""``fpt-cosim export-ssp``: the closed loop of a scenario as an SSP 1.0 archive.

The archive (:mod:`cosim.export.ssp`) holds the scenario's plant FMU (the built-in
van der Pol FMU unless ``plant.fmu`` names one), the controller FMU built from
the same scenario (:mod:`cosim.export.controller`), the connections of the
roles the plant mapping has, the plant's parameter values as a run gives them
to the FMU, and the experiment: ``timing.t0``, ``timing.t_end`` and
``timing.dt``. ``fpt-cosim run --ssp`` runs the plant of such an archive
against fpt-cosim's own master; FMPy's ``fmpy.ssp`` and libcosim run the
pair of FMUs on their own.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from ..errors import UserError, input_file, output_file
from ..master import builtin_fmu, plant_arguments, plant_path
from ..plants import resolve_roles
from ..scenario import Scenario
from .ssp import write_ssp

__all__ = ["export_ssp"]


def export_ssp(scenario: Scenario, out: str | Path, *, fmi_version: int | None = None,
               controller_fmu: str | Path | None = None, force: bool = False) -> Path:
    """Write the SSP archive ``out`` of ``scenario``'s closed loop and return its
    path. ``fmi_version`` (default ``plant.fmi_version``) is the FMI version of
    the built-in plant FMU and of the controller FMU; ``controller_fmu`` puts
    that FMU in the archive instead of building one. An existing ``out`` is a
    UserError unless ``force``."""
    out = output_file(out, "the SSP archive", force=force, parents=True)
    if controller_fmu is not None:
        input_file(controller_fmu, "controller FMU")
    if scenario.plant.kind != "fmu":
        raise UserError("export-ssp needs an FMU plant (plant.kind = \"fmu\"), not the "
                        "in-process model")
    version = int(fmi_version or scenario.plant.fmi_version)
    p = scenario.plant
    plant = builtin_fmu(version) if not (p.fmu or p.ssp) else plant_path(scenario)
    mapping, parameters, _ = plant_arguments(scenario)
    roles = resolve_roles(plant, mapping)
    t = scenario.timing
    with tempfile.TemporaryDirectory(prefix="fpt-cosim-export-") as tmp:
        if controller_fmu is None:
            try:
                from .controller import export_controller
            except ImportError:
                raise UserError("this installation cannot build the controller FMU: give one "
                                "with --controller") from None
            controller_fmu = export_controller(scenario, Path(tmp) / "controller.fmu",
                                               fmi_version=version)
        elif not Path(controller_fmu).is_file():
            raise UserError(f"controller FMU {str(controller_fmu)!r} does not exist")
        return write_ssp(out, plant, controller_fmu, roles, parameters, start=t.t0,
                         stop=t.t_end, step=t.dt)
