"""The rotation memory: layers, merging, transactions, crash safety, foreign files."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from learning.exceptions import (
    CorruptMemoryError,
    ForeignMemoryError,
    LearningError,
    MemoryFileError,
    MemoryVersionError,
    RotationInputError,
)
from learning.rotation import APPLICATION_ID, RotationMemory, rot_x, rot_z, rotation_angle_deg

DESC = {"describer": "test", "values": [1.0, 2.0]}


def test_fresh_file_is_wal_with_ids(tmp_path):
    path = tmp_path / "sub" / "memory.sqlite"
    RotationMemory(path).close()
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    assert db.execute("PRAGMA user_version").fetchone()[0] == 1
    db.close()


def test_success_moves_a_face_from_unidentified_to_identified(tmp_path):
    m = RotationMemory(tmp_path / "m.sqlite")
    with m.transaction():
        f = m.add_face("test", DESC)
        m.record(f, "WP1.1", rot_x(np.pi / 2), False)
    assert m.faces()[0].part_type is None
    assert m.counts()["unidentified_faces"] == 1
    with m.transaction():
        m.record(f, "WP1.1", rot_z(0.1) @ rot_x(-np.pi / 2), True)
    face = m.faces()[0]
    assert face.part_type == "WP1.1" and face.evidence == 1
    assert m.objects() == {"WP1.1": [f]}
    hyps = m.hypotheses(f)
    assert [(h.successes, h.failures) for h in hyps] == [(1, 0), (0, 1)]
    assert rotation_angle_deg(hyps[0].R_delta, rot_z(0.1) @ rot_x(-np.pi / 2)) < 1e-6
    assert face.descriptor == DESC  # JSON round trip, no pickle


def test_close_rotations_merge_far_ones_do_not(tmp_path):
    m = RotationMemory(tmp_path / "m.sqlite", merge_deg=20)
    with m.transaction():
        f = m.add_face("test", DESC)
        m.record(f, "P", rot_z(0.0), True)
        m.record(f, "P", rot_z(np.radians(10)), True)  # merges
        m.record(f, "P", rot_z(np.radians(90)), False)  # a new hypothesis
        m.record(f, "Q", rot_z(0.0), False)  # another part type: a new hypothesis
    hyps = m.hypotheses(f)
    assert len(hyps) == 3
    assert hyps[0].successes == 2


def test_rejected_only_hypothesis_unidentifies_the_face(tmp_path):
    m = RotationMemory(tmp_path / "m.sqlite")
    with m.transaction():
        f = m.add_face("test", DESC)
        m.record(f, "P", np.eye(3), True)
        m.record(f, "P", np.eye(3), False)
        m.record(f, "P", np.eye(3), False)
    assert m.faces()[0].part_type is None


def test_exception_in_a_transaction_writes_nothing(tmp_path):
    m = RotationMemory(tmp_path / "m.sqlite")
    before = m.digest()
    with pytest.raises(RuntimeError), m.transaction():
        m.add_face("test", DESC)
        raise RuntimeError("crash in the middle of a cycle")
    assert m.digest() == before and m.faces() == []


def test_writes_need_a_transaction_and_valid_rotations(tmp_path):
    m = RotationMemory(tmp_path / "m.sqlite")
    with pytest.raises(MemoryFileError, match="transaction"):
        m.add_face("test", DESC)
    with m.transaction():
        f = m.add_face("test", DESC)
        with pytest.raises(RotationInputError):
            m.record(f, "P", np.diag([1.0, 1.0, -1.0]), True)  # a reflection
        with pytest.raises(RotationInputError):
            m.record(f, "P", np.ones((2, 2)), True)


@pytest.mark.parametrize("merge_deg", [0.0, 90.0, -1.0])
def test_bad_merge_angle(tmp_path, merge_deg):
    with pytest.raises(RotationInputError):
        RotationMemory(tmp_path / "m.sqlite", merge_deg=merge_deg)


def test_memory_persists_across_opens(tmp_path):
    path = tmp_path / "m.sqlite"
    m = RotationMemory(path)
    with m.transaction():
        f = m.add_face("test", DESC)
        m.record(f, "P", np.eye(3), True)
        m.set_state("window", [True, False])
    digest = m.digest()
    m.close()
    m2 = RotationMemory(path)
    assert m2.digest() == digest
    assert m2.state("window") == [True, False]
    assert m2.digest(include_state=False) != digest


def test_random_bytes_are_refused_and_left_alone(tmp_path):
    path = tmp_path / "m.sqlite"
    data = np.random.default_rng(0).bytes(4096)
    path.write_bytes(data)
    with pytest.raises(CorruptMemoryError) as err:
        RotationMemory(path)
    assert str(path) in str(err.value)
    assert isinstance(err.value, LearningError)
    assert path.read_bytes() == data


def test_damaged_sqlite_file_is_refused(tmp_path):
    path = tmp_path / "m.sqlite"
    m = RotationMemory(path)
    with m.transaction():
        for _ in range(50):
            m.add_face("test", {"describer": "test", "pad": "x" * 500})
    m.close()
    raw = bytearray(path.read_bytes())
    raw[100:4096] = b"\xff" * (4096 - 100)  # header kept, schema page destroyed
    path.write_bytes(bytes(raw))
    with pytest.raises(CorruptMemoryError, match=str(path.name)):
        RotationMemory(path)


def test_another_programs_database_is_refused(tmp_path):
    path = tmp_path / "m.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE customers (id INTEGER PRIMARY KEY, name TEXT)")
    db.commit()
    db.close()
    with pytest.raises(ForeignMemoryError, match="customers"):
        RotationMemory(path)
    # The cell's own eliminate-learner memory is another program too.
    db = sqlite3.connect(path)
    db.execute("PRAGMA application_id=1234")
    db.commit()
    db.close()
    with pytest.raises(ForeignMemoryError, match=str(path)):
        RotationMemory(path)


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "m.sqlite"
    RotationMemory(path).close()
    db = sqlite3.connect(path)
    db.execute("PRAGMA user_version=7")
    db.commit()
    db.close()
    with pytest.raises(MemoryVersionError) as err:
        RotationMemory(path)
    assert err.value.found == 7 and err.value.supported == 1
    assert str(path) in str(err.value)


def test_empty_sqlite_file_is_initialised(tmp_path):
    path = tmp_path / "m.sqlite"
    sqlite3.connect(path).close()  # zero bytes
    m = RotationMemory(path)
    assert m.counts()["identified_faces"] == 0


_CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from learning.rotation import RotationMemory
    m = RotationMemory(sys.argv[1])
    for cycle in range(1000):
        with m.transaction():
            f = m.add_face("test", {"describer": "test", "cycle": cycle})
            if cycle == 3:
                print("MID", flush=True)
                time.sleep(60)  # killed here, in the middle of cycle 3
            m.record(f, "P", np.eye(3), True)
        print("DONE", cycle, flush=True)
    """
)


def test_kill_9_mid_cycle_loses_only_that_cycle(tmp_path):
    path = tmp_path / "m.sqlite"
    RotationMemory(path).close()
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True
    )
    lines = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = child.stdout.readline()
        lines.append(line.strip())
        if line.startswith("MID"):
            break
    assert lines[-1] == "MID", lines
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert child.returncode == -signal.SIGKILL
    m = RotationMemory(path)
    faces = m.faces()
    assert [f.descriptor["cycle"] for f in faces] == [0, 1, 2]
    assert all(f.part_type == "P" and len(m.hypotheses(f.id)) == 1 for f in faces)
    # And it keeps working after the crash.
    with m.transaction():
        m.add_face("test", DESC)
    assert len(m.faces()) == 4


def test_faces_read_once_per_change_and_every_change_is_seen(tmp_path):
    # faces() keeps what it read until the file changes: its own writes, a rollback, and a
    # commit by another connection (another process sharing the memory) are all seen.
    m = RotationMemory(tmp_path / "m.sqlite")
    with m.transaction():
        a = m.add_face("mln", {"k": 1})
    assert [f.id for f in m.faces("mln")] == [a]
    assert m.faces("mln") == m.faces("mln")
    with m.transaction():
        m.touch(a)
    assert m.faces("mln")[0].seen == 1
    with pytest.raises(RuntimeError), m.transaction():
        m.add_face("mln", {"k": 2})
        assert len(m.faces("mln")) == 2  # read inside the transaction
        raise RuntimeError("abort")
    assert [f.id for f in m.faces("mln")] == [a]  # the rolled-back row is gone
    other = RotationMemory(tmp_path / "m.sqlite")
    with other.transaction():
        b = other.add_face("mln", {"k": 3})
    other.close()
    assert [f.id for f in m.faces("mln")] == [a, b]
    assert [f.id for f in m.faces()] == [a, b]
    m.close()
