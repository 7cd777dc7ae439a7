"""An FMU plant in a child process (``plant.isolate``, ``fpt-cosim run --isolate``).

:class:`IsolatedPlant` is a :class:`~cosim.plants.Plant` whose
:class:`~cosim.plants.FMUPlant` lives in a child process (``python -m
cosim.plants.isolated``), so an FMU that crashes -- a segmentation fault, an abort in
its own clean-up -- takes only that process down. The master then gets an
:class:`~cosim.plants.FMUError` with the status "fmu_crashed" and a message
naming the signal ("the FMU process died by signal 11 (SIGSEGV) ..."), and
ends the run as after any other FMU failure, with what was recorded.

The two processes talk over a pair of pipes, one request and one reply per
call, each a pickled tuple behind a 4-byte length: ``set_input`` is kept here
and sent with the next ``step`` (or ``read_outputs``), so a communication step
costs one round trip. FMU errors, with their status, come back as the same
FMUError the plant raised in the child. The child ignores SIGINT (Ctrl-C
interrupts the master, which then closes the plant) and leaves with
``os._exit`` after closing the FMU, so no finaliser of an FMU library runs at
its exit. What the child writes to stderr is passed on to this process's
stderr when the plant is closed, and its last line quoted when it dies.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ..errors import UserError
from .base import ClosingPlant, FMUError

__all__ = ["IsolatedPlant"]

_LENGTH = struct.Struct("<I")

#: Seconds the child has to answer "close", and to exit after it.
CLOSE_TIMEOUT = 10.0


def _send(fd: int, message: tuple) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_LENGTH.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _read_exactly(fd: int, n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = os.read(fd, left)
        if not chunk:
            raise EOFError("the other process closed the pipe")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _receive(fd: int) -> tuple:
    (n,) = _LENGTH.unpack(_read_exactly(fd, _LENGTH.size))
    return pickle.loads(_read_exactly(fd, n))


class _Replies:
    """The parent's end of the child's pipe: messages read through a buffer that
    keeps what has arrived, so a Ctrl-C in the middle of a reply (which ends the
    blocking read, having consumed nothing) loses no byte, and the next read
    finishes the same message instead of reading its middle as a length."""

    def __init__(self, fd: int):
        self.fd = fd
        self.buffer = bytearray()

    def _complete(self) -> int | None:
        """The end of the first message in the buffer, if it is all there."""
        if len(self.buffer) < _LENGTH.size:
            return None
        end = _LENGTH.size + _LENGTH.unpack_from(self.buffer)[0]
        return end if len(self.buffer) >= end else None

    def receive(self, timeout: float | None = None) -> tuple:
        """The next message; ``subprocess.TimeoutExpired`` when it is not all there
        within ``timeout`` seconds (None: wait as long as it takes)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while (end := self._complete()) is None:
            if deadline is not None and not select.select(
                    [self.fd], [], [], max(0.0, deadline - time.monotonic()))[0]:
                raise subprocess.TimeoutExpired("a reply of the FMU process", timeout)
            size = len(self.buffer)
            self.buffer += os.read(self.fd, 65536)
            if len(self.buffer) == size:
                raise EOFError("the other process closed the pipe")
        message = bytes(self.buffer[_LENGTH.size:end])
        del self.buffer[:end]
        return pickle.loads(message)


class IsolatedPlant(ClosingPlant):
    """An :class:`~cosim.plants.FMUPlant` (same arguments) run in a child process.

    ``fmu_info`` (with ``"isolated": True`` added), ``fmi_state`` and
    ``warnings`` mirror the child's plant (``fmi_state`` is "died" once the
    child is gone); ``pid`` is the child's process id.
    """

    def __init__(self, fmu_path: str | Path, mapping=None, parameters=None, **options: Any):
        self.path = Path(fmu_path)
        self.fmi_state, self.warnings = "loaded", 0
        self._u: float | None = None
        self._outputs = (float("nan"),) * 3
        self._recording = False  # output.variables: their values follow the outputs
        self._recorded: tuple = ()
        self._t = None
        self._pending = False  # a request whose reply was not read (an interrupt)
        self._proc = None
        to_child, self._to = os.pipe()
        self._from, from_child = os.pipe()
        self._replies = _Replies(self._from)
        self._stderr = tempfile.TemporaryFile()
        root = str(Path(__file__).resolve().parents[1])  # where this cosim is imported from
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            p for p in (root, os.environ.get("PYTHONPATH", "")) if p))
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "cosim.plants.isolated", str(to_child), str(from_child)],
                pass_fds=(to_child, from_child), stdin=subprocess.DEVNULL,
                stderr=self._stderr, env=env, close_fds=True)
        except OSError as exc:
            self._close_fds()
            raise UserError(f"cannot start a process for FMU {self.path.name!r}: {exc}") from None
        finally:
            os.close(to_child)
            os.close(from_child)
        self.pid = self._proc.pid
        try:
            self.fmu_info = {**self._call("open", "opening the FMU", str(self.path), mapping,
                                          parameters, options), "isolated": True}
        except BaseException:
            self.close()
            raise

    # --- the protocol --------------------------------------------------------------

    def _call(self, op: str, doing: str, *args: Any):
        if self._proc is None or self.fmi_state == "died":
            raise FMUError(f"FMU {self.path.name!r}: its process is gone", "fmu_crashed")
        try:
            _send(self._to, (op, *args))
            self._pending = True   # until its reply is read (a Ctrl-C may come first)
            reply = self._replies.receive()
            self._pending = False
        except (EOFError, OSError):
            raise self._died(doing) from None
        status, value, (self.fmi_state, self.warnings) = reply
        if status == "ok":
            return value
        kind, text, fmu_status = value
        if kind == "fmu":
            raise FMUError(text, fmu_status)
        if kind == "user":
            raise UserError(text)
        raise RuntimeError(f"in the FMU process: {text}")

    def _died(self, doing: str) -> FMUError:
        """The error for a child that is gone (waited for, so its status is known)."""
        try:
            rc = self._proc.wait(timeout=CLOSE_TIMEOUT)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            rc = self._proc.wait()
        self.fmi_state = "died"
        if rc < 0:
            try:
                name = signal.Signals(-rc).name
            except ValueError:
                name = "unknown"
            how = f"died by signal {-rc} ({name})"
        else:
            how = f"exited with code {rc}"
        when = f" at t = {self._t:.6g} s" if self._t is not None else ""
        last = self._last_words()
        return FMUError(f"the FMU process of {self.path.name!r} {how} while {doing}{when}"
                        + (f" (its last words: {last})" if last else ""), "fmu_crashed")

    def _last_words(self) -> str:
        try:
            self._stderr.seek(0)
            lines = [ln.strip() for ln in self._stderr.read().decode("utf-8", "replace")
                     .splitlines() if ln.strip()]
        except (OSError, ValueError):
            return ""
        return lines[-1][:300] if lines else ""

    # --- Plant protocol ---------------------------------------------------------------

    def reset(self, t0: float = 0.0) -> None:
        self._t = float(t0)
        self._u = None
        self._take(self._call("reset", "initialising", float(t0)))

    def set_input(self, u: float) -> None:
        self._u = u

    def step(self, t: float, dt: float) -> None:
        self._t = t
        self._take(self._call("step", "stepping", self._u, t, dt))

    def _take(self, values: tuple) -> None:
        """The reply of reset or step: the outputs, then the recorded values."""
        if self._recording:
            self._outputs, self._recorded = values[:3], values[3:]
        else:
            self._outputs = values

    def record_variables(self, names) -> dict[str, str]:
        """:meth:`FMUPlant.record_variables` in the child; their values come back
        with every reset and step."""
        units = self._call("record", "checking output.variables", list(names))
        self._recording = True
        return units

    def recorded_values(self) -> list[float]:
        """The recorded variables' values at the last reset or step."""
        return list(self._recorded)

    def outputs(self) -> tuple[float, float, float]:
        return self._outputs

    def read_outputs(self) -> tuple[float, float, float]:
        self._outputs = self._call("read", "reading outputs", self._u)
        return self._outputs

    def close(self) -> None:
        """Close the FMU in the child (as :meth:`FMUPlant.close` does) and end
        the child; one that does not answer in time is killed."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            if proc.poll() is None:
                if self._pending:  # the reply of an interrupted request comes first
                    self._await_reply()
                _send(self._to, ("close",))
                self._await_reply()
            proc.wait(timeout=CLOSE_TIMEOUT)
        except (EOFError, OSError, subprocess.TimeoutExpired, pickle.UnpicklingError):
            pass
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            self._close_fds()
            self._pass_on_stderr()

    def _await_reply(self) -> None:
        self._replies.receive(CLOSE_TIMEOUT)
        self._pending = False

    def _close_fds(self) -> None:
        for fd in (getattr(self, "_to", -1), getattr(self, "_from", -1)):
            try:
                os.close(fd)
            except OSError:
                pass
        self._to = self._from = -1

    def _pass_on_stderr(self) -> None:
        try:
            self._stderr.seek(0)
            text = self._stderr.read()
            self._stderr.close()
        except (OSError, ValueError):
            return
        if text and self.fmi_state != "died":  # a dead child's last words are in the error
            sys.stderr.write(text.decode("utf-8", "replace"))


# --- the child ----------------------------------------------------------------------

def _serve(rfd: int, wfd: int) -> None:
    from .fmu import FMUPlant

    plant = None
    recording = False

    def values():
        return plant.outputs() + tuple(plant.recorded_values()) if recording else plant.outputs()
    while True:
        try:
            message = _receive(rfd)
        except EOFError:
            break
        op, args = message[0], message[1:]
        try:
            if op == "open":
                path, mapping, parameters, options = args
                plant = FMUPlant(path, mapping, parameters, **options)
                value = plant.fmu_info
            elif op == "record":
                value = plant.record_variables(args[0])
                recording = True
            elif op == "reset":
                plant.reset(args[0])
                value = values()
            elif op == "step":
                u, t, dt = args
                if u is not None:
                    plant.set_input(u)
                plant.step(t, dt)
                value = values()
            elif op == "read":
                if args[0] is not None:
                    plant.set_input(args[0])
                value = plant.read_outputs()
            elif op == "close":
                if plant is not None:
                    plant.close()
                value = None
            else:
                raise ValueError(f"unknown request {op!r}")
            reply = ("ok", value)
        except FMUError as exc:
            reply = ("error", ("fmu", str(exc), exc.status))
        except UserError as exc:
            reply = ("error", ("user", str(exc), None))
        except Exception as exc:
            reply = ("error", ("internal", f"{type(exc).__name__}: {exc}", None))
        state = (plant.fmi_state, plant.warnings) if plant is not None else ("loaded", 0)
        _send(wfd, (*reply, state))
        if op == "close":
            break


def main(argv: list[str]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the master's to handle
    code = 0
    try:
        _serve(int(argv[0]), int(argv[1]))
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # no finaliser of an FMU library runs at exit


if __name__ == "__main__":
    main(sys.argv[1:])
