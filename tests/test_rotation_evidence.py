"""Eq. 9 evidence and the all-atoms yaw alignment, on hand-made MLN descriptors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from learning.rotation.evidence import atom_alignment, eq9_votes, rank_by_alignment
from perception.base import make_describer
from perception.mln import AtomRecord, Formula, MLNDescriptor
from perception.segmentation import ObjectGeometry

RED, BLUE, GREEN = (190.0, 40.0, 40.0), (40.0, 60.0, 190.0), (40.0, 170.0, 60.0)
LABELS = {RED: 49, BLUE: 7, GREEN: 25}
SIZE = (0.04, 0.03)  # [m] top face
EXTENTS = np.array([0.04, 0.03, 0.035])


def _atom(frame, rgb, xy, area=400):
    return AtomRecord(frame, LABELS[rgb], (0,), area, area * 1e-7, (0.0, 0.0), xy, rgb)


def _descriptor(frames, genuine):
    formulas = []
    seen = set()
    for atoms in frames:
        for a in atoms:
            if a.label not in seen:
                seen.add(a.label)
                formulas.append(Formula(a.label, (0,), 1.0, 1, 1, a))
    g = ObjectGeometry((80.0, 80.0), (0.45, -0.3, 0.05), 1000, SIZE[0] * SIZE[1], SIZE, 0.0,
                       0.035, genuine, len(frames))  # fmt: skip
    return MLNDescriptor(g, tuple(formulas), tuple(tuple(f) for f in frames), genuine)


@pytest.fixture(scope="module")
def describer():
    return make_describer("mln")


def _target():
    # Red at +x, blue at -x: a face that a half turn changes.
    return _descriptor([[_atom(0, RED, (0.01, 0.0)), _atom(0, BLUE, (-0.01, 0.0))]], 0)


def test_a_side_seen_in_a_serial_frame_votes_for_the_tilt_that_brings_it_up(describer):
    # The top face is plain green; a serial frame shows red beyond the top face's +x edge.
    top = [_atom(1, GREEN, (0.0, 0.0), 1200)]
    side = [_atom(0, GREEN, (0.0, 0.0), 900), _atom(0, RED, (0.021, 0.0), 300)]
    query = _descriptor([side, top], genuine=1)
    votes = eq9_votes(describer, query, _target(), np.eye(3), EXTENTS)
    assert votes["tilt"].get("y-90", 0.0) > 0.0  # rot_y(-90) takes +x up
    assert votes["tilt"].get("y+90", 0.0) == 0.0
    assert any(v[0] == LABELS[RED] for v in votes["vectors"])


def test_without_serial_frames_there_is_no_side_vote(describer):
    query = _descriptor([[_atom(0, GREEN, (0.0, 0.0), 1200)]], genuine=0)
    votes = eq9_votes(describer, query, _target(), np.eye(3), EXTENTS)
    assert set(votes["tilt"]) <= {"id"} and votes["psi"] is None


def test_all_atoms_tell_the_half_turn(describer):
    target = _target()
    turned = _descriptor([[_atom(0, RED, (-0.01, 0.0)), _atom(0, BLUE, (0.01, 0.0))]], 0)
    right = atom_alignment(describer, turned, target, math.pi)
    wrong = atom_alignment(describer, turned, target, 0.0)
    assert right == pytest.approx(1.0) and wrong < 0.5
    assert rank_by_alignment(describer, turned, target, [0.0, math.pi]) == [1, 0]


def test_a_symmetric_face_keeps_the_given_order(describer):
    plain = _descriptor([[_atom(0, GREEN, (0.0, 0.0), 1200)]], 0)
    assert rank_by_alignment(describer, plain, plain, [0.0, math.pi]) == [0, 1]
    assert rank_by_alignment(describer, plain, object(), [0.0, math.pi]) == [0, 1]


def test_a_sides_atoms_tell_the_half_turn_of_the_tilt_that_brings_it_up(describer):
    from learning.rotation import rot_y, rot_z
    from learning.rotation.evidence import side_yaw_agreement

    # Red seen on the +x side, towards +y: once +x is up, red must lie where the target has
    # it (+x of the target face), which fixes the yaw of the tilt up to nothing.
    top = [_atom(1, GREEN, (0.0, 0.0), 1200)]
    side = [_atom(0, GREEN, (0.0, 0.0), 900), _atom(0, RED, (0.021, 0.008), 300)]
    votes = eq9_votes(describer, _descriptor([side, top], 1), _target(), np.eye(3), EXTENTS)
    sides = votes["sides"]
    assert sides and {s.tilt for s in sides} == {"y-90"}
    a = -math.pi / 2  # turns the estimated +y (where red is on the side) onto world +x
    right = side_yaw_agreement(sides, "y-90", rot_z(a) @ rot_y(-math.pi / 2))
    wrong = side_yaw_agreement(sides, "y-90", rot_z(a + math.pi) @ rot_y(-math.pi / 2))
    assert right > 0 > wrong
    assert side_yaw_agreement(sides, "x+90", rot_z(a) @ rot_y(-math.pi / 2)) == 0.0
