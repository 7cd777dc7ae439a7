"""``fpt-cosim export-controller``: the controller as an FMI 2.0 / 3.0 Co-Simulation FMU.

The FMU runs the controller's C implementation
(``fpt_controller/csrc/fpt_controller.c``: the FPT horizon solver and one tick
of the compiled master loop, :mod:`cosim.fastloop`, without the plant) with the
scenario's model, settings and nominal trajectory compiled in, so it runs in
any master with no Python installed. Its model folder is generated here into
a build folder and built by plant_fmu's build step (:func:`plant_fmu.build.build_model`)
as a discrete-time unit (``[model] kind = "discrete"``):

* ``variables.toml``: inputs ``x``, ``v``, ``a``, ``x_ref``; outputs ``u``,
  ``x_opt``, ``xd_opt``, ``xdd_opt``, ``horizon``, ``iterations``,
  ``status``; the settings as parameters with the scenario's values as start
  values (docs/export.md lists them);
* ``controller_data.h``: the nominal positions and the kernels' arrays
  (``cfg``, ``opt``, ``ip``, ``fp``, ``mp``) as C99 hexadecimal literals, so
  they are exact;
* ``model_memory.h`` and ``controller_fmu.c`` (package data next to this
  module): the memory and the adapter between the glue and the controller;
* ``fpt_controller.c`` / ``.h``, copied from ``fpt_controller/csrc``.

:func:`c_library` builds the same C source into a plain shared library for
ctypes (the tests compare it with the numba kernels).
"""

from __future__ import annotations

import ctypes
import math
import shutil
from pathlib import Path

import numpy as np

from ..errors import UserError

__all__ = ["export_controller", "controller_folder", "c_library", "CSRC_DIR", "EXPORT_SOURCES"]

CSRC_DIR = Path(__file__).resolve().parents[2] / "fpt_controller" / "csrc"
#: The adapter and memory header of the controller FMU (package data of cosim.export).
EXPORT_SOURCES = Path(__file__).resolve().parent / "csrc"

_D = ctypes.POINTER(ctypes.c_double)
_I64 = ctypes.POINTER(ctypes.c_int64)
_INT = ctypes.POINTER(ctypes.c_int)


class Tick(ctypes.Structure):
    """``FptcTick`` of fpt_controller.h."""

    _fields_ = [("u", ctypes.c_double), ("x_opt", ctypes.c_double), ("xd_opt", ctypes.c_double),
                ("xdd_opt", ctypes.c_double), ("xdd_des", ctypes.c_double),
                ("r", ctypes.c_double), ("saturated", ctypes.c_int),
                ("replanned", ctypes.c_int), ("iterations", ctypes.c_int),
                ("status", ctypes.c_int), ("psi", ctypes.c_double),
                ("grad_norm", ctypes.c_double)]


def c_library(out_dir=None) -> ctypes.CDLL:
    """``fpt_controller.c`` built as a plain shared library (cached) and loaded,
    its functions' argument types set."""
    import plant_fmu

    try:
        path = plant_fmu.build_library("fpt_controller", [CSRC_DIR / "fpt_controller.c"], out_dir)
    except plant_fmu.BuildError as exc:
        raise UserError(f"cannot build the controller's C library: {exc}") from None
    lib = ctypes.CDLL(str(path))
    lib.fptc_solve.restype = ctypes.c_int
    lib.fptc_solve.argtypes = [_D, ctypes.c_int, ctypes.c_double, ctypes.c_double, _D, _D, _D,
                               _D, _D, _D, _D, _INT, _D, _D, _D, _D, _D]
    lib.fptc_tick.restype = ctypes.c_int
    lib.fptc_tick.argtypes = [_I64, _D, _D, _D, _D, _D, ctypes.c_int64, ctypes.c_double,
                              ctypes.c_double, _D, _D, ctypes.POINTER(Tick)]
    lib.fptc_reset.restype = None
    lib.fptc_reset.argtypes = [_D, ctypes.c_int]
    lib.fptc_commit.restype = None
    lib.fptc_commit.argtypes = [_D, ctypes.c_double]
    return lib
