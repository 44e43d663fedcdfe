"""A triangular cap's thirds are ordered by the caps, not by the estimated box's sides
(learning.rotation.ranking): once a part type's face models are learned, the side views'
signatures must not turn a WP1.5 cap by a third (seed 7's memory breaks)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from learning.rotation.ranking import _sides_shared_in_cap_groups
from learning.rotation.views import ViewScore

DATA = Path(__file__).parent / "data"


def test_a_cap_groups_sides_are_shared_and_its_caps_order_it():
    # Two thirds of one cap (group g), and a hypothesis of no cap group.
    scores = [ViewScore(0.86, 7), ViewScore(0.66, 7), ViewScore(0.5, 4)]
    caps = [ViewScore(0.62, 1), ViewScore(0.80, 1), None]
    groups = [("P", True), ("P", True), None]
    out = _sides_shared_in_cap_groups(scores, caps, groups)
    totals = [v.score * v.compared for v in out]
    # The sides of both thirds count as their mean: the cap sent up decides between them.
    assert totals[1] > totals[0]
    assert totals[1] - totals[0] == pytest.approx(0.80 - 0.62)
    # The group's level against every other hypothesis is kept, and others are untouched.
    assert sum(totals[:2]) == pytest.approx(0.86 * 7 + 0.66 * 7)
    assert out[2] == scores[2]
    assert [v.compared for v in out] == [7, 7, 4]


def test_groups_of_the_other_cap_keep_their_own_sides():
    scores = [ViewScore(0.9, 5), ViewScore(0.2, 5)]
    caps = [ViewScore(0.5, 1), ViewScore(0.5, 1)]
    out = _sides_shared_in_cap_groups(scores, caps, [("P", True), ("P", False)])
    assert out == scores


# ---------------------------------------------------------------------- in the cell


@pytest.fixture(scope="module")
def taught(tmp_path_factory):
    """A cell whose learner was taught four WP1.5 placements right (the rests of seed 7's
    learning stream that camera 2 accepted: parts 49, 64, 96, 138), as camera 2's yes would:
    the right rotation is found by ground truth here, standing in for its verdict."""
    from cell.experiments.recognition import TestArrival
    from cell.layout import load_cell_config
    from cell.run import CellRun, RunOptions

    out = tmp_path_factory.mktemp("cap-thirds")
    run = CellRun(load_cell_config(), RunOptions(parts=0, seed=4, out=out, lighting="uncontrolled",
                                                 memory=out / "memory.sqlite"))  # fmt: skip
    learner = run.learner.learner
    for face, yaw in ((2, 0.1226), (0, 0.5679), (3, 2.4918), (2, 1.2071)):
        observation, cands, right = _decide(run, TestArrival("WP1.5", face, yaw, 0.0))
        learner.feedback(observation, cands[right.index(True)], True)
        learner._cycle = None
    assert len(learner.face_models) == 4
    yield run
    run.close()


def _first_decision_right(run, seed: int, index: int, part_type: str):
    """Test arrival ``index`` of ``seed``'s set: its first candidate is of ``part_type`` and
    right (ground truth); the candidates and which are right."""
    from cell.experiments.recognition import draw_test_arrivals

    arrival = draw_test_arrivals(run.part_types, run.metas, 100, seed)[index]
    assert arrival.part_type == part_type
    _, cands, right = _decide(run, arrival)
    run.learner.learner._cycle = None
    assert cands[0].part_type == part_type and right[0], (index, math.degrees(arrival.yaw_rad))
    return cands, right


def _decide(run, arrival):
    from cell.experiments.recognition import _show_test_part, score_rotation

    capture, quat_rest = _show_test_part(run, arrival)
    observation = run.perception.observe(capture.frames, views=capture.views)
    cands = run.learner.learner.candidates(observation)
    meta = run.metas[arrival.part_type]
    right = [score_rotation(meta, quat_rest, np.asarray(c.R_delta)).success for c in cands]
    return observation, cands, right


# Seed 7's test arrivals 3 (target on a side, face 3 down) and 48 (target down): with these
# four signatures, the box's sides put a third-turned cap first (checked against the ranking
# without cap groups); 49 stands on the target cap's other cap. (Arrival 9, target up, is
# left out: which cap it keeps up turns on camera 1's atoms shared with the target, which the
# render noise of the arrivals shown before it moves by about 3 in cost.)
@pytest.mark.parametrize("index", [3, 48, 49])
def test_a_taught_learner_turns_the_cap_onto_the_banded_third(taught, index):

    cands, right = _first_decision_right(taught, 7, index, "WP1.5")
    # The memory's recalls (carried by a yaw known to a sixth turn) do not come first wrong.
    recalled = [ok for c, ok in zip(cands, right, strict=True) if c.source == "memory"]
    assert not recalled or recalled[0] or cands[0].source != "memory"


# ---------------------------------------------------------------------- sides that differ


@pytest.fixture(scope="module")
def taught_wp34(tmp_path_factory):
    """A cell on fresh seed 13's own memory after its 150 learning parts
    (``tests/data/memory/seed13-150parts.sqlite.xz``, written by ``cell experiment converge
    --motion full --parts 150 --seed 13``, vacuumed): the memory its last checkpoint decided
    with."""
    import lzma
    import shutil

    from cell.layout import load_cell_config
    from cell.run import CellRun, RunOptions

    out = tmp_path_factory.mktemp("sides-differ")
    memory = out / "memory.sqlite"
    with lzma.open(DATA / "memory" / "seed13-150parts.sqlite.xz") as src, memory.open("wb") as dst:
        shutil.copyfileobj(src, dst)
    run = CellRun(load_cell_config(), RunOptions(parts=0, seed=13, out=out, lighting="uncontrolled",
                                                 memory=memory))  # fmt: skip
    yield run
    run.close()


# Seed 13's test arrivals 26 (cap G up: only a yaw to find) and 31 (lying on a side). WP3.4's
# sides each show their own colour, so they tell the thirds apart where the caps' glyphs,
# seen under the uncontrolled light, put a third-turned cap first (both failed before).
@pytest.mark.parametrize("index", [26, 31])
def test_sides_that_differ_order_the_thirds(taught_wp34, index):

    _first_decision_right(taught_wp34, 13, index, "WP3.4")


def test_faces_alike_reads_the_body_colour_only():
    from types import SimpleNamespace

    from learning.rotation.views import FaceModels, faces_alike

    def face(name, *colours):
        cols = [SimpleNamespace(share=s, rgb=rgb, centroid_m=(0.0, 0.0, 0.0)) for s, rgb in colours]
        return SimpleNamespace(face=name, px=400, colours=cols, normal_xyz=(1.0, 0.0, 0.0))

    orange, grey, teal = (0.9, 0.5, 0.15), (0.5, 0.48, 0.37), (0.1, 0.4, 0.45)
    models = FaceModels()
    # One body colour, a neighbour's colour bled into one face: alike.
    box = SimpleNamespace(faces=[face("+y", (0.8, orange), (0.2, grey)), face("-y", (1.0, orange))])
    assert faces_alike(box, models, ["+y", "-y"]) is True
    box = SimpleNamespace(faces=[face("+y", (1.0, teal)), face("-y", (1.0, orange))])
    assert faces_alike(box, models, ["+y", "-y"]) is False
    assert faces_alike(box, models, ["+y"]) is None
