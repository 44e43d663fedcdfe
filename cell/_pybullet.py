"""Quiet import of PyBullet.

PyBullet prints a build banner from C on import. Benchmarks print JSON and the CLI prints
progress, so the banner is sent to /dev/null here, once, at the file-descriptor level.
Everything in :mod:`cell` gets pybullet as ``from cell._pybullet import p``.
"""

from __future__ import annotations

from cell._fds import redirected_fds

with redirected_fds((1, 2)):
    import pybullet as p
    import pybullet_data

__all__ = ["p", "pybullet_data"]
