"""Chromaticity histograms: normalised, blind to the light's intensity, shape-checked."""

import numpy as np
import pytest

from perception.colour import CHROMA_BINS, chroma_histogram
from perception.exceptions import InvalidInputError


def test_chroma_histogram_is_normalised_and_ignores_dark_pixels():
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[:2] = (200, 50, 50)
    mask = np.ones((4, 4), bool)
    h = chroma_histogram(rgb, mask)
    assert h.shape == (CHROMA_BINS**2,)
    assert h.sum() == pytest.approx(1.0)
    # r = 0.67, g = 0.17: one bin holds every coloured pixel; the black half counts nowhere.
    assert h[5 * CHROMA_BINS + 1] == pytest.approx(1.0)
    assert chroma_histogram(rgb, np.zeros((4, 4), bool)).sum() == 0.0


def test_chroma_histogram_does_not_see_the_light_intensity():
    rgb = np.random.default_rng(0).integers(40, 120, (8, 8, 3)).astype(np.uint8)
    mask = np.ones((8, 8), bool)
    np.testing.assert_allclose(chroma_histogram(rgb, mask), chroma_histogram(2 * rgb, mask))


def test_chroma_histogram_refuses_mismatched_shapes():
    with pytest.raises(InvalidInputError, match=r"\(4, 4\)"):
        chroma_histogram(np.zeros((4, 4), np.uint8), np.ones((4, 4), bool))
    with pytest.raises(InvalidInputError, match=r"\(3, 3\)"):
        chroma_histogram(np.zeros((4, 4, 3), np.uint8), np.ones((3, 3), bool))
