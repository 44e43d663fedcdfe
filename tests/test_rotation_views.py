"""The side views' evidence for rotation hypotheses (learning.rotation.views) and the box-face
records perception hands over (perception.base.BoxViews, perception.box_views)."""

from __future__ import annotations

import json
import math

import _synthetic_faces as synth
import numpy as np

from learning.rotation.hypotheses import rot_x, rot_z
from learning.rotation.views import (
    FaceModels,
    colour_agreement,
    up_face_agreement,
    view_agreement,
)
from perception.base import BoxFace, BoxViews, SurfaceColour
from perception.box_views import face_of_points

RED, GREEN, BLUE, GREY = (200.0, 30.0, 30.0), (30.0, 180.0, 40.0), (30.0, 40.0, 200.0), (120.0,) * 3


def _face(name: str, rgb, px: int = 500) -> BoxFace:
    return BoxFace(name, "test", px, (SurfaceColour(7, 1.0, rgb, (0.0, 0.0, 0.0)),))


def _box(**faces) -> BoxViews:
    return BoxViews(
        tuple(_face(k.replace("p", "+").replace("m", "-"), v) for k, v in faces.items())
    )


def _c(rgb, share=1.0, pos=(0.0, 0.0, 0.0)):
    return (share, tuple(np.array(rgb) / sum(rgb)), pos)


def test_colours_agree_by_hue_not_brightness():
    red, blue = [_c(RED)], [_c(BLUE)]
    dark_red = [_c(tuple(np.array(RED) * 0.5))]
    assert colour_agreement(red, dark_red) > 0.99
    assert colour_agreement(red, blue) < 0.01
    half = [_c(RED, 0.5), _c(BLUE, 0.5)]
    assert 0.4 < colour_agreement(red, half) < 0.9


def test_a_mark_in_the_wrong_place_disagrees():
    face = [_c(GREY, 0.8), _c(RED, 0.2, pos=(0.015, 0.0, 0.0))]
    turned = [_c(GREY, 0.8), _c(RED, 0.2, pos=(-0.015, 0.0, 0.0))]
    target = [_c(GREY, 0.8), _c(RED, 0.2, pos=(0.015, 0.0, math.nan))]  # (x, y) only
    assert colour_agreement(face, target) > 0.95
    assert colour_agreement(turned, target) < 0.85


def test_the_face_sent_up_must_show_the_target_colours():
    box = _box(pz=GREY, mz=RED, px=GREY)
    target = [_c(RED)]
    models = FaceModels()
    keep = view_agreement(box, np.eye(3), "P", target, models)
    flip = view_agreement(box, rot_x(math.pi), "P", target, models)  # brings -z (red) up
    assert flip.score > 0.9 and flip.compared == 1
    assert keep.score < -0.9


def test_identified_faces_tell_the_half_turn_and_survive_json():
    # An identified part: +x red, -x green, top grey, identified at the goal R = identity.
    seen = _box(pz=GREY, px=RED, mx=GREEN)
    models = FaceModels()
    models.add("P", seen, np.eye(3))
    models = FaceModels(json.loads(json.dumps(models.to_json())))
    # The same part arrives turned by a half turn about z: its +x side is now green.
    turned = _box(pz=GREY, px=GREEN, mx=RED)
    right = view_agreement(turned, rot_z(math.pi), "P", None, models)
    wrong = view_agreement(turned, np.eye(3), "P", None, models)
    assert right.score > 0.9 and right.compared == 3
    assert wrong.score < right.score - 1.0
    # A signature speaks for its own type only: another type's hypothesis compares nothing
    # with it (a look-alike's signature must not outscore a type that has none yet).
    assert view_agreement(turned, rot_z(math.pi), "Q", None, models).compared == 0
    # A part that looks like no signature (all blue) takes no support from it beyond chance.
    other = _box(pz=BLUE, px=BLUE, mx=BLUE)
    assert view_agreement(other, np.eye(3), "P", None, models).score < 0.0


def test_each_type_is_compared_with_its_best_signature_only():
    models = FaceModels()
    models.add("P", _box(pz=GREY, px=RED, mx=GREEN), np.eye(3))
    models.add("Q", _box(pz=GREY, px=GREEN, mx=RED), np.eye(3))  # Q: the colours swapped
    seen = _box(pz=GREY, px=RED, mx=GREEN)
    assert set(models.shortlist(seen)) == {"P", "Q"}
    p = view_agreement(seen, np.eye(3), "P", None, models)
    q = view_agreement(seen, np.eye(3), "Q", None, models)
    assert p.score > 0.9 and p.compared == 3
    assert q.compared == 3 and q.score < p.score - 1.0
    # Q's own signature fits the half turn: its best pose is another one.
    assert view_agreement(seen, rot_z(math.pi), "Q", None, models).score > 0.9


def test_the_face_sent_up_tells_the_yaw_by_where_its_mark_lies():
    mark = SurfaceColour(3, 0.2, RED, (0.015, 0.0, 0.02))  # on +z, towards +x
    top = BoxFace("+z", "test", 800, (SurfaceColour(7, 0.8, GREY, (0.0, 0.0, 0.02)), mark))
    box = BoxViews((top, _face("-z", GREY)))
    # The target image knows (x, y) at the goal only.
    target = [_c(GREY, 0.8, pos=(0.0, 0.0, math.nan)), _c(RED, 0.2, pos=(0.015, 0.0, math.nan))]
    models = FaceModels()
    right = up_face_agreement(box, np.eye(3), target, models)
    half = up_face_agreement(box, rot_z(math.pi), target, models)
    assert right > 0.9 and half < right - 0.1
    assert up_face_agreement(box, rot_x(math.pi / 2), target, models) is None  # no seen face up
    assert up_face_agreement(box, np.eye(3), None, models) is None


def test_small_faces_and_no_views_say_nothing():
    box = BoxViews((_face("+z", RED, px=5),))
    assert view_agreement(box, np.eye(3), "P", [_c(RED)], FaceModels()).compared == 0
    assert view_agreement(None, np.eye(3), "P", None, FaceModels()).score == 0.0


def test_points_go_to_the_face_of_the_box_they_lie_on():
    extents = (0.04, 0.02, 0.01)
    pts = np.array([[0.02, 0.0, 0.0], [0.0, -0.01, 0.001], [0.0, 0.0, 0.005], [0.0, 0.0, 0.0]])
    face, on = face_of_points(pts, extents)
    assert face[:3].tolist() == [0, 3, 4]  # +x, -y, +z in BOX_FACES order
    assert on[:3].all() and not on[3]  # the centre is on no face


def test_box_views_round_trip_through_the_mln_descriptor():
    from perception.mln import MLNDescriptor
    from perception.mln_describer import MLNDescriber

    frames = synth.arrival_series(synth.plain((200, 30, 30)), (0.04, 0.03), n=2)
    d = MLNDescriber().describe(frames)
    box = _box(pz=GREY, mz=RED)
    d2 = d.with_box_views(box)
    assert d.box_views is None and d2.box_views == box
    back = MLNDescriptor.from_dict(json.loads(json.dumps(d2.to_dict())))
    assert back.box_views == box
    assert MLNDescriptor.from_dict(d.to_dict()).box_views is None
