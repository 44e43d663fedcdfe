"""``perceive``: what the part is and where it lies (camera 1's series, or camera 2 after a
placement, or a fresh look with either camera after the part was lost)."""

from __future__ import annotations

import numpy as np

from cell.cycle.context import PartContext, Where
from cell.cycle.env import CycleEnv

# [m] how far camera 2's measured top may lie from the commanded rest's before the part is
# taken to have landed otherwise (the measured top is good to a few millimetres).
HEIGHT_TOL_M = 0.01


def on_perceive(env: CycleEnv, part: PartContext) -> str:
    from perception.exceptions import PerceptionError
    from perception.pose import PartEstimate

    rec = env.recorder
    # One attempt (perceive ... verdict) is one pick-rotate-place cycle.
    part.t_attempt = env.world.sim_time
    part.attempt_planned_s = 0.0
    part.trajectory_s_at_attempt = env.motion.trajectory_s
    part.motion_s_at_attempt = dict(getattr(env.motion, "motion_s", {}))
    if part.observation is None:
        retake = _refuse_damaged(env, part)
        if retake is not None:
            return retake
        try:
            part.observation = env.perception.observe(part.frames, views=part.views)
        except PerceptionError as error:
            rec.event("not_seen", reason=str(error))
            part.reject_reason = f"not seen: {error}"
            return "not_seen"
        part.estimate = part.observation.estimate
        env.locator.note_estimate(part.estimate)
        part.where = Where.CAMERA1
        part.strip = [part.frames[part.observation.genuine].rgb]
        part.strip_labels = [f"part {part.index} camera 1"]
        rec.event(
            "observed",
            genuine=part.observation.genuine,
            xyz=part.estimate.T_world_part[:3, 3],
            extents=part.estimate.extents_xyz,
            yaw=part.estimate.yaw,
        )
        return "perceived"
    if part.where is Where.PLACED and part.on_station:
        # After a failed verdict: camera 2's frame (the part has not moved since) gives the
        # position; dead reckoning keeps camera 1's part frame, so Θ stays meaningful: the
        # orientation is the commanded goal's.
        # The box fitted in the frame the part should be in: its centre is then the centre of
        # the dead-reckoned frame's box (a standing triangle fits three boxes; another's centre
        # put the cup 10 mm off its cap and both grips missed).
        R_goal = part.plan.T_world_part_goal[:3, :3]
        measured = env.locator.locate("camera2", part.last_frame2, R_goal)
        place = env.config.place
        extents = np.asarray(part.observation.estimate.extents_xyz)
        height = float(np.abs(R_goal @ extents)[2]) if measured is not None else 0.0
        if measured is not None and abs(measured.top_z - place.top_z - height) > HEIGHT_TOL_M:
            # Camera 2 sees another height than the commanded rest would have: the part did not
            # land as commanded (it tipped), so dead reckoning would grasp it wrongly. It is
            # seen afresh where it lies.
            rec.event("dead_reckoning_refused", measured_top_z=measured.top_z,
                      expected_top_z=place.top_z + height)  # fmt: skip
            measured = None
        if measured is None:
            part.where = Where.LOST
        else:
            T = np.eye(4)
            T[:3, :3] = R_goal
            T[:3, 3] = measured.T_world_part[:3, 3]
            T[2, 3] = place.top_z + height / 2
            part.estimate = PartEstimate(T, extents, place.top_z + height, measured.pixel_centroid)
            env.locator.note_estimate(part.estimate)
            part.where = Where.CAMERA2
            rec.event("located", camera="camera2", xyz=T[:3, 3], dead_reckoning=True)
            return "perceived"
    # The part fell, was knocked or a regrasp failed: camera 1's part frame is lost, so it is
    # seen afresh where it lies, as a new observation (the learner gets no verdict about the
    # old frame's hypotheses from this part any more).
    found = env.locator.find_at_station()
    if found is None:
        why = "no camera sees the part"
        known = env.locator.last_known
        if known is not None:
            # Said honestly: where it was lost, and that no camera sees that place (or only
            # another part there).
            why += f" within {known.tol_m} m of ({known.xy[0]:.3f}, {known.xy[1]:.3f}) m"
        rec.event("not_seen", reason=why)
        part.reject_reason = why
        return "not_seen"
    where, frame, _ = found
    try:
        part.observation = env.perception.observe([frame], camera=where)
    except PerceptionError as error:
        rec.event("not_seen", reason=str(error))
        part.reject_reason = f"not seen: {error}"
        return "not_seen"
    part.estimate = part.observation.estimate
    env.locator.note_estimate(part.estimate)
    part.excluded = []
    part.where = Where.of_camera(where)
    rec.event("located", camera=where, xyz=part.estimate.T_world_part[:3, 3])
    return "perceived"


def _refuse_damaged(env: CycleEnv, part: PartContext) -> str | None:
    """Camera 1's damaged frames (empty, NaN depth, another size): each is refused (a
    ``frame_refused`` event) and the series goes on without it; the last one, taken with the
    part at rest, is taken again. ``"bad_frame"`` (perceive again) when any was refused,
    ``"not_seen"`` after :data:`~cell.cycle.phases.checks.MAX_RETAKES` of them."""
    from cell.cycle.phases.checks import MAX_RETAKES, frame_fault

    spec = env.config.camera1
    faults = [(k, frame_fault(f, spec)) for k, f in enumerate(part.frames)]
    faults = [(k, why) for k, why in faults if why is not None]
    if not faults:
        return None
    last = len(part.frames) - 1
    for k, why in faults:
        env.recorder.event("frame_refused", camera=spec.name, frame=k, reason=why)
    part.frame_retakes += len(faults)
    if part.frame_retakes > MAX_RETAKES:
        part.reject_reason = "camera 1 keeps returning damaged frames"
        return "not_seen"
    bad = {k for k, _ in faults}
    frames = [f for k, f in enumerate(part.frames) if k not in bad or k == last]
    if last in bad:
        frames[-1] = env.world.render(spec)  # the part is at rest: the same view again
    part.frames = frames
    return "bad_frame"
