"""Calibration of camera 2's verdict behind ``cell bench verdict``: how often it is right.

Every part of the library is put on the place pedestal of a :class:`~cell.parts.stage.PartStage`
with each face that can be up (``meta.up_faces``), at yaws :data:`YAWS_DEG` from the face's
texture up, up to :data:`XY_OFFSET_M` off the station centre (placement is never perfect), and
camera 2 renders it under the chosen light. :meth:`perception.validation.Validator.judge`
decides from that frame against the part's own ``target.png``; ground truth (the part's
orientation, read back with the scoring helpers of :mod:`cell.scoring`) labels each case: it
should pass when the target face is up with its yaw error, modulo the face's symmetry, under
``YAW_TOLERANCE_DEG`` (15 deg; the yaws of +-20 deg test that edge).

Cross-type: each part's target face at yaw 0 is judged against every *other* part type's target
too; all of those should fail.

Figures (printed, never asserted in tests):

* ``own``: counts (``tp``, ``fn``, ``fp``, ``tn``), the score distribution
  (``min_should_pass``, ``max_should_fail``), ``max_should_fail_not_turned`` (the highest score
  of a should-fail case that only the threshold rejects: no other yaw looks more like the
  target) and ``max_should_fail_away``: the highest score of a should-fail case other than a
  near miss (the target face up within twice the yaw tolerance, e.g. at 20 deg, which looks
  almost like the target and which only the yaw search rejects). ``margin`` is
  ``min_should_pass - max_should_fail_away`` and ``best_threshold`` the middle of that gap: the
  threshold tells the target face from everything else, the yaw search tells its yaw.
* ``turned_target``: the target face up at a wrong yaw: how often ``best_any_yaw`` reaches the
  threshold and ``yaw_offset_deg`` names the yaw within the tolerance (the learner's hint).
* ``per_part``: each part's worst should-pass and worst should-fail case.
* ``errors``: every wrong verdict (part, face, yaw, score, reason).
* ``cross``: the counts, the highest scores, every case that passed, and ``look_alike_turned``:
  the cases whose ``best_any_yaw`` reaches the threshold (the part's target face, turned, looks
  like the other type's target).
* ``threshold_choice``: ``margin`` and ``best_threshold`` over the own and the cross-type cases.
* ``verdict_ms_median``, ``verdict_ms_p90``: wall time of camera 2's verdict as the cell asks
  for it (:meth:`perception.validation.Validator.recognise`: the frame against every part
  type's target) per own case [ms], and ``recognise``: what those verdicts said (successes,
  another part type named, no target up).
"""

from __future__ import annotations

import math
import time

import numpy as np

from cell.exceptions import CellConfigError

YAWS_DEG = (0.0, 5.0, -5.0, 10.0, -10.0, 20.0, -20.0, 90.0, 180.0)
XY_OFFSET_M = 0.006  # [m] largest offset of a placement per axis (real runs: median 1, p90 4.5 mm)
EMPTY_FRAMES = 3
LIGHTINGS = ("uncontrolled", "controlled")


def _timed_recognise(validator, part_id: str, frame, times_ms: list[float]):
    """The cell's verdict on the frame, its wall time appended to ``times_ms``."""
    t0 = time.perf_counter()
    verdict = validator.recognise(part_id, frame)
    times_ms.append(1000.0 * (time.perf_counter() - t0))
    return verdict


def _case(validator, part_id: str, frame, should_pass: bool) -> dict:
    similarity = validator.measure(part_id, frame)
    verdict = validator.decide(similarity)
    objection = validator.objection(similarity) if similarity is not None else "no part"
    return {
        "should_pass": should_pass,
        "passed": bool(verdict.success),
        "score": round(float(verdict.score), 4),
        "mark": round(float(similarity.mark), 4) if similarity is not None else 0.0,
        "best_any_yaw": round(float(verdict.best_any_yaw), 4),
        "yaw_offset_deg": float(verdict.yaw_offset_deg),
        "decided_by_score": not objection,
        "reason": verdict.reason,
    }


def _counts(cases: list[dict]) -> dict:
    tp = sum(c["should_pass"] and c["passed"] for c in cases)
    fn = sum(c["should_pass"] and not c["passed"] for c in cases)
    fp = sum(not c["should_pass"] and c["passed"] for c in cases)
    tn = sum(not c["should_pass"] and not c["passed"] for c in cases)
    return {"cases": len(cases), "tp": tp, "fn": fn, "fp": fp, "tn": tn}


def _distribution(cases: list[dict]) -> dict:
    passing = [c["score"] for c in cases if c["should_pass"]]
    failing = [c["score"] for c in cases if not c["should_pass"]]
    decided = [c["score"] for c in cases if not c["should_pass"] and c["decided_by_score"]]
    away = [c["score"] for c in cases if not c["should_pass"] and not c.get("near_miss")]
    low = min(passing) if passing else None
    high = max(away) if away else 0.0
    out = {
        "min_should_pass": low,
        "median_should_pass": round(float(np.median(passing)), 4) if passing else None,
        "max_should_fail": max(failing) if failing else 0.0,
        "max_should_fail_not_turned": max(decided) if decided else 0.0,
        "max_should_fail_away": high,
        "min_should_pass_mark": min((c["mark"] for c in cases if c["should_pass"]), default=None),
    }
    if low is not None:
        out["margin"] = round(low - high, 4)
        out["best_threshold"] = round((low + high) / 2.0, 4)
    return out


def run_verdict_benchmark(
    lighting: str = "uncontrolled", seed: int = 0, threshold: float | None = None
) -> dict:
    """Judge every part's every up face at :data:`YAWS_DEG` and the cross-type cases.

    Args:
        lighting: "uncontrolled" (random light per frame, sensor noise) or "controlled".
        seed: Seed of the light, the noise and the placement offsets.
        threshold: Validation threshold (default: ``urdf/cell.toml``'s).

    Returns:
        The figures described in the module docstring.
    """
    from cell._pybullet import p
    from cell.camera import Lighting, render
    from cell.layout import load_cell_config
    from cell.parts import face_tilt_deg, face_yaw, load_part_meta, part_ids, yaw_error_deg
    from cell.parts.stage import PartStage
    from cell.scoring import TILT_TOLERANCE_DEG, YAW_TOLERANCE_DEG
    from perception.segmentation import Background
    from perception.validation import Validator

    if lighting not in LIGHTINGS:
        raise CellConfigError(
            "unknown lighting", field="--lighting", value=lighting, choices=LIGHTINGS
        )
    config = load_cell_config()
    threshold = config.cycle.validation_threshold if threshold is None else threshold
    rng = np.random.default_rng(seed)
    light = Lighting(lighting)
    t0 = time.perf_counter()
    ids = part_ids()
    metas = {pid: load_part_meta(pid) for pid in ids}
    own: list[dict] = []
    cross: list[dict] = []
    verdict_ms: list[float] = []
    recognised: list = []
    with PartStage(config) as stage:
        empty = [render(stage.client, config.camera2, light, rng) for _ in range(EMPTY_FRAMES)]
        controlled = render(stage.client, config.camera2, Lighting("controlled"))
        validator = Validator(controlled, Background.fit(empty), threshold=threshold)
        for pid in ids:
            validator.add_target(pid, metas[pid].target_image_path)

        def look(meta, face: int, yaw_rad: float):
            body = stage.show(meta, face, yaw_rad)
            (x, y, z), quat = stage.pose_face_up(meta, face, yaw_rad)
            dx, dy = rng.uniform(-XY_OFFSET_M, XY_OFFSET_M, 2)
            p.resetBasePositionAndOrientation(
                body, [x + dx, y + dy, z], list(quat), physicsClientId=stage.client
            )
            return render(stage.client, config.camera2, light, rng), quat

        for pid in ids:
            meta = metas[pid]
            target = meta.target_face
            for face in meta.up_faces:
                for yaw_deg in YAWS_DEG:
                    frame, quat = look(meta, face, math.radians(yaw_deg))
                    # The label comes from the pose, as cell.scoring scores a real placement.
                    tilt = face_tilt_deg(meta, quat, target)
                    yaw_err = yaw_error_deg(meta, target, face_yaw(meta, quat, target), 0.0)
                    should = bool(tilt < TILT_TOLERANCE_DEG and yaw_err < YAW_TOLERANCE_DEG)
                    case = _case(validator, pid, frame, should)
                    recognised.append(_timed_recognise(validator, pid, frame, verdict_ms))
                    # A near miss (the target face a little past the yaw tolerance) looks almost
                    # like the target: only the yaw search, not the threshold, can reject it.
                    case["near_miss"] = bool(
                        face == target and not should and yaw_err < 2 * YAW_TOLERANCE_DEG
                    )
                    if face == target and not should:
                        # The learner's hint: camera 2 saw the target face turned, and by how much.
                        offset = math.radians(case["yaw_offset_deg"])
                        case["hint_right"] = bool(
                            case["best_any_yaw"] >= validator.threshold
                            and yaw_error_deg(meta, target, offset, math.radians(yaw_deg))
                            < YAW_TOLERANCE_DEG
                        )
                    own.append({"part": pid, "face": face, "yaw_deg": yaw_deg, **case})
            frame, _ = look(meta, target, 0.0)
            for other in ids:
                if other != pid:
                    case = _case(validator, other, frame, False)
                    cross.append({"part": pid, "judged_as": other, **case})

    per_part = {}
    for pid in ids:
        mine = [c for c in own if c["part"] == pid]
        good = [c for c in mine if c["should_pass"]]
        bad = [c for c in mine if not c["should_pass"]]
        worst_pass = min(good, key=lambda c: c["score"])
        worst_fail = max(bad, key=lambda c: (c["decided_by_score"], c["score"]))
        per_part[pid] = {
            "worst_should_pass": {k: worst_pass[k] for k in ("face", "yaw_deg", "score", "mark")},
            "worst_should_fail": {
                k: worst_fail[k] for k in ("face", "yaw_deg", "score", "mark", "decided_by_score")
            },
        }
    errors = [
        {k: c[k] for k in ("part", "face", "yaw_deg", "should_pass", "score", "mark", "reason")}
        for c in own
        if c["passed"] != c["should_pass"]
    ]
    keys = ("part", "judged_as", "score", "mark", "best_any_yaw", "yaw_offset_deg")
    cross_passed = [{k: c[k] for k in keys} for c in cross if c["passed"]]
    cross_top = sorted(cross, key=lambda c: c["score"], reverse=True)[:5]
    turned = [c for c in own if "hint_right" in c]
    look_alikes = [
        {k: c[k] for k in keys} for c in cross if c["best_any_yaw"] >= validator.threshold
    ]
    return {
        "lighting": lighting,
        "seed": seed,
        "threshold": threshold,
        "yaws_deg": list(YAWS_DEG),
        "xy_offset_m": XY_OFFSET_M,
        "own": {**_counts(own), **_distribution(own)},
        "turned_target": {
            "cases": len(turned),
            "hint_right": sum(c["hint_right"] for c in turned),
            "hint_wrong": [
                {k: c[k] for k in ("part", "yaw_deg", "best_any_yaw", "yaw_offset_deg")}
                for c in turned
                if not c["hint_right"]
            ],
        },
        "per_part": per_part,
        "errors": errors,
        "cross": {
            **_counts(cross),
            "max_score": max(c["score"] for c in cross),
            "top": [{k: c[k] for k in keys} for c in cross_top],
            "passed": cross_passed,
            "look_alike_turned": look_alikes,
        },
        "threshold_choice": _distribution(own + cross),
        "verdict_ms_median": round(float(np.median(verdict_ms)), 2),
        "verdict_ms_p90": round(float(np.percentile(verdict_ms, 90)), 2),
        "recognise": {
            "cases": len(recognised),
            "success": sum(bool(v.success) for v in recognised),
            "other_type": sum(bool(v.part_type) for v in recognised),
            "no_target_up": sum(bool(v.no_target_up) for v in recognised),
        },
        "wall_s": round(time.perf_counter() - t0, 2),
    }
