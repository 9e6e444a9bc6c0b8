"""Tests of estimator.objects and estimator.mesh: constructors, keypoints, symmetries, colours."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import trimesh

from estimator.mesh import (
    MAX_HULL_VERTICES,
    bop_symmetries,
    convex_piece,
    distance_to_surface,
    farthest_point_sampling,
    kmeans,
    quantise_vertex_colors,
    rotations_about_axis,
)
from estimator.objects import ObjectModel, default_lmo_dir

LMO = default_lmo_dir()
needs_lmo = pytest.mark.skipif(
    LMO is None,
    reason="LM-O data absent (../shared/data/lmo or $STEREOPOSE_LMO_DIR): real-model tests skipped",
)
LMO_IDS = [1, 5, 6, 8, 9, 10, 11, 12]


def _cube_file(tmp_path, side=100.0, ext="ply", stem="cube"):
    path = tmp_path / f"{stem}.{ext}"
    trimesh.creation.box(extents=(side, side, side)).export(path)
    return path


# ---------------------------------------------------------------------- pure helpers


def test_farthest_point_sampling_on_a_line_picks_ends_then_middle():
    points = np.stack([np.arange(11.0), np.zeros(11), np.zeros(11)], axis=1)
    idx = farthest_point_sampling(points, 3, start_from=np.array([2.0, 0, 0]))
    # farthest from x=2 is x=10; then x=0; then the middle x=5
    assert idx.tolist() == [10, 0, 5]


def test_farthest_point_sampling_rejects_too_many():
    with pytest.raises(ValueError, match="count"):
        farthest_point_sampling(np.zeros((3, 3)), 4)


def test_rotations_about_axis_through_a_point():
    T = rotations_about_axis(np.array([0, 0, 2.0]), 4, point=np.array([1.0, 0, 0]))
    assert T.shape == (4, 4, 4)
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-12)
    # 90 degrees about the vertical line through (1, 0, 0): the origin goes to (1, -1, 0)
    np.testing.assert_allclose(T[1] @ [0, 0, 0, 1.0], [1, -1, 0, 1], atol=1e-12)
    np.testing.assert_allclose(T[1] @ [1, 0, 5, 1.0], [1, 0, 5, 1], atol=1e-12)


def test_kmeans_separates_two_clusters():
    x = np.array([[0, 0, 0]] * 5 + [[1, 1, 1]] * 3, dtype=float)
    labels, centres = kmeans(x, 2, seed=0)
    assert len(set(labels[:5])) == 1 and len(set(labels[5:])) == 1 and labels[0] != labels[5]
    np.testing.assert_allclose(sorted(centres.sum(axis=1)), [0.0, 3.0])


def test_convex_piece_limits_vertex_count():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)  # 2562 vertices
    piece = convex_piece(sphere.vertices)
    assert 4 <= len(piece) <= MAX_HULL_VERTICES
    # an inner approximation within a few mm of the sphere
    r = np.linalg.norm(piece, axis=1)
    assert np.all(r <= 0.05 + 1e-9) and np.all(r > 0.045)
    with pytest.raises(ValueError, match="collision part"):
        convex_piece(np.zeros((2, 3)))


def test_distance_to_surface_of_a_cube_is_closed_form():
    cube = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    points = np.array([[0, 0, 3.0], [0.5, 0.5, 1.0], [2.0, 2.0, 1.0], [0, 0, 0.0]])
    np.testing.assert_allclose(
        distance_to_surface(cube, points), [2.0, 0.0, math.sqrt(2), 1.0], atol=1e-12
    )


def test_bop_symmetries_converts_mm_and_discretises_continuous():
    flip = [-1, 0, 0, 10.0, 0, -1, 0, 20.0, 0, 0, 1, 0, 0, 0, 0, 1]
    sym = bop_symmetries({"symmetries_discrete": [flip]})
    assert sym.shape == (2, 4, 4)
    np.testing.assert_allclose(sym[0], np.eye(4))
    np.testing.assert_allclose(sym[1][:3, 3], [0.010, 0.020, 0.0])
    cont = bop_symmetries({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]})
    assert cont.shape == (36, 4, 4)
    both = bop_symmetries(
        {
            "symmetries_discrete": [flip],
            "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
        }
    )
    assert both.shape == (72, 4, 4)
    np.testing.assert_allclose(both[0], np.eye(4))


# ---------------------------------------------------------------------- from_mesh


def test_from_mesh_keypoints_points_and_centre():
    mesh = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    mesh.apply_translation((0.01, 0.02, 0.03))
    obj = ObjectModel.from_mesh(mesh, name="b", rgba=(1, 0, 0, 1))
    assert obj.points.shape == (1500, 3) and obj.keypoints.shape == (9, 3)
    np.testing.assert_allclose(obj.center, [0.01, 0.02, 0.03], atol=1e-12)
    np.testing.assert_allclose(obj.keypoints[-1], obj.center)
    assert distance_to_surface(obj.mesh, obj.keypoints[:8]).max() < 1e-9
    assert distance_to_surface(obj.mesh, obj.points).max() < 1e-9
    # FPS on a box: the 8 keypoints lie near the 8 corners (one per octant)
    octants = {tuple(np.sign(k - obj.center).astype(int)) for k in obj.keypoints[:8]}
    assert len(octants) == 8
    assert obj.diameter == pytest.approx(math.sqrt(0.1**2 + 0.06**2 + 0.04**2))
    np.testing.assert_allclose(obj.symmetries, np.eye(4)[None])
    assert not obj.is_symmetric
    assert len(obj.visual_parts) == 1
    np.testing.assert_allclose(obj.visual_parts[0].rgba, [1, 0, 0, 1])
    assert obj.points.flags.writeable is False


def test_from_mesh_is_deterministic():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    a = ObjectModel.from_mesh(mesh, name="s")
    b = ObjectModel.from_mesh(mesh, name="s")
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.keypoints, b.keypoints)


def test_from_mesh_symmetries_identity_first_and_checked():
    mesh = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    rz = rotations_about_axis(np.array([0, 0, 1.0]), 2)
    obj = ObjectModel.from_mesh(mesh, name="b", symmetries=rz[::-1])
    assert obj.symmetries.shape == (2, 4, 4) and obj.is_symmetric
    np.testing.assert_allclose(obj.symmetries[0], np.eye(4))
    with pytest.raises(ValueError, match="symmetries"):
        ObjectModel.from_mesh(mesh, name="b", symmetries=np.eye(3)[None])
    with pytest.raises(ValueError, match="symmetries"):
        ObjectModel.from_mesh(mesh, name="b", symmetries=2 * np.eye(4)[None])


def test_from_mesh_rejects_empty_mesh():
    with pytest.raises(ValueError, match="0 faces"):
        ObjectModel.from_mesh(trimesh.Trimesh(), name="empty")


def test_vertex_colours_split_into_parts_covering_all_faces():
    red = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    blue = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    blue.apply_translation((0.06, 0, 0))
    red.visual.vertex_colors = [255, 0, 0, 255]
    blue.visual.vertex_colors = [0, 0, 255, 255]
    mesh = trimesh.util.concatenate([red, blue])
    parts = quantise_vertex_colors(mesh, num_colors=6)
    assert len(parts) == 2
    assert sum(len(p.faces) for p in parts) == len(mesh.faces)
    colours = sorted(tuple(p.rgba) for p in parts)
    np.testing.assert_allclose(colours, [(0, 0, 1, 1), (1, 0, 0, 1)])
    for p in parts:
        assert p.faces.dtype == np.int32 and p.faces.max() < len(p.vertices)
    obj = ObjectModel.from_mesh(mesh, name="two")
    assert len(obj.visual_parts) == 2


# ---------------------------------------------------------------------- from_file


@pytest.mark.parametrize("ext", ["ply", "obj", "stl", "glb"])
def test_from_file_mm_cube_has_diameter_in_metres(tmp_path, ext):
    obj = ObjectModel.from_file(_cube_file(tmp_path, 100.0, ext), units="mm")
    assert obj.diameter == pytest.approx(0.1 * math.sqrt(3), rel=1e-6)
    np.testing.assert_allclose(obj.extents, [0.1, 0.1, 0.1], atol=1e-9)
    assert obj.name == "cube"


def test_from_file_units_cm_and_m(tmp_path):
    path = _cube_file(tmp_path, 10.0)
    assert ObjectModel.from_file(path, units="cm").diameter == pytest.approx(0.1732, abs=1e-4)
    small = _cube_file(tmp_path, 0.1, stem="small")
    assert ObjectModel.from_file(small, units="m").diameter == pytest.approx(0.1732, abs=1e-4)


def test_from_file_warns_on_implausible_size(tmp_path):
    path = _cube_file(tmp_path, 100.0)  # a 100 mm cube read as metres: 173 m
    with pytest.warns(UserWarning, match="did you mean units='mm'"):
        ObjectModel.from_file(path, units="m")
    tiny = _cube_file(
        tmp_path, 0.001, stem="tiny"
    )  # 1 mm read as metres, no unit makes it plausible
    with pytest.warns(UserWarning, match="implausible"):
        ObjectModel.from_file(tiny, units="m")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ObjectModel.from_file(path, units="mm")


def test_from_file_errors(tmp_path):
    missing = tmp_path / "nope.ply"
    with pytest.raises(FileNotFoundError, match="nope.ply"):
        ObjectModel.from_file(missing, units="mm")
    path = _cube_file(tmp_path)
    with pytest.raises(ValueError, match="units"):
        ObjectModel.from_file(path, units="inch")
    empty = tmp_path / "empty.obj"
    empty.write_text("v 0 0 0\nv 1 0 0\n")
    with pytest.raises(ValueError, match="empty.obj"):
        ObjectModel.from_file(empty, units="mm")
    garbage = tmp_path / "garbage.ply"
    garbage.write_text("this is not a ply file\n")
    with pytest.raises(ValueError, match="garbage.ply"):
        ObjectModel.from_file(garbage, units="mm")


# ---------------------------------------------------------------------- from_bop


def _write_bop_cube(root, obj_id=3):
    root.mkdir()
    cube = trimesh.creation.box(extents=(80.0, 60.0, 40.0))
    cube.export(root / f"obj_{obj_id:06d}.ply")
    flip_z = [-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    info = {str(obj_id): {"diameter": 107.7033, "symmetries_discrete": [flip_z]}}
    (root / "models_info.json").write_text(json.dumps(info))
    return root


def test_from_bop_synthetic_folder(tmp_path):
    root = _write_bop_cube(tmp_path / "models")
    obj = ObjectModel.from_bop(root, 3)
    assert obj.obj_id == 3 and obj.name == "obj_000003"
    assert obj.diameter == pytest.approx(0.1077033)
    assert obj.symmetries.shape == (2, 4, 4) and obj.is_symmetric
    np.testing.assert_allclose(obj.extents, [0.08, 0.06, 0.04], atol=1e-9)
    assert ObjectModel.from_bop(root, 3) is obj  # cached
    with pytest.raises(ValueError, match=r"obj_id: 4 not in .*\[3\]"):
        ObjectModel.from_bop(root, 4)
    with pytest.raises(FileNotFoundError, match="models_info.json"):
        ObjectModel.from_bop(tmp_path, 3)


@needs_lmo
def test_from_bop_lmo_all_eight_load():
    with open(LMO / "models" / "models_info.json") as f:
        infos = json.load(f)
    for obj_id in LMO_IDS:
        obj = ObjectModel.from_bop(LMO / "models", obj_id)
        assert obj.diameter == pytest.approx(infos[str(obj_id)]["diameter"] / 1000.0)
        assert 0.06 < obj.diameter < 0.3
        assert obj.is_symmetric == (obj_id in (10, 11))
        assert sum(len(p.faces) for p in obj.visual_parts) == len(obj.mesh.faces)
        assert all(len(c) <= MAX_HULL_VERTICES for c in obj.collision_parts)
        assert obj.keypoints.shape == (9, 3)


@needs_lmo
def test_lmo_ape_parts_have_scanned_colours():
    ape = ObjectModel.from_bop(LMO / "models", 1)
    assert ape.name == "ape"
    colours = np.stack([p.rgba for p in ape.visual_parts])
    assert 2 <= len(colours) <= 8
    assert np.ptp(colours[:, :3], axis=0).max() > 0.05  # not all the same colour
    # the ape is brown-red: red channel above blue on average over faces
    mean_rgb = (colours[:, :3] * [[len(p.faces)] for p in ape.visual_parts]).sum(0)
    assert mean_rgb[0] > mean_rgb[2]
    assert distance_to_surface(ape.mesh, ape.keypoints[:8]).max() < 1e-9


@needs_lmo
@pytest.mark.parametrize("obj_id", [10, 11])
def test_lmo_symmetries_map_the_model_onto_itself(obj_id):
    obj = ObjectModel.from_bop(LMO / "models", obj_id)
    S = obj.symmetries[1]
    points = obj.points[::3]
    d = distance_to_surface(obj.mesh, points @ S[:3, :3].T + S[:3, 3])
    # scanned meshes are only approximately symmetric: a few mm
    assert np.median(d) < 0.01 * obj.diameter and d.max() < 0.08 * obj.diameter
    # a non-symmetry (90 degrees about z) maps it far off
    R = rotations_about_axis(np.array([0, 0, 1.0]), 4, point=obj.center)[1]
    d_bad = distance_to_surface(obj.mesh, points @ R[:3, :3].T + R[:3, 3])
    assert d_bad.max() > 2 * d.max()


def test_face_colours_become_parts():
    mesh = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    colours = np.zeros((12, 4), dtype=np.uint8)
    colours[:, 3] = 255
    colours[:6, 1] = 255  # half the faces green, half black
    mesh.visual.face_colors = colours
    obj = ObjectModel.from_mesh(mesh, name="faces")
    got = sorted((len(p.faces), tuple(p.rgba)) for p in obj.visual_parts)
    assert got == [(6, (0.0, 0.0, 0.0, 1.0)), (6, (0.0, 1.0, 0.0, 1.0))]


def test_default_lmo_dir_reads_env_var(tmp_path, monkeypatch):
    root = tmp_path / "lmo"
    (root / "models").mkdir(parents=True)
    (root / "models" / "models_info.json").write_text("{}")
    monkeypatch.setenv("STEREOPOSE_LMO_DIR", str(root))
    assert default_lmo_dir() == root.resolve()
    monkeypatch.setenv("STEREOPOSE_LMO_DIR", str(tmp_path / "absent"))
    assert default_lmo_dir() != tmp_path / "absent"  # falls back to ../shared or None
