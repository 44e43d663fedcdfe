"""Recognition checkpoints of `cell experiment converge`: the rotation scoring on hand-made
poses, the test set, the curves, and real placed runs (memory untouched, keys sane)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from cell.experiments.recognition import (
    Checkpoints,
    average_curves,
    decided_rotation,
    draw_test_arrivals,
    parts_to_accuracy,
    score_rotation,
)
from cell.parts import load_part_meta, orientation_with_face_down, orientation_with_face_up
from kinematics.rotations import quat_xyzw_to_matrix


def _rot_z(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])


def _rot_x(deg):
    a = math.radians(deg)
    return np.array([[1.0, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def _with_target_symmetry(meta, symmetry_deg):
    faces = tuple(
        dataclasses.replace(f, symmetry_deg=symmetry_deg) if f.index == meta.target_face else f
        for f in meta.faces
    )
    return dataclasses.replace(meta, faces=faces)


@pytest.fixture(scope="module")
def box():
    meta = load_part_meta("WP2.4")  # a box, target face +y, no symmetry
    assert meta.shape_kind == "box" and meta.target.symmetry_deg == 360
    return meta


def _rest(meta, face_down, yaw):
    quat = orientation_with_face_down(meta, face_down, yaw)
    return quat, quat_xyzw_to_matrix(quat)


def _right_rotation(meta, B_rest):
    """The world rotation taking the rest orientation to the target face up at yaw 0."""
    B_target = quat_xyzw_to_matrix(orientation_with_face_up(meta, meta.target_face, 0.0))
    return B_target @ B_rest.T


@pytest.mark.parametrize("face_down", [0, 1, 2, 3, 4, 5])
def test_the_right_rotation_scores_right_from_every_rest(box, face_down):
    quat, B = _rest(box, face_down, 0.7)
    score = score_rotation(box, quat, _right_rotation(box, B))
    assert score.success and score.tilt_deg < 1e-6 and score.yaw_error_deg < 1e-6


def test_the_rotation_acts_on_the_world_side_of_the_true_pose(box):
    # Applied on the body side (B_rest @ R) the same matrix is another rotation: with a tilted
    # rest and a yaw, the two orders differ, and only the world-side one is right.
    quat, B = _rest(box, 0, 1.1)
    R = _right_rotation(box, B)
    assert score_rotation(box, quat, R).success
    body_side = B @ R @ B.T  # scoring it applies R on the body side: body_side @ B == B @ R
    assert np.allclose(body_side @ B, B @ R) and not np.allclose(body_side, R)
    assert not score_rotation(box, quat, body_side).success


@pytest.mark.parametrize(
    "turn_deg, symmetry_deg, success",
    [(10, 360, True), (-14, 360, True), (20, 360, False), (180, 360, False),
     (180, 180, True), (90, 180, False), (90, 90, True), (45, 90, False), (270, 90, True)],
)  # fmt: skip
def test_a_turned_result_is_right_only_modulo_the_target_faces_symmetry(
    box, turn_deg, symmetry_deg, success
):
    meta = _with_target_symmetry(box, symmetry_deg)
    quat, B = _rest(meta, 3, -2.0)
    R = _rot_z(turn_deg) @ _right_rotation(meta, B)
    score = score_rotation(meta, quat, R)
    assert score.success is success
    assert score.tilt_deg < 1e-6  # a turn about world z never tilts the face


@pytest.mark.parametrize("tilt_deg, success", [(10, True), (30, False), (90, False), (180, False)])
def test_a_tilted_result_fails_beyond_the_tilt_tolerance(box, tilt_deg, success):
    quat, B = _rest(box, 1, 0.3)
    R = _rot_x(tilt_deg) @ _right_rotation(box, B)
    score = score_rotation(box, quat, R)
    assert score.tilt_deg == pytest.approx(tilt_deg, abs=1e-6)
    assert score.success is success


def test_a_decision_is_scored_by_the_rotation_it_commands_not_its_frame_labels(box):
    # The estimate may name the part's axes differently from the body frame (a box's frame is
    # known only up to its symmetries): the goal is stated for the estimated frame, and what
    # moves the part is R_world_goal @ R_est.T.
    quat, B = _rest(box, 2, 2.5)
    R_right = _right_rotation(box, B)
    for R_est in (B, B @ _rot_z(90), B @ _rot_x(180) @ _rot_z(-90)):
        R_world_goal = R_right @ R_est
        assert score_rotation(box, quat, decided_rotation(R_world_goal, R_est)).success
    # Reading the goal as the body's own orientation is wrong when the labels differ.
    R_est = B @ _rot_z(90)
    assert not score_rotation(box, quat, (R_right @ R_est) @ B.T).success


def test_the_test_set_is_seeded_from_its_own_stream():
    ids = ["WP1.5", "WP3.2", "WP3.5"]
    metas = {i: load_part_meta(i) for i in ids}
    a = draw_test_arrivals(ids, metas, 40, seed=3)
    assert a == draw_test_arrivals(ids, metas, 40, seed=3)
    assert a != draw_test_arrivals(ids, metas, 40, seed=4)
    assert {t.part_type for t in a} == set(ids)
    assert all(t.face_down in metas[t.part_type].stable_faces for t in a)
    assert all(-math.pi <= t.yaw_rad <= math.pi and abs(t.lateral_m) <= 0.008 for t in a)
    # Not the cell's part stream ([seed, 0]): the first draws differ.
    cell_stream = np.random.default_rng([3, 0])
    first = [ids[int(cell_stream.integers(len(ids)))] for _ in range(40)]
    assert first != [t.part_type for t in a]


def test_checkpoints_fall_at_zero_every_k_parts_and_after_the_last():
    c = Checkpoints([], every=50, total=120, learning="mln")
    assert [n for n in range(121) if c.due(n)] == [0, 50, 100, 120]
    c.results.append({"parts": 50})
    assert not c.due(50)  # a state entered twice with the same count is one checkpoint


def _p(parts, accuracy, by_class=None, n=10):
    return {"parts": parts, "accuracy": accuracy, "by_class": by_class or {}, "n": n}


def test_parts_to_accuracy_is_the_first_checkpoint_at_the_threshold():
    curve = [_p(0, 0.5), _p(50, 0.949), _p(100, 0.95), _p(150, 0.9), _p(200, 1.0)]
    assert parts_to_accuracy(curve, 0.95) == 100
    assert parts_to_accuracy(curve[:2], 0.95) is None
    assert parts_to_accuracy([_p(0, None), _p(10, 0.96)], 0.95) == 10


def test_curves_are_averaged_at_the_checkpoints_every_repeat_reached():
    a = [_p(0, 0.2, {"WP1": 0.2}), _p(10, 0.6, {"WP1": 0.4, "WP2": 0.8})]
    b = [_p(0, 0.4, {"WP1": 0.4}), _p(10, 0.8, {"WP2": 0.8}), _p(20, 1.0, {"WP2": 1.0})]
    out = average_curves([a, b])
    assert [p["parts"] for p in out] == [0, 10]  # the second repeat's 20 has no partner
    assert out[1]["accuracy"] == pytest.approx(0.7)
    assert out[1]["by_class"] == pytest.approx({"WP1": 0.4, "WP2": 0.8})
    assert out[0]["n"] == 20 and out[0]["errors"] == {}


# ---------------------------------------------------------------------- real runs


def test_checkpoint_decisions_leave_the_memory_alone_and_are_the_learners(tmp_path):
    from cell.experiments.converge import _placed_executor
    from cell.experiments.recognition import (
        _show_test_part,
        evaluate_checkpoint,
        live_digest,
        snapshot_learner,
    )
    from cell.layout import load_cell_config
    from cell.parts import part_ids
    from cell.run import CellRun, RunOptions

    options = RunOptions(parts=3, seed=2, out=tmp_path / "r", perception="mln", learning="mln",
                         part_ids=part_ids("WP3"))  # fmt: skip
    run = CellRun(load_cell_config(), options, motion=_placed_executor)
    arrivals = draw_test_arrivals(run.part_types, run.metas, 3, seed=2)
    seen = {}

    def check(run, parts_done):
        seen.setdefault("calls", []).append(parts_done)
        if parts_done < 3:
            return
        seen["counts"] = run.learner.memory.counts()
        before = live_digest(run.learner)
        window = run.learner.memory.state("window", [])
        sightings = {}
        result = evaluate_checkpoint(run, arrivals, "mln", parts_done, sightings)
        seen["result"] = result
        # A second checkpoint on the kept sightings renders nothing and, with the memory
        # unchanged, decides the same.
        again = evaluate_checkpoint(run, arrivals, "mln", parts_done, sightings)
        seen["kept"] = (result["shown"], again["shown"], again["sim_s"],
                        [a.get("decided_type") for a in again["arrivals"]]
                        == [a.get("decided_type") for a in result["arrivals"]],
                        again["accuracy"] == result["accuracy"])  # fmt: skip
        seen["unchanged"] = (live_digest(run.learner) == before,
                             run.learner.memory.state("window", []) == window)  # fmt: skip
        # The snapshot decides as the live learner would on a new part.
        capture, _ = _show_test_part(run, arrivals[0])
        observation = run.perception.observe(capture.frames, views=capture.views)
        seen["box_views"] = observation.descriptor.box_views
        with snapshot_learner(run, "mln") as copy:
            from_copy = copy.decide(observation)
        live = run.learner.decide(observation)
        seen["same"] = (from_copy.hypothesis == live.hypothesis
                        and np.allclose(from_copy.R_world_goal, live.R_world_goal))  # fmt: skip

    run.between_parts.append(check)
    try:
        run.run()
    finally:
        run.close()
    assert seen["calls"] == [0, 1, 2, 3]  # before each part and once after the last
    assert seen["counts"]["hypotheses"] > 0  # there was something to leave alone
    assert seen["unchanged"] == (True, True)
    assert seen["result"]["memory_unchanged"] and seen["result"]["n"] == 3
    assert seen["kept"] == (3, 0, 0.0, True, True)
    assert seen["same"]
    # The arrival views were captured with camera 1's series and reached the descriptor: the
    # top face (camera 1) and the face lying down (the camera below the belt) at least.
    faces = {f.face: f.view for f in seen["box_views"].faces}
    assert faces.get("+z") == "camera1" and faces.get("-z") == "below"
    assert not list((tmp_path / "r").glob("checkpoint-*"))  # the snapshot is deleted


def test_a_tiny_placed_converge_run_reports_recognition(tmp_path):
    from cell.experiments.converge import ConvergeOptions, run_converge

    o = ConvergeOptions(classes="all", parts=4, eval_every=2, eval_parts=3, motion="placed",
                        seed=1, out=tmp_path / "c")  # fmt: skip
    s = run_converge(o, plot=True).summary
    assert s == json.loads((tmp_path / "c" / "converge.json").read_text())
    curve = s["recognition_curve"]
    assert [p["parts"] for p in curve] == [0, 2, 4]
    assert all(p["n"] == 3 and p["accuracy"] in (0.0, 1 / 3, 2 / 3, 1.0) for p in curve)
    for p in curve:  # the classes' accuracies are shares of the same three arrivals
        assert all(v in (0.0, 1 / 3, 0.5, 2 / 3, 1.0) for v in p["by_class"].values())
    assert s["no_memory_accuracy"] == curve[0]["accuracy"]
    assert s["recognition_final"] == curve[-1]["accuracy"]
    assert s["recognition_final_by_class"] == curve[-1]["by_class"]
    expected = next((p["parts"] for p in curve if p["accuracy"] >= 0.95), None)
    assert s["parts_to_95"] == expected
    assert s["checkpoint_memory_unchanged"] is True
    assert "identifiability_bound" in s and s["identifiability_bound_note"]
    if s["identifiability_bound"] is not None:
        assert 0.0 <= s["identifiability_bound"]["overall"] <= 1.0
    assert s["motion"] == "placed" and s["feedback"] == "verdict"
    assert s["feedback_in_effect"] in ("verdict", "recognise")
    # The outcome figures are still there, named for what they are.
    assert len(s["outcome_curve"]) == 4 and 0.0 <= s["outcome_accuracy"] <= 1.0
    repeat = s["per_repeat"][0]
    assert repeat["checkpoint_wall_s"] > 0
    for mine, mean in zip(repeat["recognition_curve"], curve, strict=True):  # one repeat
        keys = ("parts", "accuracy", "by_class", "n", "errors")
        assert {k: mine[k] for k in keys} == {k: mean[k] for k in keys}
        assert sum(mine["errors"].values()) == round(3 * (1 - mine["accuracy"]))
        # Every wrong first decision has a cause, counted by part too.
        failures = mine["recognition_failures"]
        assert failures["n"] == sum(mine["errors"].values()) == len(failures["cases"])
        assert sum(sum(v.values()) for v in failures["by_part"].values()) == failures["n"]
        assert mean["recognition_failures"]["by_cause"] == failures["by_cause"]
        # One record per test arrival, the same arrivals at every checkpoint, scored alike.
        assert [a["index"] for a in mine["arrivals"]] == [0, 1, 2]
        assert sum(a["right"] for a in mine["arrivals"]) == round(3 * mine["accuracy"])
        assert {a["target_at_arrival"] for a in mine["arrivals"]} <= {"up", "down", "side"}
    gain = s["memory_gain"]
    assert gain["gap"] == pytest.approx(s["recognition_final"] - s["no_memory_accuracy"])
    assert gain["n_memory_only_solves"] - gain["n_memory_breaks"] == round(3 * gain["gap"])
    summary = json.loads((tmp_path / "c" / "repeat_1" / "summary.json").read_text())
    assert summary["motion"] == "placed"
    assert summary["recognition_curve"] == repeat["recognition_curve"]
    rows = list(csv.DictReader((tmp_path / "c" / "recognition_curve.csv").open()))
    assert [int(r["parts"]) for r in rows] == [0, 2, 4]
    assert {r["motion"] for r in rows} == {"placed"}
    classes = sorted({c for p in curve for c in p["by_class"]})
    _check_curve_png(tmp_path / "c" / "curve.png", classes)
    events = [json.loads(x) for x in (tmp_path / "c" / "repeat_1" / "events.jsonl").open()]
    assert [e["data"]["parts"] for e in events if e["event"] == "checkpoint"] == [0, 2, 4]
    # The checkpoints are not part of the learning stream: the same parts arrive without them.
    quiet = run_converge(dataclasses.replace(o, eval_parts=0, out=tmp_path / "q")).summary
    assert quiet["recognition_curve"] == []

    def spawned(folder):
        lines = (folder / "repeat_1" / "events.jsonl").open()
        return [e["data"]["truth"] for e in map(json.loads, lines) if e["event"] == "spawn"]

    assert spawned(tmp_path / "c") == spawned(tmp_path / "q")


def test_feedback_is_passed_to_a_cell_that_has_the_choice_and_labelled_when_not(monkeypatch):
    import cell.run
    from cell.experiments.converge import ConvergeOptions, _run_options

    o = ConvergeOptions(feedback="verdict", out="unused")
    has_field = "feedback" in {f.name for f in dataclasses.fields(cell.run.RunOptions)}
    options, in_effect = _run_options(o, parts=3)
    assert options.parts == 3
    assert in_effect == ("verdict" if has_field else "recognise")

    @dataclasses.dataclass
    class WithFeedback(cell.run.RunOptions):
        feedback: str = "recognise"

    monkeypatch.setattr(cell.run, "RunOptions", WithFeedback)
    options, in_effect = _run_options(o, parts=3)
    assert options.feedback == "verdict" and in_effect == "verdict"


def test_the_recognition_plot_draws_the_bound_when_known(tmp_path):
    from cell.experiments.converge_outputs import plot_recognition

    curve = [_p(0, 0.3, {"WP1": 0.2, "WP3": 0.4}), _p(50, 0.8, {"WP1": 0.7, "WP3": 0.9})]
    with_bound = {"recognition_curve": curve,
                  "identifiability_bound": {"overall": 0.93, "WP1": 0.9, "WP3": 1.0}}  # fmt: skip
    without = {"recognition_curve": curve, "identifiability_bound": None}
    plot_recognition(tmp_path / "a.png", {"known": with_bound, "unknown": without})
    _check_curve_png(tmp_path / "a.png", ["WP1", "WP3"], panels=2)
    # The bound is drawn: the panel that knows it has more of the classes' colours (their
    # dashed bound lines) than the one that does not.
    image = _png(tmp_path / "a.png")
    half = image.shape[1] // 2
    for k in range(2):
        known, unknown = (_colour_pixels(part, f"C{k}") for part in (image[:, :half],
                                                                     image[:, half:]))  # fmt: skip
        assert known > unknown + 50


def _png(path):
    import matplotlib.image

    return matplotlib.image.imread(str(path))[..., :3]


def _colour_pixels(image, colour: str, tolerance: float = 0.08) -> int:
    from matplotlib.colors import to_rgb

    return int((np.abs(image - np.array(to_rgb(colour))).max(axis=2) < tolerance).sum())


def _check_curve_png(path, classes, panels: int = 1) -> None:
    """``curve.png`` as plot_recognition draws it: one 780 x 480 px panel per condition (6.5 x 4
    in at 120 dpi), not blank, with a line in each class's colour and the overall curve in
    black."""
    image = _png(path)
    assert image.shape[:2] == (480, 780 * panels)
    assert (image.min(axis=2) < 0.9).mean() > 0.02  # more than a blank canvas and its frame
    assert _colour_pixels(image, "k") > 200
    for k, _ in enumerate(classes):
        assert _colour_pixels(image, f"C{k}") > 30, k
