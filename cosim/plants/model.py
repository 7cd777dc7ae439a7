"""An in-process plant: a second-order model integrated by RK4."""

from __future__ import annotations

import math
from typing import Any

from fpt_controller.models import rk4

__all__ = ["ModelPlant"]


class ModelPlant:
    """A second-order model ``xdd = model.f(x, xd, u)`` integrated in Python with
    classical RK4, ``ceil(dt / max_substep)`` equal sub-steps per communication
    step: the same scheme and default sub-step as the van der Pol FMU's internal
    integrator, so both give the same trajectories to round-off."""

    def __init__(self, model: Any, x0: float = 0.0, v0: float = 0.0,
                 max_substep: float = 1e-4):
        self.model = model
        self.x0, self.v0 = float(x0), float(v0)
        if not max_substep > 0:
            raise ValueError(f"max_substep must be > 0, got {max_substep!r}")
        self.max_substep = float(max_substep)
        self._dt = None
        self.fmu_info = {"path": None, "guid": None, "fmi_version": None, "kind": "model"}
        self.reset()

    def reset(self, t0: float = 0.0) -> None:
        """Back to the initial state ``(x0, v0)`` at time ``t0`` (s), force 0."""
        self.time = float(t0)
        self._x, self._v, self._u = self.x0, self.v0, 0.0
        self._a = float(self.model.f(self._x, self._v, 0.0))

    def set_input(self, u: float) -> None:
        self._u = u
        self._a = float(self.model.f(self._x, self._v, u))

    def step(self, t: float, dt: float) -> None:
        if dt != self._dt:
            self._dt = dt
            self._n = max(1, math.ceil(dt / self.max_substep - 1e-9))
        n = self._n
        x, v = rk4(self.model.f, self._x, self._v, self._u, dt / n, n)
        self._x, self._v = float(x), float(v)
        self.time = t + dt

    def outputs(self) -> tuple[float, float, float]:
        return self._x, self._v, self._a

    def close(self) -> None:
        pass
