"""One error root per package: the errors that moved are under their package's root."""

import pytest

from cell.bench import ik as bench_ik
from cell.exceptions import CellError, MemoryFileError, PeerUnavailableError
from learning.exceptions import LearningError
from learning.exceptions import MemoryFileError as LearningMemoryFileError
from perception.exceptions import PerceptionError, TargetImageError, UnknownTargetError


def test_one_memory_file_error_that_names_the_file():
    assert MemoryFileError is LearningMemoryFileError
    error = MemoryFileError("not a usable SQLite memory", "/tmp/m.sqlite")
    assert isinstance(error, LearningError) and error.path == "/tmp/m.sqlite"
    assert str(error) == "/tmp/m.sqlite: not a usable SQLite memory"


def test_peer_unavailable_is_a_cell_error():
    assert bench_ik.PeerUnavailableError is PeerUnavailableError
    with pytest.raises(CellError):
        raise PeerUnavailableError("pytracik is not installed")


def test_validator_errors_are_perception_errors():
    assert issubclass(TargetImageError, PerceptionError)
    error = UnknownTargetError("WP9.9", ["WP1.2", "WP1.1"])
    assert isinstance(error, PerceptionError)
    assert str(error) == "no target image for 'WP9.9'; valid choices: WP1.1, WP1.2"
