"""Errors of the cell package (the composition root)."""

from __future__ import annotations

from kinematics.exceptions import ConfigError


class CellError(Exception):
    """Root of every error raised by :mod:`cell`."""


class CellConfigError(CellError, ConfigError):
    """The cell layout (``urdf/cell.toml``) or a CLI argument naming a config is invalid.

    It is also a :class:`kinematics.exceptions.ConfigError`, so ``except ConfigError`` catches
    every bad-config case of the project in one place.
    """
