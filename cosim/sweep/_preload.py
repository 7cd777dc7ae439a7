"""Imported once by the local pool's fork server (and by nothing else).

Importing this module imports the master and the controller and runs two tiny
in-process co-simulations (one per registered solver, no FMU), so the controller's
compiled core is loaded before the fork server forks the pool's workers:
each worker starts warm instead of spending its first run loading it. When
the sweep runs the built-in plant FMU (``FPT_COSIM_WARMUP_FMU`` names it), a
third tiny run drives it through the compiled master loop, so FMPy, the
compiled loop and the package versions a run.json records are loaded once here
rather than in every worker (about 0.1 s of each worker's first run on the
2-core development machine). Any failure here is ignored; the workers then
load what they need themselves.
"""

from __future__ import annotations

import gc
import os


def _warm_up() -> None:
    try:
        from fpt_controller import SOLVERS

        from .. import master
        from . import worker  # noqa: F401
        from ..scenario import PAPER_SCENARIO, apply_overrides

        for solver in SOLVERS:
            scenario = apply_overrides(PAPER_SCENARIO, {
                "plant.kind": "model", "timing.t_end": 0.02, "horizon.solver": solver})
            master.run(scenario, progress=False)
        fmu = os.environ.get("FPT_COSIM_WARMUP_FMU", "")
        if fmu and os.path.isfile(fmu):
            from ..results import package_versions

            package_versions()
            # 0.1 s: long enough for the nominal's generator to run in the core too
            scenario = apply_overrides(PAPER_SCENARIO, {
                "plant.fmu": fmu, "plant.probe": False, "timing.t_end": 0.1,
                "master.loop": "compiled"})
            master.run(scenario, progress=False)
    except Exception:  # pragma: no cover - a warm-up only
        pass


_warm_up()
# What the warm-up loaded stays for the fork server's life: out of the
# collector's sight, so a forked worker's first collections do not walk (and
# copy, page by page) the whole inherited heap.
gc.collect()
gc.freeze()
