"""An independent check of the horizon solutions: eq. (10a) as a constrained NLP
solved by scipy's ``trust-constr``.

Nothing here uses :mod:`fpt_controller`'s problem code: the van der Pol right-hand
side, its partial derivatives, the cost and the dynamics constraints are written
out again, and the problem is posed the classical way -- minimise the cost over
positions and controls subject to the dynamics equalities -- instead of solving
``grad Psi = 0`` for positions, controls and multipliers together.  If the two
agree on horizons taken from a run, the run's Newton plans are the constrained
optima they claim to be.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from fpt_controller import VANDERPOL_PARAMETERS

__all__ = ["NLPSolution", "solve_nlp", "dynamics_residuals"]


@dataclass(frozen=True)
class NLPSolution:
    """The NLP optimum of one horizon.

    x : positions at grid points 1..G (x1, x2 included), m
    u : controls u_1..u_{G-2}, N
    cost : tracking + control cost at the optimum
    constraint_max : max |c_j| at the optimum, m
    success, message, iterations : as scipy reports them
    """

    x: np.ndarray
    u: np.ndarray
    cost: float
    constraint_max: float
    success: bool
    message: str
    iterations: int


def _vdp(params: Mapping[str, float], x, xd, u):
    """f of eq. (9) with its first and second partials (f_xdxd = f_u* = 0)."""
    m, k, b, d, c, e = (float(params[n]) for n in VANDERPOL_PARAMETERS)
    f = (-k * x - b * (x * x - d) * xd - c * x**3 + e * u) / m
    fx = (-k - 2.0 * b * x * xd - 3.0 * c * x * x) / m
    fxd = -b * (x * x - d) / m
    fu = e / m
    fxx = (-2.0 * b * xd - 6.0 * c * x) / m
    fxxd = -2.0 * b * x / m
    return f, fx, fxd, fu, fxx, fxxd


def dynamics_residuals(params: Mapping[str, float], x, u, dt: float) -> np.ndarray:
    """The NLP's equality constraints of a plan, m: ``c_j = x_{j+2} - 2 x_{j+1} + x_j
    - dt^2 f(x_j, (x_{j+1} - x_j)/dt, u_j)`` for j = 1..G-2, with the model of
    :func:`_vdp` (``params``: m, k, b, d, c, e), positions ``x`` at grid points
    1..G (m), controls ``u`` (N) and the step ``dt`` (s)."""
    x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
    n = x.size - 2
    f = _vdp(params, x[:n], (x[1:n + 1] - x[:n]) / dt, u)[0]
    return x[2:] - 2.0 * x[1:n + 1] + x[:n] - dt * dt * f


def solve_nlp(params: Mapping[str, float], x1: float, x2: float, x_nom, *, dt: float = 1e-3,
              a_x: float = 0.5, alpha_x: float = 6.1, a_u: float = 100.0, alpha_u: float = 8.0,
              b_u: float = 100.0, u_start=None, maxiter: int = 3000) -> NLPSolution:
    """Minimise ``sum_{j=3..G} |(xN_j - x_j)/A_x|^alpha_x + B_u sum |u_j/A_u|^alpha_u``
    subject to ``c_j = x_{j+2} - 2 x_{j+1} + x_j - dt^2 f(x_j, (x_{j+1}-x_j)/dt, u_j) = 0``
    with scipy's ``trust-constr`` (sparse constraint Jacobian and Lagrangian Hessian).

    ``params`` are the constraint model's m, k, b, d, c, e; ``x_nom`` has G entries
    (grid points 1..G).  The start is ``u_start`` (default 0) with the positions the
    dynamics give for it.
    """
    import scipy.sparse as sp
    from scipy.optimize import NonlinearConstraint

    x_nom = np.asarray(x_nom, dtype=float).ravel()
    G = x_nom.size
    n = G - 2
    u_start = np.zeros(n) if u_start is None else np.asarray(u_start, dtype=float).ravel()
    xs = [float(x1), float(x2)]
    for j in range(n):
        f = _vdp(params, xs[j], (xs[j + 1] - xs[j]) / dt, float(u_start[j]))[0]
        xs.append(2.0 * xs[j + 1] - xs[j] + dt * dt * f)
    rows = np.arange(n)

    # unknowns z = (x_3..x_G, v_1..v_n) with v = u / A_u (controls scaled to O(1))
    def split(z):
        return np.concatenate(([x1, x2], z[:n])), z[n:]

    def parts(z):
        x, v = split(z)
        xj, xj1 = x[:n], x[1:n + 1]
        return x, v, _vdp(params, xj, (xj1 - xj) / dt, v * a_u)

    def cost(z):
        x, v = split(z)
        ex = (x_nom[2:] - x[2:]) / a_x
        return float(np.sum(np.abs(ex) ** alpha_x) + b_u * np.sum(np.abs(v) ** alpha_u))

    def cost_grad(z):
        x, v = split(z)
        ex = (x[2:] - x_nom[2:]) / a_x
        return np.concatenate((alpha_x * np.abs(ex) ** (alpha_x - 1.0) * np.sign(ex) / a_x,
                               b_u * alpha_u * np.abs(v) ** (alpha_u - 1.0) * np.sign(v)))

    def cost_hess(z):
        x, v = split(z)
        ex = (x[2:] - x_nom[2:]) / a_x
        return sp.diags(np.concatenate((
            alpha_x * (alpha_x - 1.0) * np.abs(ex) ** (alpha_x - 2.0) / a_x**2,
            b_u * alpha_u * (alpha_u - 1.0) * np.abs(v) ** (alpha_u - 2.0))))

    def cons(z):
        x, v = split(z)
        return dynamics_residuals(params, x, v * a_u, dt)

    def cons_jac(z):
        _, _, (_, fx, fxd, fu, _, _) = parts(z)
        r, c, val = [], [], []
        # dc_j/dx_j, dx_{j+1}, dx_{j+2}; full position index j + offset, free from 2 on
        for off, dv in ((0, 1.0 - dt * dt * (fx - fxd / dt)), (1, -2.0 - dt * fxd),
                        (2, np.ones(n))):
            col = rows + off
            ok = col >= 2
            r.append(rows[ok]), c.append(col[ok] - 2), val.append(np.broadcast_to(dv, n)[ok])
        r.append(rows), c.append(n + rows), val.append(np.full(n, -dt * dt * fu * a_u))
        return sp.csr_matrix((np.concatenate(val), (np.concatenate(r), np.concatenate(c))),
                             shape=(n, 2 * n))

    def cons_hess(z, mu):
        # c_j depends on x_j and x_{j+1} through g = f(x_j, (x_{j+1} - x_j)/dt):
        # g_jj = f_xx - 2 f_xxd/dt, g_j(j+1) = f_xxd/dt, g_(j+1)(j+1) = 0
        _, _, (_, _, _, _, fxx, fxxd) = parts(z)
        djj = -dt * dt * (fxx - 2.0 * fxxd / dt) * mu
        dj1 = -dt * dt * (fxxd / dt) * mu
        a, b = rows - 2, rows - 1
        r, c, val = [], [], []
        ok = a >= 0
        r.append(a[ok]), c.append(a[ok]), val.append(djj[ok])
        ok = (a >= 0) & (b >= 0)
        r += [a[ok], b[ok]]
        c += [b[ok], a[ok]]
        val += [dj1[ok], dj1[ok]]
        return sp.csr_matrix((np.concatenate(val), (np.concatenate(r), np.concatenate(c))),
                             shape=(2 * n, 2 * n))

    z0 = np.concatenate((np.array(xs[2:]), u_start / a_u))
    res = minimize(cost, z0, jac=cost_grad, hess=cost_hess, method="trust-constr",
                   constraints=[NonlinearConstraint(cons, 0.0, 0.0, jac=cons_jac,
                                                    hess=cons_hess)],
                   options={"maxiter": maxiter, "gtol": 1e-12, "xtol": 1e-14})
    x, v = split(res.x)
    return NLPSolution(x=x, u=v * a_u, cost=cost(res.x),
                       constraint_max=float(np.max(np.abs(cons(res.x)))),
                       success=bool(res.status in (1, 2)), message=str(res.message),
                       iterations=int(res.nit))
