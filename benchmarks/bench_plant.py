"""Microseconds per communication step of the plant FMU, through FMPy and raw ctypes.

One communication step = set u, doStep 1 ms, get x, v, a. Measured for FMI 2
and FMI 3 along three paths:

* ``fmpy``        FMPy's friendly layer: ``FMU2Slave.setReal`` / ``doStep`` /
                  ``getReal`` (FMU3Slave: ``setFloat64`` ...), Python lists.
* ``fmpy-bound``  the ctypes functions FMPy has already bound for the
                  instance (``fmu._functions[...]``), called with preallocated
                  arrays: the fastest way to drive an FMPy-loaded FMU.
* ``fmpy-dll``    untyped function objects taken from the library FMPy
                  loaded (``fmu.dll["fmi2DoStep"]``), arguments as in ``raw``:
                  FMPy loads and instantiates, the loop bypasses ctypes'
                  argument conversion. What a fast master should do.
* ``raw-typed``   our own ctypes binding of the same library with argtypes
                  declared (what FMPy's binding does), preallocated arrays.
* ``raw``         our own ctypes function objects without argtypes, every
                  argument a preallocated ctypes object (the time is updated
                  in place): the floor for a Python master.

A second table measures ``cosim.plants.FMUPlant`` itself (``set_input`` +
``step``, the master's calls; FMI 2 and 3) on the same FMU along its three
ways of advancing: Co-Simulation (``cs``), Model Exchange with the compiled
DOPRI5 integrator (``me-dopri5``, default tolerances) and Model Exchange with
the fixed-step RK4 in Python (``me-rk4``, 10 steps per 1 ms), with the ratio
to ``cs``.

Each path runs ``--steps`` steps per repeat (reset + initialise between
repeats, outside the timing); the median over ``--repeats`` is reported, with
its ratio to the raw path. Usage::

    python benchmarks/bench_plant.py [--steps 5000] [--repeats 15] [--fmi 2 3]
"""

from __future__ import annotations

import argparse
import ctypes as C
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.fmi3 import FMU3Slave  # noqa: E402

import plant_fmu  # noqa: E402

DT = 1e-3


class Plant:
    """One FMPy-loaded instance, with reset + initialise for each repeat."""

    def __init__(self, version: int) -> None:
        path = plant_fmu.build(version)
        self.version = version
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        cls = FMU2Slave if version == 2 else FMU3Slave
        self.fmu = cls(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="bench",
        )
        self.fmu.instantiate()
        self.initialised = False

    def restart(self) -> None:
        if self.initialised:
            self.fmu.reset()
        if self.version == 2:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        self.initialised = True

    def library_path(self) -> str:
        import fmpy

        platform = fmpy.platform if self.version == 2 else fmpy.platform_tuple
        return str(Path(self.dir) / "binaries" / platform / (self.md.coSimulation.modelIdentifier + ".so"))

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def loop_fmpy(p: Plant, n: int) -> float:
    fmu, vr_u, vr_out = p.fmu, [p.vr["u"]], [p.vr["x"], p.vr["v"], p.vr["a"]]
    set_, get = (fmu.setReal, fmu.getReal) if p.version == 2 else (fmu.setFloat64, fmu.getFloat64)
    do_step = fmu.doStep
    t = 0.0
    start = time.perf_counter()
    for _ in range(n):
        set_(vr_u, [300.0])
        do_step(t, DT)
        t += DT
        x, v, a = get(vr_out)
    return time.perf_counter() - start


def _buffers(p: Plant):
    vr_u = (C.c_uint32 * 1)(p.vr["u"])
    u = (C.c_double * 1)(300.0)
    vr_out = (C.c_uint32 * 3)(p.vr["x"], p.vr["v"], p.vr["a"])
    out = (C.c_double * 3)()
    return vr_u, u, vr_out, out


def loop_fmpy_bound(p: Plant, n: int) -> float:
    f, c = p.fmu._functions, p.fmu.component
    vr_u, u, vr_out, out = _buffers(p)
    t = 0.0
    if p.version == 2:
        set_real, do_step, get_real = f["fmi2SetReal"], f["fmi2DoStep"], f["fmi2GetReal"]
        start = time.perf_counter()
        for _ in range(n):
            set_real(c, vr_u, 1, u)
            do_step(c, t, DT, 1)
            t += DT
            get_real(c, vr_out, 3, out)
        return time.perf_counter() - start
    set_f, do_step, get_f = f["fmi3SetFloat64"], f["fmi3DoStep"], f["fmi3GetFloat64"]
    ev, term, early, last = C.c_bool(), C.c_bool(), C.c_bool(), C.c_double()
    pev, pterm, pearly, plast = C.byref(ev), C.byref(term), C.byref(early), C.byref(last)
    start = time.perf_counter()
    for _ in range(n):
        set_f(c, vr_u, 1, u, 1)
        do_step(c, t, DT, True, pev, pterm, pearly, plast)
        t += DT
        get_f(c, vr_out, 3, out, 3)
    return time.perf_counter() - start


class RawBinding:
    """Our own ctypes function objects for the same library and instance."""

    def __init__(self, p: Plant, typed: bool, lib: C.CDLL | None = None) -> None:
        lib = lib if lib is not None else C.CDLL(p.library_path())  # same file: same library
        pre = f"fmi{p.version}"
        vp, dp, up, sz = C.c_void_p, C.POINTER(C.c_double), C.POINTER(C.c_uint32), C.c_size_t
        bp = C.POINTER(C.c_bool)

        def bind(name, *argtypes):
            fn = lib[pre + name]  # indexing makes a fresh function object, not FMPy's
            fn.restype = C.c_int
            if typed:
                fn.argtypes = argtypes
            return fn

        if p.version == 2:
            self.set = bind("SetReal", vp, up, sz, dp)
            self.step = bind("DoStep", vp, C.c_double, C.c_double, C.c_int)
            self.get = bind("GetReal", vp, up, sz, dp)
        else:
            self.set = bind("SetFloat64", vp, up, sz, dp, sz)
            self.step = bind("DoStep", vp, C.c_double, C.c_double, C.c_bool, bp, bp, bp, dp)
            self.get = bind("GetFloat64", vp, up, sz, dp, sz)
        self.lib = lib


def loop_raw_typed(p: Plant, n: int, raw: RawBinding) -> float:
    c = C.c_void_p(p.fmu.component)
    vr_u, u, vr_out, out = _buffers(p)
    set_, step, get = raw.set, raw.step, raw.get
    t = 0.0
    if p.version == 2:
        start = time.perf_counter()
        for _ in range(n):
            set_(c, vr_u, 1, u)
            step(c, t, DT, 1)
            t += DT
            get(c, vr_out, 3, out)
        return time.perf_counter() - start
    ev, term, early, last = C.c_bool(), C.c_bool(), C.c_bool(), C.c_double()
    pev, pterm, pearly, plast = C.byref(ev), C.byref(term), C.byref(early), C.byref(last)
    start = time.perf_counter()
    for _ in range(n):
        set_(c, vr_u, 1, u, 1)
        step(c, t, DT, True, pev, pterm, pearly, plast)
        t += DT
        get(c, vr_out, 3, out, 3)
    return time.perf_counter() - start


def loop_raw(p: Plant, n: int, raw: RawBinding) -> float:
    c = C.c_void_p(p.fmu.component)
    vr_u, u, vr_out, out = _buffers(p)
    set_, step, get = raw.set, raw.step, raw.get
    one, three = C.c_size_t(1), C.c_size_t(3)
    t, h = C.c_double(0.0), C.c_double(DT)
    tt = 0.0
    if p.version == 2:
        yes = C.c_int(1)
        start = time.perf_counter()
        for _ in range(n):
            set_(c, vr_u, one, u)
            t.value = tt
            step(c, t, h, yes)
            tt += DT
            get(c, vr_out, three, out)
        return time.perf_counter() - start
    yes = C.c_bool(True)
    ev, term, early, last = C.c_bool(), C.c_bool(), C.c_bool(), C.c_double()
    pev, pterm, pearly, plast = C.byref(ev), C.byref(term), C.byref(early), C.byref(last)
    start = time.perf_counter()
    for _ in range(n):
        set_(c, vr_u, one, u, one)
        t.value = tt
        step(c, t, h, yes, pev, pterm, pearly, plast)
        tt += DT
        get(c, vr_out, three, out, three)
    return time.perf_counter() - start


def measure(version: int, steps: int, repeats: int) -> dict[str, float]:
    p = Plant(version)
    typed, untyped = RawBinding(p, typed=True), RawBinding(p, typed=False)
    via_fmpy = RawBinding(p, typed=False, lib=p.fmu.dll)
    loops = {
        "fmpy": lambda: loop_fmpy(p, steps),
        "fmpy-bound": lambda: loop_fmpy_bound(p, steps),
        "fmpy-dll": lambda: loop_raw(p, steps, via_fmpy),
        "raw-typed": lambda: loop_raw_typed(p, steps, typed),
        "raw": lambda: loop_raw(p, steps, untyped),
    }
    samples: dict[str, list[float]] = {k: [] for k in loops}
    for _ in range(repeats):
        for name, loop in loops.items():  # interleaved, so drift hits all paths alike
            p.restart()
            samples[name].append(loop() / steps * 1e6)
    p.close()
    return {k: statistics.median(v) for k, v in samples.items()}


PLANT_PATHS = {"cs": {"interface": "cs"},
               "me-dopri5": {"interface": "me", "me_solver": "dopri5"},
               "me-rk4": {"interface": "me", "me_solver": "rk4"}}


def measure_plant(version: int, steps: int, repeats: int) -> dict[str, float]:
    """us per FMUPlant step (set_input + step) along PLANT_PATHS, interleaved."""
    from cosim.plants import FMUPlant

    path = plant_fmu.build(version)
    plants = {name: FMUPlant(path, **kw) for name, kw in PLANT_PATHS.items()}
    samples: dict[str, list[float]] = {k: [] for k in plants}
    try:
        for name, p in plants.items():  # outside the timing: the first step builds or loads
            # the Model Exchange integrator
            p.reset(0.0)
            p.set_input(300.0)
            p.step(0.0, DT)
        for _ in range(repeats):
            for name, p in plants.items():
                p.reset(0.0)
                set_input, step = p.set_input, p.step
                start = time.perf_counter()
                for k in range(steps):
                    set_input(300.0)
                    step(k * DT, DT)
                samples[name].append((time.perf_counter() - start) / steps * 1e6)
    finally:
        for p in plants.values():
            p.close()
    return {k: statistics.median(v) for k, v in samples.items()}


def rows(quick: bool = False) -> list:
    """The figures of ``python -m benchmarks``: FMUPlant's Model Exchange step (the
    event-locating integrator) against its Co-Simulation step, same process."""
    from _table import Row

    steps, repeats = (2000, 5) if quick else (5000, 15)
    out = []
    for version in (2, 3):
        medians = measure_plant(version, steps, repeats)
        out.append(Row(f"FMI {version} Model Exchange step (dopri5)", medians["me-dopri5"],
                       "us", target=2.0, baseline=medians["cs"],
                       baseline_name="Co-Simulation step"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000, help="steps per repeat (default 5000 = 5 s)")
    parser.add_argument("--repeats", type=int, default=15, help="repeats per path (default 15)")
    parser.add_argument("--fmi", type=int, nargs="+", choices=(2, 3), default=[2, 3])
    args = parser.parse_args(argv)
    print(f"plant FMU, one step = set u + doStep {DT * 1e3:g} ms + get x,v,a; "
          f"median of {args.repeats} x {args.steps} steps")
    print(f"{'FMI':>3}  {'path':<11} {'us/step':>8}  {'x raw':>6}")
    for version in args.fmi:
        medians = measure(version, args.steps, args.repeats)
        for name, us in medians.items():
            print(f"{version:>3}  {name:<11} {us:8.2f}  {us / medians['raw']:6.2f}")
    print(f"\nFMUPlant, one step = set_input + step {DT * 1e3:g} ms; "
          f"median of {args.repeats} x {args.steps} steps")
    print(f"{'FMI':>3}  {'path':<11} {'us/step':>8}  {'x cs':>6}")
    for version in args.fmi:
        medians = measure_plant(version, args.steps, args.repeats)
        for name, us in medians.items():
            print(f"{version:>3}  {name:<11} {us:8.2f}  {us / medians['cs']:6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
