"""Whether this controller can drive a plant, found out before the first step.

The controller plans and inverts a second-order model ``xdd = f(x, v) + g(x, v) u``:
the force must reach the mapped position through its second derivative. A plant
where it does not (the force drives the velocity, relative degree 1; or the
position output itself, direct feedthrough), or where the position moves the
other way than the controller's model says, blows up after a few steps. So the
master runs a short experiment on the plant first: from its initial state
(reset before each part) it holds the force at ``+du`` and at ``-du`` for two
steps and compares the position responses

    d_k = (x_k(+du) - x_k(-du)) / 2,   k = 0 (no step yet), 1, 2 steps

For relative degree 2 and a force held over each step, ``d_k`` grows as
``g du (k dt)^2 / 2``: ``d_0 = 0`` and ``d_2 / d_1 = 4``. Relative degree 1
gives ``d_2 / d_1 = 2`` (``d_k`` grows as ``k dt``), feedthrough a ``d_0`` of the
order of ``d_1``. The ratio separates them with a wide margin
(:data:`DEGREE_2_RATIO`), whatever the plant's gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from ..errors import UserError

__all__ = ["Response", "measure_response", "check_drivable", "probe_plant", "DEGREE_2_RATIO"]

#: The smallest response the experiment tells from none, per metre of the positions' size.
RESOLUTION = 1e-12
#: d_2 / d_1 at or above this counts as relative degree 2 (4 in theory; 2 for degree 1).
DEGREE_2_RATIO = 3.0
#: |d_0| above this fraction of |d_2| counts as direct feedthrough (0 in theory) ...
FEEDTHROUGH_SHARE = 0.05
#: ... as does d_2 / d_1 below this (1 for an output that follows the force at once).
FEEDTHROUGH_RATIO = 1.5


@dataclass(frozen=True)
class Response:
    """The position responses ``d_0, d_1, d_2`` (m) to a force step ``du`` (N)."""

    du: float
    d0: float
    d1: float
    d2: float
    scale: float
    """The size of the positions (m), for the round-off of the differences."""

    @property
    def ratio(self) -> float:
        return self.d2 / self.d1 if self.d1 != 0.0 else math.inf


def measure_response(plant, t0: float, dt: float, du: float) -> Response:
    """Hold ``+du`` and ``-du`` on ``plant`` (reset before each) for two steps of
    ``dt`` from ``t0`` and return the position responses."""
    x = {}
    for sign in (1.0, -1.0):
        plant.reset(t0)
        plant.set_input(sign * du)
        x0 = getattr(plant, "read_outputs", plant.outputs)()[0]  # before any step
        plant.step(t0, dt)
        x1 = plant.outputs()[0]
        plant.step(t0 + dt, dt)
        x[sign] = (x0, x1, plant.outputs()[0])
    d = [(p - m) / 2.0 for p, m in zip(x[1.0], x[-1.0])]
    scale = max(1.0, *(abs(v) for v in x[1.0] + x[-1.0]))
    return Response(du, d[0], d[1], d[2], scale)


def check_drivable(r: Response, gain_sign: float, position: str, force: str) -> None:
    """Raise :class:`UserError` naming the reason when ``r`` shows a plant this
    controller cannot drive; ``gain_sign`` is the sign of ``g`` in the
    controller's model at the plant's initial state."""
    where = f"the position output {position!r} (force input {force!r})"
    floor = RESOLUTION * r.scale
    if not all(math.isfinite(v) for v in (r.d0, r.d1, r.d2)):
        raise UserError(f"{where}: the plant's response to a force of +-{r.du:g} N is not finite")
    if abs(r.d2) <= floor:
        raise UserError(f"{where} does not respond to a force of +-{r.du:g} N within two steps: "
                        "map the input that drives the position, and the position it drives")
    if abs(r.d0) > FEEDTHROUGH_SHARE * abs(r.d2) and abs(r.d0) > floor:
        raise UserError(f"{where} changes with the force before any step (direct feedthrough): "
                        "the controller needs a position the force reaches through its second "
                        "derivative; map the plant's position state instead")
    if r.ratio < FEEDTHROUGH_RATIO:
        raise UserError(f"{where} moves as much after one step as after two ({r.ratio:.2f} "
                        "times, 4 for a force that drives the acceleration): it follows the force "
                        "at once (relative degree 0, direct feedthrough); map the plant's "
                        "position state instead")
    if r.ratio < DEGREE_2_RATIO:
        raise UserError(f"{where} responds to the force with relative degree 1 (after two steps "
                        f"{r.ratio:.2f} times its response after one, 4 for a force that drives "
                        "the acceleration): the force drives its velocity directly. fpt-cosim "
                        "controls second-order plants; map a position whose acceleration the "
                        "force drives")
    if gain_sign * r.d2 < 0:
        raise UserError(f"{where} moves against the force, while the controller's model says it "
                        "moves with it: check the sign of the input (or of the model's g)")


def probe_plant(plant, t0: float, dt: float, du: float, gain_sign: float, position: str,
                force: str) -> Response:
    """Measure the response of ``plant`` (left after the experiment: reset it
    before use) and check it (:func:`check_drivable`)."""
    r = measure_response(plant, t0, dt, du)
    check_drivable(r, gain_sign, position, force)
    return r
