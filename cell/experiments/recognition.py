"""Recognition checkpoints of ``cell experiment converge`` (issue 13; seed 000 §V's "accuracy of
recognized result").

Where it sits: :mod:`cell.experiments.converge` runs the cell's learning stream; between two of
its parts (every ``eval_every`` parts, at 0 and after the last part) a :class:`Checkpoints`
hook makes the learner decide on a fixed, seeded set of test arrivals, with no feedback and no
motion: each test part is spawned on the belt, carried into the input station's cameras (the
same arrival capture as a learning part), observed, decided on, and removed. The decided
rotation is scored by ground truth only here (:func:`score_rotation`); nothing of it flows
back into the cell.

Why the decisions use a copy of the memory: a learner's ``decide`` is not free of side effects.
The MLN learner opens a per-part cycle on every new descriptor and closes the previous part's
open cycle as a failure (its accuracy window, stored in the memory, is the learning switch), so
deciding on test parts with the live learner would feed the switch failures that never
happened. Each checkpoint therefore builds the same learning service on a snapshot of the
memory file (SQLite's backup API), decides with that, and throws it away; the live memory's
digest before and after is recorded (``memory_unchanged``) as the proof.

Test arrivals are drawn from their own random stream (``[seed, 2]``; the cell's parts use
``[seed, 0]`` and its sensor noise ``[seed, 1]``), so they are never part of the learning stream
and the learning stream's parts do not depend on the checkpoints.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import sqlite3
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cell.experiments.recognition_failures import (
    FailureTally,
    arrival_target_side,
    face_brought_up,
    failure_cause,
    merge_failures,
)
from cell.scoring import TILT_TOLERANCE_DEG, YAW_TOLERANCE_DEG

__all__ = [
    "EVAL_STREAM",
    "Checkpoints",
    "RotationScore",
    "Sighting",
    "TestArrival",
    "average_curves",
    "bound_for",
    "decided_rotation",
    "draw_test_arrivals",
    "evaluate_checkpoint",
    "identifiability",
    "parts_to_accuracy",
    "score_rotation",
    "show_and_observe",
]

EVAL_STREAM = 2  # the test arrivals' random stream: np.random.default_rng([seed, EVAL_STREAM])
LATERAL_M = 0.008  # [m] spawn offset across the belt, as the cell's own parts (cell.run)


class TestArrival(NamedTuple):
    """One test part (ground truth, used to spawn and to score).

    Attributes:
        part_type: Part id ("WP1.3").
        face_down: The stable face it is spawned resting on.
        yaw_rad: Spawn yaw of that face's texture up axis [rad].
        lateral_m: Spawn offset across the belt [m].
    """

    part_type: str
    face_down: int
    yaw_rad: float
    lateral_m: float


class RotationScore(NamedTuple):
    """Ground truth of one decided rotation, applied to the part's true resting pose.

    Attributes:
        success: The target face is up within the tilt tolerance, at the target yaw (modulo
            the face's symmetry), the tolerances of :mod:`cell.scoring`.
        tilt_deg: Tilt of the target face from straight up after the rotation [deg].
        yaw_error_deg: Yaw error of the target face, modulo its symmetry [deg].
    """

    success: bool
    tilt_deg: float
    yaw_error_deg: float


def score_rotation(meta, quat_rest_xyzw, R_delta: np.ndarray) -> RotationScore:
    """Does the world-frame rotation ``R_delta``, applied to the part at rest in
    ``quat_rest_xyzw``, bring the target face up at the target yaw (yaw 0, modulo symmetry)?

    The cell commands ``R_delta = R_world_goal @ R_world_est.T`` (the decided goal orientation
    of the *estimated* part frame, relative to the estimate); the part's true body frame ends
    at ``R_delta @ B_rest``, whatever axes the estimate labelled.

    Args:
        meta: The part's :class:`cell.parts.meta.PartMeta` (scoring-side ground truth).
        quat_rest_xyzw: The part's true orientation where the decision was made.
        R_delta: 3x3 world-frame rotation.
    """
    from cell.parts import face_tilt_deg, face_yaw, yaw_error_deg
    from kinematics.rotations import matrix_to_quat_xyzw, quat_xyzw_to_matrix

    B_goal = np.asarray(R_delta, float) @ quat_xyzw_to_matrix(quat_rest_xyzw)
    quat_goal = matrix_to_quat_xyzw(B_goal)
    target = meta.target_face
    tilt = face_tilt_deg(meta, quat_goal, target)
    yaw_err = yaw_error_deg(meta, target, face_yaw(meta, quat_goal, target), 0.0)
    success = bool(tilt < TILT_TOLERANCE_DEG and yaw_err < YAW_TOLERANCE_DEG)
    return RotationScore(success, float(tilt), float(yaw_err))


def decided_rotation(R_world_goal: np.ndarray, R_world_est: np.ndarray) -> np.ndarray:
    """The world-frame rotation a decision commands: ``R_world_goal @ R_world_est.T``, its goal
    orientation of the estimated part frame relative to that estimate (what the planner and
    the placed mode apply to the part)."""
    return np.asarray(R_world_goal, float) @ np.asarray(R_world_est, float).T


def draw_test_arrivals(part_types: Sequence[str], metas: dict, n: int, seed: int
                       ) -> list[TestArrival]:  # fmt: skip
    """``n`` test arrivals from ``part_types`` (uniform type, stable face and yaw), seeded by
    ``[seed, EVAL_STREAM]``: one fixed set, scored at every checkpoint of a repeat."""
    rng = np.random.default_rng([seed, EVAL_STREAM])
    out = []
    for _ in range(n):
        pid = part_types[int(rng.integers(len(part_types)))]
        face = int(rng.choice(metas[pid].stable_faces))
        yaw = float(rng.uniform(-math.pi, math.pi))
        lateral = float(rng.uniform(-LATERAL_M, LATERAL_M))
        out.append(TestArrival(pid, face, yaw, lateral))
    return out


# ---------------------------------------------------------------------- the arrival


def _show_test_part(run, arrival: TestArrival):
    """Spawn the test part, carry it into the input station's cameras; the capture
    (:class:`cell.cycle.phases.arrive.ArrivalCapture`: camera 1's series and the arrival
    views) and its true resting pose."""
    from cell.cycle.phases.arrive import capture_arrival
    from cell.parts import orientation_with_face_down

    meta = run.metas[arrival.part_type]
    conv = run.config.conveyor
    axis = run.world.belt_axis
    xy = np.asarray(conv.start_xy) + arrival.lateral_m * np.array([-axis[1], axis[0]])
    z = conv.top_z + conv.spawn_height + meta.faces[arrival.face_down].distance_m
    quat = orientation_with_face_down(meta, arrival.face_down, arrival.yaw_rad)
    run.world.wrap_belt_home()
    body = run.world.spawn_part(arrival.part_type, (xy[0], xy[1], z), quat)
    try:
        run.world.wait(run.config.cycle.settle_s)
        capture = capture_arrival(run.world, run.config)
        _, quat_rest = run.world.part_pose(body)
    finally:
        run.world.remove_part(body)
    return capture, quat_rest


# ---------------------------------------------------------------------- the memory snapshot


def live_digest(learner) -> str:
    """Everything the live learner has stored, its bookkeeping (the learning switch's window)
    included where the memory can say so."""
    memory = getattr(learner, "memory", None)
    if memory is not None and hasattr(memory, "digest"):
        return memory.digest(include_state=True)
    return learner.memory_digest


@contextlib.contextmanager
def snapshot_learner(run, learning: str) -> Iterator[Any]:
    """The learning service ``learning`` on a copy of ``run``'s memory file, closed and deleted
    on exit: its decisions are the live learner's, its side effects land in the copy."""
    from cell.services import make_learning

    folder = Path(tempfile.mkdtemp(prefix="checkpoint-", dir=run.out))
    copy = folder / "memory.sqlite"
    try:
        if Path(run.memory_path).is_file():
            src = sqlite3.connect(run.memory_path)
            dst = sqlite3.connect(copy)
            try:
                src.backup(dst)
            finally:
                dst.close()
                src.close()
        learner = make_learning(learning, run.perception, run.targets_info, copy)
        try:
            yield learner
        finally:
            learner.close()
    finally:
        shutil.rmtree(folder, ignore_errors=True)


# ---------------------------------------------------------------------- one checkpoint


def _part_class(part_type: str) -> str:
    return part_type.split(".")[0]


class Sighting(NamedTuple):
    """One test arrival as the cell saw it: perception's observation of camera 1's series
    and the arrival views (``None``: perception found no part), the true resting pose
    (scoring only) and where the target face lay (scoring only)."""

    observation: Any
    quat_rest_xyzw: Any
    target_at_arrival: str


def show_and_observe(run, arrival: TestArrival) -> Sighting:
    """Show ``arrival`` to the input station's cameras and observe it."""
    from perception.exceptions import PerceptionError

    capture, quat_rest = _show_test_part(run, arrival)
    try:
        observation = run.perception.observe(capture.frames, views=capture.views)
    except PerceptionError:
        observation = None
    side = arrival_target_side(run.metas[arrival.part_type], quat_rest)
    return Sighting(observation, quat_rest, side)


def evaluate_checkpoint(run, arrivals: Sequence[TestArrival], learning: str, parts: int,
                        sightings: dict[int, Sighting] | None = None) -> dict:  # fmt: skip
    """Decide on every test arrival with a snapshot of the memory; score each decision.

    ``sightings`` (index -> :class:`Sighting`) keeps each arrival as first shown: a repeat's
    checkpoints then decide on the same frames, so only the memory differs between them (and
    a checkpoint costs the decisions, not the renders). Perception keeps nothing between
    observations but the empty-scene backgrounds, so a kept sighting is what showing the
    arrival again would give, up to render noise.

    Returns:
        ``{"parts", "accuracy", "by_class", "n", "errors", "recognition_failures",
        "part_type_right", "memory_unchanged", "arrivals", "wall_s", "sim_s"}``: ``errors``
        counts the wrong decisions by kind (``not_seen``: perception found no part;
        ``no_decision``: the learner had none; ``face``: the target face does not come up;
        ``yaw``: it comes up turned); ``arrivals`` has one ``{"index", "part", "face_down",
        "target_at_arrival", "right", "decided_type", "source"}`` per test arrival (the
        last two where there was a decision); ``shown``: arrivals rendered and observed
        for this checkpoint (the others came from ``sightings``).
    """
    t0, sim0 = time.perf_counter(), run.world.sim_time
    before = live_digest(run.learner)
    right: list[bool] = []
    by_class: dict[str, list[bool]] = {}
    errors = {"not_seen": 0, "no_decision": 0, "face": 0, "yaw": 0}
    failures = FailureTally()
    type_right = []
    seen: list[dict] = []  # per arrival, for what memory adds (cell.experiments.memory_gain)
    shown = 0
    with snapshot_learner(run, learning) as learner:
        for index, arrival in enumerate(arrivals):
            sighting = None if sightings is None else sightings.get(index)
            if sighting is None:
                sighting = show_and_observe(run, arrival)
                shown += 1
                if sightings is not None:
                    sightings[index] = sighting
            observation, quat_rest = sighting.observation, sighting.quat_rest_xyzw
            ok = False
            row = {"index": index, "part": arrival.part_type, "face_down": arrival.face_down,
                   "target_at_arrival": sighting.target_at_arrival}  # fmt: skip
            if observation is None:
                errors["not_seen"] += 1
                failures.add(arrival.part_type, arrival.face_down, "not_seen")
            decision = learner.decide(observation) if observation is not None else None
            if observation is not None and decision is None:
                errors["no_decision"] += 1
                failures.add(arrival.part_type, arrival.face_down, "no_decision")
            if decision is not None:
                meta = run.metas[arrival.part_type]
                R_est = np.asarray(observation.estimate.T_world_part)[:3, :3]
                R_delta = decided_rotation(decision.R_world_goal, R_est)
                score = score_rotation(meta, quat_rest, R_delta)
                ok = score.success
                if not ok:
                    errors["face" if score.tilt_deg >= TILT_TOLERANCE_DEG else "yaw"] += 1
                    failures.add(
                        arrival.part_type, arrival.face_down,
                        failure_cause(meta, decision.part_type, score.tilt_deg,
                                      score.yaw_error_deg),
                        source=decision.source, decided_type=decision.part_type,
                        face_up=face_brought_up(meta, quat_rest, R_delta),
                        target_at_arrival=sighting.target_at_arrival,
                        tilt_deg=round(score.tilt_deg, 1),
                        yaw_error_deg=round(score.yaw_error_deg, 1),
                    )  # fmt: skip
                type_right.append(decision.part_type == arrival.part_type)
                row.update(decided_type=decision.part_type, source=decision.source)
            right.append(ok)
            seen.append({**row, "right": bool(ok)})
            by_class.setdefault(_part_class(arrival.part_type), []).append(ok)
    after = live_digest(run.learner)
    result = {
        "parts": int(parts),
        "accuracy": float(np.mean(right)) if right else None,
        "by_class": {c: float(np.mean(v)) for c, v in sorted(by_class.items())},
        "n": len(right),
        "errors": errors,
        "recognition_failures": failures.result(),
        "part_type_right": float(np.mean(type_right)) if type_right else None,
        "memory_unchanged": before == after,
        "arrivals": seen,
        "shown": shown,
        "wall_s": time.perf_counter() - t0,
        "sim_s": run.world.sim_time - sim0,
    }
    logged = {
        k: v for k, v in result.items() if k not in ("by_class", "recognition_failures", "arrivals")
    }
    run.recorder.event("checkpoint", **logged, failures=result["recognition_failures"]["by_cause"],
                       by_class=result["by_class"], memory=after)  # fmt: skip
    return result


class Checkpoints:
    """The between-parts hook: a checkpoint at 0, every ``every`` parts, and after the last.

    Args:
        arrivals: The fixed test set (:func:`draw_test_arrivals`).
        every: Parts of the learning stream between two checkpoints.
        total: Parts of the learning stream (the last part is always followed by one).
        learning: The learning service's registry name (the snapshot is built by it).
    """

    def __init__(self, arrivals: Sequence[TestArrival], every: int, total: int,
                 learning: str) -> None:  # fmt: skip
        self.arrivals = list(arrivals)
        self.every = int(every)
        self.total = int(total)
        self.learning = learning
        self.results: list[dict] = []
        # Each test arrival as first shown (evaluate_checkpoint): every checkpoint of the
        # repeat decides on the same frames.
        self.sightings: dict[int, Sighting] = {}

    def due(self, parts_done: int) -> bool:
        done = {r["parts"] for r in self.results}
        return parts_done not in done and (parts_done % self.every == 0 or parts_done >= self.total)

    def __call__(self, run, parts_done: int) -> None:
        if self.arrivals and self.due(parts_done):
            self.results.append(evaluate_checkpoint(run, self.arrivals, self.learning, parts_done,
                                                    self.sightings))  # fmt: skip


# ---------------------------------------------------------------------- curves


def parts_to_accuracy(curve: Sequence[dict], threshold: float) -> int | None:
    """Parts learned at the first checkpoint whose accuracy reaches ``threshold``."""
    for point in curve:
        a = point.get("accuracy")
        if a is not None and a >= threshold - 1e-12:
            return int(point["parts"])
    return None


def average_curves(curves: Sequence[Sequence[dict]]) -> list[dict]:
    """The repeats' recognition curves averaged at the checkpoints every repeat reached
    (``n`` and the wrong decisions by kind, ``errors``, are summed over the repeats)."""
    if not curves:
        return []
    common = set.intersection(*({p["parts"] for p in c} for c in curves))
    out = []
    for parts in sorted(common):
        points = [next(p for p in c if p["parts"] == parts) for c in curves]
        accs = [p["accuracy"] for p in points if p["accuracy"] is not None]
        classes = sorted({k for p in points for k in p["by_class"]})
        by_class = {
            k: float(np.mean([p["by_class"][k] for p in points if k in p["by_class"]]))
            for k in classes
        }
        errors: dict[str, int] = {}
        for p in points:
            for kind, count in p.get("errors", {}).items():
                errors[kind] = errors.get(kind, 0) + int(count)
        point = {
            "parts": parts, "accuracy": float(np.mean(accs)) if accs else None,
            "by_class": by_class, "n": int(sum(p["n"] for p in points)), "errors": errors,
        }  # fmt: skip
        if any("recognition_failures" in p for p in points):
            point["recognition_failures"] = merge_failures(
                [p["recognition_failures"] for p in points if "recognition_failures" in p]
            )
        out.append(point)
    return out


# ---------------------------------------------------------------------- the bound


def identifiability(config, part_types: Sequence[str]) -> dict[str, Any]:
    """``identifiability_bound`` and a note saying where it came from (or why it is null).

    The bound is an analysis of the cameras' renders (another tool's,
    :func:`cell.experiments.identifiability.identifiability_bound`); it is reported with the
    experiment and never read by a decision."""
    try:
        from cell.experiments.identifiability import identifiability_bound
    except ImportError as error:
        return {"identifiability_bound": None,
                "identifiability_bound_note": f"not available: {error}"}  # fmt: skip
    value = identifiability_bound(config, list(part_types))
    if hasattr(value, "_asdict"):
        value = value._asdict()
    elif isinstance(value, int | float):
        value = {"overall": float(value)}
    return {
        "identifiability_bound": json.loads(json.dumps(value, default=_json_value)),
        "identifiability_bound_note": "cell.experiments.identifiability.identifiability_bound",
    }


def _json_value(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if hasattr(v, "_asdict"):
        return v._asdict()
    return str(v)


def bound_for(options, cache: dict) -> dict:
    """The bound of a condition (a :class:`cell.experiments.converge.ConvergeOptions`), computed
    once per set of parts and lighting (``cache``): a table's conditions share it."""
    if not options.bound:
        return {"identifiability_bound": None,
                "identifiability_bound_note": "not computed (bound=False, --no-bound)"}  # fmt: skip
    key = (options.classes, options.lighting)
    if key not in cache:
        from cell.layout import load_cell_config
        from cell.parts import part_ids

        config = load_cell_config().with_lighting(options.lighting)
        ids = part_ids(None if options.classes == "all" else options.classes)
        cache[key] = identifiability(config, ids)
    return cache[key]
