"""The ``warmup`` sub-command of ``fpt-cosim``: the first-time work of a run, done ahead."""

from __future__ import annotations

import os
import sys

__all__ = ["register", "warm_up_kernels"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "warmup", help="compile the controller's kernels and build the plant FMUs ahead of runs",
        description="Compile every numba kernel of the controller into numba's on-disk cache "
        "(or load it from there), build the built-in plant FMUs (FMI 2.0 and 3.0, cached) and "
        "write the bytecode of the package's modules, so that no later run, sweep or "
        "reproduction compiles or builds anything. After an "
        "install this takes about 30 s on 2 cores; afterwards about a second.")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), metavar="N",
                   help="processes compiling at once (default: up to 2)")
    p.add_argument("--no-fmu", action="store_true",
                   help="do not build the plant FMUs (nor prepare the master's compiled loop, "
                   "which runs them)")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    p.set_defaults(func=cmd_warmup)


def warm_up_kernels(jobs: int = 1):
    """Load or compile every kernel (:func:`fpt_controller.solvers.warmup.warm_up_parallel`)."""
    from fpt_controller.solvers.warmup import warm_up_parallel

    return warm_up_parallel(jobs=max(1, jobs))


def compile_counts() -> tuple[int, int]:
    """``(loaded, compiled)`` kernel signatures of this process, the controller's
    and the master's compiled loop's (:mod:`cosim.compiled_loop`)."""
    from fpt_controller.solvers.warmup import compile_counts as counts

    from .. import compiled_loop

    return counts(compiled_loop)


def warm_up_loop() -> tuple[int, int]:
    """Load or compile the master's compiled loop: a 20 ms run of each solver on
    each built-in plant FMU (they build on first use); ``(loaded, compiled)`` in it."""
    import plant_fmu

    from ..master import run
    from ..scenario import load_scenario

    before = compile_counts()
    for version in plant_fmu.FMI_VERSIONS:
        for solver in ("fpt", "newton"):
            run(load_scenario(None, [f"plant.fmi_version={version}", f"horizon.solver={solver}",
                                     "timing.t_end=0.02", "output.progress=off",
                                     "output.plots=false", "master.loop=compiled"]))
    after = compile_counts()
    return after[0] - before[0], after[1] - before[1]


def _compile_bytecode() -> int:
    """Write the bytecode (``__pycache__/*.pyc``) of the three packages where it is
    missing or stale, so no command compiles them from source (Python reads it
    also where it is told not to write any, PYTHONDONTWRITEBYTECODE); the number
    of modules compiled. A folder that cannot be written is left as it is."""
    import compileall
    import importlib.util
    from pathlib import Path

    count = 0
    for name in ("plant_fmu", "fpt_controller", "cosim"):
        spec = importlib.util.find_spec(name)
        folder = Path(spec.origin).parent if spec and spec.origin else None
        if folder is None:
            continue
        for path in sorted(folder.rglob("*.py")):
            cached = Path(importlib.util.cache_from_source(str(path)))
            if cached.exists() and cached.stat().st_mtime >= path.stat().st_mtime:
                continue
            count += bool(compileall.compile_file(str(path), quiet=2))
    return count


def cmd_warmup(args) -> int:
    from ..errors import UserError

    if args.jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {args.jobs}")
    say = (lambda m: None) if args.quiet else print
    if not args.no_fmu:
        import plant_fmu

        for version in plant_fmu.FMI_VERSIONS:
            try:
                say(f"plant FMU (FMI {version}.0)  {plant_fmu.build(version)}")
            except plant_fmu.BuildError as exc:
                raise UserError(f"cannot build the plant FMU: {exc}") from None
    compiled = _compile_bytecode()
    say(f"bytecode            {compiled} of the package's modules compiled")
    w = warm_up_kernels(args.jobs)
    say(f"controller kernels  {w.loaded} loaded from the cache, {w.compiled} compiled into it, "
        f"{w.seconds:.1f} s")
    if not args.no_fmu:
        import time

        t = time.perf_counter()
        loaded, compiled = warm_up_loop()
        say(f"compiled loop       {loaded} loaded from the cache, {compiled} compiled into it, "
            f"{time.perf_counter() - t:.1f} s")
    sys.stdout.flush()
    return 0
