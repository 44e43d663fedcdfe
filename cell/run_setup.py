"""A cell run's start-up checks and calibration: the stations' reach and the empty scenes.

Where it sits: :class:`cell.run.CellRun` calls these once, while it builds the cell.
"""

from __future__ import annotations

import time

from cell.exceptions import CellConfigError

__all__ = ["check_reach", "fit_backgrounds"]


def check_reach(run, arm_name: object) -> None:
    """Fail at start-up where the arm cannot reach a station (``cell arm check``'s reach
    map, each station's first reachable grasp only), not by rejecting every part.

    Raises:
        CellConfigError: Naming the arm, the stations it cannot reach and the verdict.
    """
    from cell.arm_check import FAIL, station_reach

    t0 = time.perf_counter()
    rows = station_reach(run.model, run.collision, run.config, first_only=True)
    run.reach_check_s = time.perf_counter() - t0
    failed = [row for row in rows if row.verdict == FAIL]
    if failed:
        stations = ", ".join(row.name.removeprefix("reach_") for row in failed)
        verdicts = "; ".join(f"{row.name}: {row.detail}" for row in failed)
        raise CellConfigError(
            f"arm {run.arm.name!r} cannot reach the {stations} station"
            f"{'s' if len(failed) > 1 else ''} of this layout ({verdicts}); "
            "see `cell arm check`",
            file=run.config.file,
            field="--arm" if run.options.arm is not None else "arm.config",
            value=str(arm_name),
        )


def fit_backgrounds(run) -> None:
    """Learn every camera's empty scene (the arm at home), build camera 2's validator and the
    targets' descriptions the learning service gets (``run.validator``, ``run.targets_info``)."""
    from cell.camera import Lighting, render
    from cell.run import EMPTY_FRAMES
    from perception.segmentation import Background
    from perception.validation import Validator

    w = run.world
    w.wait(0.2)
    empty = {}
    for name, spec in (("camera1", run.config.camera1), ("camera2", run.config.camera2)):
        empty[name] = [w.render(spec) for _ in range(EMPTY_FRAMES)]
        run.perception.fit_background(name, empty[name])
    # Every arrival view is segmented against its own empty scene.
    for view in run.config.arrival_views:
        frames = [w.render_view(view) for _ in range(EMPTY_FRAMES)]
        run.perception.fit_background(view.spec.name, frames)
    empty2 = render(w.client, run.config.camera2, Lighting("controlled"))
    # The validator keeps its own model of the empty station (any perception service may
    # be plugged in; camera 2's verdict does not depend on it).
    run.validator = Validator(
        empty2,
        Background.fit(empty["camera2"]),
        threshold=run.config.cycle.validation_threshold,
    )
    from cell.services import TargetInfo
    from perception.colour import chroma_histogram

    infos = []
    height = float(run.config.camera2.eye_xyz[2] - run.config.place.top_z)
    for pid, meta in run.metas.items():
        t = run.validator.add_target(pid, meta.target_image_path)
        appearance = chroma_histogram(t.raw_rgb, t.mask)
        infos.append(TargetInfo(pid, t.size_norm, t.yaw_rad, t.square, appearance, height))
    run.targets_info = infos
