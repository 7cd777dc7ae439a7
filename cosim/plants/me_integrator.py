"""Integration of a Model Exchange FMU between two communication points, with
event location: the Python side of ``cosim/csrc/me_integrator.c``.

The method (DOPRI5, the method of ``scipy.integrate.solve_ivp(method="RK45")``,
with the usual step-size control, state events located by bisection to
``event_tol``, step events after ``CompletedIntegratorStep``) is described in
the C file. It calls the FMU's C functions directly, no Python per
right-hand-side evaluation. :meth:`Workspace.run` does not enter event mode
itself: it returns why it stopped (one of the ``REACHED`` ... ``TOO_MANY_STEPS``
codes) and the caller (:class:`cosim.plants.FMUPlant`) does the event
iteration and calls it again for the rest of the interval.

The C is in the library of :mod:`cosim.core`; the codes and the struct are
``cosim/csrc/layout.toml``'s.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ..core import LAYOUT, library

__all__ = ["FUNCTIONS", "STATUS_NAMES", "Workspace", "REACHED", "STATE_EVENT", "STEP_EVENT",
           "TERMINATE", "FMI_FAILED", "STEP_TOO_SMALL", "TOO_MANY_STEPS"]


#: Why :meth:`Workspace.run` returned, by code.
STATUS_NAMES: tuple[str, ...] = LAYOUT.names("me_status")
REACHED, STATE_EVENT, STEP_EVENT, TERMINATE, FMI_FAILED, STEP_TOO_SMALL, TOO_MANY_STEPS = \
    range(len(STATUS_NAMES))
#: The FMU functions the integrator calls, by role (the order of the addresses).
FUNCTIONS: tuple[str, ...] = LAYOUT.names("me_function")


class Workspace:
    """The integration of one FMU instance with ``n`` states and ``nz`` event
    indicators: the addresses of its functions (in the order of :data:`FUNCTIONS`),
    the settings, the states :attr:`y` and indicators :attr:`z_ref` (updated in
    place), and the counts."""

    def __init__(self, addresses, comp: int, n: int, nz: int, rtol: float, atol: float,
                 event_tol: float = 1e-12, max_steps: int = 1_000_000, *, fmi3: bool) -> None:
        self._fn = library().cosim_me_integrate
        W = self._W = LAYOUT.struct("CosimMe")()
        W.fn[:] = list(addresses)
        W.component = int(comp)
        self.n, self.nz = int(n), int(nz)
        self.y, self.z_ref = np.zeros(self.n), np.zeros(self.nz)
        self._scratch = np.zeros(10 * self.n + self.nz)
        W.y, W.z_ref, W.scratch = (a.__array_interface__["data"][0] if a.size else None
                                   for a in (self.y, self.z_ref, self._scratch))
        W.rtol, W.atol, W.h, W.event_tol = float(rtol), float(atol), 0.0, float(event_tol)
        W.max_steps = int(max_steps)
        W.n, W.nz, W.fmi3 = self.n, self.nz, bool(fmi3)
        self._address = ctypes.addressof(W)

    def run(self, t0: float, t1: float) -> int:
        """Integrate from t0 towards t1; the status code."""
        return self._fn(self._address, t0, t1)

    @property
    def time(self) -> float:
        """The time the last :meth:`run` reached (s)."""
        return self._W.t

    @property
    def failed(self) -> tuple[str, int]:
        """The FMU function (role) and status of the failed call."""
        return FUNCTIONS[self._W.failed_fn], int(self._W.failed_status)

    def take_warnings(self) -> int:
        """Calls that returned Warning since the last time this was asked."""
        w, self._W.warnings = self._W.warnings, 0
        return int(w)

    def counts(self) -> dict[str, int]:
        W = self._W
        return {"steps": W.steps, "rejected": W.rejected, "evaluations": W.evaluations,
                "warnings": W.warnings}
