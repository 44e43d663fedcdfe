"""The rotation learner's hypothesis space: ids that round-trip through the cell's int, tilts."""

from __future__ import annotations

import numpy as np
import pytest

from learning.exceptions import RotationInputError
from learning.rotation import CostWeights, HypothesisId
from learning.rotation.hypotheses import HINT_BASE, MEASURED_YAW, MEMORY_BASE, TILTS


@pytest.mark.parametrize(
    "hid",
    [HypothesisId("infer", 0, 0, 0), HypothesisId("infer", 5, len(TILTS) - 1, 1),
     HypothesisId("infer", 98, 3, MEASURED_YAW), HypothesisId("memory", 0, 0, 0),
     HypothesisId("memory", 12345, 0, 3), HypothesisId("memory", 12345, 0, 4),
     HypothesisId("memory", 7, 0, 5), HypothesisId("hint", 0), HypothesisId("hint", 7)],
)  # fmt: skip
def test_ids_round_trip_through_the_int_the_cell_sees(hid):
    code = hid.encode()
    assert isinstance(code, int)
    assert HypothesisId.decode(code) == hid


def test_codes_are_the_historical_offsets():
    # Memory files and event logs carry these ints: the encoding must not drift.
    assert HypothesisId("infer", 5, 1, 0).encode() == 50010
    assert HypothesisId("memory", 3, 0, 2).encode() == MEMORY_BASE + 14
    assert HypothesisId("hint", 2).encode() == HINT_BASE + 2


def test_codes_of_distinct_ids_are_distinct():
    ids = {HypothesisId("infer", p, t, v) for p in range(3) for t in range(len(TILTS))
           for v in (0, 1, 2, 3, MEASURED_YAW)}  # fmt: skip
    ids |= {HypothesisId("memory", r, 0, v) for r in range(50) for v in range(6)}
    ids |= {HypothesisId("hint", k) for k in range(10)}
    assert len({h.encode() for h in ids}) == len(ids)


@pytest.mark.parametrize(
    "hid",
    [HypothesisId("infer", 100, 0, 0), HypothesisId("infer", 0, 0, 10),
     HypothesisId("memory", 0, 0, 6), HypothesisId("memory", -1, 0, 0),
     HypothesisId("hint", 0, 1, 0), HypothesisId("guess", 0)],
)  # fmt: skip
def test_out_of_range_ids_are_refused(hid):
    with pytest.raises(RotationInputError):
        hid.encode()


@pytest.mark.parametrize("code", [-1, 2.5, True, "7"])
def test_bad_codes_are_refused(code):
    with pytest.raises(RotationInputError):
        HypothesisId.decode(code)


def test_tilts_are_proper_rotations():
    for t in TILTS:
        assert np.allclose(t.R @ t.R.T, np.eye(3)) and np.isclose(np.linalg.det(t.R), 1.0)


@pytest.mark.parametrize(
    "kw",
    [{"size_sigma": 0.0}, {"dims_sigma_m": -0.001}, {"yaw_cost": -1.0},
     {"max_size_cost": float("nan")}, {"up_faces": 1}, {"up_faces": 2.0},
     {"object_weight": True}],
)  # fmt: skip
def test_cost_weights_are_checked(kw):
    with pytest.raises(RotationInputError, match=next(iter(kw))):
        CostWeights(**kw)
