"""The cell layout, ``urdf/cell.toml``, loaded into frozen dataclasses at the boundary.

Every station, camera and the lighting mode come from here; nothing else in the project hard-codes
a position. A bad file raises :class:`cell.exceptions.CellConfigError` naming file, field, value
and, for unknown names, the valid choices.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from cell.camera import LIGHTING_MODES, CameraSpec, Lighting
from cell.exceptions import CellConfigError
from kinematics._toml import Fields, load_toml

REPO_ROOT = Path(__file__).resolve().parent.parent
URDF_DIR = REPO_ROOT / "urdf"
DEFAULT_CELL_CONFIG = URDF_DIR / "cell.toml"
TOOLS = ("suction", "gripper")


@dataclass(frozen=True)
class ArmPlacement:
    config: str  # arm name under urdf/arms/ or a path relative to the cell file
    base_xyz: tuple[float, float, float]
    base_rpy: tuple[float, float, float]
    tool: str


@dataclass(frozen=True)
class Box:
    center_xyz: tuple[float, float, float]
    size_xyz: tuple[float, float, float]


@dataclass(frozen=True)
class Conveyor:
    start_xy: tuple[float, float]
    end_xy: tuple[float, float]
    width: float  # [m]
    top_z: float  # [m]
    speed: float  # [m/s]
    spawn_height: float  # [m]


@dataclass(frozen=True)
class PlaceStation:
    xy: tuple[float, float]
    pedestal_size_xyz: tuple[float, float, float]

    @property
    def top_z(self) -> float:
        return self.pedestal_size_xyz[2]


@dataclass(frozen=True)
class RejectBin:
    xy: tuple[float, float]
    size_xyz: tuple[float, float, float]
    drop_height: float  # [m]


@dataclass(frozen=True)
class SuctionConfig:
    """The suction cup (``[suction]``, optional): see :class:`cell.tool.SuctionSpec`."""

    length: float = 0.03  # [m] lip beyond the arm's tool point
    radius: float = 0.012  # [m]
    attach_distance: float = 0.006  # [m]
    attach_angle_deg: float = 20.0  # [deg]
    max_force: float = 60.0  # [N]


@dataclass(frozen=True)
class CycleConfig:
    """How the cycle runs (``[cycle]``, optional).

    Attributes:
        max_attempts: Hypotheses (placements) tried for one part before it is rejected; a
            last placement that camera 2 found right but turned gets one more, turned back.
        perception: Perception service name (see :func:`cell.services.perception_names`).
        learning: Learning service name (see :func:`cell.services.learning_names`).
        settle_s: Time the part settles after spawning, before the belt starts [s].
        arrival_spacing: Belt travel between two frames of camera 1's arrival series [m].
        max_tracking_error: Tracking error that aborts a motion [rad].
        validation_threshold: Camera 2 similarity at or above which a placement succeeds.
    """

    max_attempts: int = 8
    perception: str = "mln"
    learning: str = "mln"
    settle_s: float = 0.3
    arrival_spacing: float = 0.012
    max_tracking_error: float = 0.15
    validation_threshold: float = 0.72  # urdf/cell.toml gives the measured figures


@dataclass(frozen=True)
class ArrivalView:
    """One more camera that takes camera 1's arrival series with it (``[arrival_views.NAME]``).

    Camera 1 (straight down) sees the top face; these views see the sides (oblique cameras) and
    the underside (a camera below the belt, looking up through a window in the belt at the
    input station).

    Attributes:
        spec: The camera.
        frames: It takes the last ``frames`` frames of the arrival series (the belt marks
            nearest the station, where the part is in its field of view).
        below_belt: The camera looks up from under the belt: the belt and the table are a
            window to it (see :meth:`cell.world.CellWorld.render_view`).
    """

    spec: CameraSpec
    frames: int
    below_belt: bool = False


@dataclass(frozen=True)
class CellConfig:
    file: Path | None
    arm: ArmPlacement
    table: Box
    conveyor: Conveyor
    input_xy: tuple[float, float]
    place: PlaceStation
    reject_bin: RejectBin
    camera1: CameraSpec
    camera1_frames: int
    camera2: CameraSpec
    lighting: Lighting
    timestep: float  # [s]
    suction: SuctionConfig = SuctionConfig()
    cycle: CycleConfig = CycleConfig()
    arrival_views: tuple[ArrivalView, ...] = ()
    # ``[overview]`` (optional): a camera over the table between and around the stations,
    # where a part dropped in transfer lands and neither station camera looks.
    overview: CameraSpec | None = None

    def with_lighting(self, mode: str) -> CellConfig:
        if mode not in LIGHTING_MODES:
            raise CellConfigError(
                "unknown lighting mode", field="lighting.mode", value=mode, choices=LIGHTING_MODES
            )
        return replace(self, lighting=replace(self.lighting, mode=mode))

    def resolve_arm_config(self) -> str | Path:
        """The arm config: a name under ``urdf/arms/`` or a path relative to the cell file."""
        text = self.arm.config
        if text.endswith(".toml") or "/" in text:
            base = self.file.parent if self.file is not None else URDF_DIR
            return (base / text).resolve()
        return text


def _camera(f: Fields, name: str) -> CameraSpec:
    return CameraSpec(
        name=name,
        eye_xyz=f.vector("eye_xyz", 3),
        target_xyz=f.vector("target_xyz", 3),
        up_xyz=f.vector("up_xyz", 3),
        fov_deg=f.number("fov_deg", positive=True),
        width=f.integer("width", minimum=16),
        height=f.integer("height", minimum=16),
        near=f.number("near", positive=True),
        far=f.number("far", positive=True),
    )


CAMERA_KEYS = ("eye_xyz", "target_xyz", "up_xyz", "fov_deg", "width", "height", "near", "far")


def _overview(top: Fields) -> CameraSpec | None:
    """The optional ``[overview]`` camera (``None`` when the section is absent)."""
    if not top.has("overview"):
        return None
    f = top.sub("overview")
    f.unknown_keys(CAMERA_KEYS)
    spec = _camera(f, "overview")
    if not spec.near < spec.far:
        f.fail("far", f"must be > near ({spec.near})", spec.far)
    return spec


VIEW_KEYS = (
    "eye_xyz", "target_xyz", "up_xyz", "fov_deg", "width", "height", "near", "far", "frames",
    "below_belt",
)  # fmt: skip


def _arrival_views(f: Fields, camera1_frames: int) -> tuple[ArrivalView, ...]:
    views = []
    for name in f.table:
        v = f.sub(name)
        v.unknown_keys(VIEW_KEYS)
        frames = v.integer("frames", camera1_frames, minimum=1)
        if frames > camera1_frames:
            v.fail("frames", f"must be <= camera1.frames ({camera1_frames})", frames)
        below = v.raw("below_belt", False)
        if not isinstance(below, bool):
            v.fail("below_belt", "must be true or false", below, choices=(True, False))
        views.append(ArrivalView(_camera(v, name), frames, below))
    return tuple(views)


def load_cell_config(path: str | Path | None = None) -> CellConfig:
    """Load and validate a cell layout file (default ``urdf/cell.toml``)."""
    file = Path(path) if path is not None else DEFAULT_CELL_CONFIG
    top = Fields(load_toml(file, CellConfigError), file, error=CellConfigError)
    sections = (
        "arm",
        "table",
        "conveyor",
        "input_station",
        "place_station",
        "reject_bin",
        "camera1",
        "camera2",
        "lighting",
        "physics",
        "suction",
        "cycle",
        "arrival_views",
        "overview",
    )
    top.unknown_keys(sections)

    a = top.sub("arm")
    arm = ArmPlacement(
        config=a.string("config", "panda"),
        base_xyz=a.vector("base_xyz", 3, (0.0, 0.0, 0.0)),
        base_rpy=a.vector("base_rpy", 3, (0.0, 0.0, 0.0)),
        tool=a.string("tool", "suction", choices=TOOLS),
    )
    t = top.sub("table")
    table = Box(t.vector("center_xyz", 3), t.vector("size_xyz", 3, positive=True))
    c = top.sub("conveyor")
    conveyor = Conveyor(
        start_xy=c.vector("start_xy", 2),
        end_xy=c.vector("end_xy", 2),
        width=c.number("width", positive=True),
        top_z=c.number("top_z", nonnegative=True),
        speed=c.number("speed", positive=True),
        spawn_height=c.number("spawn_height", positive=True),
    )
    place_f = top.sub("place_station")
    place = PlaceStation(
        place_f.vector("xy", 2), place_f.vector("pedestal_size_xyz", 3, positive=True)
    )
    r = top.sub("reject_bin")
    reject = RejectBin(
        r.vector("xy", 2),
        r.vector("size_xyz", 3, positive=True),
        r.number("drop_height", positive=True),
    )
    c1 = top.sub("camera1")
    camera1_frames = c1.integer("frames", 6, minimum=1)
    light = top.sub("lighting")
    diffuse = light.vector("diffuse_range", 2, (0.5, 0.9))
    if not 0.0 <= diffuse[0] <= diffuse[1]:
        light.fail("diffuse_range", "must be [low, high] with 0 <= low <= high", list(diffuse))
    lighting = Lighting(
        mode=light.string("mode", "uncontrolled", choices=LIGHTING_MODES),
        rgb_noise_std=light.number("rgb_noise_std", 4.0, nonnegative=True),
        depth_noise_std=light.number("depth_noise_std", 0.001, nonnegative=True),
        min_elevation_deg=light.number("min_elevation_deg", 35.0, nonnegative=True),
        diffuse_range=diffuse,
    )
    physics = top.sub("physics", required=False)
    su = top.sub("suction", required=False)
    su.unknown_keys(("length", "radius", "attach_distance", "attach_angle_deg", "max_force"))
    d = SuctionConfig()
    suction = SuctionConfig(
        length=su.number("length", d.length, positive=True),
        radius=su.number("radius", d.radius, positive=True),
        attach_distance=su.number("attach_distance", d.attach_distance, positive=True),
        attach_angle_deg=su.number("attach_angle_deg", d.attach_angle_deg, positive=True),
        max_force=su.number("max_force", d.max_force, positive=True),
    )
    if not suction.attach_angle_deg < 90.0:
        su.fail("attach_angle_deg", "must be < 90", suction.attach_angle_deg)
    cy = top.sub("cycle", required=False)
    cy.unknown_keys(tuple(CycleConfig.__dataclass_fields__))
    dc = CycleConfig()
    threshold = cy.number("validation_threshold", dc.validation_threshold, positive=True)
    if not threshold < 1.0:
        cy.fail("validation_threshold", "must be in (0, 1)", threshold)
    cycle = CycleConfig(
        max_attempts=cy.integer("max_attempts", dc.max_attempts, minimum=1),
        perception=cy.string("perception", dc.perception),
        learning=cy.string("learning", dc.learning),
        settle_s=cy.number("settle_s", dc.settle_s, positive=True),
        arrival_spacing=cy.number("arrival_spacing", dc.arrival_spacing, positive=True),
        max_tracking_error=cy.number("max_tracking_error", dc.max_tracking_error, positive=True),
        validation_threshold=threshold,
    )
    return CellConfig(
        file=file.resolve(),
        arm=arm,
        table=table,
        conveyor=conveyor,
        input_xy=top.sub("input_station").vector("xy", 2),
        place=place,
        reject_bin=reject,
        camera1=_camera(c1, "camera1"),
        camera1_frames=camera1_frames,
        camera2=_camera(top.sub("camera2"), "camera2"),
        lighting=lighting,
        timestep=physics.number("timestep", 1.0 / 240.0, positive=True),
        suction=suction,
        cycle=cycle,
        arrival_views=_arrival_views(top.sub("arrival_views", required=False), camera1_frames),
        overview=_overview(top),
    )
