"""Errors the command line reports as one clear message instead of a traceback."""

__all__ = ["UserError", "Interrupted"]


class UserError(Exception):
    """A problem with the user's input (files, names, settings) or with a model
    the user supplied; the CLI prints its message and exits non-zero."""

    exit_code = 2


class Interrupted(KeyboardInterrupt):
    """A signal that ends a run as Ctrl-C does (SIGTERM for ``fpt-cosim run``);
    ``signum`` is its number, ``name`` its name."""

    def __init__(self, signum: int, name: str):
        super().__init__(name)
        self.signum, self.name = signum, name
