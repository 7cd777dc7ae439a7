"""What every plant is: the :class:`Plant` protocol the master drives, the
:class:`FMUError` an FMU call ends a run with, and :class:`ClosingPlant`."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from ..errors import UserError

__all__ = ["Plant", "FMUError", "ClosingPlant"]


class FMUError(UserError):
    """An FMU call returned Discard, Error or Fatal (or asked to terminate).

    ``status`` is the run status word: "fmu_discard", "fmu_error", "fmu_fatal",
    "fmu_terminated" or "fmu_init_failed".
    """

    exit_code = 3

    def __init__(self, message: str, status: str = "fmu_error"):
        super().__init__(message)
        self.status = status


@runtime_checkable
class Plant(Protocol):
    """What the master needs from a plant.

    ``reset(t0)`` (re)initialises at time t0 (state from the plant's start
    values); ``set_input(u)`` sets the force for the coming step; ``step(t, dt)``
    advances from t to t + dt; ``outputs()`` returns ``(x, v, a)`` as described
    in the module docstring. ``close()`` releases resources.
    """

    def reset(self, t0: float = 0.0) -> None: ...
    def set_input(self, u: float) -> None: ...
    def step(self, t: float, dt: float) -> None: ...
    def outputs(self) -> tuple[float, float, float]: ...
    def close(self) -> None: ...


class ClosingPlant:
    """A plant that is closed by ``with`` and, failing that, when it is collected."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
