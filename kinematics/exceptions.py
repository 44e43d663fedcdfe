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
        self.message = message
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


class UnknownNameError(KinematicsError, ValueError):
    """A frame, joint or IK backend name that does not exist.

    Attributes:
        kind: What was looked up ("frame", "IK backend", ...).
        name: The unknown name.
        choices: The valid names.
    """

    def __init__(self, kind: str, name: object, choices: object) -> None:
        self.kind = kind
        self.name = name
        self.choices = sorted(map(str, choices))
        shown = ", ".join(self.choices[:40])
        more = "" if len(self.choices) <= 40 else f", ... ({len(self.choices)} in all)"
        super().__init__(f"unknown {kind} {name!r}; valid choices: {shown}{more}")


class InvalidConfigurationError(KinematicsError, ValueError):
    """A joint configuration of the wrong size, or with NaN/Inf entries."""


class InvalidTargetError(KinematicsError, ValueError):
    """An IK target that is not a finite 4x4 rigid transform."""


class RotationError(KinematicsError, ValueError):
    """A rotation, quaternion or transform argument that is malformed (shape, NaN, not orthonormal).

    Attributes:
        value: The bad value, when there is one.
    """

    def __init__(self, message: str, *, value: object | None = None) -> None:
        self.value = value
        super().__init__(message if value is None else f"{message} (got {value!r})")


class TrajectoryError(KinematicsError, ValueError):
    """A trajectory request that cannot be planned: bad states or limits, or an infeasible motion.

    Attributes:
        field: The offending argument (``"q_goal"``, ``"limits.v_max"``, ...), or ``None``.
        value: The bad value, when there is one.
    """

    def __init__(
        self, message: str, *, field: str | None = None, value: object | None = None
    ) -> None:
        self.field = field
        self.value = value
        text = f"{field}: {message}" if field is not None else message
        if value is not None:
            text += f" (got {value!r})"
        super().__init__(text)


class CartesianPathError(TrajectoryError):
    """A straight-line Cartesian path that IK could not track.

    Attributes:
        fraction: Path fraction ``s`` in [0, 1] of the first point that failed.
        reason: ``"ik"`` (IK did not converge) or ``"jump"`` (a joint moved further between two
            neighbouring path points than the continuity bound allows).
        q_last: The last joint configuration that tracked the path, shape (nq,).
    """

    def __init__(self, message: str, *, fraction: float, reason: str, q_last: object) -> None:
        self.fraction = float(fraction)
        self.reason = reason
        self.q_last = q_last
        super().__init__(f"{message} at path fraction {self.fraction:.3f} ({reason})")


class NoFeasiblePlanError(KinematicsError):
    """No pick-place plan (nor regrasp) satisfies IK, limits and collisions for any candidate.

    Attributes:
        reasons: Per candidate (``"R_delta[0]"``, ``"regrasp R_delta[0] via tilt +x"``, ...), the
            reasons its grasps were rejected, e.g. ``"grasp +z/90: place IK failed"``.
    """

    def __init__(self, message: str, reasons: dict[str, list[str]] | None = None) -> None:
        self.reasons = dict(reasons or {})
        lines = [message]
        for key, items in self.reasons.items():
            shown = "; ".join(items[:4]) + (
                f"; ... ({len(items)} in all)" if len(items) > 4 else ""
            )
            lines.append(f"{key}: {shown}")
        super().__init__(" | ".join(lines))


class InvalidOptionError(KinematicsError, ValueError):
    """A solver option (``IKOptions`` field, posture of the wrong size) is out of range."""


class InfeasibleMotionError(KinematicsError):
    """A candidate's motion fails a check (a collision, a straight move IK cannot track).

    The planner catches it inside its search and turns it into one of the rejection reasons of
    :class:`NoFeasiblePlanError`; it escapes only from the planner's building blocks.
    """


class InvalidGoalError(ConfigError):
    """A planner call's goal arguments are invalid: an unknown goal kind, a goal-kind list of
    the wrong length, or a prism side count that is missing or below 3 (``field``, ``value``
    and ``choices`` say which)."""
