"""The van der Pol plant of eq. (9) as a Functional Mock-up Unit (FMI 2.0 and 3.0).

``build()`` compiles the plant into a Co-Simulation + Model Exchange ``.fmu``;
``build_model()`` does the same for any model folder in the same layout
(``variables.toml`` + C sources, see docs/plant.md); ``build_library()``
compiles C sources into a plain shared library with the same compiler and flags.
"""

from __future__ import annotations

from .build import (FMI_VERSIONS, VANDERPOL_DIR, BuildError, build, build_library, build_model,
                    default_cache_dir)

__all__ = [
    "BuildError",
    "FMI_VERSIONS",
    "PARAMETER_SETS",
    "VANDERPOL_DIR",
    "build",
    "build_library",
    "build_model",
    "default_cache_dir",
]



def __getattr__(name: str):
    """``PARAMETER_SETS``: Table 1 of the paper (``models/vanderpol/table1.toml``): preset ->
    FMU parameter name -> value. "exact" gives the FMU's start values (the controlled
    system). Read on first use (a run does not need it)."""
    if name == "PARAMETER_SETS":
        from .modeltable import load_table

        value = globals()["PARAMETER_SETS"] = load_table(VANDERPOL_DIR).parameter_sets
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
