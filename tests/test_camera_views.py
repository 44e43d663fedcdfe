"""Camera 1's arrival views in the real world: oblique cameras and a camera below the belt."""

from dataclasses import replace

import numpy as np
import pytest
from _cell_fixtures import panda_cell

from cell._pybullet import p
from cell.experiments.identifiability import candidate_views
from cell.layout import ArrivalView
from cell.parts import load_part_meta, orientation_with_face_down
from cell.world import render_arrival_views


@pytest.fixture(scope="module")
def cell():
    config, arm, world, cup, model, ik = panda_cell(with_cup=False)
    pool = candidate_views(config)
    config = replace(config, arrival_views=(pool["oblique-90"], pool["below"]))
    yield config, world
    world.close()


def _centre(frame):
    h, w = frame.depth_m.shape
    return float(frame.depth_m[h // 2, w // 2])


def test_the_camera_below_looks_through_the_window(cell):
    config, world = cell
    below = config.arrival_views[1]
    assert below.below_belt
    seen = world.render_view(below)
    blocked = world.render_view(ArrivalView(below.spec, below.frames, below_belt=False))
    under_table = below.spec.target_xyz[2] - below.spec.eye_xyz[2] - config.conveyor.top_z
    # Without the window the table's underside fills the view; with it, nothing is in front.
    assert _centre(blocked) < under_table + 0.01
    assert _centre(seen) > 0.9 * below.spec.far
    # The belt and the table are drawn again for every other camera.
    alpha = [d[7][3] for d in p.getVisualShapeData(world.belt_id, physicsClientId=world.client)]
    assert alpha and min(alpha) == 1.0


def test_views_see_a_part_at_the_station(cell):
    config, world = cell
    meta = load_part_meta("WP3.1")
    face = meta.stable_faces[0]
    x, y = config.input_xy
    z = config.conveyor.top_z + meta.faces[face].distance_m
    body = world.spawn_part("WP3.1", (x, y, z), orientation_with_face_down(meta, face, 0.3))
    try:
        world.wait(0.2)
        oblique, below = (world.render_view(v) for v in config.arrival_views)
        distance_up = config.conveyor.top_z - config.arrival_views[1].spec.eye_xyz[2]
        assert _centre(below) == pytest.approx(distance_up, abs=0.01)  # the part's underside
        # The oblique camera sees the part nearer than the belt behind it.
        eye = np.asarray(config.arrival_views[0].spec.eye_xyz)
        to_belt = float(np.linalg.norm(eye - np.array([x, y, config.conveyor.top_z])))
        assert _centre(oblique) < to_belt - 0.01
    finally:
        world.remove_part(body)


def test_each_view_takes_the_last_marks_of_the_series(cell):
    config, world = cell
    n = config.camera1_frames
    counts = [len(render_arrival_views(world, config, k)) for k in range(n)]
    oblique, below = config.arrival_views
    assert counts == [int(k >= n - oblique.frames) + int(k >= n - below.frames) for k in range(n)]
    assert counts[-1] == 2 and counts[0] == 0
    last = render_arrival_views(world, config, n - 1)
    assert list(last) == [v.spec.name for v in config.arrival_views]
    series = {}
    for k in range(n):
        render_arrival_views(world, config, k, into=series)
    assert {name: len(f) for name, f in series.items()} == {
        v.spec.name: v.frames for v in config.arrival_views
    }


def test_segmentation_finds_the_part_in_every_view(cell):
    from perception.segmentation import Background, segment_views

    config, world = cell
    views = {"camera1": None, **{v.spec.name: v for v in config.arrival_views}}

    def shoot(name):
        v = views[name]
        return world.render(config.camera1) if v is None else world.render_view(v)

    backgrounds = {name: Background.fit([shoot(name) for _ in range(2)]) for name in views}
    meta = load_part_meta("WP2.1")
    face = meta.stable_faces[1]
    x, y = config.input_xy
    z = config.conveyor.top_z + meta.faces[face].distance_m
    body = world.spawn_part("WP2.1", (x, y, z), orientation_with_face_down(meta, face, 0.5))
    try:
        world.wait(0.2)
        found = segment_views({name: [shoot(name)] for name in views}, backgrounds)
        assert set(found) == set(views)
        for name, series in found.items():
            g = series.geometry
            # Every camera places the part at the station (its visible surface's mean point).
            assert np.hypot(g.centre_world[0] - x, g.centre_world[1] - y) < 0.02, name
            assert not series.genuine_view.touches_border, name
    finally:
        world.remove_part(body)
