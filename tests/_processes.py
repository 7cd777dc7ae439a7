"""Waiting on subprocesses of the tests: a run inside its loop, a process group gone."""

from __future__ import annotations

import os
import select
import time

import pytest


def wait_for_loop(p, timeout: float = 120.0) -> bytes:
    """Block until the progress bar of ``p`` (a Popen with ``stderr=PIPE`` running
    ``run --progress``) shows, then a little longer: the loop is running. The
    stderr read so far."""
    deadline, seen = time.time() + timeout, b""
    while b"%" not in seen and time.time() < deadline and p.poll() is None:
        if select.select([p.stderr], [], [], 1.0)[0]:
            seen += os.read(p.stderr.fileno(), 4096)
    assert b"%" in seen, seen
    time.sleep(0.3)
    return seen


def wait_for_group_gone(pgid: int, what: str, timeout: float = 10.0) -> None:
    """Wait until no process of group ``pgid`` is left; fail naming ``what`` if
    one still is after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    pytest.fail(f"{what} still alive")
