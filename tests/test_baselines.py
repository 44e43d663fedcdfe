"""The 2-D baselines (seed 000, Table III): each one's own behaviour and argument checks."""

from __future__ import annotations

import _synthetic_faces as synth
import numpy as np
import pytest

from perception.baselines import (
    BRISKDescriber,
    HistogramDescriber,
    ORBDescriber,
    SIFTDescriber,
    ZernikeDescriber,
)
from perception.exceptions import InvalidInputError
from perception.segmentation import Background

RED, BLUE, YELLOW, GREEN = (190, 45, 45), (45, 75, 190), (205, 185, 45), (45, 150, 65)


def checkerboard(a, b, n=6):
    return lambda s, t: np.where(
        (((s + 0.5) * n).astype(int) + ((t + 0.5) * n).astype(int))[:, None] % 2 == 0,
        np.asarray(a, float),
        np.asarray(b, float),
    )


def glyph_like(a, b):
    """Asymmetric texture with corners: an L of bars and a dot grid."""

    def paint(s, t):
        out = np.tile(np.asarray(a, float), (len(s), 1))
        out[(s < -0.2) & (t > -0.35)] = b
        out[(t < -0.25) & (s > -0.35)] = b
        out[((np.round(s * 8) % 2 == 0) & (np.round(t * 8) % 2 == 0)) & (s > 0) & (t > 0)] = b
        return out

    return paint


@pytest.fixture(scope="module")
def background():
    return Background.fit(synth.empty_frames(3))


@pytest.fixture(scope="module")
def textured(background):
    def series(paint, yaw):
        return synth.arrival_series(paint, (0.05, 0.05), n=2, yaw=yaw, noise=1.0)

    return series


@pytest.mark.parametrize("cls", [SIFTDescriber, BRISKDescriber, ORBDescriber])
def test_keypoints_match_a_textured_face_to_itself(cls, background, textured):
    d = cls()
    a = d.describe(textured(glyph_like(RED, YELLOW), 0.0), background)
    b = d.describe(textured(checkerboard(BLUE, GREEN), 0.3), background)
    query = d.describe(textured(glyph_like(RED, YELLOW), 0.9), background)
    assert len(a.descriptors) >= 5
    ranked = d.match(query, [b, a])
    assert ranked[0].index == 1
    assert 0.0 <= ranked[1].score <= ranked[0].score <= 1.0


@pytest.mark.parametrize("cls", [SIFTDescriber, BRISKDescriber, ORBDescriber])
def test_plain_face_has_few_keypoints(cls, background, textured):
    d = cls()
    plain = d.describe([synth.render_face(synth.plain(RED), (0.04, 0.03))], background)
    rich = d.describe(textured(glyph_like(RED, YELLOW), 0.0), background)
    assert len(plain.descriptors) < len(rich.descriptors) / 2  # only the outline's corners
    empty = plain.__class__(plain.geometry, plain.descriptors[:0], plain.points_px[:0], d.name)
    assert d.similarity(empty, rich) == 0.0


def test_histogram_tells_colours_apart(background):
    d = HistogramDescriber()
    red = d.describe([synth.render_face(synth.plain(RED), (0.04, 0.03), gain=0.8)], background)
    red2 = d.describe([synth.render_face(synth.plain(RED), (0.03, 0.03), gain=1.2)], background)
    blue = d.describe([synth.render_face(synth.plain(BLUE), (0.04, 0.03))], background)
    assert d.similarity(red, red2) > 0.8
    assert d.similarity(red, blue) < 0.1
    assert red.hist.sum() == pytest.approx(1.0)


def test_zernike_is_rotation_invariant(background):
    d = ZernikeDescriber()
    paint = glyph_like(RED, YELLOW)
    a = d.describe([synth.render_face(paint, (0.05, 0.03), yaw=0.0)], background)
    b = d.describe([synth.render_face(paint, (0.05, 0.03), yaw=1.0)], background)
    c = d.describe([synth.render_face(synth.plain(RED), (0.04, 0.04), yaw=0.0)], background)
    assert d.similarity(a, b) > d.similarity(a, c)
    with pytest.raises(InvalidInputError, match="different lengths"):
        d.similarity(
            a,
            ZernikeDescriber(degree=4).describe(
                [synth.render_face(paint, (0.05, 0.03))], background
            ),
        )


@pytest.mark.parametrize(
    ("cls", "kwargs"),
    [
        (SIFTDescriber, {"ratio": 0}),
        (SIFTDescriber, {"reprojection_px": 0}),
        (BRISKDescriber, {"ratio": 1.5}),
        (ORBDescriber, {"side_px": 4}),
        (SIFTDescriber, {"threshold": -0.1}),
        (ZernikeDescriber, {"degree": 0}),
        (ZernikeDescriber, {"side_px": 2}),
        (ZernikeDescriber, {"scale": 0}),
        (HistogramDescriber, {"bins": 1}),
        (HistogramDescriber, {"bins": 64}),
    ],
)
def test_constructor_validation(cls, kwargs):
    with pytest.raises(InvalidInputError):
        cls(**kwargs)
