"""A part lying against the place station's pedestal, where no centred top grasp of the cup
clears the pedestal, is binned by a grasp off its top face's centre (cell/cycle/removal.py:
``RemovalMotions._plan_off_centre``), through the planner, IK, Ruckig and the motors."""

import tempfile
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def run():
    from cell.layout import load_cell_config
    from cell.run import CellRun, RunOptions

    run = CellRun(load_cell_config(), RunOptions(out=Path(tempfile.mkdtemp()), parts=1, seed=0))
    yield run
    run.close()


def _in_bin(run, body) -> bool:
    """Ground truth, scoring only."""
    xyz, _ = run.world.part_pose(body)
    b = run.config.reject_bin
    return bool(
        abs(xyz[0] - b.xy[0]) < b.size_xyz[0] / 2
        and abs(xyz[1] - b.xy[1]) < b.size_xyz[1] / 2
        and xyz[2] < b.size_xyz[2]
    )


def test_a_part_against_the_pedestal_is_binned_by_an_off_centre_grasp(run):
    from dataclasses import replace

    from cell.cycle.context import PartContext
    from cell.cycle.locate import SEEN_TOL_M
    from cell.cycle.removal import WIDER_GRASPS
    from cell.parts import load_part_meta, resting_orientation
    from kinematics.exceptions import NoFeasiblePlanError

    w, place = run.world, run.config.place
    # Against the pedestal's +x side.
    x = place.xy[0] + place.pedestal_size_xyz[0] / 2 + 0.02
    body = w.spawn_part("WP1.1", (x, place.xy[1], 0.05),
                        resting_orientation(load_part_meta("WP1.1"), 0, 0.3))  # fmt: skip
    w.wait(1.0)
    estimate = run.locator.locate("camera2", w.render(run.config.camera2))
    assert estimate is not None
    gap = estimate.T_world_part[0, 3] - estimate.extents_xyz.max() / 2
    assert gap - (place.xy[0] + place.pedestal_size_xyz[0] / 2) < 0.01  # it touches, nearly
    # No centred grasp clears the pedestal, with the planner's settings or the wider ones.
    b = run.config.reject_bin
    for wider in ({}, *WIDER_GRASPS):
        options = replace(run.planner.options, **wider) if wider else None
        with pytest.raises(NoFeasiblePlanError):
            run.planner.plan_reject(estimate, run.motion.q(), b.xy, b.drop_height,
                                    options=options)  # fmt: skip
    events = []
    record = run.motion.recorder.event
    run.motion.recorder.event = lambda kind, **data: (events.append((kind, data)),
                                                     record(kind, **data))  # fmt: skip
    part = PartContext(0, observation=object(), estimate=estimate)
    run.locator.note_estimate(estimate, SEEN_TOL_M)
    outcome = run.motion.remove(part, "reject")
    assert outcome.into_bin and outcome.seen_by == "camera2", events
    off = [data for kind, data in events if kind == "reject_off_centre"]
    assert off and 0.002 <= off[0]["offset_m"] <= estimate.extents_xyz.max() / 2, events
    w.wait(1.0)
    assert _in_bin(run, body)
    assert np.allclose(run.motion.q(), run.model.q_home, atol=0.05)  # back home
