"""Compile a model folder into an FMI 2.0 or 3.0 ``.fmu``, cached by content.

The ``.fmu`` holds ``modelDescription.xml``, the binary for this platform and
the complete sources (glue, model, generated header and, for FMI 3.0,
``sources/buildDescription.xml``), so ``fmpy compile`` or any other importer
can rebuild it elsewhere. The FMI headers are the importer's: the standard
leaves them out of ``sources/``, and this build takes them from FMPy.

Builds are cached: the file name carries a hash of everything that goes into
the binary (glue and model sources, the variable table and its parameter-sets
file, the generator code, the compiler and its flags, the FMI version). A second build with nothing
changed finds the file and returns it without compiling.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import zipfile
from functools import lru_cache
from pathlib import Path
from typing import Mapping

from . import modeltable
from .modeltable import ModelTable, TableError, load_table

__all__ = ["BuildError", "build", "build_model", "build_library", "default_cache_dir", "VANDERPOL_DIR",
           "FMI_VERSIONS"]

PACKAGE_DIR = Path(__file__).resolve().parent
GLUE_DIR = PACKAGE_DIR / "sources"
#: The files of ``GLUE_DIR`` each FMI version's FMU is built from and carries in
#: ``sources/``: the glue's C files (compiled, in this order, before the model's) and
#: its headers.
GLUE_FILES = {version: (*sources, *modeltable.GLUE_HEADERS)
              for version, sources in modeltable.GLUE_SOURCES.items()}
VANDERPOL_DIR = PACKAGE_DIR / "models" / "vanderpol"
#: The FMI versions the build step writes.
FMI_VERSIONS = (2, 3)

CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-fvisibility=hidden", "-Wall",
          "-Wextra")
#: The flags of a plain shared library (:func:`build_library`): the FMUs' flags, its functions
#: visible, and -O3, which vectorises loops without reassociating floating-point sums (no
#: -ffast-math), so results stay those of the FMUs' -O2 bit for bit (measured: the core's
#: fpt solve 7 % faster, identical iterates).
LIBRARY_CFLAGS = tuple("-O3" if f == "-O2" else f for f in CFLAGS if f != "-fvisibility=hidden")

_INSTALL_HINT = (
    "Install one and retry: on Debian/Ubuntu `apt-get install gcc`, on Fedora "
    "`dnf install gcc`, on macOS `xcode-select --install`; or point the CC "
    "environment variable at your compiler."
)


#: The files this process compiled (FMUs and libraries, by name), in order: a build found
#: in the cache adds nothing.
COMPILED: list[str] = []


class BuildError(RuntimeError):
    """The FMU could not be built (no compiler, a compile error, a bad table)."""


def default_cache_dir() -> Path:
    """``$FPT_COSIM_CACHE`` if set, else ``~/.cache/fpt-cosim``."""
    env = os.environ.get("FPT_COSIM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "fpt-cosim"


def build(fmi_version: int = 2, out_dir: str | Path | None = None, *, force: bool = False) -> Path:
    """Build the van der Pol plant FMU and return the path of the ``.fmu``.

    Parameters
    ----------
    fmi_version : 2 or 3
    out_dir : folder for the ``.fmu`` (default :func:`default_cache_dir`).
    force : rebuild even if an up-to-date ``.fmu`` is cached.
    """
    return build_model(VANDERPOL_DIR, fmi_version, out_dir, force=force)


def build_model(
    model_dir: str | Path,
    fmi_version: int = 2,
    out_dir: str | Path | None = None,
    *,
    force: bool = False,
) -> Path:
    """Build any model folder (``variables.toml`` + C sources) into a ``.fmu``.

    The result is ``<out_dir>/<model>-fmi<version>-<hash>.fmu``; an existing
    file with the same hash is returned as is unless ``force``.
    """
    if fmi_version not in FMI_VERSIONS:
        raise BuildError(f"fmi_version must be one of {FMI_VERSIONS}, not {fmi_version!r}")
    model_dir = Path(model_dir)
    try:
        table = load_table(model_dir)
    except TableError as exc:
        raise BuildError(str(exc)) from None
    compiler = find_compiler()
    headers = fmi_header_dir()
    key = cache_key(table, fmi_version, compiler, headers)
    out_dir = Path(out_dir) if out_dir is not None else default_cache_dir()
    target = out_dir / f"{table.name}-fmi{fmi_version}-{key[:16]}.fmu"
    if target.is_file() and not force:
        return target
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f".{table.name}-build-", dir=out_dir) as tmp:
            tree = Path(tmp) / "fmu"
            _write_tree(table, fmi_version, tree, token=table.token(salt=key))
            _compile(compiler, headers, table, fmi_version, tree)
            partial = Path(tmp) / "out.fmu"
            _zip_tree(tree, partial)
            os.replace(partial, target)  # atomic: concurrent builds never see half a file
            COMPILED.append(target.name)
    except OSError as exc:
        raise BuildError(f"cannot write the FMU to {out_dir}: {exc}") from None
    return target


def build_library(name: str, sources, out_dir: str | Path | None = None, *,
                  headers: Mapping[str, str] | None = None, include_dirs=(),
                  force: bool = False) -> Path:
    """Compile C ``sources`` into a plain shared library ``<out_dir>/<name>-<hash><suffix>``
    with the compiler and flags of the FMUs, cached by content like :func:`build_model`;
    no FMI is involved (a library for ctypes, so its functions stay visible: no
    ``-fvisibility=hidden``).

    ``headers`` maps file names to the text of generated headers (a layout table's,
    :meth:`plant_fmu.layout.Layout.header`), written into the build; they, the folders
    of the sources and ``include_dirs`` are on the include path, and every header
    there is part of the hash."""
    sources = [Path(src).resolve() for src in sources]
    folders = sorted({src.parent for src in sources} | {Path(d).resolve() for d in include_dirs})
    headers = dict(headers or {})
    flags = list(LIBRARY_CFLAGS)
    compiler = find_compiler()
    h = hashlib.sha256()
    for part in (" ".join(compiler), _compiler_identity(compiler), " ".join(flags)):
        h.update(part.encode() + b"\0")
    for path in [*sources, *sorted({hdr for folder in folders for hdr in folder.glob("*.h")})]:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    for hname, text in sorted(headers.items()):
        h.update(hname.encode() + b"\0" + text.encode() + b"\0")
    out_dir = Path(out_dir) if out_dir is not None else default_cache_dir()
    target = out_dir / f"{name}-{h.hexdigest()[:16]}{_shared_lib_suffix()}"
    if target.is_file() and not force:
        return target
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f".{name}-build-", dir=out_dir) as tmp:
            for hname, text in headers.items():
                (Path(tmp) / hname).write_text(text, encoding="utf-8")
            includes = [arg for folder in [Path(tmp), *folders] for arg in ("-I", str(folder))]
            lib = Path(tmp) / target.name
            cmd = [*compiler, *flags, *includes, *map(str, sources), "-o", str(lib), "-lm"]
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
            except OSError as exc:
                raise BuildError(f"the C compiler {compiler[0]!r} cannot be run ({exc}). "
                                 f"{_INSTALL_HINT}") from None
            if proc.returncode != 0 or not lib.is_file():
                raise BuildError(f"compiling {name} failed:\n{shlex.join(cmd)}\n"
                                 f"{(proc.stderr or proc.stdout).strip()}")
            os.replace(lib, target)
            COMPILED.append(target.name)
    except OSError as exc:
        raise BuildError(f"cannot write the library to {out_dir}: {exc}") from None
    return target


# --------------------------------------------------------------------------


@lru_cache(maxsize=None)
def _compiler_identity(compiler: tuple[str, ...]) -> str:
    try:
        proc = subprocess.run([*compiler, "--version"], capture_output=True, text=True, timeout=30)
    except OSError as exc:
        raise BuildError(f"the C compiler {compiler[0]!r} cannot be run ({exc}). {_INSTALL_HINT}") from None
    first = (proc.stdout or proc.stderr).strip().splitlines()
    return first[0] if first else compiler[0]


def find_compiler() -> tuple[str, ...]:
    """The C compiler command: ``$CC``, else the first of cc, gcc, clang on PATH."""
    env = os.environ.get("CC", "").strip()
    candidates = [shlex.split(env)] if env else [["cc"], ["gcc"], ["clang"]]
    for cmd in candidates:
        exe = shutil.which(cmd[0])
        if exe:
            return (exe, *cmd[1:])
    looked = f"$CC={env!r}" if env else "cc, gcc, clang"
    raise BuildError(f"No C compiler found (looked for {looked}); plant_fmu needs one to build FMUs. {_INSTALL_HINT}")


def fmi_header_dir() -> Path:
    """The folder with the FMI 2.0 and 3.0 headers (shipped with FMPy)."""
    try:
        import fmpy
    except ImportError:  # pragma: no cover - fmpy is a dependency
        raise BuildError("FMPy is not installed; it provides the FMI headers: pip install fmpy") from None
    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file() or not (path / "fmi3Functions.h").is_file():
        raise BuildError(f"FMI headers not found in {path}; reinstall FMPy (pip install --force-reinstall fmpy)")
    return path


def _platform_dir(fmi_version: int) -> str:
    import fmpy

    return fmpy.platform if fmi_version == 2 else fmpy.platform_tuple


def _shared_lib_suffix() -> str:
    if sys.platform == "win32":
        return ".dll"
    if sys.platform == "darwin":
        return ".dylib"
    return ".so"


def _model_files(table: ModelTable) -> list[Path]:
    """Every file of the model folder that goes into the build."""
    files = {table.model_dir / modeltable.TABLE_FILE}
    if table.parameter_sets_file is not None:
        files.add(table.parameter_sets_file)
    files.update(_c_files(table))
    return sorted(files)


def _c_files(table: ModelTable) -> set[Path]:
    """The model's C sources and headers (copied into the FMU's ``sources/``)."""
    return {table.model_dir / s for s in table.sources} | set(table.model_dir.glob("*.h"))


def cache_key(table: ModelTable, fmi_version: int, compiler: tuple[str, ...], headers: Path) -> str:
    """Hash of everything the built ``.fmu`` depends on."""
    h = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        h.update(label.encode() + b"\0" + len(data).to_bytes(8, "little") + data)

    add("fmi", str(fmi_version).encode())
    add("compiler", " ".join(compiler).encode())
    add("compiler-version", _compiler_identity(compiler).encode())
    add("cflags", " ".join(CFLAGS).encode())
    add("platform", _platform_dir(fmi_version).encode())
    for name in GLUE_FILES[fmi_version]:
        add(f"glue/{name}", (GLUE_DIR / name).read_bytes())
    for path in _model_files(table):
        add(f"model/{path.name}", path.read_bytes())
    for gen in (Path(modeltable.__file__), Path(__file__)):
        add(f"generator/{gen.name}", gen.read_bytes())
    header = "fmi2Functions.h" if fmi_version == 2 else "fmi3Functions.h"
    add("headers", (headers / header).read_bytes())
    return h.hexdigest()


def _write_tree(table: ModelTable, fmi_version: int, tree: Path, token: str) -> None:
    src = tree / "sources"
    src.mkdir(parents=True)
    (tree / "modelDescription.xml").write_text(
        modeltable.model_description_xml(table, fmi_version, token), encoding="utf-8"
    )
    (src / modeltable.VARIABLES_HEADER).write_text(
        modeltable.variables_header(table, fmi_version, token), encoding="utf-8"
    )
    if fmi_version == 3:
        (src / "buildDescription.xml").write_text(modeltable.build_description_xml(table), encoding="utf-8")
    for name in GLUE_FILES[fmi_version]:
        shutil.copyfile(GLUE_DIR / name, src / name)
    for path in sorted(_c_files(table)):
        shutil.copyfile(path, src / path.name)


def _compile(compiler: tuple[str, ...], headers: Path, table: ModelTable, fmi_version: int, tree: Path) -> None:
    """Run the C compiler on the sources in ``tree``; raise BuildError on failure."""
    src = tree / "sources"
    bindir = tree / "binaries" / _platform_dir(fmi_version)
    bindir.mkdir(parents=True)
    lib = bindir / (table.name + _shared_lib_suffix())
    sources = [str(src / name) for name in modeltable.c_sources(table, fmi_version)]
    cmd = [*compiler, *CFLAGS, "-I", str(src), "-I", str(headers), *sources, "-o", str(lib), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except OSError as exc:
        raise BuildError(f"the C compiler {compiler[0]!r} cannot be run ({exc}). {_INSTALL_HINT}") from None
    if proc.returncode != 0 or not lib.is_file():
        raise BuildError(
            f"compiling {table.name} (FMI {fmi_version}) failed:\n{shlex.join(cmd)}\n"
            f"{(proc.stderr or proc.stdout).strip()}"
        )


def _zip_tree(tree: Path, target: Path) -> None:
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(tree.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(tree).as_posix())
