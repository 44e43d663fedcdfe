"""Why a checkpoint's first decisions were wrong (cell.experiments.recognition_failures)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell.experiments.recognition_failures import (
    FailureTally,
    arrival_target_side,
    face_brought_up,
    failure_cause,
    merge_failures,
)
from cell.parts import load_part_meta, orientation_with_face_down, orientation_with_face_up
from kinematics.rotations import quat_xyzw_to_matrix


@pytest.fixture(scope="module")
def box():
    return load_part_meta("WP2.4")  # a box, target face +y, no symmetry


@pytest.fixture(scope="module")
def prism():
    meta = load_part_meta("WP1.5")
    assert meta.shape_kind == "prism"
    return meta


def test_causes_are_told_apart_in_order(box, prism):
    assert failure_cause(box, "WP2.1", 0.0, 0.0) == "part_type"
    assert failure_cause(box, "WP2.4", 90.0, 0.0) == "face"
    assert failure_cause(prism, "WP1.5", 90.0, 0.0) == "prism_side"
    assert failure_cause(box, "WP2.4", 1.0, 179.0) == "yaw_180"
    assert failure_cause(box, "WP2.4", 1.0, 90.0) == "yaw_other"


def test_the_face_brought_up_and_where_the_target_lay(box):
    quat = orientation_with_face_down(box, box.target_face, 0.3)
    assert arrival_target_side(box, quat) == "down"
    up = quat_xyzw_to_matrix(orientation_with_face_up(box, box.target_face, 0.0))
    R_right = up @ quat_xyzw_to_matrix(quat).T
    assert face_brought_up(box, quat, R_right) == box.target_face
    assert face_brought_up(box, quat, np.eye(3)) != box.target_face
    assert arrival_target_side(box, orientation_with_face_up(box, box.target_face, 1.0)) == "up"
    side = next(f.index for f in box.faces if abs(f.normal_array @ box.target.normal_array) < 0.5)
    assert arrival_target_side(box, orientation_with_face_down(box, side, 0.0)) == "side"


def test_the_tally_counts_by_cause_class_part_and_source_and_merges():
    t = FailureTally()
    t.add("WP2.4", 0, "yaw_180", source="infer", target_at_arrival="up")
    t.add("WP2.4", 1, "face", source="memory", target_at_arrival="side")
    t.add("WP1.5", 0, "not_seen")
    r = t.result()
    assert r["n"] == 3 and r["by_cause"] == {"face": 1, "not_seen": 1, "yaw_180": 1}
    assert r["by_class"] == {"WP1": {"not_seen": 1}, "WP2": {"face": 1, "yaw_180": 1}}
    assert r["by_part"]["WP2.4"] == {"face": 1, "yaw_180": 1}
    assert r["by_source"] == {"infer": {"yaw_180": 1}, "memory": {"face": 1}}
    merged = merge_failures([r, r])
    assert merged["n"] == 6 and merged["by_cause"]["face"] == 2
    assert math.isclose(len(merged["cases"]), 6)
