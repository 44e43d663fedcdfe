"""Errors of the perception package."""

from __future__ import annotations


class PerceptionError(Exception):
    """Root of every error raised by :mod:`perception`."""


class InvalidInputError(PerceptionError, ValueError):
    """An image, depth map or point cloud has the wrong shape, dtype or values."""


class PCDError(PerceptionError, ValueError):
    """A PCD file is missing, corrupt, truncated, of an unsupported layout, or holds no points.

    Attributes:
        path: the file that failed.
        reason: what is wrong with it.
    """

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class UnknownDescriberError(PerceptionError, KeyError):
    """A cloud describer name is not registered.

    Attributes:
        name: the name asked for.
        choices: the registered names.
    """

    kind = "cloud describer"

    def __init__(self, name: str, choices: list[str]) -> None:
        self.name = name
        self.choices = list(choices)
        super().__init__(f"unknown {self.kind} {name!r}; choose one of {', '.join(choices)}")

    def __str__(self) -> str:  # KeyError would quote the whole message
        return self.args[0]


class DescriberUnavailableError(PerceptionError, ImportError):
    """A describer needs an optional extra that is not installed."""


class NoObjectError(PerceptionError):
    """No object was found in any frame of a series (empty scene, all background).

    Attributes:
        n_frames: how many frames were looked at.
        reason: why no frame held an object.
    """

    def __init__(self, n_frames: int, reason: str) -> None:
        self.n_frames = int(n_frames)
        self.reason = reason
        super().__init__(f"no object found in {self.n_frames} frame(s): {reason}")


class UnknownFaceDescriberError(UnknownDescriberError):
    """A face (2-D image) describer name is not registered (attributes as its base)."""

    kind = "face describer"


class TargetImageError(PerceptionError, ValueError):
    """A part type's ``target.png`` cannot be used: unreadable, of another size than camera 2's
    frames, or showing no part against the empty station.

    Attributes:
        path: The offending file.
    """

    def __init__(self, message: str, path: object) -> None:
        self.path = str(path)
        super().__init__(f"{self.path}: {message}")


class UnknownTargetError(PerceptionError, KeyError):
    """Camera 2's validator was asked about a part type whose target image it was never given.

    Attributes:
        name: The part type asked about.
        choices: The part types it has targets for.
    """

    def __init__(self, name: str, choices) -> None:
        self.name = name
        self.choices = sorted(choices)
        super().__init__(
            f"no target image for {name!r}; valid choices: {', '.join(self.choices) or 'none'}"
        )

    def __str__(self) -> str:  # KeyError would quote the whole message
        return self.args[0]
