"""Errors of the perception package."""

from __future__ import annotations


class PerceptionError(Exception):
    """Root of every error raised by :mod:`perception`."""


class InvalidInputError(PerceptionError, ValueError):
    """An image, depth map or point cloud has the wrong shape, dtype or values."""
