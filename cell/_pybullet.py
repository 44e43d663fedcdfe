"""Quiet import of PyBullet.

PyBullet prints a build banner from C on import. Benchmarks print JSON and the CLI prints
progress, so the banner is sent to /dev/null here, once, at the file-descriptor level (fds 1 and
2, flushing C stdio before restoring them). Everything in :mod:`cell` gets pybullet as
``from cell._pybullet import p``.
"""

from __future__ import annotations

import ctypes
import os
import sys


def _import_quietly():
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in saved:
            os.dup2(devnull, fd)
        import pybullet
        import pybullet_data
    finally:
        ctypes.CDLL(None).fflush(None)
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
    return pybullet, pybullet_data


p, pybullet_data = _import_quietly()

__all__ = ["p", "pybullet_data"]
