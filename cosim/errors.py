"""Errors the command line reports as one clear message instead of a traceback."""

__all__ = ["UserError"]


class UserError(Exception):
    """A problem with the user's input (files, names, settings) or with a model
    the user supplied; the CLI prints its message and exits non-zero."""

    exit_code = 2
