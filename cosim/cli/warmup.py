"""The ``warmup`` sub-command of ``fpt-cosim``: the first-time work of a run, done ahead."""

from __future__ import annotations

import sys
import time

__all__ = ["register", "build_all"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "warmup", help="build the compiled core and the plant FMUs ahead of runs",
        description="Build the compiled core (the controller's C library and the co-simulation "
        "loop's) and the built-in plant FMUs (FMI 2.0 and 3.0), and write the bytecode of the "
        "package's modules, so that no later run, sweep or reproduction builds anything. Each "
        "is cached by a hash of its sources: a few seconds after an install, well under a "
        "second afterwards. Any run builds what it needs itself otherwise.")
    p.add_argument("--no-fmu", action="store_true", help="do not build the plant FMUs")
    p.add_quiet("print only errors")
    p.set_defaults(func=cmd_warmup)


def build_all(fmus: bool = True):
    """Build (or find in the cache) every library and FMU a run may need: yields
    ``(what, path, seconds)``."""
    import plant_fmu
    from fpt_controller import core

    from .. import core as loop_core

    for what, build in (("controller core", core.library), ("loop core", loop_core.library)):
        t = time.perf_counter()
        lib = build()
        yield what, lib._name, time.perf_counter() - t
    if fmus:
        for version in plant_fmu.FMI_VERSIONS:
            t = time.perf_counter()
            path = plant_fmu.build(version)
            yield f"plant FMU (FMI {version}.0)", str(path), time.perf_counter() - t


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
    import plant_fmu

    from ..errors import UserError

    say = (lambda m: None) if args.quiet else print
    try:
        for what, path, seconds in build_all(not args.no_fmu):
            say(f"{what:<20} {path} ({seconds:.1f} s)")
    except plant_fmu.BuildError as exc:
        raise UserError(f"cannot build the compiled core or the plant FMUs: {exc}") from None
    say(f"{'bytecode':<20} {_compile_bytecode()} of the package's modules compiled")
    sys.stdout.flush()
    return 0
