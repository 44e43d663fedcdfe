"""Finding the part by vision alone: camera 2, then camera 1, then the overview camera (when the
layout has one); and re-learning a changed view.

Where it sits: the phases ask a :class:`PartLocator` where a part is after it fell, was knocked
or a regrasp failed (no ground truth: the cameras' frames through the perception service), and
whether camera 2 sees it on the pedestal. A part only the overview camera sees lies off the
stations (it is binned by the reject, :mod:`cell.cycle.removal`), or in the bin already.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["DROP_TOL_M", "SEEN_TOL_M", "STATIONS", "LastKnown", "PartLocator", "expected_yaw"]

SEEN_TOL_M = 0.10  # [m] a part seen at rest (or knocked by a failed pick) lies this near
# [m] a part let go of in the air lands (and rolls) this near the drop: the overview camera saw
# one dropped mid-transfer 0.37 m from where it fell (soak seed 0, part 26)
DROP_TOL_M = 0.45
SIZE_TOL = 0.35  # relative, plus SIZE_TOL_M: a camera's measured extents of one part agree
SIZE_TOL_M = 0.006  # [m]
STATIONS = ("camera1", "camera2")  # the cameras whose part the cycle picks and perceives again


class LastKnown(NamedTuple):
    """Where the cell last knew the part to be, from its own cameras and motions (never the
    simulator): ``xy`` [m, world], how far from it the part may be found (``tol_m``), and its
    measured box ``extents_xyz`` [m] (``None``: no size check)."""

    xy: tuple[float, float]
    tol_m: float
    extents_xyz: tuple[float, float, float] | None = None

    def mismatch(self, estimate) -> str | None:
        """Why ``estimate`` is not this part (too far, another size), or ``None``."""
        xy = np.asarray(estimate.T_world_part[:2, 3], float)
        off = float(np.hypot(*(xy - np.asarray(self.xy, float))))
        if off > self.tol_m:
            return f"{off:.3f} m from where the part was last known (tolerance {self.tol_m} m)"
        if self.extents_xyz is not None:
            # The footprint only: a camera's height of a part is measured down to the table,
            # and on the pedestal (or on another part) it is the stack's. Its longer level side
            # must be one of the part's sides (it may land on any face); the shorter may come
            # out short (an edge hidden by the pedestal), never longer than the part's longest.
            R = np.asarray(estimate.T_world_part[:3, :3], float)
            e = np.asarray(estimate.extents_xyz, float)
            short, long = np.sort(e[np.argsort(np.abs(R[2]))[:2]])
            want = np.asarray(self.extents_xyz, float)
            tol = SIZE_TOL * want + SIZE_TOL_M
            if not np.any(np.abs(want - long) <= tol) or short > np.max(want + tol):
                got_m, want_m = [round(float(short), 3), round(float(long), 3)], np.round(want, 3)
                return f"footprint {got_m} m, not the part's sides {want_m.tolist()} m"
        return None


def expected_yaw(R_world_part) -> float:
    """The world yaw [rad] of the part frame's most level axis: the box side a camera above
    should fit (``yaw_hint_rad`` of the perception's ``locate``)."""
    R = np.asarray(R_world_part, float)
    level = int(np.argmin(np.abs(R[2])))
    return float(np.arctan2(R[1, level], R[0, level]))


class PartLocator:
    """Vision-only part search over the two cameras.

    Args:
        world: The :class:`cell.world.CellWorld` (renders the frames).
        config: The cell layout (camera specs, place station).
        perception: The perception service (``locate``, ``fit_background``).
        validator: Camera 2's validator (its background is refitted with the perception's).
        recorder: Where the ``background_refit`` events go.
    """

    def __init__(self, world, config, perception, validator, recorder) -> None:
        self.world = world
        self.config = config
        self.perception = perception
        self.validator = validator
        self.recorder = recorder
        self._found_at = -1
        self._found = None
        # The part in process where the cell last knew it (``None``: any part is taken): a
        # part the cell lost earlier may lie in a camera's view, and it is not this one.
        self.last_known: LastKnown | None = None
        # ``(camera, estimate)`` of each other part the last search passed over.
        self.passed_over: list = []
        self.overview = None
        if getattr(config, "overview", None) is not None:
            from cell.cycle.overview import OverviewCamera

            self.overview = OverviewCamera(world, config.overview, perception, config.conveyor)

    def fit_overview(self, frames: int = 4) -> None:
        """Learn the overview camera's empty scene (the arm at home); none without one."""
        if self.overview is not None:
            self.overview.fit(frames)

    def note(self, xy, tol_m: float, extents_xyz=None) -> None:
        """The part in process is now known to lie within ``tol_m`` of ``xy`` [m]; its
        extents stay the last measured when ``extents_xyz`` is ``None``."""
        if extents_xyz is None and self.last_known is not None:
            extents_xyz = self.last_known.extents_xyz
        if extents_xyz is not None:
            extents_xyz = tuple(float(e) for e in extents_xyz)
        self.last_known = LastKnown((float(xy[0]), float(xy[1])), float(tol_m), extents_xyz)
        self._found_at = -1

    def note_estimate(self, estimate, tol_m: float = SEEN_TOL_M) -> None:
        """The part was just measured at ``estimate``: its position; its size too when none
        is known yet (camera 1's, on the belt's known top, is kept: camera 2's height of a
        part on the pedestal or on another part is not its own)."""
        sized = self.last_known is not None and self.last_known.extents_xyz is not None
        self.note(estimate.T_world_part[:2, 3], tol_m, None if sized else estimate.extents_xyz)

    def forget(self) -> None:
        """The part left the cell's care: the next part is unknown."""
        self.last_known = None
        self._found_at = -1

    def find(self):
        """``(camera name, frame, estimate)`` of the part, or ``None``; cached per sim step."""
        if self._found_at == self.world.steps:
            return self._found
        self._found_at = self.world.steps
        self.passed_over = []
        self._found = self._search()
        return self._found

    def find_at_station(self):
        """:meth:`find`'s part when a station camera (camera 1 or 2) sees it, else ``None``."""
        found = self.find()
        return found if found is not None and found[0] in STATIONS else None

    def overview_sighting(self):
        """``("overview", frame, estimate)`` of the part meant, whole in the overview's view,
        or ``None`` (no overview, the arm away from home, not seen, or another part)."""
        frame = self.overview.frame() if self.overview is not None else None
        estimate = None if frame is None else self.locate("overview", frame)
        if estimate is None or getattr(estimate, "clipped", False):
            return None
        if self.last_known is not None and self.last_known.mismatch(estimate) is not None:
            return None
        return "overview", frame, estimate

    def in_bin(self, xy) -> bool:
        """``xy`` [m, world] lies within the reject bin's footprint."""
        b = self.config.reject_bin
        off = np.asarray(xy, float)[:2] - np.asarray(b.xy, float)
        return bool(np.all(np.abs(off) < 0.5 * np.asarray(b.size_xyz[:2], float)))

    def _frames(self):
        """``(camera, frame)`` of each camera in search order, rendered only when asked for:
        the overview's (about 0.1 s) only where both station cameras found nothing."""
        yield "camera2", self.world.render(self.config.camera2)
        yield "camera1", self.world.render(self.config.camera1)
        if self.overview is not None:
            frame = self.overview.frame()
            if frame is not None:
                yield "overview", frame

    def _search(self):
        """The first camera's part that matches :attr:`last_known`; another part seen (one
        the cell lost before) is passed over with a ``wrong_part_seen`` event."""
        from perception.exceptions import PerceptionError

        for name, frame in self._frames():
            try:
                estimate = self.perception.locate(name, frame)
            except PerceptionError:
                continue
            why = None if self.last_known is None else self.last_known.mismatch(estimate)
            if why is not None:
                self.recorder.event("wrong_part_seen", camera=name, reason=why,
                                    xyz=estimate.T_world_part[:3, 3])  # fmt: skip
                self.passed_over.append((name, estimate))
                continue
            return name, frame, estimate
        return None

    def locate(self, camera: str, frame, R_world_part_expected=None):
        """The perception's estimate of the part in ``frame``, or ``None``.

        ``R_world_part_expected``: the orientation the part should rest in (a commanded goal):
        the box is fitted with its level side's yaw as the hint (:func:`expected_yaw`). A
        triangle's outline fits three boxes 60 deg apart, whose centres lie up to 10 mm apart;
        a centre from another box than the expected frame's put the cup off the part.
        """
        from perception.exceptions import PerceptionError

        try:
            if R_world_part_expected is None:
                return self.perception.locate(camera, frame)
            yaw = expected_yaw(R_world_part_expected)
            return self.perception.locate(camera, frame, yaw_hint_rad=yaw)
        except PerceptionError:
            return None

    def on_station(self, frame) -> bool:
        """Camera 2: does the part rest on the pedestal (not beside it, not fallen off)?"""
        measured = self.locate("camera2", frame)
        if measured is None:
            return False
        xy = measured.T_world_part[:2, 3] - np.asarray(self.config.place.xy)
        half = 0.5 * np.asarray(self.config.place.pedestal_size_xyz[:2])
        return bool(
            abs(measured.support_z - self.config.place.top_z) < 0.01 and np.all(np.abs(xy) < half)
        )

    def absorb_debris(self) -> None:
        """A part the arm could not remove lies in a camera's view for good: that view's
        empty scene has changed, so its background is learned again (arm at home, nothing
        else moving), or every later frame would find the old part instead of the new one."""
        from perception.segmentation import Background

        for name, spec in (("camera1", self.config.camera1), ("camera2", self.config.camera2)):
            if self.locate(name, self.world.render(spec)) is not None:
                frames = [self.world.render(spec) for _ in range(3)]
                self.perception.fit_background(name, frames)
                if name == "camera2":
                    self.validator.background = Background.fit(frames)
                self.recorder.event("background_refit", camera=name)
                if name == "camera1":
                    # The input station's other cameras see the same debris.
                    for view in self.config.arrival_views:
                        frames = [self.world.render_view(view) for _ in range(3)]
                        self.perception.fit_background(view.spec.name, frames)
        if self.overview is not None:
            frame = self.overview.frame()
            if frame is not None and self.locate("overview", frame) is not None:
                self.overview.refit()
                self.recorder.event("background_refit", camera="overview")
        self._found_at = -1
