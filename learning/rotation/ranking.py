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
from learning.rotation.views import FaceModels, up_face_agreement, view_agreement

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


def rank_by_views(w: CostWeights, box, observation, candidates: list[Candidate],
                  target_colours: dict, models: FaceModels) -> list[Candidate]:  # fmt: skip
    """Memory matches and inferred hypotheses in one ranking, each shifted by how well the side
    views and the camera below the belt agree with what it predicts (:func:`view_agreement`,
    summed over the faces compared): a memory match the views contradict gives way to an
    inferred hypothesis they support."""
    R_pick = np.asarray(observation.estimate.T_world_part)[:3, :3]
    top = np.asarray(observation.estimate.top_face_extents_xyz, float)
    _, prism_side, prism_cap = box_from_views(top, R_pick, observation.descriptor)
    prism_seen = prism_side or prism_cap

    def agreement(c: Candidate):
        R_world_goal = np.asarray(c.R_delta) @ R_pick
        target = target_colours.get(c.part_type)
        return view_agreement(box, R_world_goal, c.part_type, target, models)

    scores = [agreement(c) for c in candidates]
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
