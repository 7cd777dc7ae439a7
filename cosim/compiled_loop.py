"""The master loop compiled (numba) for Co-Simulation FMUs.

:func:`cosim.master.run` has two loops that do the same steps: the Python loop
in :mod:`cosim.master`, the reference, which drives any plant, model and
solver; and this one, which runs the same steps without the interpreter for
the common case: a Co-Simulation :class:`~cosim.plants.FMUPlant`, the ``fpt``
or ``newton`` solver on their compiled kernels, a controller model of the
family the kernels run (:class:`~fpt_controller.models.VanDerPol`,
:class:`~fpt_controller.models.AffineModel`), the built-in tracker, and no
eigenvalues. :func:`compiled_loop` says whether a run qualifies and why not.
Both loops give the same ``steps.csv``, ``horizons.csv`` and detail bit for
bit, except the timing columns (``controller_time``, ``solve_time``); the
tests compare them.

What one step does, as in the Python loop: re-plan every R steps (the start
``initial_guess`` / ``warm_start``, the solver's kernel, the plan's
differences), the tracker (the PD law, the ``fpt`` or ``tanh`` deformation, the
inverse dynamics, the force limits), then the FMU's own calls through their C
entry points (numba calls them as ctypes function pointers): set the force,
read the acceleration, doStep, read position and velocity; and the rows of
the recorder's preallocated arrays. The model's ``f`` and ``inverse`` and the
starts are the Python expressions written again, term by term in the same
order, so they round the same way.

The loop runs in chunks of up to 256 steps: between two chunks the
interpreter runs, so the progress bar moves, Ctrl-C stops the run within a
chunk's time, and the recorder's counters are brought up to date. A chunk
stops early at anything that ends the run; the Python side then raises or
reports it exactly as the Python loop does: an FMI call's status through the
plant (:meth:`~cosim.plants.FMUPlant.raise_status`, the same FMUError), a
diverged or refused horizon by solving that horizon again through the solver
(the same result and message, or the same exception).

Why numba and not a C extension of the project's own: numba calls a C
function pointer with a direct call, as compiled C does, and needs no compiler
at install time. Measured on the 2-core development machine (shared, under
load; 10 alternating runs of 10 000 steps of the built-in FMI 2.0 FMU), the four
calls of a step took 1.19 us (fastest run; median 2.20 us) from numba and
1.60 us (median 2.40 us) from a loop in C compiled with ``gcc -O2``: the same,
the FMU's own doStep being the cost.

The solvers' kernels are called in one place, :func:`_solve` with
:func:`kernel_arguments` (the settings as the solvers pass them) and
:func:`_status_names`: the one adapter to change when the kernels' entry points
change.

Eq. (9) itself is :mod:`fpt_controller._generator_kernel`'s (``vdp_f``,
``vdp_inverse``), compiled once for the generator and this loop.

The compiled function is cached on disk by numba; its cache is also renewed
when ``fpt_controller/solvers/_kernels.py`` or ``_generator_kernel.py`` changes
(numba itself only watches this file).
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import time
from ctypes import CFUNCTYPE, c_bool, c_double, c_int, c_ssize_t

import numba
import numpy as np
from fpt_controller import _generator_kernel
from fpt_controller._generator_kernel import vdp_f, vdp_inverse
from fpt_controller.solvers import _kernels

from .plants import FMUPlant
from .signals import STEP_COLUMNS

__all__ = ["compiled_loop", "CompiledLoop", "kernel_arguments", "controller_arrays"]

#: Steps per chunk (between two chunks the interpreter runs: progress, Ctrl-C).
CHUNK = 256

# the FMI functions as the compiled loop calls them: pointers (and size_t) as
# pointer-sized integers, which C passes the same way
_P = c_ssize_t
_SET2 = CFUNCTYPE(c_int, _P, _P, _P, _P)
_STEP2 = CFUNCTYPE(c_int, _P, c_double, c_double, c_int)
_SET3 = CFUNCTYPE(c_int, _P, _P, _P, _P, _P)
_STEP3 = CFUNCTYPE(c_int, _P, c_double, c_double, c_bool, _P, _P, _P, _P)
_CLOCK = CFUNCTYPE(c_int, c_int, _P)

# ends of a chunk
_GO, _PLAN_FAILED, _FORCE_NAN, _PLANT_NAN, _FMU_STATUS, _FMU_TERMINATED = range(6)
# the calls of a step, in order (for the name in an error message)
_CALL_SET, _CALL_GET_A, _CALL_STEP, _CALL_GET = range(4)

# the integer settings (ip), float settings (fp), state (st) and counters (cnt)
(I_N, I_G, I_R, I_CHAINED, I_SHIFT, I_ADAPTIVE, I_TANH, I_LIMITED, I_FMI3, I_HAS_V, I_HAS_A,
 I_N_OUT, I_SOLVER, I_MODEL, I_BOUNDED, I_CLOCK_ID) = range(16)
(F_DT, F_T0, F_INV_DT, F_INV_DT2, F_LAMBDA, F_A_DC, F_T_ON, F_SLOPE, F_OFFSET, F_XI, F_TANH_K,
 F_TANH_B, F_TANH_A, F_U_MIN, F_U_MAX, F_DU_MAX, F_P_DT, F_P_U_MIN, F_P_U_MAX) = range(19)
(S_X, S_XD, S_XDD_PREV, S_HAS_XDD_PREV, S_R_PREV, S_HAS_R_PREV, S_T_PREV, S_HAS_T_PREV, S_U_PREV,
 S_PLANT_T, S_PLANT_X, S_PLANT_V, S_PLANT_A, S_SOLVE_TIME, S_X_NEXT, S_XD_NEXT, S_HAS_PLAN,
 S_WARNINGS, S_FAIL_STATUS, S_FAIL_CALL, S_FAIL_T, S_X1, S_X2, S_SAT, S_CTIME) = range(25)
C_K, C_H, C_HZ = range(3)


# ------------------------------------------------------------------ eligibility

def compiled_loop(s, plant, solver, problem, tracker) -> str:
    """Why this run cannot take the compiled loop, or "" when it can."""
    from fpt_controller import AdaptiveTracker, LinearPhi
    from fpt_controller.solvers import FPTSolver, NewtonSolver
    from fpt_controller.models import AffineModel, VanDerPol

    if s.master.realtime > 0:
        return "master.realtime paces the steps against the wall clock (the Python loop paces)"
    if type(plant) is not FMUPlant:
        return f"the plant is not an FMUPlant (it is {type(plant).__name__})"
    if plant.interface != "cs":
        return "the FMU runs as Model Exchange (the master integrates it)"
    if plant.step_calls() is None:
        return ("the FMU's roles are not all scalar Float64 (FMI 2.0 Real) variables, or its "
                "calls are traced")
    if type(solver) not in (FPTSolver, NewtonSolver):
        return f"the solver {solver.name!r} has no compiled loop"
    if type(solver) is FPTSolver and not (isinstance(solver.options.phi, LinearPhi)
                                          and isinstance(solver.options.preconditioner, str)):
        return "the fpt solver has a phi or preconditioner of its own"
    if type(problem.model) not in (VanDerPol, AffineModel) or tracker.model is not problem.model:
        return (f"the controller's model is a {type(problem.model).__name__}, not a "
                "VanDerPol or AffineModel")
    if type(tracker) is not AdaptiveTracker or not isinstance(tracker.phi, LinearPhi):
        return "the tracker has a phi of its own"
    if s.horizon.eigenvalues:
        return "horizon.eigenvalues asks for the eigenvalues of every iterate"
    if s.disturbance.active:
        return "[disturbance] perturbs the loop (noise, an added force)"
    if s.output.variables:
        return "output.variables records FMU variables, which the compiled loop does not read"
    if set(STEP_COLUMNS) != set(_COLUMNS) | set(_UNPACED):
        return "the step record has other columns"
    if _clock() is None:
        return f"no monotonic clock for compiled code on {sys.platform}"
    return ""


_COLUMNS = ("time", "x_nom", "x_opt", "xd_opt", "xdd_opt", "x", "xd", "xdd", "xdd_des", "r", "u",
            "controller_time", "horizon", "saturated")
#: Columns of a paced run only, which the compiled loop leaves NaN (it does not pace).
_UNPACED = ("lateness",)


def _clock():
    """``(clock_gettime as a function pointer, CLOCK_MONOTONIC)``, the clock of the
    timing columns (on Linux also ``time.perf_counter``'s), or None where there is
    none (Windows: the Python loop runs)."""
    if not hasattr(time, "CLOCK_MONOTONIC"):
        return None
    try:
        libc = ctypes.CDLL(None)
        address = ctypes.cast(libc.clock_gettime, ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None
    return _CLOCK(address), int(time.CLOCK_MONOTONIC)


# ------------------------------------------------------------------ the solvers' kernels

def kernel_arguments(solver, problem, n: int) -> tuple:
    """``(kind, opt, regs, cfg, vec, co, band, flags)`` for :func:`_solve`: the
    solver's kernel options as its ``_run_kernel`` passes them (``regs`` empty for
    fpt), the problem's ``cfg``, and work arrays for ``n`` unknowns (``band`` and
    ``flags`` unused by fpt)."""
    from fpt_controller.problem import BANDWIDTH
    from fpt_controller.solvers import FPTSolver
    from fpt_controller.solvers.base import _kernel_config

    cfg = _kernel_config(problem)
    if type(solver) is FPTSolver:
        vec, co = _kernels.fpt_workspace(n)
        return (0, solver.kernel_options(_kernels), np.zeros(0), cfg, vec, co,
                np.empty((1, 1)), np.zeros((1, 1), dtype=np.bool_))
    opt, regs = solver.kernel_options(_kernels)
    return (1, opt, regs, cfg) + _kernels.newton_workspace(n, BANDWIDTH)


def _status_names() -> tuple[str, ...]:
    return tuple(_kernels._STATUS)


# ------------------------------------------------------------------ the compiled code

_jit = numba.njit(cache=True, nogil=False, fastmath=False)
_inline = numba.njit(cache=True, fastmath=False, inline="always")


@_jit
def _solve(kind, X, x1, x2, xn, cfg, opt, regs, vec, co, band, kflags, hist, xhist, res):
    """One horizon on the solver's kernel, in place on X, its ``||grad Psi||``
    history into ``hist`` and its dynamics residuals into ``res``:
    ``(iterations, status code, Psi, success)``, success as ``HorizonResult.success``."""
    if kind == 0:
        k, code, _g0, _gn, tracking, control, lc = _kernels.fpt_solve_kernel(
            X, x1, x2, xn, cfg, opt, vec, co, hist, xhist, False, res)
    else:
        k, code, _g0, _gn, tracking, control, lc = _kernels.newton_solve_kernel(
            X, x1, x2, xn, cfg, opt, regs, vec, co, band, kflags, hist, xhist, False, res)
    psi = tracking + control + lc
    success = code != _kernels.DIVERGED and math.isfinite(psi)
    for i in range(X.shape[0]):
        if not math.isfinite(X[i]):
            success = False
    return k, code, psi, success


@_inline
def _model_f(kind, mp, x, xd, u):
    """``f(x, xd, u)`` of VanDerPol (kind 0) or AffineModel (kind 1), as in Python."""
    if kind == 0:
        return vdp_f(x, xd, u, mp[0], mp[1], mp[2], mp[3], mp[4], mp[5])
    return _value(mp, 1, mp[0], x, xd) + _value(mp, 14, mp[0], x, xd) * u


@_inline
def _model_inverse(kind, mp, x, xd, xdd):
    if kind == 0:
        return vdp_inverse(x, xd, xdd, mp[0], mp[1], mp[2], mp[3], mp[4], mp[5])
    return (xdd - _value(mp, 1, mp[0], x, xd)) / _value(mp, 14, mp[0], x, xd)


@_inline
def _value(mp, o, eps, x, v):
    """``sum_k c[k] TERMS[k](x, v)`` for the 13 coefficients at ``mp[o:]``, the
    expression of ``fpt_controller.models._combination`` (order 0)."""
    sn = 0.0
    cs = 0.0
    t = 0.0
    if mp[o + 10] != 0.0 or mp[o + 11] != 0.0:
        sn = math.sin(x)
        cs = math.cos(x)
    if mp[o + 12] != 0.0:
        t = math.tanh(v / eps)
    x2 = x * x
    xv = x * v
    v2 = v * v
    return ((((mp[o] + mp[o + 1] * x) + (mp[o + 2] * v + mp[o + 3] * x2))
             + ((mp[o + 4] * xv + mp[o + 5] * v2) + (mp[o + 6] * (x2 * x) + mp[o + 7] * (x2 * v)))
             + (mp[o + 8] * (x * v2) + mp[o + 9] * (v2 * v)))
            + ((mp[o + 10] * sn + mp[o + 11] * cs) + mp[o + 12] * t))


@_inline
def _clip(u, lo, hi):
    """``np.minimum(np.maximum(u, lo), hi)`` of one value."""
    u = u if u >= lo else lo
    return u if u <= hi else hi


@_inline
def _start(first, X0, planX, x1, x2, m, shift, bounded, lo, hi, kind, mp, dt):
    """``initial_guess`` (first) or ``warm_start`` into X0."""
    finite = True
    for j in range(m):
        if first:
            X0[m + j] = _clip(0.0, lo, hi) if bounded else 0.0
            X0[2 * m + j] = 0.0
        else:
            i = min(j + shift, m - 1)
            X0[m + j] = planX[m + i]
            X0[2 * m + j] = planX[2 * m + i]
            if not (math.isfinite(X0[m + j]) and math.isfinite(X0[2 * m + j])):
                finite = False
    if not finite:
        for j in range(m):
            X0[m + j] = 0.0
            X0[2 * m + j] = 0.0
    if bounded and not first:
        for j in range(m):
            X0[m + j] = _clip(X0[m + j], lo, hi)
    dt2 = dt * dt
    a = x1
    b = x2
    for j in range(m):
        c = (b + (b - a)) + dt2 * _model_f(kind, mp, a, (b - a) / dt, X0[m + j])
        X0[j] = c
        a = b
        b = c


@_inline
def _now(clock, cid, ts):
    clock(cid, np.int64(ts.ctypes.data))
    return float(ts[0]) + float(ts[1]) * 1e-9


@_inline
def _stop(cnt, st, k, x, xd, code):
    """End a chunk with ``code``: the next step to run (``k``) and the measured state
    ``x, xd`` it starts from, for the Python side and the next chunk."""
    cnt[C_K] = k
    st[S_X] = x
    st[S_XD] = xd
    return code


@_jit
def _chunk(k_end, set2, get2, step2, set3, get3, step3, clock, comp, vrs, bufs, flags,
           fp, ip, mp, cfg, opt, regs, vec, co, kflags, xnom, steps, cols, hsc, hng, hres, hu,
           hlam, hx, hgrad, hcode, st, cnt, planX, px, pxd, pxdd, X0, Xw, hist, res, band,
           xhist, ts):
    """Steps ``cnt[C_K]`` up to ``k_end``; returns one of the chunk ends."""
    n_steps = ip[I_N]
    G = ip[I_G]
    R = ip[I_R]
    m = G - 2
    n = 3 * m
    fmi3 = ip[I_FMI3] != 0
    has_v = ip[I_HAS_V] != 0
    has_a = ip[I_HAS_A] != 0
    n_out = ip[I_N_OUT]
    mkind = ip[I_MODEL]
    cid = ip[I_CLOCK_ID]
    dt = fp[F_DT]
    t0 = fp[F_T0]
    inv_dt = fp[F_INV_DT]
    inv_dt2 = fp[F_INV_DT2]
    lam = fp[F_LAMBDA]
    bounded = ip[I_BOUNDED] != 0
    vr_u = np.int64(vrs.ctypes.data)     # addresses as signed integers (as _P)
    vr_a = vr_u + 4
    vr_out = vr_u + 8
    b_u = np.int64(bufs.ctypes.data)
    b_a = b_u + 8
    b_out = b_u + 16
    b_last = b_u + 32
    f_evt = np.int64(flags.ctypes.data)
    x = st[S_X]
    xd = st[S_XD]
    hz = cnt[C_HZ]
    x_opt = xd_opt = xdd_opt = 0.0
    for k in range(cnt[C_K], min(k_end, n_steps)):
        t = t0 + k * dt
        c0 = _now(clock, cid, ts)
        j = k % R
        if j == 0:
            first = st[S_HAS_PLAN] == 0.0
            if first or ip[I_CHAINED] == 0:
                x1 = x
                x2 = x + dt * xd
            else:
                x1 = px[R]
                x2 = px[R + 1]
            ok = math.isfinite(x1) and math.isfinite(x2)
            if ok:
                _start(first, X0, planX, x1, x2, m, ip[I_SHIFT], bounded, fp[F_P_U_MIN],
                       fp[F_P_U_MAX], mkind, mp, fp[F_P_DT])
                for i in range(n):
                    if not math.isfinite(X0[i]):
                        ok = False
                for i in range(G):
                    if not math.isfinite(xnom[k + i]):
                        ok = False
            st[S_X1] = x1
            st[S_X2] = x2
            hz += 1
            cnt[C_HZ] = hz
            if not ok:
                return _stop(cnt, st, k, x, xd, _PLAN_FAILED)
            for i in range(n):
                Xw[i] = X0[i]
            xn = xnom[k:k + G]
            ts0 = _now(clock, cid, ts)
            iters, code, psi, success = _solve(ip[I_SOLVER], Xw, x1, x2, xn, cfg, opt, regs,
                                               vec, co, band, kflags, hist, xhist, res)
            st[S_SOLVE_TIME] = _now(clock, cid, ts) - ts0
            if not success:
                return _stop(cnt, st, k, x, xd, _PLAN_FAILED)
            for i in range(n):
                planX[i] = Xw[i]
            px[0] = x1
            px[1] = x2
            for i in range(m):
                px[2 + i] = Xw[i]
            for i in range(R):
                pxd[i] = (px[i + 1] - px[i]) * inv_dt
                pxdd[i] = (px[i + 2] - 2.0 * px[i + 1] + px[i]) * inv_dt2
            st[S_HAS_PLAN] = 1.0
            last_iters = iters
            last_code = code
            last_psi = psi
        x_opt = px[j]
        xd_opt = pxd[j]
        xdd_opt = pxdd[j]
        # --- the tracker (AdaptiveTracker.step)
        xdd_des = xdd_opt + 2.0 * lam * (xd_opt - xd) + lam * lam * (x_opt - x)
        if st[S_HAS_XDD_PREV] == 0.0 or st[S_HAS_R_PREV] == 0.0 or ip[I_ADAPTIVE] == 0 \
                or t < fp[F_T_ON]:
            r = xdd_des
        else:
            h = st[S_XDD_PREV] - xdd_des
            r_prev = st[S_R_PREV]
            if ip[I_TANH] == 0:
                if h == 0.0:
                    r = r_prev
                else:
                    a_n = abs(h)
                    r = r_prev + ((fp[F_SLOPE] * (fp[F_A_DC] * a_n + fp[F_XI]) + fp[F_OFFSET])
                                  - fp[F_XI]) * (1.0 if h > 0.0 else -1.0)
            else:
                kk = fp[F_TANH_K]
                r = (r_prev + kk) * (1.0 + fp[F_TANH_B] * math.tanh(fp[F_TANH_A] * h)) - kk
        u = _model_inverse(mkind, mp, x, xd, r)
        if ip[I_LIMITED] != 0:
            lo = fp[F_U_MIN]
            hi = fp[F_U_MAX]
            if st[S_HAS_T_PREV] != 0.0 and math.isfinite(fp[F_DU_MAX]):
                room = fp[F_DU_MAX] * (t - st[S_T_PREV])
                v_lo = st[S_U_PREV] - room
                v_hi = st[S_U_PREV] + room
                lo = v_lo if v_lo > lo else lo
                hi = v_hi if v_hi < hi else hi
            st[S_T_PREV] = t
            st[S_HAS_T_PREV] = 1.0
            sat = not (lo <= u and u <= hi) and not math.isnan(u)
            st[S_SAT] = 1.0 if sat else 0.0
            if sat:
                u = lo if lo > u else u
                u = hi if hi < u else u
                r = _model_f(mkind, mp, x, xd, u)
        st[S_R_PREV] = r
        st[S_HAS_R_PREV] = 1.0
        st[S_U_PREV] = u
        controller_time = _now(clock, cid, ts) - c0
        if j == 0:
            hh = cnt[C_H]
            nn = min(last_iters + 1, hgrad.shape[1])
            for i in range(nn):
                hgrad[hh, i] = hist[i]
            hng[hh] = nn
            for i in range(m):
                hu[hh, i] = planX[m + i]
                hlam[hh, i] = planX[2 * m + i]
                hres[hh, i] = res[i]
            for i in range(G):
                hx[hh, i] = px[i]
            hsc[hh, 0] = t
            hsc[hh, 1] = last_iters
            hsc[hh, 2] = st[S_SOLVE_TIME]
            hsc[hh, 3] = last_psi
            hcode[hh] = last_code
            cnt[C_H] = hh + 1
        row = steps[k]
        row[cols[0]] = t
        row[cols[1]] = xnom[k]
        row[cols[2]] = x_opt
        row[cols[3]] = xd_opt
        row[cols[4]] = xdd_opt
        row[cols[5]] = x
        row[cols[6]] = xd
        row[cols[8]] = xdd_des
        row[cols[9]] = r
        row[cols[10]] = u
        row[cols[11]] = controller_time
        row[cols[12]] = hz
        row[cols[13]] = st[S_SAT]
        if not math.isfinite(u):
            row[cols[7]] = math.nan
            return _stop(cnt, st, k + 1, x, xd, _FORCE_NAN)
        # --- the plant (FMUPlant.set_input, step, outputs)
        bufs[0] = u
        if fmi3:
            status = set3(comp, vr_u, 1, b_u, 1)
        else:
            status = set2(comp, vr_u, 1, b_u)
        call = _CALL_SET
        ptime = st[S_PLANT_T]
        if status == 0 or status == 1:
            if status == 1:
                st[S_WARNINGS] += 1.0
            if has_a:
                if fmi3:
                    status = get3(comp, vr_a, 1, b_a, 1)
                else:
                    status = get2(comp, vr_a, 1, b_a)
                call = _CALL_GET_A
                if status == 1:
                    st[S_WARNINGS] += 1.0
                if status == 0 or status == 1:
                    st[S_PLANT_A] = bufs[1]
        if status == 0 or status == 1:
            call = _CALL_STEP
            ptime = t
            if fmi3:
                status = step3(comp, t, dt, True, f_evt, f_evt + 1, f_evt + 2, b_last)
            else:
                status = step2(comp, t, dt, 1)
            if status == 1:
                st[S_WARNINGS] += 1.0
            if (status == 0 or status == 1) and fmi3 and flags[1]:
                st[S_FAIL_T] = t
                return _stop(cnt, st, k, x, xd, _FMU_TERMINATED)
        if status == 0 or status == 1:
            st[S_PLANT_T] = t + dt
            call = _CALL_GET
            ptime = t + dt
            if fmi3:
                status = get3(comp, vr_out, n_out, b_out, n_out)
            else:
                status = get2(comp, vr_out, n_out, b_out)
            if status == 1:
                st[S_WARNINGS] += 1.0
        if status != 0 and status != 1:
            st[S_FAIL_STATUS] = status
            st[S_FAIL_CALL] = call
            st[S_FAIL_T] = ptime
            return _stop(cnt, st, k, x, xd, _FMU_STATUS)
        x_next = bufs[2]
        v_old = st[S_PLANT_V]
        xd_next = bufs[3] if has_v else (x_next - st[S_PLANT_X]) / dt
        if not has_a:
            st[S_PLANT_A] = (xd_next - v_old) / dt
        st[S_PLANT_X] = x_next
        st[S_PLANT_V] = xd_next
        xdd = st[S_PLANT_A]
        row[cols[7]] = xdd
        if not (math.isfinite(x_next) and math.isfinite(xd_next)):
            st[S_X_NEXT] = x_next
            st[S_XD_NEXT] = xd_next
            return _stop(cnt, st, k + 1, x, xd, _PLANT_NAN)
        st[S_XDD_PREV] = xdd
        st[S_HAS_XDD_PREV] = 1.0
        x = x_next
        xd = xd_next
        cnt[C_K] = k + 1
    return _stop(cnt, st, cnt[C_K], x, xd, _GO)


def _renew_cache_with(dispatcher, *modules) -> None:
    """Make numba's cache of ``dispatcher`` stale when the source of ``modules``
    changes too (numba compares only the stamp of the file that defines the
    function; the modules' functions are compiled into it)."""
    try:
        cache_file = dispatcher._cache._cache_file
        own = cache_file._source_stamp
        stamps = tuple((st.st_mtime, st.st_size) for st in (os.stat(m.__file__) for m in modules))
        cache_file._source_stamp = (own, *stamps)
    except (AttributeError, OSError):  # pragma: no cover - another numba: its own stamp only
        pass


_renew_cache_with(_solve, _kernels)
_renew_cache_with(_chunk, _kernels, _generator_kernel)


# ------------------------------------------------------------------ the Python side

def controller_arrays(s, problem, tracker, kind: int) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]:
    """``(ip, fp, mp)`` of the controller: the integer and float settings of a
    tick (the plant's entries of ``ip`` left 0) and the model's parameters
    (``mp``: VanDerPol's ``m, k, b, d, c, e``, or an AffineModel's ``eps`` and the
    coefficients of f and g). ``kind`` is the solver's (0 fpt, 1 newton)."""
    from fpt_controller.models import VanDerPol

    h, tm = s.horizon, s.timing
    dt = tm.dt
    model = problem.model
    if type(model) is VanDerPol:
        mkind, mp = 0, np.array(model.params, dtype=float)
    else:
        mkind = 1
        mp = np.array((model.eps,) + tuple(model._fc) + tuple(model._gc), dtype=float)
    ip = np.zeros(16, dtype=np.int64)
    ip[[I_N, I_G, I_R, I_CHAINED, I_SHIFT, I_ADAPTIVE, I_TANH, I_LIMITED, I_SOLVER, I_MODEL,
        I_BOUNDED]] = (
        s.n_steps, h.G, h.replan_every, h.start == "chained", h.warm_shift, tracker.enabled,
        tracker.deformation == "tanh", tracker._limited, kind, mkind, problem.bounded)
    fp = np.zeros(19)
    fp[[F_DT, F_T0, F_INV_DT, F_INV_DT2, F_LAMBDA, F_A_DC, F_T_ON, F_SLOPE, F_OFFSET, F_XI,
        F_TANH_K, F_TANH_B, F_TANH_A, F_U_MIN, F_U_MAX, F_DU_MAX, F_P_DT, F_P_U_MIN,
        F_P_U_MAX]] = (
        dt, tm.t0, 1.0 / dt, 1.0 / (dt * dt), tracker.lambda_, tracker.a_dc, tracker.t_on,
        tracker.phi.slope, tracker.phi.offset, tracker.xi_star, tracker.tanh_k,
        tracker.tanh_b, tracker.tanh_a, tracker.u_min, tracker.u_max, tracker.du_max,
        problem.dt, problem.u_min, problem.u_max)
    return ip, fp, mp


class CompiledLoop:
    """The compiled loop of one run: built by :func:`cosim.master.run` after its
    setup, run by :meth:`run` in place of the Python loop (the same recorder,
    the same statuses and messages)."""

    def __init__(self, s, plant: FMUPlant, solver, problem, tracker, positions: np.ndarray,
                 rec) -> None:
        self.s, self.plant, self.solver, self.problem, self.rec = s, plant, solver, problem, rec
        self.positions = np.ascontiguousarray(positions, dtype=float)
        calls = plant.step_calls()
        self.calls = calls
        G, R = s.horizon.G, s.horizon.replan_every
        m = G - 2
        n = 3 * m
        self._fns = _function_pointers(calls)
        self._clock, cid = _clock()
        (kind, self._opt, self._regs, self._cfg, self._vec, self._co, self._band,
         self._kflags) = kernel_arguments(solver, problem, n)
        ip, fp, self._mp = controller_arrays(s, problem, tracker, kind)
        ip[[I_FMI3, I_HAS_V, I_HAS_A, I_N_OUT, I_CLOCK_ID]] = (
            calls.fmi3, calls.has_v, calls.has_a, len(calls.out_vrs), cid)
        self._ip = ip
        self._fp = fp
        vrs = [calls.u_vr, calls.a_vr or 0] + list(calls.out_vrs) + [0] * (2 - len(calls.out_vrs))
        self._vrs = np.array(vrs, dtype=np.uint32)
        self._bufs = np.zeros(5)
        self._flags = np.zeros(3, dtype=np.bool_)
        self._st = np.zeros(25)
        self._cnt = np.zeros(3, dtype=np.int64)
        self._cnt[C_HZ] = -1
        self._planX, self._X0, self._Xw = np.zeros(n), np.zeros(n), np.zeros(n)
        self._px, self._pxd, self._pxdd = np.zeros(G), np.zeros(R), np.zeros(R)
        self._hist = np.zeros(solver.history_length)
        self._res = np.zeros(m)
        self._xhist = np.empty((1, 1))
        self._ts = np.zeros(2, dtype=np.int64)
        self._codes = np.zeros(rec.n_horizons, dtype=np.int64)
        self._cols = np.array([STEP_COLUMNS.index(c) for c in _COLUMNS], dtype=np.int64)
        self._steps = rec.steps.view(np.float64).reshape(rec.n_steps, len(STEP_COLUMNS))
        self._names = _status_names()
        self.k = 0
        #: The step a Ctrl-C arriving now interrupts (in the messages): the next one to
        #: run, or during the progress callback the one it follows, as in the Python loop.
        self.at = 0

    @property
    def _args(self) -> tuple:
        r = self.rec
        return (*self._fns, self._clock, self.calls.component, self._vrs, self._bufs, self._flags,
                self._fp, self._ip, self._mp, self._cfg, self._opt, self._regs, self._vec,
                self._co, self._kflags,
                self.positions, self._steps, self._cols, r.h_scalars, r.n_grad, r.residuals, r.u,
                r.lambda_, r.x_plan, r.grad_norm, self._codes, self._st, self._cnt, self._planX,
                self._px, self._pxd, self._pxdd, self._X0, self._Xw, self._hist, self._res,
                self._band, self._xhist, self._ts)

    def prepare(self) -> None:
        """Compile (or load) the loop and take the plant's state; before the clock starts."""
        x, v, a, t = self.plant.step_state()
        st = self._st
        st[S_X], st[S_XD] = x, v
        st[S_PLANT_X], st[S_PLANT_V], st[S_PLANT_A], st[S_PLANT_T] = x, v, a, t
        st[S_U_PREV] = math.nan
        self._cnt[C_K] = 0
        _chunk(0, *self._args)   # no step: the types, hence the machine code, are settled

    def run(self, bar=None) -> tuple[str, str]:
        """Run every step; ``(status, message)`` as the Python loop ends, or the
        same FMUError it raises. KeyboardInterrupt passes through (the recorder is
        up to date)."""
        chunk = _chunk
        args = self._args
        n_steps = self.s.n_steps
        end = 1                 # chunks end after the steps the progress bar is drawn at: 0, 256, ...
        try:
            while True:
                code = chunk(end, *args)
                self._sync()
                if code != _GO:
                    return self._ended(code)
                if bar is not None and not (self.k - 1) & 255:
                    self.at = self.k - 1         # the step the Python loop draws it after
                    bar(self.at, n_steps)
                    self.at = self.k
                if self.k >= n_steps:
                    return "ok", "completed"
                end = self.k + CHUNK
        finally:
            self._sync()

    def _sync(self) -> None:
        """The recorder's counters and statuses, the plant's state, from the chunk's."""
        rec, cnt, st = self.rec, self._cnt, self._st
        names = self._names
        for i in range(rec.h, int(cnt[C_H])):
            rec.h_status[i] = names[self._codes[i]]
        rec.h = int(cnt[C_H])
        rec.k = self.k = self.at = int(cnt[C_K])
        warnings = int(st[S_WARNINGS])
        st[S_WARNINGS] = 0.0
        self.plant.resume(float(st[S_PLANT_X]), float(st[S_PLANT_V]), float(st[S_PLANT_A]),
                          float(st[S_PLANT_T]), warnings)

    def _ended(self, code: int) -> tuple[str, str]:
        st, s, k = self._st, self.s, self.k
        t = s.timing.t0 + k * s.timing.dt
        if code == _PLAN_FAILED:
            return self._plan_failed(t)
        if code == _FORCE_NAN:
            t = s.timing.t0 + (k - 1) * s.timing.dt
            u = float(self.rec.steps["u"][k - 1])
            return ("controller_diverged",
                    f"the controller's force is not finite (u = {u}) at t = {t:.6g} s")
        if code == _PLANT_NAN:
            t = s.timing.t0 + (k - 1) * s.timing.dt
            return ("plant_diverged",
                    f"the plant's outputs are not finite (x = {float(st[S_X_NEXT])}, xd = "
                    f"{float(st[S_XD_NEXT])}) at t = {t + s.timing.dt:.6g} s")
        calls = self.calls
        if code == _FMU_TERMINATED:
            self.plant.raise_terminated(float(st[S_FAIL_T]))
        name = {_CALL_SET: calls.set_name, _CALL_GET_A: calls.get_name,
                _CALL_STEP: calls.do_step_name, _CALL_GET: calls.get_name}[int(st[S_FAIL_CALL])]
        self.plant.raise_status(int(st[S_FAIL_STATUS]), name, float(st[S_FAIL_T]))
        raise RuntimeError(f"{name} returned status {int(st[S_FAIL_STATUS])} and no FMUError "
                           "followed")

    def _plan_failed(self, t: float) -> tuple[str, str]:
        """The horizon at step k failed or was refused: solve it again through the
        solver, which raises as in the Python loop or returns the failed result."""
        k, G = self.k, self.s.horizon.G
        x1, x2 = float(self._st[S_X1]), float(self._st[S_X2])
        res = self.solver.solve(self.problem, x1, x2, self.positions[k:k + G], self._X0.copy(),
                                eigenvalues=False)
        hz = int(self._cnt[C_HZ])
        if res.success:
            raise RuntimeError(f"horizon {hz}: the compiled loop's solve failed where the "
                               "solver's succeeds")
        self.rec.horizon(t, res, float(self._st[S_SOLVE_TIME]))
        self._cnt[C_H] = self.rec.h
        return ("controller_diverged", f"the horizon solve diverged at t = {t:.6g} s "
                f"(horizon {hz}, {res.status}: {res.message})")


def _function_pointers(calls) -> tuple:
    """The six FMI function pointers the compiled loop takes: FMI 2.0's and FMI
    3.0's set/get/doStep; those of the other version are the same addresses under
    the other prototypes, never called (one machine code serves both versions)."""
    a = (calls.set_real, calls.get_real, calls.do_step)
    return (_SET2(a[0]), _SET2(a[1]), _STEP2(a[2]), _SET3(a[0]), _SET3(a[1]), _STEP3(a[2]))
