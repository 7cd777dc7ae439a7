"""Co-simulation master: steps a plant FMU at a fixed rate and closes the loop
with the fixed-point-transformation controller of :mod:`fpt_controller`.

The public names below are imported on first use (a command pays only for
the modules it needs)::

    import cosim
    scenario = cosim.load_scenario("my.toml", ["fpt.a_opt=-1e-5"])
    result = cosim.run(scenario, out_dir="results/mine")
    data = cosim.load_run("results/mine")
"""

import importlib

#: Public name -> the module that defines it.
_PUBLIC = {
    "Scenario": "cosim.scenario", "PAPER_SCENARIO": "cosim.scenario",
    "load_scenario": "cosim.scenario", "apply_overrides": "cosim.scenario",
    "scenario_to_toml": "cosim.scenario",
    "run": "cosim.master", "RunResult": "cosim.master", "format_summary": "cosim.summary",
    "Plant": "cosim.plants", "FMUPlant": "cosim.plants", "ModelPlant": "cosim.plants",
    "FMUError": "cosim.plants", "describe_fmu": "cosim.plants",
    "load_run": "cosim.results", "RunData": "cosim.results",
    "run_metrics": "cosim.metrics", "METRICS": "cosim.metrics",
    "SIGNALS": "cosim.signals",
    "plot_run": "cosim.plots",
    "load_sweep": "cosim.sweep", "run_sweep": "cosim.sweep",
    "reproduce": "cosim.reproduction.cases",
    "UserError": "cosim.errors",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name):
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'cosim' has no attribute {name!r}")


def __dir__():
    return __all__
