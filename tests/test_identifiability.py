"""The identifiability bound: which arrivals camera 1's views can tell apart (issue 13).

Two parts, four yaws a face, half-size renders: WP1.1 is a plain cube whose only mark is its
target face, so a top view alone leaves most arrivals ambiguous; WP3.1 has a distinct glyph on
every face.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from cell.exceptions import CellConfigError
from cell.experiments import identifiability as ident
from cell.layout import load_cell_config
from cell.parts import load_part_meta

PARTS = ("WP1.1", "WP3.1")
POOL = ("top", "oblique-90", "oblique+30", "oblique+150", "below")


@pytest.fixture(scope="module")
def config():
    return load_cell_config()


@pytest.fixture(scope="module")
def analyses(config):
    views = ident.candidate_views(config)
    return ident._analyse(config, PARTS, {k: views[k] for k in POOL}, 4, 0.5, 0)


def test_top_view_cannot_tell_a_plain_cube_apart(analyses):
    top = ident._bound(analyses, ("top",))
    # WP1.1 from above: only its target face is marked, so only arrivals with the target up
    # (one face in six) show which way to turn.
    assert top["by_part"]["WP1.1"] <= 0.34
    assert top["by_part"]["WP3.1"] == 1.0
    assert top["overall"] == pytest.approx(np.mean(list(top["by_part"].values())), abs=1e-3)
    assert set(top) >= {"overall", "WP1", "WP3", "capped_by"}
    capped = {(c["part"], c["face_down"]) for c in top["capped_by"]}
    assert ("WP1.1", "+z") in capped  # target face down, plain symmetric top


def test_side_views_and_the_window_resolve_it(analyses):
    top = ident._bound(analyses, ("top",))
    sides = ident._bound(analyses, ("top", "oblique-90", "oblique+30", "oblique+150"))
    every = ident._bound(analyses, POOL)
    assert sides["WP1"] > top["WP1"] + 0.3
    # With the target face down and a plain top, only the camera below sees which way it lies.
    assert ("WP1.1", "+z") in {(c["part"], c["face_down"]) for c in sides["capped_by"]}
    assert every["overall"] >= sides["overall"]
    assert every["WP1"] >= 0.9


def test_more_views_never_lower_the_bound(analyses):
    previous = 0.0
    for k in range(1, len(POOL) + 1):
        bound = ident._bound(analyses, POOL[:k])["overall"]
        assert bound >= previous
        previous = bound


def test_noise_floor_is_measured_above_zero(analyses):
    for a in analyses:
        assert (a.floor[:, 0] >= ident.MIN_FLOOR_APPEARANCE).all()
        # A state is never "told apart" from itself.
        for m in range(len(a.images)):
            assert np.allclose(np.diag(a.distance[m, 0]), 0.0)


def test_rotations_are_compared_modulo_the_target_symmetry():
    meta = load_part_meta("WP1.1")
    up = meta.opposite_face(meta.target_face)  # resting on it puts the target up
    states = [ident.ArrivalState("WP1.1", up, math.radians(a)) for a in (0, 90, 180)]
    conflicts = ident._conflicts(meta, states)
    assert not conflicts.diagonal().any()
    assert conflicts[0, 1] and conflicts[0, 2]  # WP1.1's target has no symmetry
    faces = list(meta.faces)
    faces[meta.target_face] = replace(faces[meta.target_face], symmetry_deg=180)
    half_turn = replace(meta, faces=tuple(faces))
    conflicts = ident._conflicts(half_turn, states)
    assert conflicts[0, 1] and not conflicts[0, 2]


def test_bad_arguments_name_the_field(config):
    with pytest.raises(CellConfigError) as info:
        ident.compare_layouts(config, PARTS, {"mine": ("top", "periscope")})
    assert info.value.field == "mine"
    assert "oblique-90" in info.value.choices
    with pytest.raises(CellConfigError) as info:
        ident.identifiability_bound(config, PARTS, scale=2.0)
    assert info.value.field == "scale"
    with pytest.raises(CellConfigError):
        ident.identifiability_bound(config, ())


def test_a_second_analysis_comes_from_the_cache(config, tmp_path, monkeypatch):
    pool = {"top": ident.candidate_views(config)["top"]}
    first = ident._analyse(config, ("WP3.1",), pool, 2, 0.25, 0, tmp_path)
    assert len(list(tmp_path.glob("WP3.1-*.npz"))) == 1

    def no_renders(*args, **kwargs):
        raise AssertionError("the cached analysis was rendered again")

    monkeypatch.setattr(ident, "ArrivalRenderer", no_renders)
    again = ident._analyse(config, ("WP3.1",), pool, 2, 0.25, 0, tmp_path)
    np.testing.assert_array_equal(again[0].distance, first[0].distance)
    np.testing.assert_array_equal(again[0].conflicts, first[0].conflicts)
    assert again[0].states == first[0].states
    # Another grid is another key: it would render.
    with pytest.raises(AssertionError, match="rendered again"):
        ident._analyse(config, ("WP3.1",), pool, 3, 0.25, 0, tmp_path)
