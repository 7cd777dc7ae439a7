"""The master loop compiled (C) for Co-Simulation FMUs.

:func:`cosim.master.run` has two loops that do the same steps: the Python loop
in :mod:`cosim.master`, the reference, which drives any plant, model and
solver; and this one, which runs the same steps in C for the common case: a
Co-Simulation :class:`~cosim.plants.FMUPlant`, a controller the compiled core
runs (the ``fpt`` or ``newton`` solver, a model of the family,
:class:`~fpt_controller.models.VanDerPol` or
:class:`~fpt_controller.models.AffineModel`, the built-in tracker) and no
eigenvalues. :func:`compiled_loop` says whether a run qualifies and why not.
Both loops give the same ``steps.csv``, ``horizons.csv`` and detail bit for
bit, except the timing columns (``controller_time``, ``solve_time``: here the
time of the re-planning step's controller call, which holds the solve); the
tests compare them.

The loop is ``cosim/csrc/loop.c`` (in the library of :mod:`cosim.core`, built
with plant_fmu's build step like the controller's core it calls). The controller comes whole from
:mod:`fpt_controller.core` (:class:`~fpt_controller.core.CompiledController`:
its settings, memory and plan), and the loop calls the core's ``fptc_tick``
through its address, as it calls the FMU's functions through theirs. What
the C and this module share (the step columns it writes, the chunk ends, the
FMU calls, the run's struct) is ``cosim/csrc/layout.toml``.

The loop runs in chunks of up to :data:`CHUNK` steps: between two chunks the
interpreter runs, so the progress bar moves, Ctrl-C stops the run within a
chunk's time, and the recorder's counters are brought up to date. The loop
writes its rows into the recorder's buffers (row ``k - steps_k0`` of
``steps``, ``h - h0`` of the horizon records) and ends a chunk early when one
is full; the recorder then writes them out and the rows start again at the
buffers' first row. A chunk
stops early at anything that ends the run; the Python side then raises or
reports it exactly as the Python loop does: an FMI call's status through the
plant (:meth:`~cosim.plants.FMUPlant.raise_status`, the same FMUError), a
diverged or refused horizon by solving that horizon again through the solver
(the same result and message, or the same exception).
"""

from __future__ import annotations

import ctypes
import math

import numpy as np

from .core import LAYOUT, library
from .errors import checkpoint
from .plants import FMUPlant
from .results import LOOP_POINT
from .signals import STEP_COLUMNS

__all__ = ["compiled_loop", "CompiledLoop"]

#: Steps per chunk (between two chunks the interpreter runs: progress, Ctrl-C).
CHUNK = 256


_END = LAYOUT.names("end")
_CALLS = LAYOUT.names("call")
#: The step columns the loop writes.
_COLUMNS = LAYOUT.names("column")
#: Columns of a paced run only, which the compiled loop leaves NaN (it does not pace).
_UNPACED = ("lateness",)
Loop = LAYOUT.struct("CosimLoop")


# ------------------------------------------------------------------ eligibility

def compiled_loop(s, plant, solver, problem, tracker) -> str:
    """Why this run cannot take the compiled loop, or "" when it can."""
    from fpt_controller import core

    if s.master.realtime > 0:
        return "master.realtime paces the steps against the wall clock (the Python loop paces)"
    if type(plant) is not FMUPlant:
        return f"the plant is not an FMUPlant (it is {type(plant).__name__})"
    if plant.interface != "cs":
        return "the FMU runs as Model Exchange (the master integrates it)"
    if plant.step_calls() is None:
        return ("the FMU's roles are not all scalar Float64 (FMI 2.0 Real) variables, or its "
                "calls are traced")
    why = core.compiled_controller_refusal(problem, solver, tracker)
    if why:
        return why
    if s.horizon.eigenvalues:
        return "horizon.eigenvalues asks for the eigenvalues of every iterate"
    if s.disturbance.active:
        return "[disturbance] perturbs the loop (noise, an added force)"
    if s.output.variables:
        return "output.variables records FMU variables, which the compiled loop does not read"
    if set(STEP_COLUMNS) != set(_COLUMNS) | set(_UNPACED):
        return "the step record has other columns"
    unavailable = core.unavailable()
    if unavailable:
        return f"the compiled core is not available ({unavailable})"
    return ""


# ------------------------------------------------------------------ one run

class CompiledLoop:
    """The compiled loop of one run: built by :func:`cosim.master.run` after its
    setup, run by :meth:`run` in place of the Python loop (the same recorder,
    the same statuses and messages)."""

    def __init__(self, s, plant: FMUPlant, solver, problem, tracker, positions: np.ndarray,
                 rec) -> None:
        from fpt_controller import core

        self.s, self.plant, self.solver, self.problem, self.rec = s, plant, solver, problem, rec
        self.positions = np.ascontiguousarray(positions, dtype=float)
        h, tm = s.horizon, s.timing
        self.controller = ctl = core.CompiledController(
            problem, solver, tracker, R=h.replan_every, chained=h.start == "chained",
            warm_shift=h.warm_shift, dt=tm.dt, t0=tm.t0)
        self.calls = calls = plant.step_calls()
        self._codes = np.zeros(rec.horizon_rows, dtype=np.int64)
        self._steps = rec.steps.view(np.float64).reshape(rec.step_rows, len(STEP_COLUMNS))
        self._lib = library()
        L = self.L = Loop()
        lib = core.library()
        L.set_real, L.get_real, L.do_step = calls.set_real, calls.get_real, calls.do_step
        L.component = calls.component
        L.tick = ctypes.cast(lib.fptc_tick, ctypes.c_void_p).value
        L.commit = ctypes.cast(lib.fptc_commit, ctypes.c_void_p).value
        L.ctrl, L.mem = ctypes.addressof(ctl.settings), ctypes.addressof(ctl.memory)
        L.plan, L.work, L.hist = (core.address(a) for a in (ctl.plan, ctl.work, ctl.hist))
        L.parts = ctypes.addressof(ctl.layout)
        L.nominal = core.address(self.positions)
        L.steps = core.address(self._steps)
        L.h_scalars, L.h_codes, L.h_ngrad, L.h_grad, L.h_u, L.h_lambda, L.h_residuals, L.h_x = (
            core.address(a) for a in (rec.h_scalars, self._codes, rec.n_grad, rec.grad_norm,
                                      rec.u, rec.lambda_, rec.residuals, rec.x_plan))
        if rec.n_grad.dtype != np.int64:
            raise TypeError("the recorder's n_grad must be int64 for the compiled loop")
        L.cols[:] = [STEP_COLUMNS.index(c) for c in _COLUMNS]
        L.vr_u = calls.u_vr
        L.vr_a = calls.a_vr or 0
        L.vr_out[:len(calls.out_vrs)] = calls.out_vrs
        L.n_steps, L.steps_k0, L.steps_rows = s.n_steps, rec.k0, rec.step_rows
        L.h_rows, L.h0 = rec.horizon_rows, rec.h0
        L.n_cols, L.hist_len = len(STEP_COLUMNS), rec.grad_norm.shape[1]
        L.fmi3, L.has_v, L.has_a, L.n_out = calls.fmi3, calls.has_v, calls.has_a, \
            len(calls.out_vrs)
        L.dt, L.t0 = tm.dt, tm.t0
        self._address = ctypes.addressof(L)
        self.k = 0
        #: The step a Ctrl-C arriving now interrupts (in the messages): the next one to
        #: run, or during the progress callback the one it follows, as in the Python loop.
        self.at = 0

    def prepare(self) -> None:
        """Take the plant's state; before the clock starts."""
        x, v, a, t = self.plant.step_state()
        L = self.L
        L.x, L.xd = x, v
        L.plant_x, L.plant_v, L.plant_a, L.plant_t = x, v, a, t
        L.k = L.h = 0
        self.controller.reset()

    def run(self, bar=None) -> tuple[str, str]:
        """Run every step; ``(status, message)`` as the Python loop ends, or the
        same FMUError it raises. KeyboardInterrupt passes through (the recorder is
        up to date)."""
        chunk, address = self._lib.cosim_chunk, self._address
        n_steps = self.s.n_steps
        go = LAYOUT.code("end", "go")
        end = 1                 # chunks end after the steps the progress bar is drawn at: 0, 256, ...
        drawing = False
        try:
            while True:
                code = chunk(address, end)
                self._sync(flush=code == go)
                if code != go:
                    return self._ended(_END[code])
                if not (self.k - 1) & 255:
                    drawing, self.at = True, self.k - 1   # the step the Python loop draws it after
                    if bar is not None:
                        bar(self.at, n_steps)
                    if self.at:
                        checkpoint(LOOP_POINT)
                    drawing, self.at = False, self.k
                if self.k >= n_steps:
                    return "ok", "completed"
                # the next step the bar is drawn after (a chunk a full buffer ended early
                # is followed by one that ends there)
                end = ((self.k - 1) // CHUNK + 1) * CHUNK + 1
        finally:
            self._sync(flush=False)
            if not drawing:   # a signal in a chunk: the loop stopped before step k
                self.at = self.k

    def _sync(self, flush: bool) -> None:
        """The recorder's counters and statuses, the plant's state, from the loop's;
        with ``flush``, a full buffer of the recorder written out and the loop's
        rows moved to the buffer's new start (the C loop stops a chunk when a
        buffer is full)."""
        from fpt_controller.core import reported_status

        rec, L = self.rec, self.L
        for i in range(rec.h, L.h):
            rec.h_status[i - rec.h0] = reported_status(int(self._codes[i - rec.h0]))
        rec.h = L.h
        rec.k = self.k = L.k
        warnings, L.warnings = L.warnings, 0
        self.plant.resume(L.plant_x, L.plant_v, L.plant_a, L.plant_t, warnings)
        if flush:
            if rec.k - rec.k0 >= rec.step_rows and rec.k < rec.n_steps:
                rec.flush_steps()
            if rec.h - rec.h0 >= rec.horizon_rows and rec.h < rec.n_horizons:
                rec.flush_horizons()
            L.steps_k0, L.h0 = rec.k0, rec.h0

    def _ended(self, end: str) -> tuple[str, str]:
        L, s, k = self.L, self.s, self.k
        dt = s.timing.dt
        if end == "plan_failed":
            return self._plan_failed(s.timing.t0 + k * dt)
        if end == "force_nan":
            t = s.timing.t0 + (k - 1) * dt
            u = float(self.rec.steps["u"][k - 1 - self.rec.k0])
            return ("controller_diverged",
                    f"the controller's force is not finite (u = {u}) at t = {t:.6g} s")
        if end == "plant_nan":
            t = s.timing.t0 + (k - 1) * dt
            return ("plant_diverged",
                    f"the plant's outputs are not finite (x = {L.x_next}, xd = {L.xd_next}) "
                    f"at t = {t + dt:.6g} s")
        calls = self.calls
        if end == "fmu_terminated":
            self.plant.raise_terminated(L.fail_t)
        name = {"set": calls.set_name, "get_a": calls.get_name, "step": calls.do_step_name,
                "get": calls.get_name}[_CALLS[L.fail_call]]
        self.plant.raise_status(L.fail_status, name, L.fail_t)
        raise RuntimeError(f"{name} returned status {L.fail_status} and no FMUError followed")

    def _plan_failed(self, t: float) -> tuple[str, str]:
        """The horizon at step k failed or was refused: solve it again through the
        solver, which raises as in the Python loop or returns the failed result."""
        k, G = self.k, self.s.horizon.G
        ctl = self.controller
        out = ctl.out
        res = self.solver.solve(self.problem, out.x1, out.x2, self.positions[k:k + G],
                                ctl.part("X0").copy(), eigenvalues=False)
        hz = int(ctl.memory.horizon)
        if res.success:
            raise RuntimeError(f"horizon {hz}: the compiled loop's solve failed where the "
                               "solver's succeeds")
        self.rec.horizon(t, res, math.nan)
        self.L.h = self.rec.h
        return ("controller_diverged", f"the horizon solve diverged at t = {t:.6g} s "
                f"(horizon {hz}, {res.status}: {res.message})")
