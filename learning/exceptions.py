"""Errors of the learning package."""

from __future__ import annotations


class LearningError(Exception):
    """Root of every error raised by :mod:`learning`."""


class UnknownDistanceError(LearningError, ValueError):
    """A distance function name that is not registered.

    Attributes:
        name: The unknown name.
        choices: The registered names.
    """

    def __init__(self, name: object, choices: object) -> None:
        self.name = name
        self.choices = list(choices)
        super().__init__(
            f"unknown distance function {name!r}; valid choices: {', '.join(self.choices)}"
        )


class MemoryInputError(LearningError, ValueError):
    """A descriptor or label given to the instance memory or an evaluation is invalid
    (wrong shape, non-finite, negative entries where a histogram is required, bad K)."""


class DatasetError(LearningError, ValueError):
    """A dataset path cannot be used: missing, without categories, a corrupt archive, an
    unreadable view. The message names the offending path.

    Attributes:
        path: The offending file or folder.
    """

    def __init__(self, message: str, path: object) -> None:
        self.path = path
        super().__init__(f"{path}: {message}")


class ExperimentError(LearningError, ValueError):
    """An experiment is set up with invalid parameters (threshold, runs, workers, backend)."""


class MemoryFileError(LearningError):
    """The rotation memory's SQLite file cannot be used. The message names the file.

    Attributes:
        path: The offending file.
    """

    def __init__(self, message: str, path: object) -> None:
        self.path = path
        super().__init__(f"{path}: {message}")


class CorruptMemoryError(MemoryFileError):
    """The file is not an SQLite database (random bytes, truncated, damaged)."""


class ForeignMemoryError(MemoryFileError):
    """The file is a valid SQLite database written by another program (other tables or another
    application id)."""


class MemoryVersionError(MemoryFileError):
    """The file is a rotation memory of a schema version this code does not know.

    Attributes:
        found: The file's schema version.
        supported: The version this code reads and writes.
    """

    def __init__(self, message: str, path: object, found: int, supported: int) -> None:
        self.found = found
        self.supported = supported
        super().__init__(message, path)


class RotationInputError(LearningError, ValueError):
    """An argument of the rotation learner is invalid (window size, threshold, rotation)."""
