"""Compiled (numba) kernels for the horizon problem of any member of the model family.

Why numba: it is already a core dependency, needs no compiler at install time
(the C toolchain is only needed for the plant FMU), compiles these loops to
within a small factor of hand-written C, and caches the machine code on disk
(``cache=True``), so only the first run after an install pays the compile
(about 20 s on a 2-core machine).  Nothing is compiled at import: this module is imported by
the solvers (:mod:`fpt_controller.solvers.fpt`, :mod:`~fpt_controller.solvers.newton`)
only when a compiled path is first needed.

The kernels implement exactly the formulas of
:class:`fpt_controller.problem.HorizonProblem` (which remains the reference;
the tests compare both) for any model affine in the force,
``xdd = f(x, v) + g(x, v) u`` with ``f`` and ``g`` linear combinations of the
terms :data:`TERMS` (:class:`fpt_controller.models.AffineModel`; eq. (9) is a
member).  The model travels in ``cfg`` as data, not as code: ``cfg[0:7]`` are
the problem's settings (``dt, A_x, alpha_x, A_u, alpha_u, B_u, w_T``), then
``eps`` of ``tanh(v/eps)``, five flags (any ``sin``/``cos`` term, any
``tanh`` term, ``g`` not constant, ``g`` with a ``sin``/``cos``/``tanh``
term, and :data:`SHAPE9`: ``f`` has only the terms ``1, x, v, x^3, x^2*v``
of eq. (9) and ``g`` is constant, the van der Pol presets) and a block each
for ``f`` and ``g``: the coefficients over
:data:`TERMS` (zeros for absent terms) and the multiples ``2 c``, ``3 c``,
``6 c`` the partials use (:data:`BLOCK`); last (at :data:`BOUNDS`) the control
bounds ``u_min, u_max`` (infinite for none; only the Newton kernel reads them).  :func:`model_block` builds that
part.  :func:`_model` evaluates ``f`` and the partials the problem needs at
one grid point: monomials by repeated multiplication, every term of a sum
evaluated and summed in a fixed order (the same expressions as the numpy
model's), the flags only choosing between whole paths (no transcendental
functions; a constant ``g``; eq. (9)'s shape, whose path leaves out the zero
terms of the same sums and so gives the same values bit for bit).  Since the
family is affine in ``u``, ``f_uu = 0`` and the Hessian's ``cuu`` entries vanish; every other second
partial (``f_xx, f_xxd, f_xdxd`` and the cross terms ``f_xu = g_x``,
``f_xdu = g_v``) enters.  The unknown vector uses the block layout
``(x_3..x_G, u_1..u_{G-2}, lambda_1..lambda_{G-2})``; the Newton kernel works
on the per-grid-point order ``(u_j, lambda_j, x_{j+2})`` with a banded LU
factorisation with partial pivoting, so each iteration costs O(G).  The band
width is not a constant here: the caller allocates the band storage, of shape
``(n, 2 kl + ku + 1)`` with ``kl = ku`` sub- and super-diagonals (``kl`` more
for the fill-in of pivoting), and the kernels read ``kl`` from its shape.

Entry points
------------
One njit function per solver runs a whole horizon solve: every iteration, with
no Python in between and no allocation (the caller passes the work arrays, made
once per problem shape), callable from Python and from other numba code (a
compiled master loop).  The options arrays and work arrays are made by plain
Python functions (nothing more to compile), once, before such a loop.  Both
work in place on ``X`` (float64, ``n = 3 (G - 2)`` unknowns in the block
layout), take the fixed positions ``x1, x2`` (float),
``xn`` the nominal positions at the grid points 1..G (float64, G entries) and
``cfg`` as above, write ``||grad Psi||`` of iterate ``k`` to ``hist[k]`` (room
for ``iterations + 1``, resp. ``max_iter + 1``) and, when ``record`` is true,
the iterate itself to ``xhist[k, :]`` (else ``xhist`` may be any 2-d float64
array, e.g. ``np.empty((1, 1))``), write the dynamics residuals ``c_j`` of the
final iterate to ``res`` (G - 2 entries), and return the tuple of plain numbers
``(iterations, status, grad_norm_first, grad_norm_last, tracking, control,
lambda_c)`` (the cost terms at the final iterate, ``Psi`` their sum), ``status``
one of :data:`CONVERGED`, :data:`MAX_ITER`, :data:`DIVERGED`, :data:`SINGULAR`,
:data:`FLOOR` (named by :data:`_STATUS`):

``fpt_solve_kernel(X, x1, x2, xn, cfg, opt, vec, co, hist, xhist, record, res)``
    Eq. (8a) on ``h = J^T grad Psi`` (or ``grad Psi``).  ``opt`` from
    :func:`fpt_options` ``(a_opt, slope, offset, xi_star, iterations, tol,
    preconditioner, divergence_factor)``: the linear ``phi(x) = slope x +
    offset``, ``tol < 0`` for none, ``preconditioner`` 0 for ``J^T``, 1 for the
    identity.  ``vec, co = fpt_workspace(n)``: shapes ``(2, n)`` and
    ``(N_COEFFICIENTS, n // 3)``.
``newton_solve_kernel(X, x1, x2, xn, cfg, opt, regs, vec, co, band, flags, hist, xhist, record, res)``
    Damped (with control bounds in ``cfg``, semismooth) Newton on
    ``grad Psi = 0``.  ``opt`` from :func:`newton_options` ``(tol, max_iter,
    armijo, min_step, divergence_factor, polish, polish_cap, roundoff_floor)``,
    ``regs`` the regularisation shifts (float64, any length), ``vec, co, band,
    flags = newton_workspace(n, kl)``: shapes ``(NEWTON_VECTORS, n)``,
    ``(N_COEFFICIENTS, n // 3)``, ``(n, 3 kl + 1)`` (the band storage above) and
    ``(2, n // 3)`` (bool), ``kl`` the half band width
    (``fpt_controller.problem.BANDWIDTH``).

The work arrays hold nothing between calls that a call reads before writing:
one set serves any number of solves of that shape, one at a time.  The
solvers keep one set per shape (:func:`fpt_controller.solvers.base._workspace`).

Powers: the fpt kernel raises to whole exponents (``alpha_u = 8`` of the
paper: ``|u/A_u|^6``) by repeated multiplication and computes one ``pow`` per
tracking term (``|e|^(alpha_x - 2)``, from which the gradient's
``sign(e) |e|^(alpha_x - 1)`` is ``e`` times it); that can change the last
bits of its iterates, within the tests' 1e-9 of the reference.  The
Newton kernel keeps ``pow`` for every power: its controls are barely
determined (they act through ``dt^2 g``), and with whole powers the last-bit
changes of its gradient moved the recorded 2 s paper run's newton plans by
1.6e-12 m and its forces by 1.3e-9 N, beyond that comparison's tolerance.

This module imports nothing of :mod:`fpt_controller` (only math, numpy and
numba): the wrappers that turn the kernels' output into results live with the
solvers.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

CONVERGED, MAX_ITER, DIVERGED, SINGULAR, FLOOR = 0, 1, 2, 3, 4
_STATUS = ("converged", "max_iter", "diverged", "singular", "converged")

_jit = nb.njit(cache=True, nogil=True, fastmath=False)
_jit_inline = nb.njit(cache=True, nogil=True, fastmath=False, inline="always")

#: The terms of the model family in the order of their coefficients in ``cfg``
#: (the names and order of ``fpt_controller.models.TERMS``; a test checks).
TERMS = ("1", "x", "v", "x^2", "x*v", "v^2", "x^3", "x^2*v", "x*v^2", "v^3",
         "sin(x)", "cos(x)", "tanh(v/eps)")
#: Offsets in ``cfg``: eps, the five flags, the blocks of f and of g.  A block holds the
#: coefficients over TERMS, then the multiples the partials of the monomials use:
#: 2 c[x^2], 2 c[v^2], 3 c[x^3], 6 c[x^3], 2 c[x^2*v], 2 c[x*v^2], 3 c[v^3], 6 c[v^3].
EPS, TRIG, TANH, GVAR, GTRANS, SHAPE9, F0 = 7, 8, 9, 10, 11, 12, 13
BLOCK = len(TERMS) + 8
G0 = F0 + BLOCK
#: Offset in ``cfg`` of the control bounds ``u_min, u_max``.
BOUNDS = G0 + BLOCK
#: Rows of the per-constraint Hessian coefficients (see :func:`_gradient_coefficients`).
N_COEFFICIENTS = 10


def model_block(eps, f, g) -> tuple:
    """``cfg[7:]``, the model's part of ``cfg``, from its ``eps`` and its
    coefficient mappings ``f`` and ``g`` (term -> value, absent terms zero)."""
    fc = [float(f.get(t, 0.0)) for t in TERMS]
    gc = [float(g.get(t, 0.0)) for t in TERMS]
    trig = any(c[10] != 0.0 or c[11] != 0.0 for c in (fc, gc))
    tanh = fc[12] != 0.0 or gc[12] != 0.0
    gvar = any(c != 0.0 for c in gc[1:])
    gtrans = any(c != 0.0 for c in gc[10:])
    shape9 = not (trig or tanh or gvar) and all(fc[i] == 0.0 for i in _NOT_IN_SHAPE9)
    return ((float(eps), float(trig), float(tanh), float(gvar), float(gtrans), float(shape9))
            + _block(fc) + _block(gc))


#: The terms of f outside eq. (9)'s shape ``f = c_1 + c_x x + c_v v + c_x3 x^3 + c_x2v x^2 v``.
_NOT_IN_SHAPE9 = tuple(i for i, t in enumerate(TERMS) if t not in ("1", "x", "v", "x^3", "x^2*v"))


def _block(c) -> tuple:
    """The coefficients ``c`` over TERMS and the multiples :func:`_polynomial` uses (the
    products it would form, so the values are the same)."""
    return tuple(c) + (2.0 * c[3], 2.0 * c[5], 3.0 * c[6], 6.0 * c[6], 2.0 * c[7], 2.0 * c[8],
                       3.0 * c[9], 6.0 * c[9])


@_jit
def _whole(p):
    """``p`` as an int when it is a whole number in ``[0, 64]``, else -1: the exponents
    :func:`_apow2` raises to by repeated multiplication."""
    if 0.0 <= p <= 64.0 and p == math.floor(p):
        return int(p)
    return -1


@_jit
def _ipow(x, k):
    """``x ** k`` for an int ``k >= 0``, by repeated squaring."""
    r = 1.0
    while k > 0:
        if k & 1:
            r *= x
        x *= x
        k >>= 1
    return r


@_jit
def _spow(x, p):
    """``sign(x) |x|^p`` (0 at x = 0)."""
    if x == 0.0:
        return 0.0
    if x > 0.0:
        return x ** p
    return -((-x) ** p)


@_jit
def _apow2(x, alpha, k):
    """``|x|^(alpha - 2)`` with the reference's convention at x = 0; ``k = _whole(alpha - 2)``."""
    if x == 0.0:
        return 1.0 if alpha == 2.0 else 0.0
    if k >= 0:
        return _ipow(abs(x), k)
    return abs(x) ** (alpha - 2.0)


@_jit
def _polynomial(c, k, a, v):
    """``sum_i c[k + i] term_i`` over the monomials (``i < 10``) at ``(x, v) = (a, v)``
    and its partials ``(value, d/dx, d/dv, d2/dx2, d2/dxdv, d2/dv2)``, for the block at
    ``k`` (see :data:`BLOCK`).

    Every term is evaluated, zero coefficient or not (branches here cost more
    than the multiplications), and the sums are short trees rather than one
    long chain; :func:`fpt_controller.models._combination` evaluates the same
    expressions."""
    x2 = a * a
    xv = a * v
    v2 = v * v
    d = k + 13                                  # the multiples, see BLOCK
    val = (((c[k] + c[k + 1] * a) + (c[k + 2] * v + c[k + 3] * x2))
           + ((c[k + 4] * xv + c[k + 5] * v2) + (c[k + 6] * (x2 * a) + c[k + 7] * (x2 * v)))
           + (c[k + 8] * (a * v2) + c[k + 9] * (v2 * v)))
    dx = (((c[k + 1] + c[d] * a) + (c[k + 4] * v + c[d + 2] * x2))
          + (c[d + 4] * xv + c[k + 8] * v2))
    dv = (((c[k + 2] + c[k + 4] * a) + (c[d + 1] * v + c[k + 7] * x2))
          + (c[d + 5] * xv + c[d + 6] * v2))
    dxx = (c[d] + c[d + 3] * a) + c[d + 4] * v
    dxv = (c[k + 4] + c[d + 4] * a) + c[d + 5] * v
    dvv = (c[d + 1] + c[d + 5] * a) + c[d + 7] * v
    return val, dx, dv, dxx, dxv, dvv


@_jit
def _shape9(c, k, a, v):
    """:func:`_polynomial` for a block whose only terms are ``1, x, v, x^3, x^2*v``
    (eq. 9's shape): the same sums with the zero terms left out, so the same values."""
    x2 = a * a
    xv = a * v
    d = k + 13                                  # the multiples, see BLOCK
    val = ((c[k] + c[k + 1] * a) + c[k + 2] * v) + (c[k + 6] * (x2 * a) + c[k + 7] * (x2 * v))
    dx = (c[k + 1] + c[d + 2] * x2) + c[d + 4] * xv
    dv = c[k + 2] + c[k + 7] * x2
    dxx = c[d + 3] * a + c[d + 4] * v
    dxv = c[d + 4] * a
    return val, dx, dv, dxx, dxv, 0.0


@_jit
def _combination(c, k, a, v, sn, cs, t, d1, d2):
    """:func:`_polynomial` plus the terms ``sin(x), cos(x), tanh(v/eps)``, given
    ``sn, cs = sin(a), cos(a)`` and ``t, d1, d2``, ``tanh(v/eps)`` and its first
    two derivatives by ``v`` (zeros for functions no term uses)."""
    val, dx, dv, dxx, dxv, dvv = _polynomial(c, k, a, v)
    return (val + ((c[k + 10] * sn + c[k + 11] * cs) + c[k + 12] * t),
            dx + (c[k + 10] * cs - c[k + 11] * sn),
            dv + c[k + 12] * d1,
            dxx - (c[k + 10] * sn + c[k + 11] * cs),
            dxv,
            dvv + c[k + 12] * d2)


@_jit
def _affine(F, G, u, gvar):
    """``f = F + G u`` and its partials (``f_u = g, f_xu = g_x, f_xdu = g_v``) from the
    partials ``F, G`` of f and g, in the order :func:`_model` returns them."""
    if not gvar:
        g = G[0]
        return F[0] + g * u, F[1], F[2], g, F[3], F[4], F[5], 0.0, 0.0
    return (F[0] + G[0] * u, F[1] + G[1] * u, F[2] + G[2] * u, G[0], F[3] + G[3] * u,
            F[4] + G[4] * u, F[5] + G[5] * u, G[1], G[2])


@_jit_inline
def _model(a, v, u, cfg):
    """The model of ``cfg`` at ``(x, xd, u) = (a, v, u)``:
    ``(f, f_x, f_xd, f_u, f_xx, f_xxd, f_xdxd, f_xu, f_xdu)`` (``f_uu = 0``).

    Inlined by numba where it is called (``inline="always"``; measured faster
    than leaving it to LLVM, and cheaper to compile than inlining the helpers
    too), so that a caller pays only for the values it uses.  A member without
    ``sin``, ``cos`` or ``tanh`` terms takes the polynomial path, and a
    constant ``g`` is not evaluated as a function."""
    if cfg[SHAPE9] != 0.0:
        return _affine(_shape9(cfg, F0, a, v), (cfg[G0], 0.0, 0.0, 0.0, 0.0, 0.0), u, False)
    gvar = cfg[GVAR] != 0.0
    if cfg[TRIG] == 0.0 and cfg[TANH] == 0.0:
        G = _polynomial(cfg, G0, a, v) if gvar else (cfg[G0], 0.0, 0.0, 0.0, 0.0, 0.0)
        return _affine(_polynomial(cfg, F0, a, v), G, u, gvar)
    sn = 0.0
    cs = 0.0
    if cfg[TRIG] != 0.0:
        sn = math.sin(a)
        cs = math.cos(a)
    t = 0.0
    d1 = 0.0
    d2 = 0.0
    if cfg[TANH] != 0.0:
        eps = cfg[EPS]
        t = math.tanh(v / eps)
        d1 = (1.0 - t * t) / eps
        d2 = -2.0 * t * d1 / eps
    if not gvar:
        G = (cfg[G0], 0.0, 0.0, 0.0, 0.0, 0.0)
    elif cfg[GTRANS] == 0.0:
        G = _polynomial(cfg, G0, a, v)
    else:
        G = _combination(cfg, G0, a, v, sn, cs, t, d1, d2)
    return _affine(_combination(cfg, F0, a, v, sn, cs, t, d1, d2), G, u, gvar)


@_jit
def _gradient(X, x1, x2, xn, cfg, g):
    """``grad Psi`` into ``g``; returns its 2-norm."""
    n = X.shape[0]
    m = n // 3
    dt, ax, alx, au, alu, bu, wt = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5], cfg[6]
    dt2 = dt * dt
    for i in range(m):
        g[i] = 0.0
    a = x1
    b = x2
    for j in range(m):
        c = X[j]
        u = X[m + j]
        lam = X[2 * m + j]
        v = (b - a) / dt
        f, fx, fxd, fu = _model(a, v, u, cfg)[:4]
        if j >= 2:
            g[j - 2] += lam * (-dt2 * fx + dt * fxd)
        if j >= 1:
            g[j - 1] += lam * (-dt * fxd)
        s = u / au
        g[m + j] = bu * alu / au * _spow(s, alu - 1.0) - lam * dt2 * fu
        g[2 * m + j] = ((c - b) - (b - a)) - dt2 * f
        a = b
        b = c
    # tracking, then the 1, -2, 1 part as a second difference of lambda (see problem.py)
    for i in range(m):
        e = (xn[i + 2] - X[i]) / ax
        w = 1.0 + wt if i == m - 1 else 1.0
        g[i] += -w * alx / ax * _spow(e, alx - 1.0)
        l2 = X[2 * m + i + 2] if i + 2 < m else 0.0
        l1 = X[2 * m + i + 1] if i + 1 < m else 0.0
        l0 = X[2 * m + i]
        g[i] += (l2 - l1) - (l1 - l0)
    acc = 0.0
    for i in range(n):
        acc += g[i] * g[i]
    return math.sqrt(acc)


@_jit
def _floor(X, x1, x2, xn, cfg):
    """Round-off floor of ``||grad Psi||`` (see HorizonProblem.gradient_floor)."""
    return _floor_into(X, x1, x2, xn, cfg, np.empty(X.shape[0] // 3))


@_jit
def _floor_into(X, x1, x2, xn, cfg, rx):
    """:func:`_floor` with work space ``rx`` (at least ``G - 2`` entries)."""
    n = X.shape[0]
    m = n // 3
    dt, ax, alx, au, alu, bu, wt = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5], cfg[6]
    dt2 = dt * dt
    for j in range(m):
        rx[j] = 0.0
    acc = 0.0
    for j in range(m):
        a = x1 if j == 0 else (x2 if j == 1 else X[j - 2])
        b = x2 if j == 0 else X[j - 1]
        c = X[j]
        u = X[m + j]
        lam = X[2 * m + j]
        v = (b - a) / dt
        f, fx, fxd, fu = _model(a, v, u, cfg)[:4]
        if j >= 2:
            rx[j - 2] += abs(lam * (1.0 - dt2 * fx + dt * fxd))
        if j >= 1:
            rx[j - 1] += abs(lam * (2.0 + dt * fxd))
        w = 1.0 + wt if j == m - 1 else 1.0
        rx[j] += abs(lam) + w * alx / ax * abs((xn[j + 2] - c) / ax) ** (alx - 1.0)
        ru = bu * alu / au * abs(u / au) ** (alu - 1.0) + abs(lam * dt2 * fu)
        rc = abs(c) + 2.0 * abs(b) + abs(a) + dt2 * abs(f)
        acc += ru * ru + rc * rc
    for j in range(m):
        acc += rx[j] * rx[j]
    return 2.220446049250313e-16 * math.sqrt(acc)


@_jit
def _gradient_coefficients(X, x1, x2, xn, cfg, g, co, whole):
    """:func:`_gradient` into ``g`` (its norm returned) and the per-constraint Hessian
    coefficients into ``co`` (shape (N_COEFFICIENTS, m)), in one pass (one power per
    cost term; with ``whole``, a whole exponent by multiplication, see :func:`_whole`).

    Rows of ``co``: 0 tracking curvature at x_{j+2}, 1 control curvature at u_j,
    2 dc_j/dx_j, 3 dc_j/dx_{j+1}, 4 lambda_j d2c_j/dx_j^2, 5 lambda_j d2c_j/dx_j dx_{j+1},
    6 dc_j/du_j, 7 lambda_j d2c_j/dx_{j+1}^2, 8 lambda_j d2c_j/dx_j du_j,
    9 lambda_j d2c_j/dx_{j+1} du_j (the caa .. cbu of HorizonProblem.hessian_entries;
    cuu = 0 in the family).
    """
    n = X.shape[0]
    m = n // 3
    dt, ax, alx, au, alu, bu, wt = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5], cfg[6]
    dt2 = dt * dt
    cx = alx * (alx - 1.0) / (ax * ax)
    cu = bu * alu * (alu - 1.0) / (au * au)
    kx = _whole(alx - 2.0) if whole else -1
    ku = _whole(alu - 2.0) if whole else -1
    # each row is complete at a known grid point: the u and c rows of j at j, the x row
    # of j at j + 2 (its lambda terms of j + 1 and j + 2, then the second difference):
    # there it joins the norm, and no row is cleared first (each is set where first met)
    acc = 0.0
    a = x1
    b = x2
    for j in range(m):
        c = X[j]
        u = X[m + j]
        lam = X[2 * m + j]
        v = (b - a) / dt
        f, fx, fxd, fu, fxx, fxxd, fxdxd, fxu, fxdu = _model(a, v, u, cfg)
        if j >= 2:
            r = g[j - 2] + lam * (-dt2 * fx + dt * fxd)
            l1 = X[2 * m + j - 1]
            r += (lam - l1) - (l1 - X[2 * m + j - 2])
            g[j - 2] = r
            acc += r * r
        if j >= 1:
            g[j - 1] += lam * (-dt * fxd)
        s = u / au
        ps = _apow2(s, alu, ku)
        gu = bu * alu / au * (s * ps) - lam * dt2 * fu
        gc = ((c - b) - (b - a)) - dt2 * f
        g[m + j] = gu
        g[2 * m + j] = gc
        acc += gu * gu + gc * gc
        a = b
        b = c
        w = 1.0 + wt if j == m - 1 else 1.0
        e = (xn[j + 2] - c) / ax
        pe = _apow2(e, alx, kx)
        g[j] = -w * alx / ax * (e * pe)
        co[0, j] = w * cx * pe
        co[1, j] = cu * ps
        co[2, j] = 1.0 - dt2 * fx + dt * fxd
        co[3, j] = -2.0 - dt * fxd
        co[4, j] = lam * (-dt2 * fxx + 2.0 * dt * fxxd - fxdxd)
        co[5, j] = lam * (-dt * fxxd + fxdxd)
        co[6, j] = -dt2 * fu
        co[7, j] = lam * (-fxdxd)
        co[8, j] = lam * (-dt2 * fxu + dt * fxdu)
        co[9, j] = lam * (-dt * fxdu)
    for i in range(max(0, m - 2), m):
        l1 = X[2 * m + i + 1] if i + 1 < m else 0.0
        r = g[i] + ((0.0 - l1) - (l1 - X[2 * m + i]))
        g[i] = r
        acc += r * r
    return math.sqrt(acc)


@_jit
def _hess_vec(m, co, y, out):
    """``out = J y`` from the coefficients (block layout); returns ``||out||``.

    The u and lambda rows of grid point j are complete at j, its x row at j + 2: each
    joins the norm there, and each row is set where it is first met (nothing cleared)."""
    acc = 0.0
    for j in range(m):
        ia = j - 2
        ib = j - 1
        ic = j
        iu = m + j
        il = 2 * m + j
        out[ic] = co[0, j] * y[ic] + y[il]
        rl = y[ic] + co[6, j] * y[iu]
        ru = co[1, j] * y[iu] + co[6, j] * y[il]
        if ib >= 0:
            out[ib] += co[3, j] * y[il] + co[7, j] * y[ib] + co[9, j] * y[iu]
            rl += co[3, j] * y[ib]
            ru += co[9, j] * y[ib]
        if ia >= 0:
            ra = (out[ia] + (co[4, j] * y[ia] + co[5, j] * y[ib] + co[2, j] * y[il]
                             + co[8, j] * y[iu]))
            out[ia] = ra
            acc += ra * ra
            out[ib] += co[5, j] * y[ia]
            rl += co[2, j] * y[ia]
            ru += co[8, j] * y[ia]
        out[il] = rl
        out[iu] = ru
        acc += rl * rl + ru * ru
    for i in range(max(0, m - 2), m):
        acc += out[i] * out[i]
    return math.sqrt(acc)


@_jit
def _finish(X, x1, x2, xn, cfg, res):
    """Residuals into ``res``; returns ``(tracking, control, lambda . c)``."""
    m = X.shape[0] // 3
    dt, ax, alx, au, alu, bu, wt = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5], cfg[6]
    tracking = 0.0
    control = 0.0
    lc = 0.0
    for j in range(m):
        a = x1 if j == 0 else (x2 if j == 1 else X[j - 2])
        b = x2 if j == 0 else X[j - 1]
        c = X[j]
        u = X[m + j]
        v = (b - a) / dt
        f = _model(a, v, u, cfg)[0]
        res[j] = ((c - b) - (b - a)) - dt * dt * f
        w = 1.0 + wt if j == m - 1 else 1.0
        tracking += w * abs((xn[j + 2] - c) / ax) ** alx
        control += abs(u / au) ** alu
        lc += X[2 * m + j] * res[j]
    return tracking, bu * control, lc


#: Entries of the fpt options array (:func:`fpt_options`).
FPT_A, FPT_SLOPE, FPT_OFFSET, FPT_XI, FPT_ITERATIONS, FPT_TOL, FPT_PRECONDITIONER, FPT_DIVERGENCE = \
    range(8)


def fpt_options(a_opt, slope, offset, xi, iterations, tol, preconditioner, divergence_factor):
    """The options array of :func:`fpt_solve_kernel` (entries at ``FPT_A`` .. ``FPT_DIVERGENCE``):
    ``tol < 0`` for none, ``preconditioner`` 0 for ``J^T``, 1 for the identity.  Plain
    Python (nothing to compile): made once, before a loop that calls the kernel."""
    return np.array((a_opt, slope, offset, xi, iterations, tol, preconditioner,
                     divergence_factor), dtype=np.float64)


def fpt_workspace(n):
    """The work arrays of :func:`fpt_solve_kernel` for ``n`` unknowns: ``(vec, co)``."""
    return np.empty((2, n)), np.empty((N_COEFFICIENTS, n // 3))


@_jit
def fpt_solve_kernel(X, x1, x2, xn, cfg, opt, vec, co, hist, xhist, record, res):
    """Eq. (8a) on ``h = J^T g`` or ``h = g``, in place on X (see the module docstring)."""
    n = X.shape[0]
    m = n // 3
    a_opt = opt[FPT_A]
    slope = opt[FPT_SLOPE]
    offset = opt[FPT_OFFSET]
    xi = opt[FPT_XI]
    iters = int(opt[FPT_ITERATIONS])
    tol = opt[FPT_TOL]
    jacobian = opt[FPT_PRECONDITIONER] == 0.0
    g = vec[0]
    h = vec[1] if jacobian else vec[0]
    gn = _gradient_coefficients(X, x1, x2, xn, cfg, g, co, True)
    g0 = gn
    hist[0] = gn
    if record:
        xhist[0, :] = X
    k = 0
    code = MAX_ITER
    if not math.isfinite(gn):
        code = DIVERGED
    elif tol >= 0.0 and gn <= tol:
        code = CONVERGED
    else:
        limit = opt[FPT_DIVERGENCE] * max(gn, 1e-300)
        for it in range(iters):
            if jacobian:
                hn = _hess_vec(m, co, g, h)
            else:
                hn = gn
            if hn > 0.0:
                s = ((slope * (a_opt * hn + xi) + offset) - xi) / hn
                for i in range(n):
                    X[i] += s * h[i]
            gn = _gradient_coefficients(X, x1, x2, xn, cfg, g, co, True)
            k = it + 1
            hist[k] = gn
            if record:
                xhist[k, :] = X
            if not math.isfinite(gn) or gn > limit:
                code = DIVERGED
                break
            if tol >= 0.0 and gn <= tol:
                code = CONVERGED
                break
    tracking, control, lc = _finish(X, x1, x2, xn, cfg, res)
    return k, code, g0, gn, tracking, control, lc


# --------------------------------------------------------------------- Newton
@_jit
def _bounded(cfg):
    """Whether a control bound of ``cfg`` is finite."""
    return cfg[BOUNDS] > -math.inf or cfg[BOUNDS + 1] < math.inf


@_jit
def _box(X, g, cfg, active):
    """The natural residual from the gradient ``g``, in place: the u rows become
    ``u - clip(u - g_u, u_min, u_max)`` (``g_u`` itself where ``u - g_u`` is inside the
    box), ``active[j]`` whether u_j is held at a bound; returns the 2-norm
    (see HorizonProblem.natural_residual)."""
    n = X.shape[0]
    m = n // 3
    lo = cfg[BOUNDS]
    hi = cfg[BOUNDS + 1]
    for j in range(m):
        u = X[m + j]
        v = u - g[m + j]
        active[j] = True
        if v < lo:
            g[m + j] = u - lo
        elif v > hi:
            g[m + j] = u - hi
        else:
            active[j] = False
    acc = 0.0
    for i in range(n):
        acc += g[i] * g[i]
    return math.sqrt(acc)


@_jit
def _residual(X, x1, x2, xn, cfg, g, active):
    """The KKT residual into ``g``, its norm returned: :func:`_gradient`, and with
    control bounds the natural residual (:func:`_box`)."""
    gn = _gradient(X, x1, x2, xn, cfg, g)
    if _bounded(cfg):
        gn = _box(X, g, cfg, active)
    return gn


@_jit
def _half_band(Bm):
    """``kl`` (= ``ku``) of the row-wise band storage ``Bm``, shape (n, 2 kl + ku + 1)."""
    return (Bm.shape[1] - 1) // 3


@_jit
def _band_add(Bm, kl, r, c, v):
    Bm[r, c - r + kl] += v


@_jit
def _assemble(co, m, Bm):
    """KKT matrix in per-grid-point order into row-wise band storage ``Bm``."""
    kl = _half_band(Bm)
    Bm[:, :] = 0.0
    for j in range(m):
        pu = 3 * j
        pl = 3 * j + 1
        pc = 3 * j + 2
        _band_add(Bm, kl, pc, pc, co[0, j])
        _band_add(Bm, kl, pu, pu, co[1, j])
        _band_add(Bm, kl, pl, pc, 1.0)
        _band_add(Bm, kl, pc, pl, 1.0)
        _band_add(Bm, kl, pl, pu, co[6, j])
        _band_add(Bm, kl, pu, pl, co[6, j])
        if j >= 1:
            pb = 3 * (j - 1) + 2
            _band_add(Bm, kl, pl, pb, co[3, j])
            _band_add(Bm, kl, pb, pl, co[3, j])
            _band_add(Bm, kl, pb, pb, co[7, j])
            _band_add(Bm, kl, pb, pu, co[9, j])
            _band_add(Bm, kl, pu, pb, co[9, j])
        if j >= 2:
            pa = 3 * (j - 2) + 2
            pb = 3 * (j - 1) + 2
            _band_add(Bm, kl, pa, pa, co[4, j])
            _band_add(Bm, kl, pa, pb, co[5, j])
            _band_add(Bm, kl, pb, pa, co[5, j])
            _band_add(Bm, kl, pl, pa, co[2, j])
            _band_add(Bm, kl, pa, pl, co[2, j])
            _band_add(Bm, kl, pa, pu, co[8, j])
            _band_add(Bm, kl, pu, pa, co[8, j])


@_jit
def _band_solve(Bm, rhs, x):
    """Solve the banded system in place (LU with partial pivoting); False if singular.

    As LAPACK's ``dgbtrf``, the elimination runs only over the columns up to ``ju``,
    the last one a row swapped so far can reach (at most ``k + kl + ku``): the
    columns beyond hold zeros, so the values are those of the full band."""
    n = rhs.shape[0]
    kl = _half_band(Bm)
    ku = kl
    ju = 0
    for k in range(n):
        last = min(n - 1, k + kl)
        p = k
        best = abs(Bm[k, kl])
        for i in range(k + 1, last + 1):
            val = abs(Bm[i, k - i + kl])
            if val > best:
                best = val
                p = i
        if not (best > 0.0) or not math.isfinite(best):
            return False
        ju = max(ju, min(n - 1, p + ku))
        if p != k:
            for j in range(k, ju + 1):
                t = Bm[k, j - k + kl]
                Bm[k, j - k + kl] = Bm[p, j - p + kl]
                Bm[p, j - p + kl] = t
            t = rhs[k]
            rhs[k] = rhs[p]
            rhs[p] = t
        piv = Bm[k, kl]
        for i in range(k + 1, last + 1):
            l = Bm[i, k - i + kl] / piv
            if l != 0.0:
                Bm[i, k - i + kl] = 0.0
                for j in range(k + 1, ju + 1):
                    Bm[i, j - i + kl] -= l * Bm[k, j - k + kl]
                rhs[i] -= l * rhs[k]
    for k in range(n - 1, -1, -1):
        acc = rhs[k]
        jmax = min(n - 1, k + kl + ku)
        for j in range(k + 1, jmax + 1):
            acc -= Bm[k, j - k + kl] * x[j]
        x[k] = acc / Bm[k, kl]
    return True


@_jit
def _polish(X, g, gn, x1, x2, xn, cfg, co, Xp, gp, diag, off, rhs, cap, active):
    """Newton step in the positions alone (see solvers.newton._polish_positions).

    On success X, g are overwritten and the new norm returned; else ``gn``.
    ``g`` is the KKT residual (:func:`_residual`; ``active`` work space).
    """
    n = X.shape[0]
    m = n // 3
    for i in range(m):
        diag[i] = (co[0, i] + (co[4, i + 2] if i + 2 < m else 0.0)
                   + (co[7, i + 1] if i + 1 < m else 0.0))
        off[i] = co[5, i + 2] if i + 2 < m else 0.0
        rhs[i] = -g[i]
    # Thomas algorithm; a zero pivot means no polish
    for i in range(1, m):
        if diag[i - 1] == 0.0:
            return gn
        w = off[i - 1] / diag[i - 1]
        diag[i] -= w * off[i - 1]
        rhs[i] -= w * rhs[i - 1]
    if diag[m - 1] == 0.0:
        return gn
    rhs[m - 1] /= diag[m - 1]
    for i in range(m - 2, -1, -1):
        rhs[i] = (rhs[i] - off[i] * rhs[i + 1]) / diag[i]
    for i in range(n):
        Xp[i] = X[i]
    for i in range(m):
        if not math.isfinite(rhs[i]):
            return gn
        Xp[i] += rhs[i]
    gpn = _residual(Xp, x1, x2, xn, cfg, gp, active)
    cmax_old = 0.0
    cmax_new = 0.0
    for j in range(m):
        cmax_old = max(cmax_old, abs(g[2 * m + j]))
        cmax_new = max(cmax_new, abs(gp[2 * m + j]))
    if math.isfinite(gpn) and gpn < gn and cmax_new <= max(cmax_old, cap):
        for i in range(n):
            X[i] = Xp[i]
            g[i] = gp[i]
        return gpn
    return gn


#: Entries of the newton options array (:func:`newton_options`).
NT_TOL, NT_MAX_ITER, NT_ARMIJO, NT_MIN_STEP, NT_DIVERGENCE, NT_POLISH, NT_POLISH_CAP, NT_FLOOR = \
    range(8)
#: Rows of the newton work array ``vec`` (:func:`newton_workspace`).
NEWTON_VECTORS = 8


def newton_options(tol, max_iter, armijo, min_step, divergence_factor, polish, polish_cap,
                   roundoff_floor):
    """The options array of :func:`newton_solve_kernel` (entries at ``NT_TOL`` .. ``NT_FLOOR``,
    flags as 0.0 / 1.0).  Plain Python, as :func:`fpt_options`."""
    return np.array((tol, max_iter, armijo, min_step, divergence_factor, 1.0 if polish else 0.0,
                     polish_cap, 1.0 if roundoff_floor else 0.0), dtype=np.float64)


def newton_workspace(n, kl):
    """The work arrays of :func:`newton_solve_kernel` for ``n`` unknowns and half band
    width ``kl``: ``(vec, co, band, flags)``."""
    m = n // 3
    return (np.empty((NEWTON_VECTORS, n)), np.empty((N_COEFFICIENTS, m)),
            np.empty((n, 3 * kl + 1)), np.zeros((2, m), dtype=np.bool_))


@_jit
def newton_solve_kernel(X, x1, x2, xn, cfg, opt, regs, vec, co, band, flags, hist, xhist,
                        record, res):
    """Damped Newton on grad Psi = 0, in place on X (see the module docstring).

    With control bounds in ``cfg`` (:data:`BOUNDS`), semismooth Newton on the
    natural residual (see solvers.newton): the rows of the held controls are
    identity rows and the line-search iterate is projected onto the box.
    Newton and polishing steps both count as iterations.
    """
    n = X.shape[0]
    m = n // 3
    tol = opt[NT_TOL]
    max_iter = int(opt[NT_MAX_ITER])
    armijo = opt[NT_ARMIJO]
    min_step = opt[NT_MIN_STEP]
    div_factor = opt[NT_DIVERGENCE]
    use_polish = opt[NT_POLISH] != 0.0
    polish_cap = opt[NT_POLISH_CAP]
    use_floor = opt[NT_FLOOR] != 0.0
    g = vec[0]
    gt = vec[1]
    Xt = vec[2]
    rhs = vec[3]
    dp = vec[4]
    sign = vec[5]
    diag = vec[6]
    off = vec[7]
    Bw = band
    active = flags[0]
    act_t = flags[1]
    kl = _half_band(Bw)
    bounded = _bounded(cfg)
    lo = cfg[BOUNDS]
    hi = cfg[BOUNDS + 1]
    for j in range(m):
        sign[3 * j] = 1.0
        sign[3 * j + 1] = -1.0
        sign[3 * j + 2] = 1.0
    gn = _residual(X, x1, x2, xn, cfg, g, active)
    g0 = gn
    it = 0
    hist[0] = gn
    if record:
        xhist[0, :] = X
    code = -1
    if not math.isfinite(gn):
        code = DIVERGED
        max_iter = 0
    limit = div_factor * max(gn, 1e-300)
    while it < max_iter:         # every pass accepts a step or ends with a status
        if gn <= tol:
            code = CONVERGED
            break
        _gradient_coefficients(X, x1, x2, xn, cfg, g, co, False)
        if bounded:
            _box(X, g, cfg, active)
        accepted = False
        gtn = 0.0
        for r in range(regs.shape[0] + 1):
            delta = 0.0 if r == 0 else regs[r - 1]
            # the KKT matrix, assembled again for each shift (the factorisation overwrites it)
            _assemble(co, m, Bw)
            if bounded:                 # held controls: identity rows, step -r
                for j in range(m):
                    if active[j]:
                        p = 3 * j
                        for q in range(max(0, p - kl), min(n, p + kl + 1)):
                            Bw[p, q - p + kl] = 0.0
                        Bw[p, kl] = 1.0
            if delta != 0.0:
                for i in range(n):
                    Bw[i, kl] += delta * sign[i]
                if bounded:
                    for j in range(m):
                        if active[j]:
                            Bw[3 * j, kl] = 1.0
            # rhs = -g in banded order
            for i in range(m):
                rhs[3 * i + 2] = -g[i]
                rhs[3 * i] = -g[m + i]
                rhs[3 * i + 1] = -g[2 * m + i]
            if not _band_solve(Bw, rhs, dp):
                continue
            finite = True
            for i in range(n):
                if not math.isfinite(dp[i]):
                    finite = False
                    break
            if not finite:
                continue
            t = 1.0
            while t >= min_step:
                for i in range(m):
                    Xt[i] = X[i] + t * dp[3 * i + 2]
                    Xt[m + i] = X[m + i] + t * dp[3 * i]
                    Xt[2 * m + i] = X[2 * m + i] + t * dp[3 * i + 1]
                if bounded:
                    for i in range(m):
                        Xt[m + i] = min(max(Xt[m + i], lo), hi)
                gtn = _residual(Xt, x1, x2, xn, cfg, gt, act_t)
                if math.isfinite(gtn) and gtn * gtn <= (1.0 - 2.0 * armijo * t) * gn * gn:
                    accepted = True
                    break
                t *= 0.5
            if accepted:
                break
        if accepted:
            slow = gtn > 0.5 * gn
            for i in range(n):
                X[i] = Xt[i]
                g[i] = gt[i]
            gn = gtn
            it += 1
            hist[it] = gn
            if record:
                xhist[it, :] = X
            if gn > limit:
                code = DIVERGED
                break
            if not slow or gn <= tol or it >= max_iter:
                continue
        if use_polish and gn <= _floor_into(X, x1, x2, xn, cfg, diag):
            _gradient_coefficients(X, x1, x2, xn, cfg, g, co, False)
            if bounded:
                _box(X, g, cfg, active)
            gpn = _polish(X, g, gn, x1, x2, xn, cfg, co, Xt, gt, diag, off, rhs, polish_cap,
                          act_t)
            if gpn < 0.5 * gn:
                gn = gpn
                it += 1
                hist[it] = gn
                if record:
                    xhist[it, :] = X
                continue
        if use_floor and gn <= _floor_into(X, x1, x2, xn, cfg, diag):
            code = FLOOR
            break
        if not accepted:
            code = SINGULAR
            break
    if code < 0:
        code = CONVERGED if gn <= tol else MAX_ITER
    tracking, control, lc = _finish(X, x1, x2, xn, cfg, res)
    return it, code, g0, gn, tracking, control, lc


@_jit
def _jtj_extremes_history(xhist, count, x1, x2, xn, cfg, Bm, emin, emax):
    """Min / max eigenvalue of J^T J (squares of J's eigenvalues) at each stored iterate.

    ``J`` is assembled by :func:`_assemble` into ``Bm`` (band storage as for
    :func:`_newton`) and expanded to a dense matrix in the per-grid-point order,
    a permutation of J that has the same eigenvalues.
    """
    n = xhist.shape[1]
    m = n // 3
    kl = _half_band(Bm)
    g = np.empty(n)
    co = np.empty((N_COEFFICIENTS, m))
    H = np.empty((n, n))
    for k in range(count):
        _gradient_coefficients(xhist[k], x1, x2, xn, cfg, g, co, False)
        _assemble(co, m, Bm)
        H[:, :] = 0.0
        finite = True
        for i in range(n):
            for j in range(max(0, i - kl), min(n, i + kl + 1)):
                H[i, j] = Bm[i, j - i + kl]
                if not math.isfinite(H[i, j]):
                    finite = False
        if not finite:
            emin[k] = np.nan
            emax[k] = np.nan
            continue
        w = np.linalg.eigvalsh(H)
        lo = np.inf
        hi = 0.0
        for i in range(n):
            s = w[i] * w[i]
            lo = min(lo, s)
            hi = max(hi, s)
        emin[k] = lo
        emax[k] = hi
