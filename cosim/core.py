"""cosim's part of the compiled core: the C library built from ``cosim/csrc``.

It holds the master's compiled co-simulation loop (``loop.c``, whose Python
side is :mod:`cosim.compiled_loop`) and the Model Exchange integrator
(``me_integrator.c``, :mod:`cosim.plants.me_integrator`). What the C and Python
share is written once in ``csrc/layout.toml`` (:data:`LAYOUT`). The loop calls
the controller's core (:mod:`fpt_controller.core`) through the addresses of its
functions, so the controller is compiled once, in that library; this one is
built against its header only.

:func:`library` builds it with plant_fmu's build step on first use (cached by a
hash of its sources, flags and compiler) and loads it with ctypes.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

from plant_fmu.layout import load_layout

__all__ = ["LAYOUT", "CSRC_DIR", "SOURCES", "library"]

CSRC_DIR = Path(__file__).resolve().parent / "csrc"
SOURCES = (CSRC_DIR / "loop.c", CSRC_DIR / "me_integrator.c")
#: The one table of what this library and Python share.
LAYOUT = load_layout(CSRC_DIR / "layout.toml")


@lru_cache(maxsize=None)
def library() -> ctypes.CDLL:
    """The library, built once (cached on disk) and loaded; its functions' prototypes set.

    Raises :class:`plant_fmu.BuildError` when it cannot be built (no C compiler)."""
    from fpt_controller import core
    from plant_fmu.build import build_library

    path = build_library("cosim_core", SOURCES,
                         headers={LAYOUT.header_name: LAYOUT.header(),
                                  core.LAYOUT.header_name: core.LAYOUT.header()},
                         include_dirs=[core.CSRC_DIR])
    lib = ctypes.CDLL(str(path))
    LAYOUT.check_sizes(lib)
    lib.cosim_chunk.restype = ctypes.c_int
    lib.cosim_chunk.argtypes = [ctypes.c_void_p, ctypes.c_int64]
    lib.cosim_me_integrate.restype = ctypes.c_int
    lib.cosim_me_integrate.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]
    return lib
