"""``clear`` and ``reject``: the part leaves the cell (into the bin, or off the belt's end),
and its record is written."""

from __future__ import annotations

from cell.cycle.context import PartContext
from cell.cycle.env import CycleEnv


def on_clear(env: CycleEnv, part: PartContext) -> str:
    outcome = env.motion.remove(part, "clear")
    if outcome.aborted:
        return "tracking_lost"
    env.recorder.event("cleared", into_bin=outcome.into_bin, **env.motion.labels)
    if outcome.left_in_view:
        env.locator.absorb_debris()
    finish_part(env, part, "success")
    return "cleared"


def on_reject(env: CycleEnv, part: PartContext) -> str:
    outcome = env.motion.remove(part, "reject")
    env.recorder.event(
        "rejected",
        into_bin=outcome.into_bin,
        seen_by=outcome.seen_by,
        memory=env.learner.memory_digest,
        reason=part.reject_reason,
        **env.motion.labels,
    )
    if outcome.left_in_view:
        env.locator.absorb_debris()
    finish_part(env, part, "reject")
    return "rejected"


def finish_part(env: CycleEnv, part: PartContext, outcome: str) -> dict:
    """Write the part's record; a part in the bin (or fallen off the cell) leaves the world.

    Ground truth, for scoring only: a part that is neither in the reject bin nor taken out of
    the cell by the executor is counted as lost (it lies somewhere in the cell, or fell off it).
    """
    world = env.world
    in_bin = fallen = False
    present = part.body in world.parts
    if present:
        xyz, _ = world.part_pose(part.body)
        b = env.config.reject_bin
        in_bin = (
            abs(xyz[0] - b.xy[0]) < b.size_xyz[0] / 2
            and abs(xyz[1] - b.xy[1]) < b.size_xyz[1] / 2
            and xyz[2] < b.size_xyz[2]
        )
        fallen = xyz[2] < -0.1
    record = env.recorder.part_done(part, outcome, lost=present and not in_bin)
    if present and not in_bin:
        # Ground truth, for the record only (where a lost part lies): nothing decides on it.
        env.recorder.event("part_lost", truth_xyz=xyz)
    if in_bin or fallen:
        world.remove_part(part.body)
    _empty_bin(env)
    env.motion.part_done(part)
    env.locator.forget()
    env.parts_done += 1
    return record


def _empty_bin(env: CycleEnv) -> None:
    """Every other part in the reject bin leaves the world too: a part the cell lost earlier and
    later binned as debris (its record was written then). Left there, binned parts pile up past
    the bin's rim and the next part dropped on them lies above it."""
    world, b = env.world, env.config.reject_bin
    for body in list(world.parts):
        xyz, _ = world.part_pose(body)
        if (
            abs(xyz[0] - b.xy[0]) < b.size_xyz[0] / 2
            and abs(xyz[1] - b.xy[1]) < b.size_xyz[1] / 2
            and xyz[2] < b.size_xyz[2]
        ):
            world.remove_part(body)
