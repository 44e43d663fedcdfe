"""What the views and the descriptor say about the order of the rotation learner's hypotheses.

Where it sits: :meth:`learning.rotation.inference.RotationLearner.infer` orders the yaw variants
of each tilt with :func:`yaw_order` (camera 1's descriptor) and :func:`yaw_ranks_by_views` (the
arrival views' face sent up against the target image), and
:meth:`~learning.rotation.inference.RotationLearner.candidates` ranks memory matches and inferred
hypotheses together with :func:`rank_by_views` (every seen face against what the hypothesis
predicts for it, :func:`learning.rotation.views.view_agreement`).
"""

from __future__ import annotations

import math

import numpy as np

from learning.rotation.costs import CostWeights, box_from_views
from learning.rotation.evidence import rank_by_alignment, side_yaw_agreement
from learning.rotation.hypotheses import Candidate, TargetFace, Tilt, goal_kind_of, rot_z
from learning.rotation.outline import CapCorners, TargetOutline, corner_turn
from learning.rotation.views import (
    SAME_DIRECTION,
    FaceModels,
    ViewScore,
    faces_alike,
    up_face_agreement,
    view_agreement,
)

__all__ = ["rank_by_views", "yaw_order", "yaw_ranks_by_views"]


def yaw_order(describer, descriptor, target: TargetFace, tilt: Tilt, yaws, alpha0: float,
              R_pick: np.ndarray, votes: dict) -> list[int]:  # fmt: skip
    """Yaw variants of ``tilt`` (indices into ``yaws``), best first, by camera 1's descriptor
    alone; the variants' own order without evidence."""
    if tilt.name == "id" and target.descriptor is not None:
        # The top face is seen: order its yaws by how well all its key atoms land on the
        # target image's (the target's atoms are known before any memory).
        est_yaw = math.atan2(R_pick[1, 0], R_pick[0, 0])
        psis = [alpha0 + yaw - est_yaw for yaw in yaws]
        return rank_by_alignment(describer, descriptor, target.descriptor, psis)
    if votes["sides"]:
        # A side seen in a serial frame with target colours: its atoms' place along the side
        # tells the half turn of the tilt that brings it up.
        agree = [
            side_yaw_agreement(votes["sides"], tilt.name, rot_z(alpha0 + yaw) @ tilt.R)
            for yaw in yaws
        ]
        return sorted(range(len(yaws)), key=lambda k: (-agree[k], k))
    return list(range(len(yaws)))


def yaw_ranks_by_views(w: CostWeights, order: list[int], box, tilt: Tilt, yaws, alpha0: float,
                       target, models: FaceModels) -> list[int]:  # fmt: skip
    """Rank (0 first) of each yaw variant of ``tilt``: by how well the face it sends up lines up
    with the target image's colours and places in the views (:func:`up_face_agreement`) where
    that tells them apart by ``w.view_yaw_margin``; near-ties (and every variant without
    views) keep ``order``, the descriptor's."""
    agree = [up_face_agreement(box, rot_z(alpha0 + yaw) @ tilt.R, target, models) for yaw in yaws]
    if all(a is not None for a in agree):
        best = max(agree)

        def key(k: int) -> tuple:
            far = best - agree[k] >= w.view_yaw_margin
            return (far, -agree[k] if far else 0.0, order.index(k))

        order = sorted(range(len(yaws)), key=key)
    return [order.index(k) for k in range(len(yaws))]


def _cap_group(corners: CapCorners | None, targets: dict, c: Candidate) -> tuple | None:
    """Which triangular cap ``c`` sends up (its part type, the cap's sign), or ``None`` when it
    sends none up, no triangle was seen, or its part type's target is no triangle."""
    target = targets.get(c.part_type)
    if corners is None or target is None or target.corner_yaw is None:
        return None
    R = np.asarray(c.R_delta, float)
    if corner_turn(corners, R, target.corner_yaw) is None:
        return None
    return c.part_type, bool((R @ corners.axis_world)[2] > 0.0)


def _caps_only(box, R_world_goal: np.ndarray) -> list[str]:
    """The seen faces that the goal turns up or down: a triangular prism's caps."""
    R = np.asarray(R_world_goal, float)
    return [f.face for f in box.faces
            if abs(float((R @ np.asarray(f.normal_xyz, float))[2])) > SAME_DIRECTION]  # fmt: skip


def _sides_order_thirds(box, models: FaceModels, R_world_goal: np.ndarray) -> bool:
    """Whether the prism's sides, as seen, can tell a cap's thirds apart: the seen faces that
    the goal stands sideways do not all show one body colour (:func:`faces_alike`). Sides
    alike (seed 7's WP1.5, all one colour) differ between the thirds only by the estimated
    box's misfit, so their group shares them (:func:`_sides_shared_in_cap_groups`); sides
    that differ (seed 13's WP3.4, one colour each) are what orders the thirds where the
    caps' own marks barely turn with them. Below two sides seen, they are shared."""
    caps = set(_caps_only(box, R_world_goal))
    alike = faces_alike(box, models, [f.face for f in box.faces if f.face not in caps])
    return alike is False


def _sides_shared_in_cap_groups(scores: list[ViewScore], caps: list, groups: list) -> list:
    """Each triangular cap hypothesis' view score with its sides' share replaced by the mean
    of its group's (same part type, same cap up): the side views cannot order a cap's thirds.

    The estimated box's sides do not follow a triangle's: a third turn carries each seen side
    30 degrees off every face a stored signature faced, where the pooled neighbours agree
    about as well as the right pose's (seed 7, WP1.5: the wrong third 0.86 over 7 faces
    against the right one's 0.66). Their mean keeps the group's level against every other
    hypothesis; the caps (the face sent up against the target image, the face lying down)
    order its members."""
    sides: dict[tuple, list[float]] = {}
    for v, cap, g in zip(scores, caps, groups, strict=True):
        if g is not None:
            sides.setdefault(g, []).append(v.score * v.compared - cap.score * cap.compared)
    out = []
    for v, cap, g in zip(scores, caps, groups, strict=True):
        if g is None or v.compared == 0:
            out.append(v)
            continue
        total = cap.score * cap.compared + float(np.mean(sides[g]))
        out.append(ViewScore(total / v.compared, v.compared))
    return out


def rank_by_views(w: CostWeights, box, observation, candidates: list[Candidate],
                  target_colours: dict, models: FaceModels, corners: CapCorners | None = None,
                  target_corners: dict[str, TargetOutline | None] | None = None,
                  ) -> list[Candidate]:  # fmt: skip
    """Memory matches and inferred hypotheses in one ranking, each shifted by how well the side
    views and the camera below the belt agree with what it predicts (:func:`view_agreement`,
    summed over the faces compared): a memory match the views contradict gives way to an
    inferred hypothesis they support.

    With a triangular prism seen (``corners``, camera 1's outline) and a triangular target
    (``target_corners``, per part type), the hypotheses that send one cap up are ordered among
    themselves by the caps alone (:func:`_sides_shared_in_cap_groups`) where the sides seen
    look alike; sides that differ keep their own say (:func:`_sides_order_thirds`)."""
    R_pick = np.asarray(observation.estimate.T_world_part)[:3, :3]
    top = np.asarray(observation.estimate.top_face_extents_xyz, float)
    _, prism_side, prism_cap = box_from_views(top, R_pick, observation.descriptor)
    prism_seen = prism_side or prism_cap

    def agreement(c: Candidate):
        R_world_goal = np.asarray(c.R_delta) @ R_pick
        target = target_colours.get(c.part_type)
        return view_agreement(box, R_world_goal, c.part_type, target, models)

    scores = [agreement(c) for c in candidates]
    groups = [_cap_group(corners, target_corners or {}, c) for c in candidates]
    # One answer per group: its members send the same cap up, so the same faces stand sideways.
    sides_order: dict[tuple, bool] = {}
    for c, g in zip(candidates, groups, strict=True):
        if g is not None and g not in sides_order:
            sides_order[g] = _sides_order_thirds(box, models, np.asarray(c.R_delta) @ R_pick)
    groups = [None if g is None or sides_order[g] else g for g in groups]
    if any(g is not None for g in groups):
        caps = []
        for c, g in zip(candidates, groups, strict=True):
            R_world_goal = np.asarray(c.R_delta) @ R_pick
            names = [] if g is None else _caps_only(box, R_world_goal)
            caps.append(ViewScore(0.0, 0) if not names else view_agreement(
                box, R_world_goal, c.part_type, target_colours.get(c.part_type), models,
                faces=names))  # fmt: skip
        scores = _sides_shared_in_cap_groups(scores, caps, groups)
    most = max((v.compared for v in scores), default=0)

    def key(c: Candidate, v) -> float:
        weight = w.view_memory_weight if c.source == "memory" else w.view_weight
        # A face the hypothesis predicts nothing for (it sends no face up, or a face its part
        # type's signatures never showed there: a type not identified yet) counts as agreeing
        # as much as a wrong pose's signature typically does: predicting nothing must not
        # beat predicting right, nor must a type with no signature yet lose to every type
        # with one (it would never be tried, so never learned).
        shifted = c.cost - weight * (v.score * v.compared - w.view_uncompared * (most - v.compared))
        if not prism_seen and goal_kind_of(np.asarray(c.R_delta) @ R_pick) != "box":
            shifted += w.unseen_prism_goal_cost
        return shifted

    keyed = [(key(c, v), k, c) for k, (c, v) in enumerate(zip(candidates, scores, strict=True))]
    keyed.sort(key=lambda t: (t[0], t[1]))
    return [c for _, _, c in keyed]
