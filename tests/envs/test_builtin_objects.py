"""Tests of the built-in procedural objects (envs.objects)."""

from __future__ import annotations

import numpy as np
import pytest

from envs.objects import builtin_object, builtin_object_names
from estimator.mesh import MAX_HULL_VERTICES, distance_to_surface, rotations_about_axis

NAMES = builtin_object_names()


def test_names_sorted_and_enough():
    assert NAMES == sorted(NAMES)
    assert len(NAMES) >= 8
    assert {"mug", "drill", "l_bracket", "can", "box"} <= set(NAMES)


def test_unknown_name_lists_valid_names():
    with pytest.raises(ValueError, match=r"teapot.*'mug'"):
        builtin_object("teapot")


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_rebuild(name):
    a = builtin_object.__wrapped__(name)  # bypass the cache: two independent builds
    b = builtin_object.__wrapped__(name)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.keypoints, b.keypoints)
    assert builtin_object(name) is builtin_object(name)


@pytest.mark.parametrize("name", NAMES)
def test_geometry_contract(name):
    obj = builtin_object(name)
    assert obj.name == name and obj.obj_id == 0
    assert 0.06 <= obj.diameter <= 0.25, obj.diameter
    # origin at the bbox centre, which is the last keypoint
    np.testing.assert_allclose(obj.mesh.bounds.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(obj.keypoints[-1], 0.0, atol=1e-12)
    assert obj.keypoints.shape == (9, 3)
    assert distance_to_surface(obj.mesh, obj.keypoints[:8]).max() < 1e-9
    # keypoints spread over the object: pairwise distances not tiny
    kp = obj.keypoints[:8]
    pair = np.linalg.norm(kp[:, None] - kp[None], axis=-1)[np.triu_indices(8, 1)]
    assert pair.min() > 0.1 * obj.diameter
    np.testing.assert_allclose(obj.symmetries[0], np.eye(4))
    assert obj.is_symmetric == (len(obj.symmetries) > 1)


@pytest.mark.parametrize("name", NAMES)
def test_visual_and_collision_parts(name):
    obj = builtin_object(name)
    assert sum(len(p.faces) for p in obj.visual_parts) == len(obj.mesh.faces)
    for p in obj.visual_parts:
        assert p.vertices.shape[1] == 3 and p.faces.dtype == np.int32
        assert p.faces.max() < len(p.vertices)
        assert p.rgba.shape == (4,) and 0 <= p.rgba.min() and p.rgba.max() <= 1
    assert obj.collision_parts
    lo, hi = obj.mesh.bounds
    for c in obj.collision_parts:
        assert 4 <= len(c) <= MAX_HULL_VERTICES
        assert np.all(c >= lo - 1e-9) and np.all(c <= hi + 1e-9)


@pytest.mark.parametrize("name", [n for n in NAMES if builtin_object(n).is_symmetric])
def test_symmetries_map_the_surface_onto_itself(name):
    obj = builtin_object(name)
    points = obj.points[::15]  # 100 points x every symmetry (exact distances are costly)
    S = obj.symmetries[1:]
    moved = np.einsum("sij,nj->sni", S[:, :3, :3], points) + S[:, None, :3, 3]
    assert distance_to_surface(obj.mesh, moved.reshape(-1, 3)).max() < 1e-6


def test_library_is_neither_all_convex_nor_all_symmetric():
    objs = [builtin_object(n) for n in NAMES]
    assert sum(not o.mesh.is_convex for o in objs) >= 5
    assert sum(not o.is_symmetric for o in objs) >= 3
    assert sum(o.is_symmetric for o in objs) >= 3


def test_mug_is_not_rotationally_symmetric():
    mug = builtin_object("mug")
    assert not mug.is_symmetric
    R = rotations_about_axis(np.array([0, 0, 1.0]), 4)[1]  # 90 degrees about z
    d = distance_to_surface(mug.mesh, mug.points @ R[:3, :3].T)
    assert d.max() > 0.01  # the handle moves off the surface


def test_multi_coloured_objects():
    mug = builtin_object("mug")
    colours = {tuple(p.rgba) for p in mug.visual_parts}
    assert len(colours) >= 2
    assert len({tuple(p.rgba) for p in builtin_object("drill").visual_parts}) >= 2


def test_mesh_carries_part_colours_through_a_bop_round_trip(tmp_path):
    import json

    from estimator.objects import ObjectModel

    mug = builtin_object("mug")
    mesh_mm = mug.mesh.copy()
    mesh_mm.apply_scale(1000.0)
    mesh_mm.export(tmp_path / "obj_000001.ply")
    info = {"1": {"diameter": mug.diameter * 1000.0}}
    (tmp_path / "models_info.json").write_text(json.dumps(info))
    back = ObjectModel.from_bop(tmp_path, 1)
    np.testing.assert_allclose(back.mesh.bounds, mug.mesh.bounds, atol=1e-6)
    assert back.diameter == pytest.approx(mug.diameter)
    want = {tuple(np.round(p.rgba[:3], 2)) for p in mug.visual_parts}
    got = {tuple(np.round(p.rgba[:3], 2)) for p in back.visual_parts}
    assert got == want  # red body and white handle, as quantised vertex colours
