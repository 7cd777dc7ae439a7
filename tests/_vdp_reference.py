"""A tight scipy reference for the van der Pol plant of eq. (9).

The FMU holds its input constant over each communication step (zero-order
hold), so the reference integrates step by step with the same held input;
each step is solved by solve_ivp (DOP853, rtol 1e-11, atol 1e-13).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from plant_fmu import PARAMETER_SETS

EXACT = PARAMETER_SETS["exact"]


def acceleration(x, v, u, p=EXACT):
    """Eq. (9): xdd = (-k x - b (x^2 - d) xd - c x^3 + e u) / m."""
    return (-p["k"] * x - p["b"] * (x * x - p["d"]) * v - p["c"] * x**3 + p["e"] * u) / p["m"]


def _rhs(t, y, u, p):
    return [y[1], acceleration(y[0], y[1], u, p)]


def reference(u_steps, dt=1e-3, x0=0.0, v0=0.0, params=EXACT, params_at=None):
    """Positions and velocities at t_i = i*dt, i = 0..len(u_steps).

    u_steps[i] is the force held over [t_i, t_i+1]. params_at, if given, maps a
    step index to the parameter table used from that step on.
    """
    n = len(u_steps)
    x = np.empty(n + 1)
    v = np.empty(n + 1)
    x[0], v[0] = x0, v0
    y = np.array([x0, v0], dtype=float)
    p = dict(params)
    for i in range(n):
        if params_at and i in params_at:
            p = dict(params_at[i])
        sol = solve_ivp(
            _rhs, (i * dt, (i + 1) * dt), y, args=(float(u_steps[i]), p),
            method="DOP853", rtol=1e-11, atol=1e-13,
        )
        y = sol.y[:, -1]
        x[i + 1], v[i + 1] = y
    return x, v
