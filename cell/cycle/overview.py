"""The overview camera (``[overview]`` of the layout): the table between and around the stations.

Where it sits: :class:`cell.cycle.locate.PartLocator` asks it for a part only when camera 2 and
camera 1 did not find it (a part dropped in transfer lands where neither station camera looks).
Its empty scene is learned at start-up, with the arm at home, like the station cameras'.

The arm at home may stand in its view. Its empty scene is learned with it there, but the arm
never stops on exactly the same pixels, and the silhouette's edge pixels then stand out of the
empty scene like a part. So the camera looks at the table only: pixels whose empty scene lies
higher than :data:`TOP_Z_M` above the table (the arm), and :data:`MARGIN_PX` around them, are
outside its region of interest (their depth is blanked, NaN, before perception sees the frame).
With the arm away from home it would see the arm itself, so it is not asked then.

The belt's slab moves between parts (it runs a transport, then wraps), and where it lies now
the empty scene had table: a slab-high object. So points of a frame that lie in the slab's
swept box, no higher than the belt's top (plus :data:`BELT_TOL_M`), are blanked too; a part on
the belt stands higher and is still seen.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ARM_MOVED_RAD", "MARGIN_PX", "NAME", "TOP_Z_M", "OverviewCamera"]

NAME = "overview"
# [m] above the table top: higher than a part on the pedestal (0.11 m + a part), the bin's rim
# (0.08 m), the belt; lower than the arm at home.
TOP_Z_M = 0.20
MARGIN_PX = 3  # [px] around the arm's pixels: the arm's own sway at home
ARM_MOVED_RAD = 0.02  # [rad] a joint this far from where it was when the empty scene was learned
BELT_TOL_M = 0.005  # [m] above the belt's top, and beside its swept box: still the slab


class OverviewCamera:
    """The overview camera's frames, as the part search takes them.

    Args:
        world: The :class:`cell.world.CellWorld` (renders the frames, reads the arm's joints).
        spec: The camera (``config.overview``).
        perception: The perception service (its empty-scene background is fitted here).
    """

    def __init__(self, world, spec, perception, conveyor) -> None:
        self.world = world
        self.spec = spec
        self.perception = perception
        self.conveyor = conveyor
        self.outside: np.ndarray | None = None  # (H, W) bool: outside the region of interest
        self.q_empty: np.ndarray | None = None  # the arm's joints when the empty scene was seen

    def fit(self, frames: int = 4) -> None:
        """Learn the empty scene (the arm where it is now, at home) and the region of
        interest from ``frames`` frames."""
        import cv2

        from perception.segmentation import world_points

        empty = [self.world.render(self.spec) for _ in range(frames)]
        self.perception.fit_background(NAME, empty)
        z_m = np.nanmedian(np.stack([world_points(f)[..., 2] for f in empty]), axis=0)
        high = ~(z_m < TOP_Z_M)  # a pixel with no depth counts as high
        kernel = np.ones((2 * MARGIN_PX + 1, 2 * MARGIN_PX + 1), np.uint8)
        self.outside = cv2.dilate(high.astype(np.uint8), kernel) > 0
        self.q_empty = np.asarray(self.world.joint_state().q, float).copy()

    def arm_at_home(self) -> bool:
        """The arm stands where it stood when the empty scene was learned (its own joints)."""
        if self.q_empty is None:
            return False
        q = np.asarray(self.world.joint_state().q, float)
        return bool(np.max(np.abs(q - self.q_empty)) < ARM_MOVED_RAD)

    def frame(self):
        """A frame with the pixels outside the region of interest blanked, or ``None`` when the
        arm is not at home (it would be seen as a part)."""
        if self.outside is None or not self.arm_at_home():
            return None
        frame = self.world.render(self.spec)
        depth = np.array(frame.depth_m, dtype=np.float32, copy=True)
        if depth.shape != self.outside.shape:
            return frame  # a damaged frame: perception refuses it on its own terms
        depth[self.outside | self._on_belt(frame)] = np.nan
        return frame._replace(depth_m=depth)

    def _on_belt(self, frame) -> np.ndarray:
        """(H, W) bool: the frame's points in the belt slab's swept box, up to its top."""
        from cell.world import BELT_MARGIN, BELT_RUNOUT
        from perception.segmentation import world_points

        c, w = self.conveyor, self.world
        p = world_points(frame)
        rel = p[..., :2] - np.asarray(c.start_xy, float)
        axis = np.asarray(w.belt_axis[:2], float)
        along = rel @ axis
        across = rel @ np.array([-axis[1], axis[0]])
        # The slab spans [-margin, length + runout] from the start at joint 0 and runs one
        # length further before it wraps.
        far = 2.0 * w.belt_length + BELT_RUNOUT
        with np.errstate(invalid="ignore"):
            return (
                (along > -BELT_MARGIN - BELT_TOL_M)
                & (along < far + BELT_TOL_M)
                & (np.abs(across) < c.width / 2 + BELT_TOL_M)
                & (p[..., 2] < c.top_z + BELT_TOL_M)
            )

    def refit(self, frames: int = 3) -> None:
        """The empty scene changed (a part the arm could not remove lies in view for good):
        learn it again (the region of interest stays: a part is lower than the arm)."""
        if self.outside is None or not self.arm_at_home():
            return
        self.perception.fit_background(NAME, [self.world.render(self.spec) for _ in range(frames)])
