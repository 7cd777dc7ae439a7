"""The van der Pol plant of eq. (9) as a Functional Mock-up Unit (FMI 2.0 and 3.0).

``build()`` compiles the plant into a Co-Simulation + Model Exchange ``.fmu``;
``build_model()`` does the same for any model folder in the same layout
(``variables.toml`` + C sources, see docs/plant.md).
"""

from __future__ import annotations

from .build import VANDERPOL_DIR, BuildError, build, build_model, default_cache_dir

__all__ = [
    "BuildError",
    "PARAMETER_SETS",
    "VANDERPOL_DIR",
    "build",
    "build_model",
    "default_cache_dir",
]

#: Table 1 of the paper: FMU parameter name -> value, per preset. "exact" is
#: the FMU's default (the controlled system).
PARAMETER_SETS: dict[str, dict[str, float]] = {
    "exact": {"m": 1.0, "k": 100.0, "b": 1.2, "d": 1.0, "c": 0.5, "e": 2.0},
    "approx": {"m": 2.0, "k": 130.0, "b": 1.5, "d": 1.3, "c": 0.8, "e": 1.5},
    "generator": {"m": 3.0, "k": 140.0, "b": 2.0, "d": 3.0, "c": 0.6, "e": 1.0},
}
