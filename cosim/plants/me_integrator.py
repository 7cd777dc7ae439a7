"""Integration of a Model Exchange FMU between two communication points, with
event location, compiled with numba and calling the FMU's C functions
directly (no Python per right-hand-side evaluation).

The method is Dormand and Prince's embedded Runge-Kutta pair of orders 5 and
4 (DOPRI5, the method of ``scipy.integrate.solve_ivp(method="RK45")``) with
the usual step-size control: a step is accepted when the weighted RMS norm of
the local error estimate, ``sqrt(mean((e_i / (atol + rtol max(|y_i|,
|y_new_i|)))^2))``, is at most 1, and the next step is scaled by
``0.9 err^(-1/5)`` within [0.2, 5]. After every accepted step the FMU's
``CompletedIntegratorStep`` is called and its event indicators are compared
with their values at the previous accepted point. A change of domain (``z > 0``
to ``z <= 0`` or back, FMI's definition of a state event) is located by bisection on the length
of the step, each trial a full DOPRI5 step from the step's start, until the
bracket is shorter than ``event_tol``; the integration stops at the right end
of the bracket (where the indicator has changed sign) with the FMU's time and
states set there, for the caller's event mode.

:func:`integrate` does not enter event mode itself: it returns why it stopped
(one of the ``REACHED`` ... ``TOO_MANY_STEPS`` codes) and the caller does the
event iteration and calls it again for the rest of the interval.

The FMU functions are passed as addresses, in the order of ``FUNCTIONS``, and
called through :func:`_ccall`, which casts an address to a C function taking
64-bit integers (instance pointer, array addresses, counts, booleans) and
doubles and returning ``int`` (the FMI status): the calling convention of the
FMI 2.0 and 3.0 functions used here on the 64-bit platforms FMI binaries
exist for.
"""

from __future__ import annotations

import numpy as np
import numba as nb
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

__all__ = ["FUNCTIONS", "STATUS_NAMES", "integrate", "Workspace", "REACHED", "STATE_EVENT",
           "STEP_EVENT", "TERMINATE", "FMI_FAILED", "STEP_TOO_SMALL", "TOO_MANY_STEPS"]

#: Why :func:`integrate` returned.
REACHED, STATE_EVENT, STEP_EVENT, TERMINATE, FMI_FAILED, STEP_TOO_SMALL, TOO_MANY_STEPS = range(7)
STATUS_NAMES = ("reached", "state event", "step event", "terminate", "FMI call failed",
                "step size too small", "too many steps")

#: The FMU functions :func:`integrate` calls, by role (index into the address array).
FUNCTIONS = ("SetTime", "SetContinuousStates", "GetDerivatives", "GetEventIndicators",
             "CompletedIntegratorStep")
_SET_TIME, _SET_STATES, _GET_DER, _GET_Z, _COMPLETED = range(5)

# opts: inputs; stats: outputs (see integrate)
_RTOL, _ATOL, _H, _EVENT_TOL, _MAX_STEPS = range(5)
_T, _FAILED_FN, _FAILED_STATUS, _STEPS, _REJECTED, _EVALS, _WARNINGS = range(7)


@intrinsic
def _ccall(typingctx, address, args):
    """``int f(args...)`` for the C function at ``address``; every element of
    the tuple ``args`` is an integer (passed as 64 bits) or a float64."""
    if not isinstance(address, types.Integer) or not isinstance(args, types.BaseTuple):
        return None
    kinds = []
    for a in args:
        if isinstance(a, types.Float):
            kinds.append("d")
        elif isinstance(a, (types.Integer, types.Boolean)):
            kinds.append("i")
        else:
            return None
    sig = types.int32(address, args)

    def codegen(context, builder, signature, llargs):
        addr, tup = llargs
        i64 = ir.IntType(64)
        params, values = [], []
        for i, (k, ty) in enumerate(zip(kinds, signature.args[1])):
            v = builder.extract_value(tup, i)
            if k == "d":
                params.append(ir.DoubleType())
                values.append(context.cast(builder, v, ty, types.float64))
            else:
                params.append(i64)
                values.append(context.cast(builder, v, ty, types.int64))
        fnty = ir.FunctionType(ir.IntType(32), params)
        fn = builder.inttoptr(context.cast(builder, addr, signature.args[0], types.int64),
                              fnty.as_pointer())
        return builder.call(fn, values)

    return sig, codegen


# Dormand-Prince 5(4) coefficients
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_A = np.array([
    [0, 0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
])
# 5th-order weights are _A[6]; error weights b5 - b4 (last entry: stage 7)
_E = np.array([71 / 57600, 0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])

_jit = nb.njit(cache=True, nogil=True)


@_jit
def _check(st, fn_index, stats):
    """0 to go on, 1 to stop (status Discard or worse, recorded in stats)."""
    if st == 0:
        return 0
    if st == 1:
        stats[_WARNINGS] += 1
        return 0
    stats[_FAILED_FN] = fn_index
    stats[_FAILED_STATUS] = st
    return 1


@_jit
def _derivatives(fn, comp, t, y, k, stats):
    """Set time and states, read the derivatives into ``k``; 1 on a failed call."""
    if _check(_ccall(fn[_SET_TIME], (comp, t)), _SET_TIME, stats):
        return 1
    if _check(_ccall(fn[_SET_STATES], (comp, y.ctypes.data, y.size)), _SET_STATES, stats):
        return 1
    stats[_EVALS] += 1
    return _check(_ccall(fn[_GET_DER], (comp, k.ctypes.data, k.size)), _GET_DER, stats)


@_jit
def _indicators(fn, comp, z, stats):
    if z.size == 0:
        return 0
    return _check(_ccall(fn[_GET_Z], (comp, z.ctypes.data, z.size)), _GET_Z, stats)


@_jit
def _crossed(z_ref, z):
    """Whether an indicator changed its domain, z > 0 or z <= 0 (FMI's state event)."""
    for i in range(z.size):
        if (z_ref[i] > 0.0) != (z[i] > 0.0):
            return True
    return False


@_jit
def _dopri_step(fn, comp, t, y, h, t_end, K, ys, y_new, stats):
    """One DOPRI5 step of size h from (t, y) with K[0] = f(t, y): y_new, K[1..6];
    the FMU is left at (t_end, y_new), t_end being t + h as the caller rounds
    it. 1 on a failed call."""
    n = y.size
    for s in range(1, 7):
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += _A[s, j] * K[j, i]
            ys[i] = y[i] + h * acc
        if s == 6:
            for i in range(n):
                y_new[i] = ys[i]
        if _derivatives(fn, comp, t + _C[s] * h if s < 5 else t_end, ys, K[s], stats):
            return 1
    return 0


@_jit
def _error_norm(y, y_new, K, h, rtol, atol):
    n = y.size
    acc = 0.0
    for i in range(n):
        e = 0.0
        for s in range(7):
            e += _E[s] * K[s, i]
        sc = atol + rtol * max(abs(y[i]), abs(y_new[i]))
        r = h * e / sc
        acc += r * r
    return np.sqrt(acc / max(n, 1))


@_jit
def integrate(fn, comp, t0, t1, y, z_ref, K, ys, y_new, z, flags, opts, stats):
    """Integrate the FMU from ``t0`` (states ``y``, event indicators at the
    last accepted point ``z_ref``) towards ``t1``; returns a status code.

    fn : int64 addresses of the FMU functions, in the order of FUNCTIONS.
    comp : the FMU instance pointer.
    y, z_ref : updated in place to the point where the integration stopped.
    K (7 x n), ys, y_new (n), z (nz) : scratch.
    flags : int32[4], zeroed: the out-arguments of CompletedIntegratorStep
        (FMI 2 fmi2Boolean at flags[0], flags[1]; FMI 3 bool at the first byte
        of each).
    opts : rtol, atol, the step size to try first (updated to the next step
        size), the length of the final bracket of a located event (s), the
        largest number of steps.
    stats : out: the time reached, the failed function's index and status,
        accepted and rejected steps, derivative evaluations and warnings
        (accumulated).
    """
    rtol, atol, event_tol = opts[_RTOL], opts[_ATOL], opts[_EVENT_TOL]
    max_steps = int(opts[_MAX_STEPS])
    n = y.size
    t = t0
    stats[_T] = t
    # the start: an input set at t0 may have moved an indicator across zero
    if _derivatives(fn, comp, t, y, K[0], stats):
        return FMI_FAILED
    if _indicators(fn, comp, z, stats):
        return FMI_FAILED
    if _crossed(z_ref, z):
        for i in range(z.size):
            z_ref[i] = z[i]
        return STATE_EVENT
    h = opts[_H]
    span = t1 - t0
    if not h > 0.0:
        h = span
    steps = 0
    rejected_last = False
    while t < t1:
        if steps >= max_steps:
            return TOO_MANY_STEPS
        h_min = 1e-14 * max(1.0, abs(t))
        last = False
        hs = h
        if t + hs >= t1 - h_min:
            hs = t1 - t
            last = True
        t_new = t1 if last else t + hs
        if _dopri_step(fn, comp, t, y, hs, t_new, K, ys, y_new, stats):
            return FMI_FAILED
        err = _error_norm(y, y_new, K, hs, rtol, atol)
        if not err <= 1.0:  # also NaN
            stats[_REJECTED] += 1
            fac = 0.9 * err ** -0.2 if err == err else 0.2
            h = hs * max(0.2, min(1.0, fac))
            rejected_last = True
            if h < h_min:
                return STEP_TOO_SMALL
            continue
        steps += 1
        stats[_STEPS] += 1
        fac = 0.9 * err ** -0.2 if err > 0.0 else 5.0
        h_next = hs * max(0.2, min(1.0 if rejected_last else 5.0, fac))
        rejected_last = False
        if _indicators(fn, comp, z, stats):
            return FMI_FAILED
        status = REACHED
        if z.size and _crossed(z_ref, z):
            # bisection on the step length; K[0] (at t, y) stays valid
            lo, hi = 0.0, hs
            while hi - lo > event_tol:
                mid = 0.5 * (lo + hi)
                if _dopri_step(fn, comp, t, y, mid, t + mid, K, ys, y_new, stats):
                    return FMI_FAILED
                if _indicators(fn, comp, z, stats):
                    return FMI_FAILED
                if _crossed(z_ref, z):
                    hi = mid
                else:
                    lo = mid
            if _dopri_step(fn, comp, t, y, hi, t + hi, K, ys, y_new, stats):
                return FMI_FAILED
            if _indicators(fn, comp, z, stats):
                return FMI_FAILED
            t_new = t + hi
            status = STATE_EVENT
        for i in range(n):
            y[i] = y_new[i]
        for i in range(z.size):
            z_ref[i] = z[i]
        t = t_new
        stats[_T] = t
        opts[_H] = h_next
        flags[0] = 0
        flags[1] = 0
        st = _ccall(fn[_COMPLETED], (comp, 1, flags.ctypes.data, flags.ctypes.data + 4))
        if _check(st, _COMPLETED, stats):
            return FMI_FAILED
        if flags[1] != 0:
            return TERMINATE
        if status == STATE_EVENT:
            return STATE_EVENT
        if flags[0] != 0:
            return STEP_EVENT
        if t >= t1:
            break
        # FSAL: the last stage is f(t_new, y_new)
        for i in range(n):
            K[0, i] = K[6, i]
        h = h_next
    return REACHED


_N_OPTS, _N_STATS = 5, 7


@_jit
def _run(fn, comp, t0, t1, n, nz, W, flags):
    """:func:`integrate` on the views of one work array (fewer arguments to
    convert per call): opts, stats, y, z_ref, ys, y_new, z, K."""
    a = _N_OPTS + _N_STATS
    opts, stats = W[:_N_OPTS], W[_N_OPTS:a]
    y, z_ref = W[a:a + n], W[a + n:a + n + nz]
    b = a + n + nz
    ys, y_new, z = W[b:b + n], W[b + n:b + 2 * n], W[b + 2 * n:b + 2 * n + nz]
    c = b + 2 * n + nz
    K = W[c:c + 7 * n].reshape((7, n))
    return integrate(fn, comp, t0, t1, y, z_ref, K, ys, y_new, z, flags, opts, stats)


class Workspace:
    """The arrays :func:`integrate` works in, for ``n`` states and ``nz``
    event indicators, and a call with them."""

    #: the slot of ``stats`` counting the calls that returned Warning
    WARNINGS = _WARNINGS

    def __init__(self, addresses, comp: int, n: int, nz: int, rtol: float, atol: float,
                 event_tol: float = 1e-12, max_steps: int = 1_000_000):
        self.fn = np.asarray(addresses, dtype=np.int64)
        self.comp = int(comp)
        self.n, self.nz = int(n), int(nz)
        a = _N_OPTS + _N_STATS
        self.W = np.zeros(a + 2 * nz + 10 * n)
        self.opts, self.stats = self.W[:_N_OPTS], self.W[_N_OPTS:a]
        self.y, self.z_ref = self.W[a:a + n], self.W[a + n:a + n + nz]
        self.opts[:] = (rtol, atol, 0.0, event_tol, float(max_steps))
        self.flags = np.zeros(4, dtype=np.int32)

    def run(self, t0: float, t1: float) -> int:
        """Integrate from t0 towards t1 (see :func:`integrate`); the status code."""
        return _run(self.fn, self.comp, t0, t1, self.n, self.nz, self.W, self.flags)

    @property
    def time(self) -> float:
        return float(self.stats[_T])

    @property
    def failed(self) -> tuple[str, int]:
        """The FMU function (role) and status of the failed call."""
        return FUNCTIONS[int(self.stats[_FAILED_FN])], int(self.stats[_FAILED_STATUS])

    def counts(self) -> dict[str, int]:
        s = self.stats
        return {"steps": int(s[_STEPS]), "rejected": int(s[_REJECTED]),
                "evaluations": int(s[_EVALS]), "warnings": int(s[_WARNINGS])}
