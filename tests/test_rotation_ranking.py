"""The order of the rotation learner's yaw variants from the views (learning.rotation.ranking)
and the yaw variants of a prism's cap (learning.rotation.hypotheses, learning.rotation.costs)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from learning.rotation.costs import CostWeights, cap_footprint
from learning.rotation.hypotheses import TILTS, in_plane_yaws
from learning.rotation.ranking import yaw_ranks_by_views
from learning.rotation.views import FaceModels
from perception.base import BoxFace, BoxViews, SurfaceColour

RED, GREY = (200.0, 30.0, 30.0), (120.0, 120.0, 120.0)


def _chroma(rgb):
    return tuple(float(v) for v in np.array(rgb) / sum(rgb))


def _top_with_mark(x_m: float) -> BoxViews:
    body = SurfaceColour(7, 0.8, GREY, (0.0, 0.0, 0.02))
    mark = SurfaceColour(3, 0.2, RED, (x_m, 0.0, 0.02))
    return BoxViews((BoxFace("+z", "test", 800, (body, mark)),))


TARGET = [(0.8, _chroma(GREY), (0.0, 0.0, math.nan)), (0.2, _chroma(RED), (0.015, 0.0, math.nan))]


def test_the_views_put_first_the_yaw_whose_face_up_lines_up_with_the_target():
    w, identity, yaws = CostWeights(), TILTS[0], in_plane_yaws(False)
    # The mark lies where the target has it: no turn; on the other side: the half turn.
    assert yaw_ranks_by_views(w, [0, 1], _top_with_mark(0.015), identity, yaws, 0.0, TARGET,
                              FaceModels()) == [0, 1]  # fmt: skip
    assert yaw_ranks_by_views(w, [0, 1], _top_with_mark(-0.015), identity, yaws, 0.0, TARGET,
                              FaceModels()) == [1, 0]  # fmt: skip


def test_without_views_or_on_a_near_tie_the_descriptors_order_stays():
    w, identity, yaws = CostWeights(), TILTS[0], in_plane_yaws(False)
    assert yaw_ranks_by_views(w, [1, 0], None, identity, yaws, 0.0, TARGET, FaceModels()) == [1, 0]
    # A mark on the centre looks the same either way round.
    assert yaw_ranks_by_views(w, [1, 0], _top_with_mark(0.0), identity, yaws, 0.0, TARGET,
                              FaceModels()) == [1, 0]  # fmt: skip


def test_a_caps_yaws_are_the_six_sixth_turns_half_turn_first():
    yaws = in_plane_yaws(False, sixths=True)
    assert len(yaws) == 6 and yaws[:2] == [0.0, math.pi]
    steps = sorted(round(math.degrees(y)) % 360 for y in yaws)
    assert steps == [0, 60, 120, 180, 240, 300]
    assert in_plane_yaws(True) == [k * math.pi / 2 for k in range(4)]


def test_a_footprint_that_fills_its_rectangle_poorly_is_a_cap():
    def descriptor(fill):
        return SimpleNamespace(geometry=SimpleNamespace(size_m=(0.04, 0.035),
                                                        area_m2=fill * 0.04 * 0.035))  # fmt: skip

    assert cap_footprint(descriptor(0.5)) and cap_footprint(descriptor(0.75))
    assert not cap_footprint(descriptor(0.97)) and not cap_footprint(None)


def _observation():
    estimate = SimpleNamespace(
        T_world_part=np.eye(4),
        extents_xyz=(0.04, 0.03, 0.02),
        top_face_extents_xyz=(0.04, 0.03, 0.02),
    )
    return SimpleNamespace(estimate=estimate, descriptor=None)


def _faces(**rgb) -> BoxViews:
    return BoxViews(tuple(
        BoxFace(k.replace("p", "+").replace("m", "-"), "test", 500,
                (SurfaceColour(7, 1.0, v, (0.0, 0.0, 0.0)),))
        for k, v in rgb.items()
    ))  # fmt: skip


def test_a_type_without_signatures_is_not_ruled_out_by_one_whose_signature_disagrees():
    from learning.rotation.hypotheses import Candidate
    from learning.rotation.ranking import rank_by_views
    from learning.rotation.views import ColourSet

    blue, green = (30.0, 40.0, 200.0), (30.0, 180.0, 40.0)
    models = FaceModels()
    models.add("P", _faces(pz=blue, px=blue, mx=blue, py=blue), np.eye(3))  # P is all blue
    seen = _faces(pz=RED, px=green, mx=green, py=green)
    red_target = ColourSet.of([(1.0, _chroma(RED), (0.0, 0.0, math.nan))])
    targets = {"P": red_target, "Q": red_target}
    p = Candidate(1, "P", np.eye(3), "infer", 0.0)
    q = Candidate(2, "Q", np.eye(3), "infer", 0.0)
    for u in (0.5, 0.0, -0.3):
        w = CostWeights(view_uncompared=u)
        ranked = rank_by_views(w, seen, _observation(), [p, q], targets, models)
        assert ranked[0].part_type == "Q", u


def test_view_uncompared_is_checked():
    import pytest

    from learning.exceptions import RotationInputError

    for bad in (-1.5, 2.0, True, float("nan")):
        with pytest.raises(RotationInputError, match="view_uncompared"):
            CostWeights(view_uncompared=bad)
    assert CostWeights(view_uncompared=-0.3).view_uncompared == -0.3
