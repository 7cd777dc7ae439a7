"""Errors the command line reports as one clear message instead of a traceback:
user errors, interruptions by a signal, and the checks that refuse bad input
files, output paths and sizes before anything is read, written or allocated.

Signals
-------
:class:`Interruptions` makes SIGINT and SIGTERM stop a command the same way,
wherever it is: the first signal raises :class:`Interrupted` (a
``KeyboardInterrupt``), except inside a phase that defers it (a run folder's
final write), which then ends normally and leaves the signal noted. Every
signal is recorded with the phase it arrived in, so that a second one is
reported as what it interrupted. For the tests of every phase, the environment
variable :data:`SIGNAL_AT` (``SIGNAME@POINT[,SIGNAME@POINT...]``) makes the
process send itself a signal the first time it reaches a named point
(:func:`checkpoint`); a command declares its points, and the command line
refuses a point the command does not have (:func:`signal_points`).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import stat
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

__all__ = ["UserError", "Interrupted", "Interruptions", "interruptions", "held", "sigterm_interrupts",
           "SIGNAL_AT", "checkpoint", "signal_points", "how", "input_file", "read_text",
           "toml_loads", "read_toml", "output_file", "output_folder", "available_memory",
           "check_memory", "MAX_TEXT_BYTES", "format_bytes", "named"]


class UserError(Exception):
    """A problem with the user's input (files, names, settings) or with a model
    the user supplied; the CLI prints its message and exits non-zero."""

    exit_code = 2


class Interrupted(KeyboardInterrupt):
    """A signal that stops the work as Ctrl-C does: ``signum`` is its number,
    ``name`` its name, ``phase`` what it interrupted and ``again`` whether an
    earlier signal had arrived. The command line exits with 128 + ``signum``."""

    def __init__(self, signum: int, name: str = "", phase: str = "", again: bool = False):
        name = name or signal.Signals(signum).name
        super().__init__(name)
        self.signum, self.name, self.phase, self.again = signum, name, phase, again


def how(exc: BaseException | int) -> str:
    """How a signal (or the exception it raised) is named in messages: "Ctrl-C"
    for SIGINT or a plain KeyboardInterrupt, the signal's name otherwise."""
    signum = exc if isinstance(exc, int) else getattr(exc, "signum", signal.SIGINT)
    return "Ctrl-C" if signum in (0, signal.SIGINT) else signal.Signals(signum).name


# ------------------------------------------------------------------ signals
#: Environment variable naming the signals a process sends itself at named
#: points (``SIGNAME@POINT``, several separated by commas); for the tests.
SIGNAL_AT = "FPT_COSIM_SIGNAL_AT"
#: The signals that interrupt a command.
SIGNALS = (signal.SIGINT, signal.SIGTERM)

_fired: set[str] = set()
_active: list["Interruptions"] = []


def _signal_specs() -> list[tuple[signal.Signals, str]]:
    """The (signal, point) pairs :data:`SIGNAL_AT` names ([] when unset); a
    UserError when one names no signal."""
    out = []
    for spec in filter(None, (s.strip() for s in os.environ.get(SIGNAL_AT, "").split(","))):
        name, _, point = spec.partition("@")
        try:
            out.append((signal.Signals[name], point))
        except KeyError:
            raise UserError(f"{SIGNAL_AT}={spec!r}: {name!r} is not a signal (SIGINT, "
                            "SIGTERM, ...)") from None
    return out


def signal_points(points: Sequence[str]) -> None:
    """A UserError when :data:`SIGNAL_AT` names a point that is not among
    ``points`` (the points of the command that runs), or no signal: a misspelt
    test hook would never fire."""
    for _, point in _signal_specs():
        if point not in points:
            raise UserError(f"{SIGNAL_AT}: no point {point!r}; the points are "
                            + ", ".join(points))


def checkpoint(point: str) -> None:
    """A named point of a command: the process sends itself the signal that
    :data:`SIGNAL_AT` names for it, the first time it gets here."""
    if not os.environ.get(SIGNAL_AT):
        return
    for signum, at in _signal_specs():
        key = f"{signum.name}@{at}"
        if at == point and key not in _fired:
            _fired.add(key)
            signal.raise_signal(signum)
            return


class Interruptions:
    """SIGINT and SIGTERM while a command runs (installed in the main thread by
    :meth:`installed`; one at a time per process, :func:`interruptions` gives
    it).

    The first signal raises :class:`Interrupted` where the work is, unless a
    phase entered with ``defer=True`` runs: then it is only noted, and that
    phase ends normally (the caller reads :attr:`first`). Any later signal
    raises, marked ``again``, except inside :meth:`stopping`, the block that
    cleans up after an interruption, where it is only noted. :attr:`received`
    keeps every signal with the phase it arrived in."""

    def __init__(self):
        self.phase = "start"
        """What the command is doing (set by :meth:`entered`)."""
        self.received: list[tuple[int, str]] = []
        """Every signal received: (number, the phase it arrived in)."""
        self._defer = 0
        self._stopping = 0
        self._held = 0
        self._pending: Interrupted | None = None

    @property
    def first(self) -> int:
        """The number of the first signal received (0: none)."""
        return self.received[0][0] if self.received else 0

    def _handler(self, signum, frame) -> None:
        self.received.append((signum, self.phase))
        if self._stopping or (self._defer and len(self.received) == 1):
            return
        exc = Interrupted(signum, phase=self.phase, again=len(self.received) > 1)
        if self._held:
            self._pending = self._pending or exc
            return
        raise exc

    @contextlib.contextmanager
    def held(self) -> Iterator["Interruptions"]:
        """The block runs whole: a signal that would interrupt it is raised
        when it ends (for a few lines that must not be cut in two, such as rows
        written and counted)."""
        self._held += 1
        try:
            yield self
        finally:
            self._held -= 1
            if not self._held and self._pending is not None:
                exc, self._pending = self._pending, None
                raise exc

    @contextlib.contextmanager
    def entered(self, phase: str, *, defer: bool = False) -> Iterator["Interruptions"]:
        """The block is the phase ``phase`` (its name in messages and the point
        ``phase`` of :data:`SIGNAL_AT`, reached on entry); with ``defer``, a
        first signal inside it is noted, not raised."""
        previous, self.phase = self.phase, phase
        self._defer += bool(defer)
        try:
            checkpoint(phase)
            yield self
        finally:
            self._defer -= bool(defer)
            self.phase = previous

    @contextlib.contextmanager
    def stopping(self) -> Iterator["Interruptions"]:
        """The block cleans up after an interruption: signals are noted, not raised."""
        self._stopping += 1
        try:
            yield self
        finally:
            self._stopping -= 1

    def later(self) -> list[tuple[int, str]]:
        """The signals after the first, with the phase each arrived in."""
        return self.received[1:]

    @contextlib.contextmanager
    def installed(self) -> Iterator["Interruptions"]:
        """The handlers in place for the block, the previous ones restored after.
        Where another :class:`Interruptions` is installed already, or outside
        the main thread, nothing is installed and that one (or this one, inert)
        is given."""
        if _active:
            yield _active[-1]
            return
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {s: signal.signal(s, self._handler) for s in SIGNALS}
        _active.append(self)
        try:
            yield self
        finally:
            _active.remove(self)
            for s, handler in previous.items():
                signal.signal(s, handler)


def interruptions() -> Interruptions | None:
    """The :class:`Interruptions` installed in this process (None: none)."""
    return _active[-1] if _active else None


def held():
    """:meth:`Interruptions.held` of the installed interruptions (where none is
    installed, a block that does nothing about signals)."""
    ints = interruptions()
    return ints.held() if ints is not None else contextlib.nullcontext()


@contextlib.contextmanager
def sigterm_interrupts():
    """Inside the block SIGTERM raises :class:`Interrupted` as SIGINT does (an
    :class:`Interruptions` installed for it, or the one already installed)."""
    with Interruptions().installed() as ints:
        yield ints


# ------------------------------------------------------------------ input files
#: The largest text file read as a scenario, sweep or model file (bytes).
MAX_TEXT_BYTES = 64 << 20


def format_bytes(n: float) -> str:
    """``n`` bytes as a short number with its unit (``1.5 GB``)."""
    for unit in ("bytes", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.3g} {unit}" if unit != "bytes" else f"{int(n)} bytes"
        n /= 1000.0
    return f"{n:.3g} TB"


def named(path: str | Path, what: str, thing: str = "file") -> Path:
    """``path`` as a Path, or a UserError for an empty name or one no system
    takes (a NUL character)."""
    if not str(path).strip():
        raise UserError(f"{what}: the {thing} name is empty: name the {thing}")
    if "\x00" in str(path):
        raise UserError(f"{what}: the {thing} name {str(path)!r} holds a NUL character")
    return Path(path)


def input_file(path: str | Path, what: str, limit: int | None = None) -> Path:
    """``path`` as a file to read, or a UserError naming ``what`` when it is
    empty, missing, a folder, not a regular file (a device such as
    ``/dev/zero``, a pipe: it would never end, or never be a file) or larger
    than ``limit`` bytes."""
    p = named(path, what)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise UserError(f"{what} {str(p)!r} does not exist") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"cannot read {what} {str(p)!r}: "
                        f"{getattr(exc, 'strerror', None) or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise UserError(f"{what} {str(p)!r} is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise UserError(f"{what} {str(p)!r} is not a regular file (a device or a pipe)")
    if limit is not None and st.st_size > limit:
        raise UserError(f"{what} {str(p)!r} is larger than {format_bytes(limit)}: not a "
                        "file of settings")
    return p


def read_text(path: str | Path, what: str, limit: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of the file ``path`` (:func:`input_file`), at most ``limit``
    bytes; a UserError naming ``what`` for anything else."""
    p = input_file(path, what, limit)
    try:
        with open(p, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise UserError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise UserError(f"{what} {str(p)!r} is larger than {format_bytes(limit)}: not a "
                        "file of settings")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{what} {str(p)!r} is not UTF-8 text (byte {exc.start}: "
                        f"{exc.reason})") from None


def toml_loads(text: str, what: str) -> dict[str, Any]:
    """``text`` parsed as TOML, or a UserError naming ``what`` (invalid TOML,
    or nested too deeply to parse)."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{what} is not valid TOML: {exc}") from None
    except RecursionError:
        raise UserError(f"{what} nests arrays or tables too deeply to read") from None


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The TOML file ``path`` (:func:`read_text`, :func:`toml_loads`)."""
    return toml_loads(read_text(path, what), f"{what} {str(path)!r}")


# ------------------------------------------------------------------ output paths
def _writable_folder(folder: Path, where: str) -> None:
    """A UserError unless ``folder`` is an existing folder one can create files in."""
    if not folder.exists():
        raise UserError(f"{where}: the folder {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise UserError(f"{where}: {str(folder)!r} is not a folder")
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise UserError(f"{where}: {exc.strerror or exc}") from None


def output_file(path: str | Path, what: str, *, force: bool = False,
                parents: bool = False) -> Path:
    """``path`` as a file to write, checked before anything is made: not empty,
    not a folder, in a folder one can write to (with ``parents``, the first
    existing folder above it), and, unless ``force``, not an existing file
    (a UserError saying ``--force`` replaces it). Nothing is created."""
    p = named(path, what)
    where = f"cannot write {what} {str(p)!r}"
    try:
        return _output_file(p, what, where, force, parents)
    except (OSError, ValueError) as exc:
        raise UserError(f"{where}: {getattr(exc, 'strerror', None) or exc}") from None


def _output_file(p: Path, what: str, where: str, force: bool, parents: bool) -> Path:
    if p.is_dir():
        raise UserError(f"{where}: it is a folder")
    if p.exists() or p.is_symlink():
        if not force:
            raise UserError(f"{what} {str(p)!r} exists; pass --force to replace it")
        if not os.access(p, os.W_OK) and not os.access(p.parent, os.W_OK):
            raise UserError(f"{where}: permission denied")
    folder = p.absolute().parent
    if parents:
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
    _writable_folder(folder, where)
    return p


def output_folder(path: str | Path, what: str) -> Path:
    """``path`` as a folder to write into, checked before anything is made: not
    empty, not a file, and either an existing folder one can write to or a new
    one whose nearest existing parent folder one can write to. Nothing is
    created."""
    p = named(path, what, "folder")
    where = f"cannot write {what} {str(p)!r}"
    try:
        return _output_folder(p, where)
    except (OSError, ValueError) as exc:
        raise UserError(f"{where}: {getattr(exc, 'strerror', None) or exc}") from None


def _output_folder(p: Path, where: str) -> Path:
    if p.exists() and not p.is_dir():
        raise UserError(f"{where}: it is a file, not a folder")
    folder = p.absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    _writable_folder(folder, where)
    return p


# ------------------------------------------------------------------ memory
def available_memory() -> int | None:
    """Bytes of memory this process can still take: MemAvailable of
    /proc/meminfo (Linux), else the free physical pages; None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(need: float, what: str) -> None:
    """A UserError when ``need`` bytes (an estimate) do not fit in the memory
    available now; ``what`` names the setting and the number that need them."""
    have = available_memory()
    if not math.isfinite(need):
        raise UserError(f"{what} needs more memory than any machine has")
    if have is not None and need > have:
        raise UserError(f"{what} needs about {format_bytes(need)} of memory, more than the "
                        f"{format_bytes(have)} available")
