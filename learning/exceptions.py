"""Errors of the learning package."""

from __future__ import annotations


class LearningError(Exception):
    """Root of every error raised by :mod:`learning`."""
