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
