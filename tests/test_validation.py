"""Camera 2's verdict from images alone: the target face at the target yaw passes under random
light, a turned target fails and reports its yaw offset, other faces and an empty station fail.
A plain face in the colour of the target's mark or of its ground, the face opposite the target,
and a look-alike without the target's mark all fail; a face turned by its own symmetry passes."""

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from cell.bench.verdict import run_verdict_benchmark
from cell.camera import Lighting, render
from cell.exceptions import CellConfigError
from cell.layout import load_cell_config
from cell.parts import load_part_meta
from cell.parts.stage import PartStage
from perception.exceptions import InvalidInputError, UnknownTargetError
from perception.segmentation import Background
from perception.validation import Validator

PARTS = ("WP3.2", "WP1.2", "WP2.4", "WP2.2")  # rich texture, corner mark, muted patterns
# Targets whose opposite face is plain: in the target's mark colour (WP1.3: yellow with a navy
# stripe, navy opposite; WP1.4: green with a cream stripe, cream opposite) or in its ground
# colour (WP1.6), and a prism's opposite cap (WP3.5) and a patterned face (WP2.3).
OPPOSITE_PARTS = ("WP1.3", "WP1.4", "WP1.6", "WP2.3", "WP3.5")
# A hexagonal prism on a side (slanted neighbours under random light) and pale pastel faces that
# a bright light clips: correct placements that the former score rejected.
HARD_PARTS = ("WP3.3", "WP2.5")


@pytest.fixture(scope="module")
def stage():
    config = load_cell_config()
    rng = np.random.default_rng(3)
    light = Lighting("uncontrolled")
    with PartStage(config) as s:
        empty = [render(s.client, config.camera2, light, rng) for _ in range(3)]
        controlled = render(s.client, config.camera2, Lighting("controlled"))
        validator = Validator(controlled, Background.fit(empty))
        for part_id in {*PARTS, *OPPOSITE_PARTS, *HARD_PARTS}:
            validator.add_target(part_id, load_part_meta(part_id).target_image_path)

        def look(part_id, face, yaw, lighting=light):
            s.show(load_part_meta(part_id), face, yaw)
            return render(s.client, config.camera2, lighting, rng)

        yield SimpleNamespace(validator=validator, look=look, empty=empty[0], stage=s, rng=rng)


@pytest.mark.parametrize("part_id", PARTS)
def test_target_face_at_target_yaw_passes(stage, part_id):
    meta = load_part_meta(part_id)
    for yaw in (0.0, math.radians(3)):
        verdict = stage.validator.judge(part_id, stage.look(part_id, meta.target_face, yaw))
        assert verdict.success, verdict
        assert verdict.score >= stage.validator.threshold


@pytest.mark.parametrize("part_id", PARTS + HARD_PARTS)
def test_small_yaw_errors_pass(stage, part_id):
    # Placement is never perfect: 5 deg is well inside the 15 deg yaw tolerance.
    meta = load_part_meta(part_id)
    for yaw_deg in (5.0, -5.0):
        frame = stage.look(part_id, meta.target_face, math.radians(yaw_deg))
        verdict = stage.validator.judge(part_id, frame)
        assert verdict.success, (yaw_deg, verdict)


@pytest.mark.parametrize("part_id", HARD_PARTS)
def test_target_under_a_clipping_light_passes(stage, part_id):
    # A bright, steep light saturates the pale faces (a channel at 255 is only a lower bound).
    bright = Lighting("uncontrolled", min_elevation_deg=85.0, diffuse_range=(0.9, 0.9))
    meta = load_part_meta(part_id)
    frame = stage.look(part_id, meta.target_face, 0.0, bright)
    top = stage.validator.part_mask(frame)
    assert (frame.rgb[top] >= 250).any(axis=1).mean() > 0.2  # the light does clip the face
    verdict = stage.validator.judge(part_id, frame)
    assert verdict.success, verdict


@pytest.mark.parametrize("part_id", PARTS)
def test_other_faces_fail(stage, part_id):
    meta = load_part_meta(part_id)
    for face in range(len(meta.faces)):
        if face != meta.target_face:
            assert not stage.validator.judge(part_id, stage.look(part_id, face, 0.0)).success


@pytest.mark.parametrize(
    ("part_id", "face"),
    [("WP1.3", 3), ("WP1.4", 4)],
    ids=["WP1.3-navy", "WP1.4-cream"],
)
def test_a_plain_face_in_the_marks_colour_fails(stage, part_id, face):
    # Seen in real runs: these plain faces passed for their targets at 0.55-0.61 (the mark's
    # colour is everywhere on them, so a mark check alone passes too).
    meta = load_part_meta(part_id)
    assert meta.faces[face].design == "plain"
    for yaw in (0.0, math.pi):
        verdict = stage.validator.judge(part_id, stage.look(part_id, face, yaw))
        assert not verdict.success, verdict
        assert verdict.score < 0.5 * stage.validator.threshold, verdict


@pytest.mark.parametrize("part_id", OPPOSITE_PARTS)
def test_the_opposite_face_fails(stage, part_id):
    meta = load_part_meta(part_id)
    opposite = meta.opposite_face(meta.target_face)
    assert opposite is not None
    for yaw in (0.0, math.pi):
        verdict = stage.validator.judge(part_id, stage.look(part_id, opposite, yaw))
        assert not verdict.success, verdict
        assert verdict.best_any_yaw < stage.validator.threshold, verdict


def test_a_look_alike_without_the_mark_fails(stage):
    # WP2.5's striped face has WP2.2's target's ground and stripes but not its tan corner mark
    # (a wrong part-type guess seen in a real run scored 0.69 on the rest of the face).
    verdict = stage.validator.judge("WP2.2", stage.look("WP2.5", 0, 0.0))
    assert not verdict.success
    assert "mark" in verdict.reason


def test_turned_target_fails_and_reports_its_yaw(stage):
    meta = load_part_meta("WP3.2")  # an elongated face with an asymmetric glyph
    assert meta.target.symmetry_deg == 360
    verdict = stage.validator.judge("WP3.2", stage.look("WP3.2", meta.target_face, math.pi))
    assert not verdict.success
    assert abs(abs(verdict.yaw_offset_deg) - 180.0) <= 10.0
    assert verdict.best_any_yaw >= stage.validator.threshold


def test_a_yaw_past_the_tolerance_fails_and_reports_its_yaw(stage):
    # 25 deg is past the 15 deg tolerance but close enough to look almost like the target:
    # the yaw search, not the threshold, rejects it.
    meta = load_part_meta("WP1.2")
    for yaw_deg in (25.0, -25.0):
        frame = stage.look("WP1.2", meta.target_face, math.radians(yaw_deg))
        verdict = stage.validator.judge("WP1.2", frame)
        assert not verdict.success, verdict
        assert abs(verdict.yaw_offset_deg - yaw_deg) <= 10.0, verdict


def test_a_face_turned_by_its_symmetry_passes(stage, tmp_path):
    # A target image of a face with 180 deg symmetry (WP2.1's dots), rendered as the generator
    # renders target.png: turned by 180 deg it is the target, turned by 90 deg it is not.
    meta = load_part_meta("WP2.1")
    face = 2
    assert meta.faces[face].symmetry_deg == 180
    frame = stage.stage.render_face(meta, face, 0.0)
    path = tmp_path / "target.png"
    cv2.imwrite(str(path), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
    stage.validator.add_target("WP2.1-dots", path)
    try:
        turned = stage.validator.judge("WP2.1-dots", stage.look("WP2.1", face, math.pi))
        assert turned.success, turned
        quarter = stage.validator.judge("WP2.1-dots", stage.look("WP2.1", face, math.pi / 2))
        assert not quarter.success, quarter
    finally:
        del stage.validator.targets["WP2.1-dots"]


def test_empty_station_and_unknown_target(stage):
    verdict = stage.validator.judge("WP3.2", stage.empty)
    assert not verdict.success and "no part" in verdict.reason
    with pytest.raises(UnknownTargetError, match="no target image for 'WP9.9'; valid choices: WP"):
        stage.validator.judge("WP9.9", stage.empty)
    with pytest.raises(InvalidInputError, match="1.5"):
        Validator(stage.empty, None, threshold=1.5)


def test_the_calibration_bench_refuses_an_unknown_lighting():
    with pytest.raises(CellConfigError, match="uncontrolled, controlled"):
        run_verdict_benchmark("dim")


@pytest.fixture(scope="module")
def every_target(stage):
    """A validator that knows all 20 targets (recognition asks whose target face is up)."""
    from cell.parts import part_ids

    v = Validator(stage.validator.empty, stage.validator.background, stage.validator.threshold)
    for part_id in part_ids():
        v.add_target(part_id, load_part_meta(part_id).target_image_path)
    return v


def test_recognise_names_the_part_type_whose_target_is_up(stage, every_target):
    # The learner guessed WP1.3, but the part is a WP1.2 with its target face up.
    frame = stage.look("WP1.2", load_part_meta("WP1.2").target_face, 0.0)
    assert not every_target.judge("WP1.3", frame).success
    verdict = every_target.recognise("WP1.3", frame)
    assert verdict.success and verdict.part_type == "WP1.2"
    own = every_target.recognise("WP1.2", frame)
    assert own.success and own.part_type == "" and not own.no_target_up


def test_recognise_prefers_the_real_target_over_a_turned_look_alike(stage, every_target):
    # WP2.3's target turned by about 80 deg looks like WP2.6's target: asked about WP2.6, the
    # frame is WP2.3's target face (turned), not a WP2.6 to turn by 80 deg.
    frame = stage.look("WP2.3", load_part_meta("WP2.3").target_face, math.radians(80))
    look_alike = every_target.judge("WP2.6", frame)
    assert not look_alike.success
    verdict = every_target.recognise("WP2.6", frame)
    assert not verdict.success and verdict.part_type == "WP2.3"
    assert verdict.best_any_yaw >= every_target.threshold
    assert abs(verdict.yaw_offset_deg - 80.0) <= 15.0


def test_recognise_says_when_no_target_face_is_up(stage, every_target):
    meta = load_part_meta("WP3.2")
    face = next(f for f in meta.up_faces if f != meta.target_face)
    verdict = every_target.recognise("WP3.2", stage.look("WP3.2", face, 0.4))
    assert not verdict.success and verdict.no_target_up
    with pytest.raises(UnknownTargetError, match="no target image"):
        every_target.recognise("WP9.9", stage.empty)


def _recognise_measuring_all(validator, part_type, frame):
    """recognise() as it was before the screen: every target measured."""
    mask = validator.part_mask(frame)
    if mask is None:
        return validator.decide(None)
    seen = validator._seen(frame, mask)
    verdicts = {
        q: validator.decide(validator._measure_seen(t, seen)) for q, t in validator.targets.items()
    }
    return validator._choose(verdicts, part_type)


def test_recognise_with_the_screen_equals_measuring_every_target(stage, every_target):
    # The screen skips only targets that cannot change the verdict: on look-alike families
    # (WP2.x), a prism (WP3.3), target faces near and far from yaw 0 and other faces up, the
    # verdict is the one that measures all 20 targets.
    for part_id in ("WP2.1", "WP2.3", "WP3.3", "WP1.2"):
        meta = load_part_meta(part_id)
        other = next(f for f in meta.up_faces if f != meta.target_face)
        for face, yaw in ((meta.target_face, 0.05), (meta.target_face, 1.4), (other, 0.3)):
            frame = stage.look(part_id, face, yaw)
            for asked in (part_id, "WP2.6"):
                assert every_target.recognise(asked, frame) == _recognise_measuring_all(
                    every_target, asked, frame
                ), (part_id, face, yaw, asked)


def test_the_screen_bounds_every_targets_best_score(stage, every_target):
    from perception.target_screen import colour_cells, screen_bound
    from perception.validation import COLOUR_SCALE, UNBOUNDED

    for part_id, yaw in (("WP2.1", 0.0), ("WP3.3", 0.5), ("WP1.4", 2.0)):
        frame = stage.look(part_id, load_part_meta(part_id).target_face, yaw)
        seen = every_target._seen(frame, every_target.part_mask(frame))
        part = (seen.masks & 1) > 0
        cells, clipped, _ = colour_cells(seen.lower[part], seen.upper[part] >= UNBOUNDED)
        for target in every_target.targets.values():
            screen = every_target._screen(target)
            bound = screen_bound(screen, cells, clipped, seen.top_px, COLOUR_SCALE)
            similarity = every_target._measure_seen(target, seen)
            best = max(similarity.score, similarity.best_other)
            assert best <= bound + 1e-6, (part_id, target.part_type, best, bound)
