"""Eq. (9) compiled (numba): its acceleration :func:`vdp_f` and force
:func:`vdp_inverse` (the expressions of :meth:`VanDerPol.f` and
:meth:`VanDerPol.inverse`, also used by the master's compiled loop), and the
paper's nominal trajectory, eq. (9) under a constant force integrated by RK4.

:func:`fpt_controller.trajectory.generator_trajectory` calls :func:`vdp_positions`
for a :class:`~fpt_controller.models.VanDerPol` generator (the paper's
construction, rebuilt for every run of a sweep); any other model keeps the
Python integration. The expressions and their order are those of
:meth:`VanDerPol.f` and :func:`fpt_controller.models.rk4`, so the positions are
the same to the last bit (a test compares them). Like the solver kernels it is
cached on disk (``cache=True``) and imports nothing of the package.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, fastmath=False, inline="always")
def vdp_f(x, xd, u, m, k, b, d, c, e):
    """:meth:`VanDerPol.f` with the parameters ``(m, k, b, d, c, e)``."""
    return (-k * x - b * (x * x - d) * xd - c * x * x * x + e * u) / m


@nb.njit(cache=True, nogil=True, fastmath=False, inline="always")
def vdp_inverse(x, xd, xdd, m, k, b, d, c, e):
    """:meth:`VanDerPol.inverse` with the parameters ``(m, k, b, d, c, e)``."""
    return (m * xdd + k * x + b * (x * x - d) * xd + c * x * x * x) / e


@nb.njit(cache=True, nogil=True, fastmath=False)
def vdp_positions(out, x, v, u, h, substeps, m, k, b, d, c, e):
    """``out[0] = x``, then the position after each further ``substeps`` RK4 steps of
    size ``h`` under the force ``u`` (``out`` is filled in place)."""
    out[0] = x
    for i in range(1, out.size):
        for _ in range(substeps):
            a1 = vdp_f(x, v, u, m, k, b, d, c, e)
            x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
            a2 = vdp_f(x2, v2, u, m, k, b, d, c, e)
            x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = vdp_f(x3, v3, u, m, k, b, d, c, e)
            x4, v4 = x + h * v3, v + h * a3
            a4 = vdp_f(x4, v4, u, m, k, b, d, c, e)
            x += h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        out[i] = x
    return out


def positions(n: int, x: float, v: float, u: float, h: float, substeps: int, params) -> np.ndarray:
    """``n`` positions of :func:`vdp_positions`; ``params`` are ``(m, k, b, d, c, e)``."""
    m, k, b, d, c, e = (float(p) for p in params)
    return vdp_positions(np.empty(n), float(x), float(v), float(u), float(h), int(substeps),
                         m, k, b, d, c, e)
