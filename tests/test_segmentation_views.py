"""Partial views and multi-camera arrival series: a part cut by the image border is kept."""

from __future__ import annotations

import _synthetic_faces as synth
import pytest

from perception.exceptions import InvalidInputError, NoObjectError
from perception.segmentation import Background, segment_series, segment_views

RED = (190, 45, 45)


@pytest.fixture(scope="module")
def background():
    return Background.fit(synth.empty_frames(4, noise=2.0))


def test_a_frame_cut_by_the_border_is_kept_with_its_cut(background):
    # 6 cm upstream the 4.5 cm part runs out of camera 1's field of view.
    cut = synth.render_face(synth.plain(RED), (0.045, 0.03), centre_xy=(0.51, -0.30))
    whole = synth.render_face(synth.plain(RED), (0.045, 0.03))
    series = segment_series([cut, whole], background)
    assert len(series.views) == 2
    first, last = series.views
    assert first.touches_border and first.cut_px > 0
    assert not last.touches_border and last.cut_px == 0
    # The visible part of the cut frame is segmented, smaller than the whole part.
    assert 0.2 * last.mask.sum() < first.mask.sum() < last.mask.sum()
    assert series.genuine == 1


def test_among_cut_frames_the_genuine_one_is_the_most_central(background):
    frames = [
        synth.render_face(synth.plain(RED), (0.045, 0.03), centre_xy=(x, -0.30))
        for x in (0.515, 0.505)
    ]
    series = segment_series(frames, background)
    assert all(v.touches_border for v in series.views)
    assert series.genuine == 1
    assert series.views[1].mask.sum() > series.views[0].mask.sum()  # more of it in view


def test_segment_views_each_against_its_own_background(background):
    series = synth.arrival_series(synth.plain(RED), (0.04, 0.03), n=3, step_m=0.01)
    empty = synth.empty_frames(1)
    out = segment_views(
        {"camera1": series, "late": empty}, {"camera1": background, "late": background}
    )
    assert list(out) == ["camera1"]  # the view that never saw the part is left out
    assert len(out["camera1"].views) == 3
    with pytest.raises(InvalidInputError, match="no entry for view 'side'"):
        segment_views({"side": series}, {"camera1": background})
    with pytest.raises(NoObjectError):
        segment_views({"camera1": empty}, {"camera1": background})
