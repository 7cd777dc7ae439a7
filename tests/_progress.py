"""Waiting for a `fpt-cosim run` subprocess to be inside its loop."""

from __future__ import annotations

import os
import select
import time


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
