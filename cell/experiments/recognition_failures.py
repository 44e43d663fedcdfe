"""Why a recognition checkpoint's first decisions were wrong (scoring only, ground truth).

Where it sits: :func:`cell.experiments.recognition.evaluate_checkpoint` scores each test
arrival's decided rotation by ground truth; for every wrong one it asks :func:`failure_cause`
what went wrong, and :class:`FailureTally` counts the causes by class, part, decision source and
where the target face lay at arrival. The result is the checkpoint's ``recognition_failures``.
Nothing here reaches a decision: it reads the part catalogue, which only scoring may.

Causes, checked in this order:

* ``not_seen``: perception found no part; ``no_decision``: the learner had none;
* ``part_type``: the decision names another part type;
* ``prism_side``: a prism whose target face does not come up;
* ``face``: a box whose target face does not come up;
* ``yaw_180``: the target face comes up, turned by a half turn (within the yaw tolerance);
* ``yaw_other``: the target face comes up, turned by anything else.
"""

from __future__ import annotations

import numpy as np

from cell.scoring import TILT_TOLERANCE_DEG, YAW_TOLERANCE_DEG

__all__ = [
    "CAUSES",
    "FailureTally",
    "arrival_target_side",
    "face_brought_up",
    "failure_cause",
    "merge_failures",
]

CAUSES = ("not_seen", "no_decision", "part_type", "prism_side", "face", "yaw_180", "yaw_other")


def face_brought_up(meta, quat_rest_xyzw, R_delta: np.ndarray) -> int:
    """The face whose outward normal the rotation ``R_delta`` turns closest to world +z."""
    from kinematics.rotations import quat_xyzw_to_matrix

    B = np.asarray(R_delta, float) @ quat_xyzw_to_matrix(quat_rest_xyzw)
    ups = [float((B @ f.normal_array)[2]) for f in meta.faces]
    return int(np.argmax(ups))


def arrival_target_side(meta, quat_rest_xyzw) -> str:
    """Where the target face lay when camera 1 saw the part: ``up``, ``down`` or ``side``."""
    from kinematics.rotations import quat_xyzw_to_matrix

    n = quat_xyzw_to_matrix(quat_rest_xyzw) @ meta.target.normal_array
    if n[2] > np.cos(np.radians(TILT_TOLERANCE_DEG)):
        return "up"
    if n[2] < -np.cos(np.radians(TILT_TOLERANCE_DEG)):
        return "down"
    return "side"


def failure_cause(meta, decided_type: str, tilt_deg: float, yaw_error_deg: float) -> str:
    """The cause of one wrong decision (see the module docstring)."""
    if decided_type != meta.part_id:
        return "part_type"
    if tilt_deg >= TILT_TOLERANCE_DEG:
        return "prism_side" if meta.shape_kind == "prism" else "face"
    period = float(meta.target.symmetry_deg)
    if period >= 360 and abs(yaw_error_deg - 180.0) < YAW_TOLERANCE_DEG:
        return "yaw_180"
    return "yaw_other"


class FailureTally:
    """The wrong decisions of one checkpoint, counted several ways (JSON-able :meth:`result`)."""

    def __init__(self) -> None:
        self.cases: list[dict] = []

    def add(self, part_type: str, face_down: int, cause: str, **details) -> None:
        self.cases.append({"part": part_type, "face_down": int(face_down), "cause": cause,
                           **details})  # fmt: skip

    def result(self) -> dict:
        def count(key_of) -> dict:
            out: dict = {}
            for c in self.cases:
                k = key_of(c)
                if k is None:
                    continue
                out.setdefault(k, {}).setdefault(c["cause"], 0)
                out[k][c["cause"]] += 1
            return {k: dict(sorted(v.items())) for k, v in sorted(out.items())}

        by_cause: dict[str, int] = {}
        for c in self.cases:
            by_cause[c["cause"]] = by_cause.get(c["cause"], 0) + 1
        return {
            "n": len(self.cases),
            "by_cause": dict(sorted(by_cause.items())),
            "by_class": count(lambda c: c["part"].split(".")[0]),
            "by_part": count(lambda c: c["part"]),
            "by_source": count(lambda c: c.get("source")),
            "by_target_at_arrival": count(lambda c: c.get("target_at_arrival")),
            "cases": list(self.cases),
        }


def merge_failures(results: list[dict]) -> dict:
    """Several checkpoints' (repeats') ``recognition_failures`` summed (cases concatenated)."""
    tally = FailureTally()
    for r in results:
        tally.cases.extend(r.get("cases", []))
    return tally.result()
