"""Camera 2's verdict from images alone: the target face at the target yaw passes under random
light, a turned target fails and reports its yaw offset, other faces and an empty station fail."""

import math

import numpy as np
import pytest

from cell.camera import Lighting, render
from cell.exceptions import CellError
from cell.layout import load_cell_config
from cell.parts import load_part_meta
from cell.parts.stage import PartStage
from cell.validation import Validator
from perception.segmentation import Background

PARTS = ("WP3.2", "WP1.2", "WP2.4", "WP2.2")  # rich texture, corner mark, muted patterns


@pytest.fixture(scope="module")
def stage():
    config = load_cell_config()
    rng = np.random.default_rng(3)
    light = Lighting("uncontrolled")
    with PartStage(config) as s:
        empty = [render(s.client, config.camera2, light, rng) for _ in range(3)]
        controlled = render(s.client, config.camera2, Lighting("controlled"))
        validator = Validator(controlled, Background.fit(empty))
        for part_id in PARTS:
            validator.add_target(part_id, load_part_meta(part_id).target_image_path)

        def look(part_id, face, yaw):
            s.show(load_part_meta(part_id), face, yaw)
            return render(s.client, config.camera2, light, rng)

        yield validator, look, empty[0]


@pytest.mark.parametrize("part_id", PARTS)
def test_target_face_at_target_yaw_passes(stage, part_id):
    validator, look, _ = stage
    meta = load_part_meta(part_id)
    for yaw in (0.0, math.radians(3)):
        verdict = validator.judge(part_id, look(part_id, meta.target_face, yaw))
        assert verdict.success, verdict
        assert verdict.score >= validator.threshold


@pytest.mark.parametrize("part_id", PARTS)
def test_other_faces_fail(stage, part_id):
    validator, look, _ = stage
    meta = load_part_meta(part_id)
    for face in range(len(meta.faces)):
        if face != meta.target_face:
            assert not validator.judge(part_id, look(part_id, face, 0.0)).success


def test_a_look_alike_without_the_mark_fails(stage):
    # WP2.5's striped face has WP2.2's target's ground and stripes but not its tan corner mark
    # (a wrong part-type guess seen in a real run scored 0.69 on the rest of the face).
    validator, look, _ = stage
    verdict = validator.judge("WP2.2", look("WP2.5", 0, 0.0))
    assert not verdict.success


def test_turned_target_fails_and_reports_its_yaw(stage):
    validator, look, _ = stage
    meta = load_part_meta("WP3.2")  # an elongated face with an asymmetric glyph
    assert meta.target.symmetry_deg == 360
    verdict = validator.judge("WP3.2", look("WP3.2", meta.target_face, math.pi))
    assert not verdict.success
    assert abs(abs(verdict.yaw_offset_deg) - 180.0) <= 10.0
    assert verdict.best_any_yaw >= validator.threshold


def test_empty_station_and_unknown_target(stage):
    validator, _, empty = stage
    verdict = validator.judge("WP3.2", empty)
    assert not verdict.success and "no part" in verdict.reason
    with pytest.raises(CellError, match="no target image"):
        validator.judge("WP9.9", empty)
    with pytest.raises(CellError):
        Validator(empty, None, threshold=1.5)
