"""Errors of the cell package (the composition root)."""

from __future__ import annotations

from kinematics.exceptions import ConfigError
from learning.exceptions import MemoryFileError as _LearningMemoryFileError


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


class TrackingError(CellError):
    """The arm left its commanded trajectory (a collision, a blocked motion).

    Attributes:
        error: The tracking error that tripped the watch [rad].
        time: When, from the trajectory's start [s].
        contacts: (body, arm link) pairs in contact at that moment.
    """

    def __init__(self, message: str, *, error: float, time: float, contacts=()) -> None:
        self.error = float(error)
        self.time = float(time)
        self.contacts = list(contacts)
        super().__init__(message)


class LimitViolationError(CellError):
    """A trajectory handed to the controller breaks the arm's position, velocity or
    acceleration limits; the motion is not started (the arm holds where it is).

    Attributes:
        violations: The offending samples (:class:`kinematics.trajectory.LimitViolation`).
    """

    def __init__(self, message: str, *, violations=()) -> None:
        self.violations = list(violations)
        super().__init__(message)


class IllegalTransitionError(CellError):
    """A state-machine trigger that is not allowed from the current state.

    Attributes:
        state: The current state.
        trigger: The trigger that was pulled.
        allowed: The triggers allowed from ``state``.
    """

    def __init__(self, state: str, trigger: str, allowed) -> None:
        self.state = state
        self.trigger = trigger
        self.allowed = sorted(allowed)
        super().__init__(
            f"trigger {trigger!r} is not allowed in state {state!r}; allowed: "
            f"{', '.join(self.allowed) or 'none'}"
        )


class UnknownServiceError(CellError):
    """A perception or learning service name that no registry or entry point provides.

    Attributes:
        kind: "perception" or "learning".
        name: The unknown name.
        choices: The known names.
    """

    def __init__(self, kind: str, name: str, choices) -> None:
        self.kind = kind
        self.name = name
        self.choices = sorted(choices)
        super().__init__(
            f"unknown {kind} service {name!r}; valid choices: {', '.join(self.choices)}"
        )


class PeerUnavailableError(CellError):
    """A peer IK solver of ``cell bench ik`` cannot run here (not installed, or the arm's tool
    frame is not a link it can reach); the message says why and the benchmark skips it."""


# One MemoryFileError in the project: the learners' memory files are learning's.
MemoryFileError = _LearningMemoryFileError
