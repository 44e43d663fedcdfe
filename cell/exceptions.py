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

class PartError(CellError, ValueError):
    """A workpiece request is invalid: an unknown part id, a bad output folder, a broken file.

    Attributes:
        value: The offending value (id, path), when there is one.
        choices: The valid choices (for example every part id), for unknown names.
    """

    def __init__(
        self, message: str, *, value: object | None = None, choices: object | None = None
    ) -> None:
        self.value = value
        self.choices = list(choices) if choices is not None else None
        text = message
        if value is not None:
            text += f" (got {value!r})"
        if self.choices is not None:
            text += f"; valid choices: {', '.join(map(str, self.choices))}"
        super().__init__(text)

