"""Errors of the kinematics package: one root, typed subclasses carrying their diagnostics."""

from __future__ import annotations


class KinematicsError(Exception):
    """Root of every error raised by :mod:`kinematics`."""


class ConfigError(KinematicsError, ValueError):
    """A configuration file (arm TOML, cell TOML, ...) is invalid.

    Attributes:
        file: The offending file, or ``None`` for in-memory configs.
        field: Dotted name of the offending field, or ``None`` for file-level problems.
        value: The bad value, when there is one.
        choices: The valid choices, for unknown names.
    """

    def __init__(
        self,
        message: str,
        *,
        file: object | None = None,
        field: str | None = None,
        value: object | None = None,
        choices: object | None = None,
    ) -> None:
        self.file = file
        self.field = field
        self.value = value
        self.choices = list(choices) if choices is not None else None
        parts = []
        if file is not None:
            parts.append(str(file))
        if field is not None:
            parts.append(f"field '{field}'")
        prefix = ": ".join(parts)
        text = f"{prefix}: {message}" if prefix else message
        if value is not None:
            text += f" (got {value!r})"
        if self.choices is not None:
            shown = ", ".join(map(str, self.choices[:40]))
            more = "" if len(self.choices) <= 40 else f", ... ({len(self.choices)} in all)"
            text += f"; valid choices: {shown}{more}"
        super().__init__(text)
