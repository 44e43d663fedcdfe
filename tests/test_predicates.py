"""Key atoms and ne predicates (seed 000, Table I, Algorithm 1) on hand-made label images."""

from __future__ import annotations

import numpy as np
import pytest

from perception.exceptions import InvalidInputError
from perception.predicates import format_predicates, key_atoms, neighbour_pairs, segment_image


def fig2b() -> np.ndarray:
    """Fig. 2b / Table I: cluster 1 surrounds clusters 3 | 2 | 4; only 1 touches background."""
    labels = np.zeros((10, 12), int)
    labels[1:9, 1:11] = 1
    labels[3:7, 3:5] = 3
    labels[3:7, 5:7] = 2
    labels[3:7, 7:9] = 4
    return labels


def test_table_one_exactly():
    atoms = key_atoms(fig2b())
    assert " ".join(format_predicates(atoms)) == (
        "ne(1,2) ne(1,3) ne(1,4) ne(1,0) ne(2,1) ne(2,3) ne(2,4) ne(3,1) ne(3,2) ne(4,1) ne(4,2)"
    )
    assert [a.label for a in atoms] == [1, 2, 3, 4]
    assert [a.area_px for a in atoms] == [80 - 24, 8, 8, 8]


def test_each_relation_sampled_once_and_symmetric():
    pairs = neighbour_pairs(segment_image(fig2b())[0])
    assert all(i < j for i, j in pairs)  # unordered, each once
    atoms = {a.label: set(a.neighbours) for a in key_atoms(fig2b())}
    for a, nb in atoms.items():
        for b in nb - {0}:
            assert a in atoms[b]


def test_each_connected_segment_is_a_key_atom():
    labels = np.zeros((5, 9), int)
    labels[1:4, 1:4] = 7
    labels[1:4, 5:8] = 7  # same colour, not touching: two key atoms
    atoms = key_atoms(labels)
    assert [(a.label, a.neighbours) for a in atoms] == [(7, (0,)), (7, (0,))]
    assert atoms[0].centroid_px == pytest.approx((2.0, 2.0))


def test_image_border_counts_as_background():
    atoms = key_atoms(np.full((4, 4), 5))
    assert atoms[0].neighbours == (0,)


def test_small_segments_merge_into_longest_neighbour():
    labels = fig2b()
    labels[1, 5] = 9  # one-pixel speckle inside cluster 1
    assert 9 in {a.label for a in key_atoms(labels)}
    merged = key_atoms(labels, min_segment_px=3)
    assert format_predicates(merged) == format_predicates(key_atoms(fig2b()))


@pytest.mark.parametrize("bad", [np.zeros((3, 3, 3), int), np.zeros((3, 3)), -np.ones((3, 3), int)])
def test_bad_label_images(bad):
    with pytest.raises(InvalidInputError):
        key_atoms(bad)
