"""How often one run loads and instantiates the plant FMU (docs/cosim.md, "How
often a run loads the FMU"), counted on the real built-in FMU."""

from __future__ import annotations

import pytest

from cosim import master
from cosim.master import run
from cosim.plants import FMUPlant
from cosim.scenario import load_scenario


@pytest.fixture
def counts(monkeypatch):
    seen = {"load": 0, "instantiate": 0, "reset": 0}

    def counted(name):
        original = getattr(FMUPlant, name)

        def call(self, *args, **kwargs):
            seen[name.strip("_")] += 1
            return original(self, *args, **kwargs)
        monkeypatch.setattr(FMUPlant, name, call)

    for name in ("_load", "_instantiate", "reset"):
        counted(name)
    monkeypatch.setattr(master, "_PROBED", set())  # the probe runs again in this process
    return seen


@pytest.mark.parametrize("generator,loads", [("model", 1), ("fmu", 2)])
def test_one_run_loads_the_plant_fmu_once(counts, generator, loads, vdp_fmu):
    s = load_scenario(None, ["timing.t_end=0.02", f"nominal.generator={generator}",
                             f"plant.fmu={vdp_fmu}"])
    assert run(s, progress=False).status == "ok"
    # the plant (and the generator's own instance with generator = "fmu")
    assert counts["load"] == counts["instantiate"] == loads
    # the plant: reset for the run, before each of the probe's two parts, after it;
    # the generator once
    assert counts["reset"] == 4 + (loads - 1)


def test_without_the_probe_the_plant_is_reset_once(counts, vdp_fmu):
    s = load_scenario(None, ["timing.t_end=0.02", "plant.probe=false", f"plant.fmu={vdp_fmu}"])
    assert run(s, progress=False).status == "ok"
    assert (counts["load"], counts["instantiate"], counts["reset"]) == (1, 1, 1)
