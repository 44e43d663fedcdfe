"""Redirecting C-level file descriptors.

Benchmarks and `cell run` print JSON on stdout, but PyBullet, URDF parsers and KDL write banners
and warnings from C straight to file descriptors 1 and 2. Python's ``contextlib.redirect_stdout``
cannot catch those, so this points the descriptors themselves elsewhere, flushing C stdio before
restoring them.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator, Sequence


@contextlib.contextmanager
def redirected_fds(fds: Sequence[int] = (1, 2), to: int | None = None) -> Iterator[None]:
    """Point the file descriptors ``fds`` at ``to`` (an open descriptor) or /dev/null (None)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in fds}
    target = os.open(os.devnull, os.O_WRONLY) if to is None else to
    try:
        for fd in fds:
            os.dup2(target, fd)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        ctypes.CDLL(None).fflush(None)
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        if to is None:
            os.close(target)


def stdout_to_stderr() -> contextlib.AbstractContextManager[None]:
    """Send everything written to descriptor 1 to stderr, so stdout carries only JSON."""
    return redirected_fds((1,), to=2)
