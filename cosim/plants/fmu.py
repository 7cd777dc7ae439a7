"""Any FMI 2.0 / 3.0 FMU as a plant, through FMPy: :class:`FMUPlant`."""

from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
import weakref
from ctypes import byref, c_double, c_int, c_uint
from pathlib import Path
from typing import Any, Mapping


from .base import ClosingPlant, FMUError
from .description import (_CTYPES, RoleBinding, StepCalls, _call, _fail, _int_bounds,
                          _only_in_initialization_mode, _read_description, _resolve_mapping,
                          _settable, _start_value, _traced, _unit, resolve_recorded)


__all__ = ["FMUPlant"]

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}

# --- FMI instance states ---------------------------------------------------------
# The states of the FMI 2.0 / 3.0 state machines an FMUPlant can be in, as far as
# they decide which calls the importer may still make (FMUPlant.fmi_state):
LOADED = "loaded"                  # library loaded, no instance (or instantiation failed)
INSTANTIATED = "instantiated"      # instantiated or reset, before initialisation mode
INITIALIZATION = "initialization"  # between Enter- and ExitInitializationMode
STEP = "step"                      # CS: step mode (FMI 2 "stepComplete")
STEP_FAILED = "step_failed"        # FMI 2 CS: doStep returned Discard ("stepFailed")
EVENT = "event"                    # ME: event mode
CONTINUOUS = "continuous"          # ME: continuous-time mode
TERMINATED = "terminated"          # Terminate returned OK or Warning
ERROR = "error"                    # a call returned Error: only FreeInstance (or Reset)
FATAL = "fatal"                    # a call returned Fatal: no further call at all
FREED = "freed"                    # instance freed and library unloaded

# Where Terminate is allowed: after a completed initialisation, in step, event or
# continuous-time mode, and (FMI 2 CS) after a discarded step. Neither standard
# allows it in the instantiated state or in initialisation mode.
_TERMINABLE = frozenset({STEP, STEP_FAILED, EVENT, CONTINUOUS})

# Model Exchange: the most discrete-state updates of one event iteration, and the
# most events in one communication step (more means the model chatters).
_ME_EVENT_ITERATIONS = 100
_ME_EVENTS_PER_STEP = 1000
#: The integrators of Model Exchange FMUs (the choices of plant.me_solver).
ME_SOLVERS = ("dopri5", "rk4")

# The live instances of each FMU (by GUID / instantiationToken). FMI 2.0 allows
# no further call to any instance of an FMU after one returned Fatal, so a Fatal
# moves every live instance of that FMU to FATAL as well (an instance made
# later loads the library afresh and is not affected).
_LIVE: dict[str, "weakref.WeakSet[FMUPlant]"] = {}

# FMUs after Fatal: their library stays loaded (unloading runs the FMU's own
# finalisers, code of an FMU the standard declares corrupted), and the objects
# their callbacks point into are kept alive for the rest of the process.
_ABANDONED: list[Any] = []

# FMI 2.0 log messages pass through FMPy's native proxy (it formats their printf
# arguments), which keeps ONE logger for the whole process: the last one
# registered. So every FMI 2.0 instance registers the same function, which hands
# each message to the instance named by the componentEnvironment it was given.
_FMI2_LOG_TARGETS: dict[int, Any] = {}
_fmi2_logger = None


def _route_fmi2_log(env, instance_name, status, category, message) -> None:
    target = _FMI2_LOG_TARGETS.get(env or 0)
    if target is not None:
        target(status, category, message)


def _fmi2_callbacks(log) -> tuple[Any, int]:
    """Callbacks for one FMI 2.0 instance whose messages go to ``log``, and its key."""
    global _fmi2_logger
    from fmpy import fmi2
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    if _fmi2_logger is None:
        _fmi2_logger = fmi2CallbackLoggerTYPE(_route_fmi2_log)
    key = max(_FMI2_LOG_TARGETS, default=0) + 1
    _FMI2_LOG_TARGETS[key] = log
    cb = fmi2CallbackFunctions()
    cb.logger = _fmi2_logger
    cb.allocateMemory = fmi2.defaultCallbacks.allocateMemory
    cb.freeMemory = fmi2.defaultCallbacks.freeMemory
    cb.componentEnvironment = key
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))
    except Exception:
        pass
    return cb, key




class FMUPlant(ClosingPlant):
    """Any FMI 2.0 or 3.0 FMU as a :class:`Plant`, through FMPy.

    Co-Simulation FMUs are stepped with doStep; Model Exchange FMUs (when
    ``interface="me"`` or the FMU offers nothing else) are integrated by the
    master: with ``me_solver="dopri5"`` (default) by the compiled embedded
    Runge-Kutta integrator of :mod:`cosim.plants.me_integrator` (tolerances
    ``me_rtol``, ``me_atol``), which stops at time events, at state events
    (zero crossings of the event indicators, located to 1e-12 s) and at step
    events for the event iteration, each recorded in ``me_events`` as
    ``(time, "time"|"state"|"step")``; with ``me_solver="rk4"`` by
    ``me_substeps`` fixed RK4 steps per communication step in Python (no
    event location; FMUs with event indicators are refused; a step event
    asked for at the end of a communication step is handled there). Every
    FMI call's status is checked: Warning is
    tolerated (counted in ``warnings``), Discard, Error and Fatal raise
    :class:`FMUError`.

    Parameters
    ----------
    fmu_path : path of the ``.fmu``.
    mapping : role -> variable name or FMI 3 array element (``pos[2]``, see the
        module docstring); "" for v or a ignores the FMU's variable and
        estimates the role.
    parameters : variable name -> start value (a list for an array), set by
        FMPy's rules when the FMU is reset (see ``_set_start_values``).
    unzipdir : where to extract the FMU (default: a temporary folder removed by
        :meth:`close`).
    interface : "auto" (Co-Simulation when offered), "cs" or "me".
    me_solver : Model Exchange integrator, "dopri5" or "rk4".
    me_rtol, me_atol : relative and absolute local error tolerances of "dopri5".
    me_substeps : RK4 steps per communication step of "rk4".
    v0 : initial velocity of the velocity estimate when the FMU has no velocity.
    instance_name : FMI instance name.
    fmi_trace : optional ``trace(function_name, result)``, called after every
        FMI function of the FMU returns (and with ``("freeLibrary", None)`` when
        the library is unloaded): for tests of the calling sequence. The calls
        the compiled "dopri5" integrator makes are not reported, except one
        that failed.

    FMI state machine
    -----------------
    ``fmi_state`` follows the instance through the states of the FMI 2.0 / 3.0
    state machines (the module constants LOADED ... FREED), updated from the
    status of every call, and :meth:`close` makes only the calls the standard
    allows in the state reached:

    * step, event or continuous-time mode, or (FMI 2 CS) a step that returned
      Discard: Terminate, then FreeInstance;
    * instantiated, initialisation mode not completed, terminated, or after
      Error (from any call, Terminate included): FreeInstance only;
    * after Fatal: nothing -- no FMI call, and the library is not unloaded
      (see ``_ABANDONED``); the extraction folder is removed all the same;
    * no instance: the library is unloaded.

    The library is unloaded once, after FreeInstance. FMI 3.0 keeps a CS
    instance in step mode after doStep returned Discard, so it is terminated;
    FMI 2.0 moves it to stepFailed, from which Terminate is allowed too.
    """

    def __init__(self, fmu_path: str | Path, mapping: Mapping[str, str] | None = None,
                 parameters: Mapping[str, Any] | None = None, unzipdir: str | Path | None = None,
                 *, interface: str = "auto", me_solver: str = "dopri5", me_rtol: float = 1e-8,
                 me_atol: float = 1e-10, me_substeps: int = 10, v0: float = 0.0,
                 instance_name: str = "plant", fmi_trace: Any = None):
        import fmpy

        self.path = Path(fmu_path)
        md, names = _read_description(self.path)
        self.md = md
        self.fmi3 = str(md.fmiVersion).startswith("3.")
        self.bindings = _resolve_mapping(md, dict(mapping or {}), self.path)
        self.roles = {role: b.variable for role, b in self.bindings.items()}
        self.parameters = self._check_parameters(dict(parameters or {}))
        if interface == "auto":
            interface = "cs" if md.coSimulation is not None else "me"
        if interface == "cs" and md.coSimulation is None:
            raise _fail(f"FMU {self.path.name!r} has no Co-Simulation interface (try "
                        "plant.interface=me)")
        if interface == "me" and md.modelExchange is None:
            raise _fail(f"FMU {self.path.name!r} has no Model Exchange interface")
        self.interface = interface
        if me_solver not in ME_SOLVERS:
            raise _fail(f"unknown Model Exchange solver {me_solver!r} (choose from "
                        f"{', '.join(ME_SOLVERS)})")
        if not (me_rtol > 0 and me_atol > 0):
            raise _fail(f"Model Exchange tolerances must be > 0, got rtol {me_rtol!r}, "
                        f"atol {me_atol!r}")
        self.me_solver, self.me_rtol, self.me_atol = me_solver, float(me_rtol), float(me_atol)
        self.me_substeps = int(me_substeps)
        self.me_events: list[tuple[float, str]] = []
        iface = md.coSimulation if interface == "cs" else md.modelExchange
        plat = fmpy.platform_tuple if self.fmi3 else fmpy.platform
        lib = f"binaries/{plat}/{iface.modelIdentifier}{fmpy.sharedLibraryExtension}"
        if lib not in names:
            have = sorted({n.split("/")[1] for n in names
                           if n.startswith("binaries/") and n.count("/") >= 2})
            hint = ""
            if any(n.startswith("sources/") for n in names):
                hint = (f"; it ships C sources: add a binary with 'python -m fmpy compile "
                        f"{self.path}'")
            raise _fail(f"FMU {self.path.name!r} has no binary for this platform ({plat}: "
                        f"missing {lib}); it has binaries for: {', '.join(have) or 'none'}{hint}")
        self._own_unzipdir = unzipdir is None
        self.unzipdir = Path(unzipdir) if unzipdir else Path(tempfile.mkdtemp(prefix="fpt-cosim-fmu-"))
        try:
            fmpy.extract(str(self.path), str(self.unzipdir))
        except Exception as exc:
            self._cleanup_dir()
            raise _fail(f"cannot extract FMU {self.path.name!r}: {exc}") from None
        self.guid = md.guid if not self.fmi3 else md.instantiationToken
        step = md.defaultExperiment.stepSize if md.defaultExperiment else None
        self.fmu_info = {"path": str(self.path.resolve()), "guid": self.guid,
                         "fmi_version": md.fmiVersion, "interface": interface,
                         "model_name": md.modelName, "generation_tool": md.generationTool,
                         "mapping": {r: b.label for r, b in self.bindings.items()},
                         "units": {r: _unit(v) for r, v in self.roles.items()},
                         "default_step": float(step) if step else None,
                         "variable_step": bool(md.coSimulation is not None and md.coSimulation
                                               .canHandleVariableCommunicationStepSize)}
        self.v0 = float(v0)
        self.warnings = 0
        self.log: list[str] = []
        self._fmu = None
        self._instantiated = False
        self.fmi_state = LOADED
        self._trace = fmi_trace
        self.recorded: list[RoleBinding] = []
        self._load(iface.modelIdentifier, instance_name)
        _LIVE.setdefault(str(self.guid), weakref.WeakSet()).add(self)
        try:
            self._prepare_buffers()
        except Exception:
            self.close()
            raise

    # --- setup -------------------------------------------------------------------

    def _check_parameters(self, params: dict[str, Any]) -> dict[str, Any]:
        """The start values ``params`` converted to their variables' types (arrays
        as flat lists), or one UserError naming every value that cannot be set."""
        by_name = {v.name: v for v in self.md.modelVariables}
        bad, out = [], {}
        for name, value in params.items():
            v = by_name.get(name)
            try:
                if v is None:
                    raise ValueError(f"{name!r} is not a variable of the FMU")
                out[name] = _start_value(v, value, self.md)
            except ValueError as exc:
                bad.append(str(exc))
        if bad:
            params_ = [v.name for v in self.md.modelVariables if _settable(v)]
            raise _fail(f"cannot set parameters of FMU {self.path.name!r}: {'; '.join(bad)} "
                        f"(settable: {', '.join(params_) or 'none'})")
        return out

    def _load(self, model_identifier: str, instance_name: str) -> None:
        from fmpy import fmi2, fmi3

        kwargs = dict(guid=self.guid, modelIdentifier=model_identifier,
                      unzipDirectory=str(self.unzipdir), instanceName=instance_name)
        try:
            if self.fmi3:
                cls = fmi3.FMU3Slave if self.interface == "cs" else fmi3.FMU3Model
            else:
                cls = fmi2.FMU2Slave if self.interface == "cs" else fmi2.FMU2Model
            self._fmu = cls(**kwargs)
        except Exception as exc:
            self._cleanup_dir()
            raise _fail(f"cannot load the shared library of FMU {self.path.name!r}: {exc}") from None
        self._fn = self._fmu._functions
        if self._trace is not None:
            for name, f in list(self._fn.items()):
                self._fn[name] = _traced(name, f, self._trace)

    def _logger3(self, env, status, category, message) -> None:
        self._log(status, category, message)

    def _log(self, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.log.append(f"[{_STATUS.get(status, status)}] {text}")
        del self.log[:-20]

    def _instantiate(self) -> None:
        fmu = self._fmu
        try:
            if self.fmi3:
                fmu.instantiate(logMessage=self._logger3)
            else:
                self._callbacks, self._log_key = _fmi2_callbacks(self._log)
                fmu.instantiate(callbacks=self._callbacks)
        except Exception as exc:
            raise FMUError(f"FMU {self.path.name!r} failed to instantiate: {exc}{self._last_log()}",
                           "fmu_init_failed") from None
        self._comp = fmu.component
        self._instantiated = True
        self.fmi_state = INSTANTIATED

    def _prepare_buffers(self) -> None:
        r = self.roles
        self._u_vr = (c_uint * 1)(r["u"].valueReference)
        self._u_buf = (c_double * 1)()
        self._has_v = "v" in r
        self._has_a = "a" in r
        out = [r["x"]] + ([r["v"]] if self._has_v else [])
        self._out_vr = (c_uint * len(out))(*[v.valueReference for v in out])
        self._out_buf = (c_double * len(out))()
        self._n_out = len(out)
        if self._has_a:
            self._a_vr = (c_uint * 1)(r["a"].valueReference)
            self._a_buf = (c_double * 1)()
        self._set_name, self._get_name = (("fmi3SetFloat64", "fmi3GetFloat64") if self.fmi3
                                          else ("fmi2SetReal", "fmi2GetReal"))
        self._set, self._get = self._fn[self._set_name], self._fn[self._get_name]
        # Roles on Float32 or integer variables or on array elements are read and set
        # through typed accessors (_bind_typed_calls) behind the same _set / _get
        # calls; with scalar Float64 variables only, _set and _get are the FMI
        # functions themselves.
        self._typed = not all(b.direct for b in self.bindings.values())
        if self._typed:
            self._set = self._get = _call
        if self.fmi3:
            self._evt, self._term = ctypes.c_bool(), ctypes.c_bool()
            self._early, self._last = ctypes.c_bool(), c_double()
            self._do_step_args = (byref(self._evt), byref(self._term), byref(self._early),
                                  byref(self._last))

    def _accessor(self, binding: RoleBinding, kind: str):
        """``(name, function, vr array, value buffer)`` of the FMI getter (kind
        "Get") or setter ("Set") of ``binding``'s variable."""
        tp = binding.type  # FMI 2: Real or Integer, FMI 3: Float64, Float32, Int8 ...
        name = f"fmi3{kind}{tp}" if self.fmi3 else f"fmi2{kind}{tp}"
        return (name, self._fn[name], (c_uint * 1)(binding.variable.valueReference),
                (_CTYPES[tp] * binding.size)())

    def _reader(self, comp, bindings: list[RoleBinding], out) -> Any:
        """A call that reads ``bindings`` into ``out[0], out[1], ...`` as floats
        and returns the worst status (naming the failing getter in _get_name)."""
        parts = [(*self._accessor(b, "Get"), b.index, b.size) for b in bindings]
        n3 = self.fmi3

        def read() -> int:
            worst = 0
            for k, (name, f, vr, buf, i, n) in enumerate(parts):
                st = f(comp, vr, 1, buf, n) if n3 else f(comp, vr, 1, buf)
                if st:
                    if st > 1:
                        self._get_name = name
                        return st
                    worst = 1
                out[k] = buf[i]
            return worst
        return read

    def _writer(self, comp, binding: RoleBinding) -> Any:
        """A call that sets ``binding`` to ``_u_buf[0]``, converted to its type
        (rounded and clipped for an integer type); an array input's other
        elements keep the values read after initialisation."""
        name, f, vr, buf = self._accessor(binding, "Set")
        i, n, src, n3 = binding.index, binding.size, self._u_buf, self.fmi3
        if n > 1:
            get_name, get, _, _ = self._accessor(binding, "Get")
            self._check(get(comp, vr, 1, buf, n), get_name, self._t)
        lo_hi = _int_bounds(binding.variable)

        if lo_hi is None:
            def write() -> int:
                buf[i] = src[0]
                return f(comp, vr, 1, buf, n) if n3 else f(comp, vr, 1, buf)
        else:
            lo, hi = lo_hi

            def write() -> int:
                u = src[0]
                if u != u:
                    raise FMUError(f"FMU {self.path.name!r}: the force is not a number at "
                                   f"t = {self._t:.6g} s; {binding.label!r} is an integer",
                                   "fmu_error")
                buf[i] = lo if u <= lo else hi if u >= hi else round(u)
                return f(comp, vr, 1, buf, n) if n3 else f(comp, vr, 1, buf)
        self._set_name = name
        return write

    def _last_log(self) -> str:
        msgs = [m for m in self.log if not m.startswith("[OK]")]
        return f" (FMU log: {msgs[-1]})" if msgs else ""

    def _check(self, status: int, function: str, t: float | None = None) -> None:
        """Raise FMUError for Discard/Error/Fatal; count Warning."""
        if status == 1:
            self.warnings += 1
            return
        if status == 0:
            return
        self._failed(status, function)
        label = _STATUS.get(status, f"illegal status {status}")
        when = f" at t = {t:.6g} s" if t is not None else ""
        kind = {2: "fmu_discard", 3: "fmu_error", 4: "fmu_fatal"}.get(status, "fmu_error")
        raise FMUError(f"FMU {self.path.name!r}: {function} returned {label}{when}"
                       f"{self._last_log()}", kind)

    def _failed(self, status: int, function: str = "") -> None:
        """The state after a call returned ``status`` (> Warning)."""
        if status == 4:
            self.fmi_state = FATAL
            for other in list(_LIVE.get(str(self.guid), ())):
                if other is not self and other._fmu is not None:
                    other.fmi_state = FATAL
                    other._fatal_elsewhere = True
        elif status == 2:
            # Discard leaves the instance usable, except that an FMI 2.0 CS
            # step that returned it moves the slave to stepFailed
            if function.endswith("DoStep") and not self.fmi3:
                self.fmi_state = STEP_FAILED
        else:  # Error, Pending (never asked for) or an illegal status
            if self.fmi_state != FATAL:
                self.fmi_state = ERROR

    def _fmi2_discarded(self, t: float) -> None:
        """After fmi2DoStep returned Discard, ask fmi2GetBooleanStatus(fmi2Terminated)
        as FMI 2.0 intends: True means the slave has ended the simulation
        (status fmu_terminated), else the step was refused (fmu_discard)."""
        self._failed(2, "fmi2DoStep")
        flag = ctypes.c_int(0)
        try:
            st = self._fn["fmi2GetBooleanStatus"](self._comp, 3, byref(flag))  # fmi2Terminated
        except Exception:
            st = 3
        if st in (3, 4):  # an Error or Fatal of the query itself decides the state
            self._failed(st, "fmi2GetBooleanStatus")
        terminated = st in (0, 1) and bool(flag.value)
        what = ("; fmi2GetBooleanStatus(fmi2Terminated) says the FMU ended the simulation"
                if terminated else "")
        raise FMUError(f"FMU {self.path.name!r}: fmi2DoStep returned Discard at t = {t:.6g} s"
                       f"{what}{self._last_log()}",
                       "fmu_terminated" if terminated else "fmu_discard")

    def _set_start_values(self, settable) -> None:
        """Set the start values of the variables ``settable(variable)`` accepts, by
        FMPy's own rules (fmpy.simulation.apply_start_values: the setter of the
        variable's type, arrays as all their elements)."""
        from fmpy.fmi1 import FMICallException
        from fmpy.simulation import apply_start_values

        by_name = {v.name: v for v in self.md.modelVariables}
        for name, value in self.parameters.items():
            if not settable(by_name[name]):
                continue
            try:
                apply_start_values(self._fmu, self.md, {name: value})
            except FMICallException as exc:
                self._failed(exc.status, exc.function)
                raise FMUError(f"FMU {self.path.name!r} rejected parameter {name} = {value!r}: "
                               f"{exc}{self._last_log()}", "fmu_init_failed") from None

    # --- Plant protocol ------------------------------------------------------------

    def reset(self, t0: float = 0.0) -> None:
        """Instantiate (or reset) the FMU, set start values and initialise at t0."""
        from fmpy.fmi1 import FMICallException
        from fmpy.simulation import settable_in_instantiated

        if self.fmi_state == FATAL:
            where = "another instance of this FMU" if getattr(self, "_fatal_elsewhere", False) \
                else "a call"
            raise FMUError(f"FMU {self.path.name!r} cannot be reset: {where} returned Fatal "
                           "before", "fmu_fatal")
        if self._fmu is None:
            raise FMUError(f"FMU {self.path.name!r} cannot be reset: it was closed",
                           "fmu_error")
        if not self._instantiated:
            self._instantiate()
        else:
            self._check(self._fn["fmi3Reset" if self.fmi3 else "fmi2Reset"](self._comp),
                        "Reset")
            self.fmi_state = INSTANTIATED
        fmu = self._fmu
        self._t = float(t0)
        step = "initialisation"
        try:
            if not self.fmi3:
                step = "fmi2SetupExperiment"
                fmu.setupExperiment(startTime=t0)
            self._set_start_values(settable_in_instantiated)
            step = "EnterInitializationMode"
            fmu.enterInitializationMode(**({"startTime": t0} if self.fmi3 else {}))
            self.fmi_state = INITIALIZATION
            self._set_start_values(_only_in_initialization_mode)
            step = "ExitInitializationMode"
            fmu.exitInitializationMode()
            self.fmi_state = STEP if self.interface == "cs" else EVENT
            if self.interface == "me":
                step = "event iteration after initialisation"
                self._me_settle()
        except FMICallException as exc:
            self._failed(exc.status, exc.function)
            raise FMUError(f"FMU {self.path.name!r} failed to initialise: {exc.function} "
                           f"returned {_STATUS.get(exc.status, exc.status)}{self._last_log()}",
                           "fmu_init_failed") from None
        except FMUError:
            raise
        except Exception as exc:
            raise FMUError(f"FMU {self.path.name!r} failed to initialise ({step}): {exc}"
                           f"{self._last_log()}", "fmu_init_failed") from None
        if self.interface == "me":
            self.me_events = []
            self._me_prepare()
        self._bind_calls()
        self._read_initial()

    def _bind_calls(self) -> None:
        """Argument tuples of the per-step FMI calls (after instantiation)."""
        c, n3 = self._comp, self.fmi3
        if self._typed:
            self._bind_typed_calls(c)
        else:
            self._set_u_args = (c, self._u_vr, 1, self._u_buf) + ((1,) if n3 else ())
            self._get_a_args = (c, self._a_vr, 1, self._a_buf) + ((1,) if n3 else ()) \
                if self._has_a else ()
            self._get_out_args = (c, self._out_vr, self._n_out, self._out_buf) + \
                ((self._n_out,) if n3 else ())
        if self.interface == "cs":
            self._do_step = self._fn["fmi3DoStep" if n3 else "fmi2DoStep"]
            self._do_step_name = "fmi3DoStep" if n3 else "fmi2DoStep"
        if self.recorded:
            self._read_recorded = self._recorded_reader(c)

    def _bind_typed_calls(self, c) -> None:
        b = self.bindings
        self._set_u_args = (self._writer(c, b["u"]),)
        self._get_out_args = (self._reader(c, [b["x"]] + ([b["v"]] if self._has_v else []),
                                           self._out_buf),)
        self._get_a_args = (self._reader(c, [b["a"]], self._a_buf),) if self._has_a else ()

    def record_variables(self, names) -> dict[str, str]:
        """Read the variables (or array elements, ``pos[2]``) ``names`` at every
        :meth:`recorded_values` from now on; checked against the model
        description (UserError naming the ones that are not there). Returns
        each one's name as recorded and its unit ("" when it declares none)."""
        self.recorded = resolve_recorded(self.md, names, self.path)
        self._recorded_buf = (c_double * len(self.recorded))()
        if self._instantiated:
            self._read_recorded = self._recorded_reader(self._comp)
        return {b.label: _unit(b.variable) for b in self.recorded}

    def _recorded_reader(self, comp):
        """The call that reads the recorded variables into ``_recorded_buf``: one
        FMI call when they are all scalar Float64 (FMI 2: Real), else one typed
        call per variable (:meth:`_reader`)."""
        b, buf = self.recorded, self._recorded_buf
        if not all(x.direct for x in b):
            return self._reader(comp, b, buf)
        name = "fmi3GetFloat64" if self.fmi3 else "fmi2GetReal"
        get, n = self._fn[name], len(b)
        vrs = (c_uint * n)(*[x.variable.valueReference for x in b])
        args = (comp, vrs, n, buf) + ((n,) if self.fmi3 else ())

        def read() -> int:
            st = get(*args)
            if st > 1:
                self._get_name = name
            return st
        return read

    def recorded_values(self) -> list[float]:
        """The values of the variables of :meth:`record_variables`, read from the
        FMU now (after :meth:`step`: at the new time, as :meth:`outputs`)."""
        st = self._read_recorded()
        if st:
            self._check(st, self._get_name, self._t)
        return self._recorded_buf[:]

    def step_calls(self) -> StepCalls | None:
        """The per-step FMI calls of this Co-Simulation instance as C entry points,
        for a master that makes them from compiled code (:mod:`cosim.compiled_loop`);
        None for Model Exchange, roles on other than scalar Float64 (FMI 2.0 Real)
        variables, a traced instance, or one not in step mode."""
        if self.interface != "cs" or self._typed or self._trace is not None \
                or self.fmi_state != STEP:
            return None
        def address(name: str) -> int:
            return ctypes.cast(self._fn[name], ctypes.c_void_p).value

        return StepCalls(
            fmi3=self.fmi3, component=int(self._comp), set_real=address(self._set_name),
            get_real=address(self._get_name), do_step=address(self._do_step_name),
            set_name=self._set_name, get_name=self._get_name, do_step_name=self._do_step_name,
            u_vr=int(self._u_vr[0]), a_vr=int(self._a_vr[0]) if self._has_a else None,
            out_vrs=tuple(int(v) for v in self._out_vr), has_v=self._has_v, has_a=self._has_a)

    def step_state(self) -> tuple[float, float, float, float]:
        """``(x, v, a, t)``: the outputs of the last step and the plant's time."""
        return self._x, self._v, self._a, self._t

    def resume(self, x: float, v: float, a: float, t: float, warnings: int = 0) -> None:
        """Take over the state after steps made through :meth:`step_calls`: the
        outputs, the time, and the number of calls that returned Warning."""
        self._x, self._v, self._a, self._t = x, v, a, t
        self.warnings += warnings

    def raise_status(self, status: int, function: str, t: float) -> None:
        """The FMUError of an FMI call made through :meth:`step_calls` that
        returned ``status`` (> Warning), as :meth:`set_input` and :meth:`step` raise it."""
        self._check(status, function, t)

    def _terminated(self, t: float) -> FMUError:
        return FMUError(f"FMU {self.path.name!r} asked to terminate the simulation at "
                        f"t = {t:.6g} s{self._last_log()}", "fmu_terminated")

    def raise_terminated(self, t: float) -> None:
        """The FMUError of an FMI 3.0 doStep at ``t`` that asked to terminate."""
        raise self._terminated(t)

    def set_input(self, u: float) -> None:
        self._u_buf[0] = u
        st = self._set(*self._set_u_args)
        if st:
            self._check(st, self._set_name, self._t)
        if self._has_a:
            st = self._get(*self._get_a_args)
            if st:
                self._check(st, self._get_name, self._t)
            self._a = self._a_buf[0]

    def step(self, t: float, dt: float) -> None:
        if self.interface == "cs":
            if self.fmi3:
                st = self._do_step(self._comp, t, dt, True, *self._do_step_args)
                if st:
                    self._check(st, "fmi3DoStep", t)
                if self._term.value:
                    raise self._terminated(t)
            else:
                st = self._do_step(self._comp, t, dt, 1)
                if st:
                    if st == 2:
                        self._fmi2_discarded(t)
                    self._check(st, "fmi2DoStep", t)
        else:
            self._me_step(t, dt)
        self._t = t + dt
        st = self._get(*self._get_out_args)
        if st:
            self._check(st, self._get_name, self._t)
        buf = self._out_buf
        x = buf[0]
        v_old = self._v
        v = buf[1] if self._has_v else (x - self._x) / dt
        if not self._has_a:
            self._a = (v - v_old) / dt
        self._x, self._v = x, v

    def _read_initial(self) -> None:
        st = self._get(*self._get_out_args)
        if st:
            self._check(st, self._get_name, self._t)
        self._x = self._out_buf[0]
        self._v = self._out_buf[1] if self._has_v else self.v0
        self._a = math.nan
        if self._has_a:
            self._check(self._get(*self._get_a_args), self._get_name, self._t)
            self._a = self._a_buf[0]

    def outputs(self) -> tuple[float, float, float]:
        return self._x, self._v, self._a

    def read_outputs(self) -> tuple[float, float, float]:
        """The outputs read from the FMU now (``outputs`` returns those of the
        last step): after :meth:`set_input`, an output with direct feedthrough
        shows the new input."""
        self._read_initial()
        return self.outputs()

    def close(self) -> None:
        """End the instance as the FMI state machine allows (see the class
        docstring), unload the library, remove the extraction folder."""
        fmu, self._fmu = getattr(self, "_fmu", None), None
        if fmu is not None:
            try:
                self._shut_down(fmu)
            except Exception:
                pass
        self._instantiated = False
        _FMI2_LOG_TARGETS.pop(getattr(self, "_log_key", None), None)
        self._cleanup_dir()

    def _shut_down(self, fmu) -> None:
        p = "fmi3" if self.fmi3 else "fmi2"
        if self.fmi_state in _TERMINABLE:
            try:
                st = self._fn[p + "Terminate"](self._comp)
            except Exception:
                st = 3
            if st in (0, 1):
                self.fmi_state = TERMINATED
            else:
                self._failed(st if st in (3, 4) else 3, p + "Terminate")
        if self.fmi_state == FATAL:
            _ABANDONED.append((fmu, getattr(self, "_callbacks", None)))
            return
        if self.fmi_state != LOADED:
            self._fn[p + "FreeInstance"](self._comp)
        self.fmi_state = FREED
        fmu.freeLibrary()
        if self._trace is not None:
            self._trace("freeLibrary", None)

    def _cleanup_dir(self) -> None:
        if getattr(self, "_own_unzipdir", False):
            shutil.rmtree(self.unzipdir, ignore_errors=True)


    # --- Model Exchange ---------------------------------------------------------------

    def _me_settle(self) -> None:
        """Event iteration after initialisation, then continuous-time mode."""
        self._me_t_next = math.inf
        self._me_event_iteration(self._t, "initialisation")

    def _me_event_iteration(self, t: float, kind: str) -> bool:
        """Event mode at time t: iterate until the discrete states settle, take
        the next time event, return to continuous-time mode. Whether the
        continuous states changed."""
        from fmpy.fmi1 import FMICallException

        fmu = self._fmu
        init = kind == "initialisation"
        changed = False
        try:
            if not init:
                fmu.enterEventMode()
                self.fmi_state = EVENT
            update = fmu.updateDiscreteStates if self.fmi3 else fmu.newDiscreteStates
            for _ in range(_ME_EVENT_ITERATIONS):
                need, terminate, _, values_changed, next_defined, next_time = update()
                changed = changed or bool(values_changed)
                if terminate:
                    word = "fmu_init_failed" if init else "fmu_terminated"
                    raise FMUError(f"FMU {self.path.name!r} asked to terminate "
                                   + ("during initialisation" if init else
                                      f"the simulation at t = {t:.6g} s (in event mode)")
                                   + self._last_log(), word)
                if not need:
                    break
            else:
                raise FMUError(f"FMU {self.path.name!r}: the event iteration at t = {t:.6g} s "
                               f"did not settle in {_ME_EVENT_ITERATIONS} updates",
                               "fmu_init_failed" if init else "fmu_error")
            self._me_t_next = float(next_time) if next_defined else math.inf
            fmu.enterContinuousTimeMode()
        except FMICallException as exc:
            if init:
                raise
            self._failed(exc.status, exc.function)
            raise FMUError(f"FMU {self.path.name!r}: {exc.function} returned "
                           f"{_STATUS.get(exc.status, exc.status)} at t = {t:.6g} s (event mode)"
                           f"{self._last_log()}", {2: "fmu_discard", 4: "fmu_fatal"}
                           .get(exc.status, "fmu_error")) from None
        self.fmi_state = CONTINUOUS
        if not init:
            self.me_events.append((t, kind))
        return changed

    def _me_prepare(self) -> None:
        n = int(self.md.numberOfContinuousStates)
        if n < 1:
            raise _fail(f"FMU {self.path.name!r} (Model Exchange) has no continuous states")
        self._nx = n
        self._nz = int(self.md.numberOfEventIndicators or 0)
        self._xs = (c_double * n)()
        self._dx = (c_double * n)()
        p = "fmi3" if self.fmi3 else "fmi2"
        self._f_set_time = self._fn[p + "SetTime"]
        self._f_set_states = self._fn[p + "SetContinuousStates"]
        self._f_get_der = self._fn[p + "GetDerivatives" if not self.fmi3
                                   else "fmi3GetContinuousStateDerivatives"]
        self._f_completed = self._fn[p + "CompletedIntegratorStep"]
        self._enter_event = (ctypes.c_bool if self.fmi3 else c_int)()
        self._terminate = (ctypes.c_bool if self.fmi3 else c_int)()
        st = self._fn[p + "GetContinuousStates"](self._comp, self._xs, n)
        self._check(st, "GetContinuousStates", self._t)
        if self.me_solver == "dopri5":
            from . import me_integrator as mi

            der = "fmi3GetContinuousStateDerivatives" if self.fmi3 else "fmi2GetDerivatives"
            self._me_names = [der if f == "GetDerivatives" else p + f for f in mi.FUNCTIONS]
            dll = self._fmu.dll
            addresses = [ctypes.cast(getattr(dll, name), ctypes.c_void_p).value
                         for name in self._me_names]
            ws = mi.Workspace(addresses, self._comp, n, self._nz, self.me_rtol, self.me_atol,
                              fmi3=self.fmi3)
            ws.y[:] = self._xs[:n]
            self._ws = ws
            self._me_read_indicators()
        elif self._nz:
            raise _fail(f"FMU {self.path.name!r} has {self._nz} event indicator(s), which "
                        "plant.me_solver = \"rk4\" does not locate; use \"dopri5\"")

    def _me_read_indicators(self) -> None:
        if self._nz:
            buf = (c_double * self._nz)()
            self._check(self._fn[("fmi3" if self.fmi3 else "fmi2") + "GetEventIndicators"](
                self._comp, buf, self._nz), "GetEventIndicators", self._t)
            self._ws.z_ref[:] = buf[:]

    def _me_after_event(self) -> None:
        """States and indicators read back after an event (their values may have changed)."""
        n = self._nx
        st = self._fn[("fmi3" if self.fmi3 else "fmi2") + "GetContinuousStates"](
            self._comp, self._xs, n)
        self._check(st, "GetContinuousStates", self._t)
        self._ws.y[:] = self._xs[:n]
        self._me_read_indicators()

    def _me_derivatives(self, t: float, states: list[float]) -> list[float]:
        xs, n, comp = self._xs, self._nx, self._comp
        for i in range(n):
            xs[i] = states[i]
        st = self._f_set_time(comp, t)
        if st:
            self._check(st, "SetTime", t)
        st = self._f_set_states(comp, xs, n)
        if st:
            self._check(st, "SetContinuousStates", t)
        st = self._f_get_der(comp, self._dx, n)
        if st:
            self._check(st, "GetDerivatives", t)
        return self._dx[:n]

    def _me_step(self, t: float, dt: float) -> None:
        if self.me_solver == "dopri5":
            self._me_step_dopri5(t, dt)
        else:
            self._me_step_rk4(t, dt)

    def _me_step_dopri5(self, t: float, dt: float) -> None:
        """From t to t + dt with the compiled DOPRI5 integrator, stopping at every
        time, state and step event for the event iteration."""
        t_end = t + dt
        tol = 1e-12 * max(1.0, abs(t_end))
        status = None
        if self._me_t_next > t_end + tol:
            status = self._ws.run(t, t_end)
            if status == 0:  # no event: the common case
                self.warnings += self._ws.take_warnings()
                return
        self._me_step_events(t, t_end, tol, status)

    def _me_step_events(self, t: float, t_end: float, tol: float, status: int | None) -> None:
        """The step from t to t_end with its events; ``status`` is that of an
        integration from t already made (it stopped before t_end), or None."""
        from . import me_integrator as mi

        ws = self._ws
        t_now, events = t, 0
        while True:
            if status is None:
                t_next = self._me_t_next
                if t_next <= t_now + tol:
                    kind = "time"  # due now
                else:
                    time_event = t_next <= t_end + tol
                    target = t_end if t_next >= t_end - tol else t_next
                    status = ws.run(t_now, target)
                    if status == mi.REACHED:
                        status, t_now = None, target
                        if not time_event:
                            break
                        kind = "time"
            if status is not None:  # stopped before the target
                t_now = ws.time
                self._me_stopped(status, t_now)
                kind = "state" if status == mi.STATE_EVENT else "step"
                status = None
            events += 1
            if events > _ME_EVENTS_PER_STEP:
                raise FMUError(f"FMU {self.path.name!r}: more than {_ME_EVENTS_PER_STEP} events "
                               f"between t = {t:.6g} s and {t_end:.6g} s (chattering)",
                               "fmu_error")
            if kind == "time":
                self._check(self._f_set_time(self._comp, t_now), "SetTime", t_now)
            self._me_event_iteration(t_now, kind)
            self._me_after_event()
            if t_now >= t_end - tol:
                break
        self.warnings += ws.take_warnings()

    def _me_stopped(self, status: int, t: float) -> None:
        """Raise FMUError unless the integrator stopped at a state or step event."""
        from . import me_integrator as mi

        ws = self._ws
        if status == mi.FMI_FAILED:
            fn, st = ws.failed
            name = self._me_names[mi.FUNCTIONS.index(fn)]
            if self._trace is not None:
                self._trace(name, st)
            self._check(st, name, t)
        if status == mi.TERMINATE:
            raise FMUError(f"FMU {self.path.name!r} asked to terminate the simulation at "
                           f"t = {t:.6g} s{self._last_log()}", "fmu_terminated")
        if status not in (mi.STATE_EVENT, mi.STEP_EVENT):
            raise FMUError(f"FMU {self.path.name!r}: the Model Exchange integration stopped at "
                           f"t = {t:.6g} s: {mi.STATUS_NAMES[status]} (plant.me_rtol = "
                           f"{self.me_rtol:g}, plant.me_atol = {self.me_atol:g})", "fmu_error")

    def _me_step_rk4(self, t: float, dt: float) -> None:
        n = self._nx
        y = self._xs[:n]
        h = dt / self.me_substeps
        der = self._me_derivatives
        for s in range(self.me_substeps):
            ts = t + s * h
            k1 = der(ts, y)
            k2 = der(ts + h / 2, [y[i] + h / 2 * k1[i] for i in range(n)])
            k3 = der(ts + h / 2, [y[i] + h / 2 * k2[i] for i in range(n)])
            k4 = der(ts + h, [y[i] + h * k3[i] for i in range(n)])
            y = [y[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(n)]
        xs = self._xs
        for i in range(n):
            xs[i] = y[i]
        self._check(self._f_set_time(self._comp, t + dt), "SetTime", t + dt)
        self._check(self._f_set_states(self._comp, xs, n), "SetContinuousStates", t + dt)
        if self.fmi3:
            st = self._f_completed(self._comp, True, byref(self._enter_event),
                                   byref(self._terminate))
        else:
            st = self._f_completed(self._comp, 1, byref(self._enter_event), byref(self._terminate))
        self._check(st, "CompletedIntegratorStep", t + dt)
        if self._terminate.value:
            raise FMUError(f"FMU {self.path.name!r} asked to terminate the simulation at "
                           f"t = {t + dt:.6g} s{self._last_log()}", "fmu_terminated")
        if self._enter_event.value:
            if self._me_event_iteration(t + dt, "step"):
                st = self._fn[("fmi3" if self.fmi3 else "fmi2") + "GetContinuousStates"](
                    self._comp, self._xs, n)
                self._check(st, "GetContinuousStates", t + dt)
