"""Errors the command line reports as one clear message instead of a traceback."""

import contextlib
import signal
import threading

__all__ = ["UserError", "Interrupted", "sigterm_interrupts"]


class UserError(Exception):
    """A problem with the user's input (files, names, settings) or with a model
    the user supplied; the CLI prints its message and exits non-zero."""

    exit_code = 2


class Interrupted(KeyboardInterrupt):
    """A signal that stops the work as Ctrl-C does (SIGTERM, see
    :func:`sigterm_interrupts`); ``signum`` is its number, ``name`` its name.
    The command line exits with 128 + ``signum``."""

    def __init__(self, signum: int, name: str):
        super().__init__(name)
        self.signum, self.name = signum, name


@contextlib.contextmanager
def sigterm_interrupts():
    """Inside the block SIGTERM raises :class:`Interrupted`, so a run or a sweep
    stops as on Ctrl-C (what was recorded is kept); the previous handler is
    restored after it. Only possible in the main thread; elsewhere it does
    nothing."""

    def interrupt(signum, frame):
        raise Interrupted(signum, "SIGTERM")

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
