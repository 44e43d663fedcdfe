"""The workpiece library: files load, parts rest where meta.json says, regeneration is exact,
targets are unique, inertia matches the closed forms, and bad input fails clearly."""

from __future__ import annotations

import filecmp
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from cell._pybullet import p
from cell.cli import main as cli_main
from cell.exceptions import PartError
from cell.parts import (
    PART_IDS,
    face_down_from_orientation,
    face_tilt_deg,
    face_up_from_orientation,
    face_yaw,
    load_part_meta,
    orientation_with_face_down,
    orientation_with_face_up,
    part_ids,
    parts_dir,
    spawn_part,
    yaw_error_deg,
)
from cell.parts.box import BoxShape
from cell.parts.catalog import PartSpec, build_catalog
from cell.parts.generator import generate_parts
from cell.parts.prism import PrismShape
from cell.parts.sheet import write_contact_sheet
from cell.parts.stage import PartStage
from cell.parts.textures import FaceDesign, face_symmetry_deg
from cell.parts.uniqueness import TARGET_MARGIN, face_histograms, histogram_distance
from cell.parts.writer import FILES

METAS = {part_id: load_part_meta(part_id) for part_id in PART_IDS}


@pytest.fixture(scope="module")
def stage():
    with PartStage() as s:
        yield s


# --- physics --------------------------------------------------------------------------------


def test_every_part_rests_on_each_stable_face():
    """Drop each part from 5 cm with each listed stable face down; it must stay on that face."""
    client = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(1.0 / 240.0, physicsClientId=client)
        half = [0.3, 0.3, 0.025]
        table = p.createMultiBody(
            0.0,
            p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client),
            -1,
            [0.0, 0.0, -0.025],
            physicsClientId=client,
        )
        p.changeDynamics(table, -1, lateralFriction=0.8, physicsClientId=client)
        checked = 0
        for part_id, meta in METAS.items():
            assert meta.stable_faces, part_id
            for face in meta.stable_faces:
                yaw = 0.4 + 0.3 * face
                quat = orientation_with_face_down(meta, face, yaw)
                z = 0.05 + meta.faces[face].distance_m
                body = spawn_part(client, part_id, (0.0, 0.0, z), quat)
                for _ in range(360):  # 1.5 s
                    p.stepSimulation(physicsClientId=client)
                pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
                lin, ang = p.getBaseVelocity(body, physicsClientId=client)
                p.removeBody(body, physicsClientId=client)
                assert face_down_from_orientation(meta, orn) == face, (part_id, face)
                assert face_tilt_deg(meta, orn, face, up=False) < 2.0, (part_id, face)
                assert abs(pos[2] - meta.faces[face].distance_m) < 2e-3, (part_id, face, pos)
                assert np.linalg.norm(lin) < 0.01 and np.linalg.norm(ang) < 0.1, (part_id, face)
                checked += 1
        assert checked >= 100
    finally:
        p.disconnect(client)


def test_spawned_part_has_generated_mass_inertia_and_friction():
    client = p.connect(p.DIRECT)
    try:
        for part_id in ("WP1.1", "WP3.3", "WP3.4"):
            meta = METAS[part_id]
            body = spawn_part(client, part_id, (0, 0, 0.1), (0, 0, 0, 1))
            info = p.getDynamicsInfo(body, -1, physicsClientId=client)
            assert info[0] == pytest.approx(meta.mass_kg, rel=1e-6)
            np.testing.assert_allclose(info[2], np.diag(meta.inertia_kg_m2), rtol=1e-4)
            assert info[1] == pytest.approx(0.8)
            visual = p.getVisualShapeData(body, physicsClientId=client)
            assert visual and visual[0][4].decode().endswith("part.obj")
    finally:
        p.disconnect(client)


# --- determinism ----------------------------------------------------------------------------


def test_regeneration_is_byte_identical(tmp_path):
    written = generate_parts(tmp_path, seed=0)
    assert [f.name for f in written] == list(PART_IDS)
    committed = sorted(p.name for p in parts_dir().iterdir() if p.is_dir())
    assert committed == sorted(PART_IDS)
    assert (tmp_path / "README.md").read_bytes() == (parts_dir() / "README.md").read_bytes()
    for part_id in PART_IDS:
        new, old = tmp_path / part_id, parts_dir() / part_id
        assert sorted(f.name for f in new.iterdir()) == sorted(FILES)
        assert sorted(f.name for f in old.iterdir()) == sorted(FILES), part_id
        match, mismatch, errors = filecmp.cmpfiles(new, old, FILES, shallow=False)
        # A mismatch after editing urdf/cell.toml (camera 2, pedestal, table) or the generator
        # means the committed parts are stale: run `cell parts generate` and commit urdf/parts.
        assert mismatch == [] and errors == [], (part_id, mismatch, errors)


def test_other_seed_changes_designs_but_not_shapes():
    a, b = build_catalog(0), build_catalog(1)
    assert [s.shape.describe() for s in a] == [s.shape.describe() for s in b]
    assert [s.designs for s in a] != [s.designs for s in b]
    assert [s.designs for s in a] == [s.designs for s in build_catalog(0)]


# --- appearance -----------------------------------------------------------------------------


def test_target_face_is_unique_by_colour_histogram(stage):
    for part_id, meta in METAS.items():
        hists = face_histograms(stage, meta)
        target = hists[meta.target_face]
        for face, hist in enumerate(hists):
            if face != meta.target_face:
                distance = histogram_distance(target, hist)
                assert distance >= TARGET_MARGIN, (part_id, face, distance)


def test_target_png_shows_the_target_face_centred(stage):
    import cv2

    for part_id, meta in METAS.items():
        image = cv2.imread(str(meta.target_image_path))
        assert image is not None and image.shape == (160, 160, 3), part_id
        frame = stage.render_face(meta, meta.target_face, 0.0)
        np.testing.assert_array_equal(image[:, :, ::-1], frame.rgb)
        mask = stage.top_face_mask(meta, meta.target_face, frame)
        v, u = np.nonzero(mask)
        # A 3 cm face spans at least ~35 px at camera 2's distance; the face sits mid-image.
        assert mask.sum() > 35 * 35 * 0.4, part_id
        assert abs(u.mean() - 79.5) < 3 and abs(v.mean() - 79.5) < 3, part_id


def test_symmetry_detection_on_known_faces():
    plain = FaceDesign("plain", ((200, 40, 40),))
    band = FaceDesign("band", ((200, 40, 40), (40, 40, 200)), frac=0.3)
    stripes2 = FaceDesign("stripes", ((200, 40, 40), (40, 40, 200), (200, 40, 40)), count=3)
    cube, brick = BoxShape((0.04, 0.04, 0.04)), BoxShape((0.03, 0.04, 0.05))
    hexagon, triangle = PrismShape(6, 0.03, 0.04), PrismShape(3, 0.025, 0.04)
    assert face_symmetry_deg(cube.faces()[0], plain) == 90
    assert face_symmetry_deg(brick.faces()[0], plain) == 180
    assert face_symmetry_deg(cube.faces()[0], band) == 360
    assert face_symmetry_deg(brick.faces()[0], stripes2) == 180
    assert face_symmetry_deg(hexagon.faces()[0], plain) == 60
    assert face_symmetry_deg(triangle.faces()[0], plain) == 120
    assert face_symmetry_deg(triangle.faces()[0], band) == 360
    dots = FaceDesign("dots", ((200, 40, 40), (40, 40, 200)), count=2)
    odd_dot = FaceDesign("dots", ((200, 40, 40), (40, 40, 200), (40, 200, 40)), count=2, where=1)
    assert face_symmetry_deg(cube.faces()[0], dots) == 90
    assert face_symmetry_deg(cube.faces()[0], odd_dot) == 360
    # WP2's subtle tones (about 25 levels apart) still break the symmetry.
    subtle = FaceDesign("band", ((150, 175, 200), (170, 150, 190)), frac=0.3, where=3)
    assert face_symmetry_deg(brick.faces()[0], subtle) == 360


def test_targets_have_no_rotational_symmetry():
    for part_id, meta in METAS.items():
        assert meta.target.symmetry_deg == 360, part_id


def test_class_rules():
    specs = {s.part_id: s for s in build_catalog(0)}
    for part_id, meta in METAS.items():
        spec = specs[part_id]
        if meta.part_class == "WP1":
            # "About 3-4 cm": the triangular prism is 4.2 cm wide so the 2.4 cm cup fits its cap.
            assert all(0.03 - 1e-9 <= d <= 0.042 + 1e-9 for d in meta.size_m), part_id
            for design in spec.designs:
                colours = set(design.colors) | {c for o in design.overlay for c in o.colors}
                assert len(colours) <= 2 and design.kind in ("plain", "band", "corner", "split")
        if meta.part_class == "WP3":
            assert all(len(d.colors) >= 3 and d.kind != "plain" for d in spec.designs), part_id
    wp2 = np.array([METAS[i].size_m for i in part_ids("WP2")])
    assert np.ptp(wp2, axis=0).max() <= 0.0025  # all WP2 boxes within 2.5 mm of each other
    kinds = [m.shape_kind for m in METAS.values()]
    assert kinds.count("prism") >= 2 and kinds.count("box") > len(kinds) / 2
    assert sum(m.elongated and m.shape_kind == "box" for m in METAS.values()) >= 2
    # SPEC.md: some elongated boxes have fewer stable faces (their tall 3 cm ends).
    short = [i for i, m in METAS.items() if len(m.stable_faces) < len(m.faces)]
    assert short and all(METAS[i].elongated for i in short)
    for i in short:
        meta = METAS[i]
        for face in set(range(len(meta.faces))) - set(meta.stable_faces):
            assert meta.faces[face].tip_angle_deg < 25.0 and face not in meta.up_faces
    assert len(part_ids("WP1")) == 7 and len(part_ids("WP2")) == 6 and len(part_ids("WP3")) == 7


def test_parts_fit_suction_cup_and_gripper():
    for part_id, meta in METAS.items():
        assert meta.mass_kg < 0.5, part_id
        assert max(meta.size_m) <= 0.08 + 1e-9, part_id
        assert min(meta.size_m) <= 0.07, part_id  # the Panda hand opens 8 cm
        for face in meta.faces:
            assert min(face_extent(face)) >= 0.03 - 1e-9, (part_id, face.name)
        assert 600.0 <= meta.density_kg_m3 <= 1200.0


def face_extent(face) -> tuple[float, float]:
    """Extent of a face polygon along its two texture axes [m]."""
    poly = np.asarray(face.polygon_m)
    up = np.asarray(face.up_axis)
    right = np.cross(up, np.asarray(face.normal))
    return float(np.ptp(poly @ right)), float(np.ptp(poly @ up))


# --- geometry and mass ----------------------------------------------------------------------


def _urdf_inertia(meta) -> tuple[float, np.ndarray]:
    link = ET.parse(meta.urdf_path).getroot().find("link")
    inertial = link.find("inertial")
    mass = float(inertial.find("mass").get("value"))
    a = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
    I = np.array(
        [
            [a["ixx"], a["ixy"], a["ixz"]],
            [a["ixy"], a["iyy"], a["iyz"]],
            [a["ixz"], a["iyz"], a["izz"]],
        ]
    )
    com = [float(v) for v in inertial.find("origin").get("xyz").split()]
    np.testing.assert_allclose(com, 0.0, atol=1e-9)
    return mass, I


def test_inertia_is_positive_definite_and_matches_closed_form():
    for part_id, meta in METAS.items():
        mass, I = _urdf_inertia(meta)
        assert np.all(np.linalg.eigvalsh(I) > 0), part_id
        shape = meta.shape
        if shape["kind"] == "box":
            x, y, z = shape["size_m"]
            volume = x * y * z
            expected = mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])
        else:
            n, R, L = shape["sides"], shape["circumradius_m"], shape["length_m"]
            volume = 0.5 * n * R * R * math.sin(2 * math.pi / n) * L
            # Regular N-gon: polar moment per unit mass R^2 (1 + 2 cos^2(pi/N)) / 6.
            j = R * R * (1 + 2 * math.cos(math.pi / n) ** 2) / 6.0
            expected = np.diag([mass * (j / 2 + L * L / 12), mass * (j / 2 + L * L / 12), mass * j])
        assert mass == pytest.approx(meta.density_kg_m3 * volume, rel=1e-5), part_id
        np.testing.assert_allclose(I, expected, rtol=1e-5, atol=1e-12, err_msg=part_id)


def test_face_meta_is_consistent_geometry():
    for part_id, meta in METAS.items():
        for face in meta.faces:
            n, up = face.normal_array, face.up_array
            assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-6)
            assert abs(n @ up) < 1e-6
            poly = np.asarray(face.polygon_m)
            np.testing.assert_allclose(poly @ n, face.distance_m, atol=2e-6, err_msg=part_id)
            # Counter-clockwise seen from outside.
            assert np.cross(poly[1] - poly[0], poly[2] - poly[0]) @ n > 0
        assert meta.target_face in meta.up_faces
        assert set(meta.up_faces) <= set(range(len(meta.faces)))
        assert meta.target_face == int(np.argmax(meta.normals() @ meta.target.normal_array))


def test_triangular_prism_sides_are_never_up():
    for part_id in ("WP1.5", "WP3.4"):
        meta = METAS[part_id]
        assert meta.shape["sides"] == 3
        assert set(meta.up_faces) == {0, 1}
        assert all(meta.opposite_face(i) is None for i in range(2, 5))


# --- pose helpers ---------------------------------------------------------------------------


def test_face_up_and_down_orientations_round_trip():
    for meta in METAS.values():
        for face in meta.faces:
            for yaw in (0.0, 1.0, -2.5):
                q = orientation_with_face_up(meta, face.index, yaw)
                assert face_up_from_orientation(meta, q) == face.index
                assert face_tilt_deg(meta, q, face.index) < 1e-6
                assert face_yaw(meta, q, face.index) == pytest.approx(yaw, abs=1e-9)
                q = orientation_with_face_down(meta, face.index, yaw)
                assert face_down_from_orientation(meta, q) == face.index
                assert face_yaw(meta, q, face.index) == pytest.approx(yaw, abs=1e-9)


def test_yaw_error_respects_face_symmetry():
    meta = METAS["WP1.1"]  # face 0 is a plain square (90 deg), face 4 the asymmetric target
    assert meta.faces[0].symmetry_deg == 90
    assert yaw_error_deg(meta, 0, math.radians(95), 0.0) == pytest.approx(5.0)
    assert yaw_error_deg(meta, 4, math.radians(95), 0.0) == pytest.approx(95.0)
    assert yaw_error_deg(meta, 4, math.radians(350), 0.0) == pytest.approx(10.0)


# --- errors ---------------------------------------------------------------------------------


def test_unknown_part_id_lists_valid_ids():
    with pytest.raises(PartError, match=r"unknown part id.*'WP9\.9'.*WP1\.1.*WP3\.7"):
        load_part_meta("WP9.9")
    client = p.connect(p.DIRECT)
    try:
        with pytest.raises(PartError, match="valid choices"):
            spawn_part(client, "nope", (0, 0, 0), (0, 0, 0, 1))
    finally:
        p.disconnect(client)
    with pytest.raises(PartError, match="unknown part id"):
        generate_parts("/tmp/never-created-by-this-test", ids=["WP1.1", "WP4.1"])
    assert not Path("/tmp/never-created-by-this-test").exists()
    with pytest.raises(PartError, match="face index out of range"):
        orientation_with_face_up(METAS["WP1.1"], 6, 0.0)
    with pytest.raises(PartError, match="unknown part class"):
        part_ids("WP4")


def test_bad_output_folder_is_a_clear_error(tmp_path):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    with pytest.raises(PartError, match="existing file"):
        generate_parts(a_file, ids=["WP1.1"])
    with pytest.raises(PartError, match="cannot create output folder"):
        generate_parts(a_file / "sub", ids=["WP1.1"])
    with pytest.raises(PartError, match="cannot create output folder"):
        generate_parts("/proc/cell-parts-out", ids=["WP1.1"])  # unwritable even for root
    with pytest.raises(PartError, match="seed"):
        generate_parts(tmp_path / "ok", seed=-1, ids=["WP1.1"])


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into read-only folders")
def test_read_only_output_folder_is_a_clear_error(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(PartError, match="not writable"):
            generate_parts(folder, ids=["WP1.1"])
    finally:
        folder.chmod(0o700)


def test_cli_reports_bad_input_in_one_line(tmp_path, capsys):
    assert cli_main(["parts", "generate", "--ids", "WP0.0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "WP0.0" in err and "WP1.1" in err
    assert cli_main(["parts", "sheet", "--out", str(tmp_path / "sheet.jpg")]) == 2
    assert ".png" in capsys.readouterr().err


def test_missing_meta_file_is_a_clear_error(tmp_path):
    with pytest.raises(PartError, match="not found.*cell parts generate"):
        load_part_meta("WP1.1", folder=tmp_path)
    (tmp_path / "WP1.1").mkdir()
    (tmp_path / "WP1.1" / "meta.json").write_text("{not json")
    with pytest.raises(PartError, match="cannot read"):
        load_part_meta("WP1.1", folder=tmp_path)


def test_constructors_validate_arguments():
    with pytest.raises(PartError, match="positive"):
        BoxShape((0.03, -0.01, 0.03))
    with pytest.raises(PartError, match="sides"):
        PrismShape(2, 0.03, 0.04)
    with pytest.raises(PartError, match="positive"):
        PrismShape(6, 0.0, 0.04)
    with pytest.raises(PartError, match="unknown face design kind.*valid choices"):
        FaceDesign("swirl", ((1, 2, 3),))
    with pytest.raises(PartError, match="RGB"):
        FaceDesign("plain", ((300, 0, 0),))
    with pytest.raises(PartError, match="needs 2 colours"):
        FaceDesign("band", ((10, 20, 30),))
    plain = FaceDesign("plain", ((10, 20, 30),))
    with pytest.raises(PartError, match="needs 6 face designs"):
        PartSpec("WPX", "WP1", BoxShape((0.03, 0.03, 0.03)), 900.0, (plain,) * 5, 0)
    with pytest.raises(PartError, match="target face out of range"):
        PartSpec("WPX", "WP1", BoxShape((0.03, 0.03, 0.03)), 900.0, (plain,) * 6, 6)


# --- contact sheet --------------------------------------------------------------------------


def test_contact_sheet_has_a_row_per_part_and_a_column_per_face(tmp_path):
    import cv2

    out = write_contact_sheet(tmp_path / "sheet.png", ["WP1.1", "WP3.3"])
    image = cv2.imread(str(out))
    # 2 rows of 134 px under an 18 px header; 8 columns (the hexagonal prism) of 120 px + labels.
    assert image.shape == (18 + 2 * 134, 64 + 8 * 120, 3)
    # The target cell of WP1.1 (face 4) carries the magenta frame.
    x0, y0 = 64 + 4 * 120, 18
    assert tuple(image[y0 + 2, x0 + 60]) == (255, 0, 255)
    assert tuple(image[y0 + 2, 64 + 60]) != (255, 0, 255)


def test_rendered_target_matches_its_painted_texture_the_right_way_up(stage):
    """UVs, texture orientation and the yaw convention agree: every pixel of the rendered target
    face (yaw 0) has the colour painted at its point of the face canvas, and not the colour of
    the canvas turned by a half turn."""
    import cv2

    from cell.parts.textures import face_canvas
    from kinematics.rotations import quat_xyzw_to_matrix

    specs = {s.part_id: s for s in build_catalog(0)}
    for part_id, meta in METAS.items():
        spec = specs[part_id]
        face = spec.shape.faces()[meta.target_face]
        canvas, _ = face_canvas(face, spec.designs[meta.target_face])
        frame = stage.render_face(meta, meta.target_face, 0.0)
        top = stage.top_face_mask(meta, meta.target_face, frame).astype(np.uint8)
        # Off the face's rim, where the height band also catches a hexagon's slanted neighbours.
        v, u = np.nonzero(cv2.erode(top, np.ones((5, 5), np.uint8)))
        z = frame.depth_m[v, u].astype(float)
        K, T = frame.K, frame.T_world_camera
        xyz_camera = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], 1)
        xyz_world = xyz_camera @ T[:3, :3].T + T[:3, 3]
        position, quat = stage.pose_face_up(meta, meta.target_face, 0.0)
        xyz_part = (xyz_world - np.asarray(position)) @ quat_xyzw_to_matrix(quat)
        st = np.array([face.uv(point) for point in xyz_part])
        seen = frame.rgb[v, u].astype(float).ravel()
        upright = float(np.corrcoef(seen, _sample(canvas, st[:, 0], st[:, 1]))[0, 1])
        turned = float(np.corrcoef(seen, _sample(canvas, 1 - st[:, 0], 1 - st[:, 1]))[0, 1])
        assert upright > 0.9 and upright > turned + 0.1, (part_id, upright, turned)


def _sample(canvas: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Canvas colours at canvas coordinates (s right, t down, in [0, 1]), flattened."""
    h, w = canvas.shape[:2]
    cols = np.clip((s * w).astype(int), 0, w - 1)
    rows = np.clip((t * h).astype(int), 0, h - 1)
    return canvas[rows, cols].astype(float).ravel()
