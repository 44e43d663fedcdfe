"""The target screen's colour cells and bound, on small synthetic images (no simulator)."""

import numpy as np
import pytest

from perception.target_screen import CELL_LEVELS, colour_cells, prepare_screen, screen_bound

UNBOUNDED = 1.0e4


def test_colour_cells_are_distinct_and_index_every_pixel():
    lower = np.array([[0, 0, 0], [7, 7, 7], [8, 0, 255], [300, -5, 12]], np.float32)
    clipped = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 1], [0, 0, 0]], bool)
    cells, cell_clipped, inverse = colour_cells(lower, clipped)
    assert len(cells) == 3  # the first two pixels share a cell
    np.testing.assert_array_equal(cells[inverse], np.clip(lower, 0, 255) // CELL_LEVELS)
    np.testing.assert_array_equal(cell_clipped[inverse], clipped)


def _target(colour, size=12):
    """A square target of one colour in a 20 x 20 image, its box with a 3 px margin."""
    mask = np.zeros((20, 20), bool)
    mask[4 : 4 + size, 4 : 4 + size] = True
    lower = np.zeros((20, 20, 3), np.float32)
    lower[mask] = colour
    upper = np.where(lower >= 250, UNBOUNDED, lower).astype(np.float32)
    ground = mask.copy()
    mark = np.zeros_like(mask)
    mark[6:8, 6:8] = True
    ground &= ~mark
    box = (1, 1, 19, 19)
    return prepare_screen(box, mask, ground, np.zeros_like(mask), mark, lower, upper, UNBOUNDED)


def _frame(colour, n=144, clipped=(False, False, False)):
    lower = np.tile(np.asarray(colour, np.float32), (n, 1))
    return colour_cells(lower, np.tile(np.asarray(clipped), (n, 1)))[:2]


def test_a_frame_of_the_targets_colour_may_match_it_fully():
    cells, clipped = _frame((120, 60, 30))
    assert screen_bound(_target((120, 60, 30)), cells, clipped, 144, 25.0) == pytest.approx(1.0)


def test_a_frame_of_other_colours_cannot_match():
    cells, clipped = _frame((20, 200, 220))
    assert screen_bound(_target((120, 60, 30)), cells, clipped, 144, 25.0) < 1e-6
    assert screen_bound(_target((120, 60, 30)), cells[:0], clipped[:0], 144, 25.0) == 0.0


def test_a_larger_top_face_lowers_the_bound():
    cells, clipped = _frame((120, 60, 30))
    target = _target((120, 60, 30))
    assert screen_bound(target, cells, clipped, 2 * 144, 25.0) < 0.6


def test_a_clipped_frame_channel_may_be_brighter_than_it_looks():
    # The frame's red channel is clipped at 200: the true colour may be the target's 252.
    target = _target((252, 60, 30))
    cells, clipped = _frame((200, 60, 30), clipped=(True, False, False))
    assert screen_bound(target, cells, clipped, 144, 25.0) == pytest.approx(1.0)
    cells, clipped = _frame((100, 60, 30))  # unclipped and far darker: no match
    assert screen_bound(target, cells, clipped, 144, 25.0) < 0.05


def test_the_screen_set_bounds_every_target_as_one_screen_does():
    from perception.target_screen import ScreenSet

    rng = np.random.default_rng(1)
    colours = [rng.integers(0, 256, 3) for _ in range(3)]
    targets = [_target(tuple(c), size) for c, size in zip(colours, (6, 9, 12), strict=True)]
    targets.append(_target((251, 252, 10)))  # clipped channels
    screens = ScreenSet(targets)
    for k in range(5):
        lower = rng.integers(0, 256, (40, 3)).astype(np.float32)
        for i in range(k % 4):
            lower[i] = colours[i]  # some frames hold some targets' colours
        cells, clipped, _ = colour_cells(lower, rng.random((40, 3)) < 0.1)
        for top_px in (30, 200):
            expected = [screen_bound(t, cells, clipped, top_px, 25.0) for t in targets]
            assert top_px == 200 or k < 2 or max(expected) > 0.5  # the test sees real bounds
            np.testing.assert_allclose(
                screens.bounds(cells, clipped, top_px, 25.0), expected, rtol=1e-6, atol=1e-7
            )
