"""The fixed-point adaptive tracker of section 4 (Fig. 1 of the paper).

The paper writes the position ``q``; here it is ``x``, as everywhere in
fpt-cosim (the names of the recorded signals). Each control step ``n``:

1. Kinematic block, PD kind (``Lambda > 0``)::

       xdd_des,n = xdd_opt + 2 Lambda (xd_opt - xd) + Lambda^2 (x_opt - x)

2. Deformation of the control signal.  With ``h = xdd_{n-1} - xdd_des,n``
   (``xdd_{n-1}`` the plant's realised acceleration in response to ``r_{n-1}``):

   * ``"fpt"`` -- eq. (8a) in one dimension, the same function the optimiser
     uses (:func:`fpt_controller.fixed_point.fpt_step`)::

         r_n = r_{n-1} + [phi(A_dc |h| + xi*) - xi*] sign(h)

     With the paper's linear phi this is ``r_{n-1} + (A_dc/2) h``; it converges
     while ``|1 + A_dc/2 * df/dr| < 1`` (``df/dr`` the sensitivity of the
     realised to the deformed acceleration, 8/3 for exact plant / approx
     model of Table 1: contraction factor 1/3 with ``A_dc = -0.5``).
   * ``"tanh"`` -- the robust fixed point transformation of Tar et al.::

         r_n = (r_{n-1} + K) (1 + B tanh(A h)) - K

     whose fixed point is also ``h = 0``; near it the contraction factor is
     ``1 + (r + K) B A df/dr``.  Defaults ``K = 1e4, B = -1, A = 2.5e-5`` give
     about 1/3 for Table 1 (``|r| << K``).

   Without adaptivity (``enabled=False``, ``t < t_on``, or on the first step)
   ``r_n = xdd_des,n``.

3. The force is the approximate model's inverse dynamics
   ``u_n = g(x, xd, r_n)``.
"""

from __future__ import annotations

import math
from typing import Callable

from .fixed_point import XI_STAR, LinearPhi, check_fixed_point, fpt_step

__all__ = ["AdaptiveTracker", "DEFORMATIONS"]

#: Names of the available deformations.
DEFORMATIONS = ("fpt", "tanh")


def _real(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a real number, got {value!r}") from None
    value = float(value)
    if math.isnan(value):
        raise ValueError(f"{name} must not be NaN")
    return value


class AdaptiveTracker:
    """Fixed-point adaptive tracking of a planned trajectory.

    Parameters
    ----------
    model : SecondOrderModel
        The approximate model; only ``inverse(x, xd, xdd)`` is used.
    lambda_ : float
        PD time-exponent ``Lambda`` (1/s), > 0 (paper: 2).
    a_dc : float
        ``A_dc`` of the ``"fpt"`` deformation (paper: -0.5), finite.
    enabled : bool
        Adaptivity on (True) or off (``r = xdd_des``).
    t_on : float
        Adaptivity acts only from this time on (s); the paper switches it on at
        the start of the 2nd horizon.  ``-inf`` is allowed (always).
    deformation : str
        ``"fpt"`` (eq. 8a) or ``"tanh"`` (robust FPT of Tar et al.).
    phi, xi_star
        Deformation function of ``"fpt"`` and its fixed point; ``phi=None``
        is the slope-1/2 line through ``xi_star`` (the paper's ``x/2 + 0.3``
        for ``xi* = 0.6``).
    tanh_k, tanh_b, tanh_a : float
        ``K`` (nonzero), ``B`` (in [-1, 1], nonzero) and ``A`` of ``"tanh"``.
    u_min, u_max : float
        Limits of the applied force (N), ``u_min < u_max`` (default: none).
    du_max : float
        Largest change of the force per second (N/s), > 0 (default: none).
        A force outside the limits is clipped and the deformed signal set to
        the model's acceleration under the clipped force (anti-windup).

    Attributes
    ----------
    xdd_des : float
        This step's desired acceleration (NaN before the first step).
    r : float
        This step's deformed signal (NaN before the first step).
    u : float
        This step's force.
    saturated : bool
        Whether this step's force was clipped to the limits.
    """

    def __init__(self, model, lambda_: float = 2.0, a_dc: float = -0.5, enabled: bool = True,
                 t_on: float = 0.0, deformation: str = "fpt", phi: Callable | None = None,
                 xi_star: float = XI_STAR, tanh_k: float = 1e4, tanh_b: float = -1.0,
                 tanh_a: float = 2.5e-5, u_min: float = -math.inf, u_max: float = math.inf,
                 du_max: float = math.inf) -> None:
        if not callable(getattr(model, "inverse", None)):
            raise ValueError("model must provide inverse(x, xd, xdd)")
        self.model = model
        self.lambda_ = _real("lambda_", lambda_)
        if not math.isfinite(self.lambda_) or self.lambda_ <= 0.0:
            raise ValueError(f"lambda_ must be finite and > 0, got {lambda_!r}")
        self.a_dc = _real("a_dc", a_dc)
        if not math.isfinite(self.a_dc):
            raise ValueError(f"a_dc must be finite, got {a_dc!r}")
        self.enabled = bool(enabled)
        self.t_on = _real("t_on", t_on)
        if self.t_on == math.inf:
            raise ValueError("t_on must be < inf (use enabled=False to switch adaptivity off)")
        if deformation not in DEFORMATIONS:
            raise ValueError(f"deformation must be one of {', '.join(DEFORMATIONS)}, got {deformation!r}")
        self.deformation = deformation
        self.xi_star = _real("xi_star", xi_star)
        if phi is None:  # the paper's slope-1/2 line through xi*
            phi = LinearPhi.through(self.xi_star)
        if not callable(phi):
            raise ValueError("phi must be callable")
        check_fixed_point(phi, self.xi_star)
        self.phi = phi
        self.tanh_k = _real("tanh_k", tanh_k)
        self.tanh_b = _real("tanh_b", tanh_b)
        self.tanh_a = _real("tanh_a", tanh_a)
        for name in ("tanh_k", "tanh_b", "tanh_a"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
        if self.tanh_k == 0.0:
            raise ValueError("tanh_k must be nonzero")
        if not 0.0 < abs(self.tanh_b) <= 1.0:
            raise ValueError(f"tanh_b must be in [-1, 1] and nonzero, got {tanh_b!r}")
        self.u_min, self.u_max = _real("u_min", u_min), _real("u_max", u_max)
        self.du_max = _real("du_max", du_max)
        if math.isnan(self.u_min) or math.isnan(self.u_max) or not self.u_min < self.u_max:
            raise ValueError(f"the force limits must satisfy u_min < u_max, got {u_min!r}, {u_max!r}")
        if not self.du_max > 0.0:
            raise ValueError(f"du_max must be > 0 (N/s), got {du_max!r}")
        self._limited = math.isfinite(self.u_min) or math.isfinite(self.u_max) \
            or math.isfinite(self.du_max)
        self._inverse = model.inverse
        self._forward = model.f
        self.reset()

    @property
    def limited(self) -> bool:
        """Whether the applied force has limits (``u_min``, ``u_max`` or ``du_max``)."""
        return self._limited

    def reset(self) -> None:
        """Forget the previous deformed signal (start of a run)."""
        self._r_prev = None
        self._t_prev = None
        self.xdd_des = math.nan
        self.r = math.nan
        self.u = math.nan
        self.saturated = False

    def active(self, t: float) -> bool:
        """Whether the deformation acts at time ``t``."""
        return self.enabled and t >= self.t_on

    def step(self, t: float, x: float, xd: float, x_opt: float, xd_opt: float,
             xdd_opt: float, xdd_prev: float | None) -> float:
        """The force ``u`` (N) for this step.

        The paper writes the tracker with ``q`` for the position; the
        arguments carry the names of the recorded signals (``cosim.signals``).

        Parameters
        ----------
        t : float
            Time (s).
        x, xd : float
            Measured position (m) and velocity (m/s) of the plant.
        x_opt, xd_opt, xdd_opt : float
            Planned position, velocity and acceleration at ``t``.
        xdd_prev : float or None
            The plant's realised acceleration (m/s^2) in response to the
            previous step's deformed signal; None on the first step.
        """
        lam = self.lambda_
        xdd_des = xdd_opt + 2.0 * lam * (xd_opt - xd) + lam * lam * (x_opt - x)
        r_prev = self._r_prev
        if xdd_prev is None or r_prev is None or not self.enabled or t < self.t_on:
            r = xdd_des
        else:
            h = float(xdd_prev) - xdd_des
            if self.deformation == "fpt":
                r = fpt_step(r_prev, h, self.a_dc, self.phi, self.xi_star)
            else:
                k = self.tanh_k
                r = (r_prev + k) * (1.0 + self.tanh_b * math.tanh(self.tanh_a * h)) - k
        u = self._inverse(x, xd, r)
        if self._limited:
            u, r = self._saturate(t, x, xd, u, r)
        self._r_prev = r
        self.xdd_des = xdd_des
        self.r = r
        self.u = u
        return u

    def _saturate(self, t: float, x: float, xd: float, u: float, r: float) -> tuple[float, float]:
        """``(u, r)`` within the force and rate limits.

        A force outside the limits is clipped, and the deformed signal is
        replaced by the acceleration the model gives for the clipped force
        (back-calculation): the deformation then goes on from what the plant
        can do instead of winding up beyond it.
        """
        lo, hi = self.u_min, self.u_max
        if self._t_prev is not None and math.isfinite(self.du_max):
            room = self.du_max * (t - self._t_prev)
            lo, hi = max(lo, self.u - room), min(hi, self.u + room)
        self._t_prev = t
        self.saturated = not lo <= u <= hi and not math.isnan(u)
        if self.saturated:
            u = min(max(u, lo), hi)
            r = float(self._forward(x, xd, u))
        return u, r
