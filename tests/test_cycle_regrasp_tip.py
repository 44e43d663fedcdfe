"""A regrasp's part that did not stay as released is noticed from camera 2's measurement
(:func:`cell.cycle.motion._tipped`), so the cycle sees it afresh instead of planning the second
leg from a rest the part is not in. Fake measurements, no simulator."""

from types import SimpleNamespace

import numpy as np
import pytest

from cell.cycle.motion import TIP_TOL_M, _tipped
from kinematics.rotations import make_T, rpy_to_matrix

PLACE = SimpleNamespace(xy=(0.35, 0.20), pedestal_size_xyz=(0.05, 0.05, 0.11))
EXTENTS = np.array([0.032, 0.032, 0.075])  # WP3.2, 75 mm long


def _info(R):
    # Resting on the pedestal (top 0.11 m) with its box centre over the site.
    half_z = 0.5 * float(np.abs(R @ EXTENTS)[2])
    return SimpleNamespace(T_world_part_intermediate=make_T(R, [0.35, 0.20, 0.11 + half_z]),
                           extents_xyz=EXTENTS)  # fmt: skip


def _measured(xy, top_z):
    return SimpleNamespace(T_world_part=make_T(np.eye(3), [*xy, top_z - 0.01]), top_z=top_z)


LYING = rpy_to_matrix([np.pi / 2, 0.0, 0.3])  # the long axis level: 32 mm high


def test_a_part_at_its_predicted_rest_has_not_tipped():
    info = _info(LYING)
    assert _tipped(_measured((0.351, 0.199), 0.11 + 0.032 + 0.003), info, PLACE) is None


@pytest.mark.parametrize("top_z", [0.11 + 0.075, 0.11 + 0.032 - 2 * TIP_TOL_M])
def test_a_part_at_another_height_has_tipped(top_z):
    why = _tipped(_measured((0.35, 0.20), top_z), _info(LYING), PLACE)
    assert why is not None and abs(why["expected_top_z"] - (0.11 + 0.032)) < 1e-9


def test_a_part_off_the_site_has_tipped():
    # Its top at the predicted height, but its centre beyond the pedestal's top.
    why = _tipped(_measured((0.35, 0.20 + 0.03), 0.11 + 0.032), _info(LYING), PLACE)
    assert why is not None and why["measured_xy"][1] == pytest.approx(0.23)
