"""Metrics against a direct transcription of the BOP toolkit formulas and closed-form cases."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from estimator import metrics


def _rigid(rng: np.random.Generator, t_scale: float = 0.5) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    T[:3, 3] = rng.normal(scale=t_scale, size=3)
    return T


# --- direct transcription of bop_toolkit_lib/pose_error.py (brute force, no KD-tree) ---
def _bop_transform_pts_Rt(pts, R, t):
    pts_h = np.hstack((pts, np.ones((pts.shape[0], 1))))
    Rt = np.hstack((R, t.reshape((3, 1))))
    return Rt.dot(pts_h.T).T


def _bop_add(R_est, t_est, R_gt, t_gt, pts):
    pts_est = _bop_transform_pts_Rt(pts, R_est, t_est)
    pts_gt = _bop_transform_pts_Rt(pts, R_gt, t_gt)
    return np.linalg.norm(pts_est - pts_gt, axis=1).mean()


def _bop_adi(R_est, t_est, R_gt, t_gt, pts):
    # pose_error.adi: nearest neighbours *from* the ground-truth vertices *to* the estimated ones
    pts_est = _bop_transform_pts_Rt(pts, R_est, t_est)
    pts_gt = _bop_transform_pts_Rt(pts, R_gt, t_gt)
    d = np.linalg.norm(pts_gt[:, None, :] - pts_est[None, :, :], axis=2)  # (M_gt, M_est)
    return d.min(axis=1).mean()


def test_add_s_direction_hand_computed():
    # gt points x = 0, 1, 3; estimate shifted by 3: x = 3, 4, 6.
    # BOP adi (gt -> nearest estimated): 3, 2, 0 -> 5/3. The reverse direction
    # (estimated -> nearest gt): 0, 1, 3 -> 4/3, which is what a swapped implementation returns.
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]])
    T_est = np.eye(4)
    T_est[0, 3] = 3.0
    assert metrics.add_s(T_est, np.eye(4), pts) == pytest.approx(5.0 / 3.0, rel=1e-12)
    assert metrics.add_s(np.eye(4), T_est, pts) == pytest.approx(4.0 / 3.0, rel=1e-12)
    scorer = metrics.PoseScorer(pts, is_symmetric=True, diameter=3.0)
    assert scorer.add_s(T_est, np.eye(4)) == pytest.approx(5.0 / 3.0, rel=1e-12)
    assert scorer.error(T_est, np.eye(4)) == pytest.approx(5.0 / 3.0, rel=1e-12)


def test_pose_scorer_matches_functions_on_random_poses():
    rng = np.random.default_rng(7)
    pts = rng.normal(scale=0.05, size=(400, 3))
    sym = metrics.PoseScorer(pts, is_symmetric=True, diameter=0.2)
    asym = metrics.PoseScorer(pts, is_symmetric=False, diameter=0.2)
    for _ in range(5):
        T_est, T_gt = _rigid(rng), _rigid(rng)
        assert sym.add_s(T_est, T_gt) == pytest.approx(metrics.add_s(T_est, T_gt, pts), rel=1e-9)
        assert asym.error(T_est, T_gt) == pytest.approx(metrics.add(T_est, T_gt, pts), rel=1e-12)
        args = (T_est[:3, :3], T_est[:3, 3], T_gt[:3, :3], T_gt[:3, 3], pts)
        assert sym.error(T_est, T_gt) == pytest.approx(_bop_adi(*args), rel=1e-9)


def test_eval_points_are_the_mesh_vertices():
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    obj = SimpleNamespace(mesh=mesh, points=np.zeros((5, 3)), is_symmetric=True, diameter=0.1)
    assert np.array_equal(metrics.eval_points(obj), np.unique(np.asarray(mesh.vertices), axis=0))
    seam = SimpleNamespace(
        mesh=SimpleNamespace(vertices=np.array([[0.0, 0, 1], [0, 0, 1], [1, 0, 0]]))
    )
    assert metrics.eval_points(seam).tolist() == [[0.0, 0, 1], [1, 0, 0]]  # a position counts once
    stored = SimpleNamespace(points=np.ones((5, 3)), is_symmetric=False, diameter=0.1)
    assert np.array_equal(metrics.eval_points(stored), np.ones((5, 3)))
    with pytest.raises(ValueError, match="diameter"):
        metrics.PoseScorer(np.zeros((3, 3)), True, diameter=0.0)


def test_against_bop_transcription():
    rng = np.random.default_rng(0)
    for _ in range(10):
        pts = rng.normal(scale=0.05, size=(300, 3))
        T_est, T_gt = _rigid(rng), _rigid(rng)
        args = (T_est[:3, :3], T_est[:3, 3], T_gt[:3, :3], T_gt[:3, 3], pts)
        assert metrics.add(T_est, T_gt, pts) == pytest.approx(_bop_add(*args), rel=1e-12)
        assert metrics.add_s(T_est, T_gt, pts) == pytest.approx(_bop_adi(*args), rel=1e-9)


def test_add_identical_poses_is_zero():
    rng = np.random.default_rng(1)
    T = _rigid(rng)
    pts = rng.normal(size=(50, 3))
    assert metrics.add(T, T, pts) == pytest.approx(0.0, abs=1e-12)
    assert metrics.add_s(T, T, pts) == pytest.approx(0.0, abs=1e-12)


def test_pure_translation_hand_computed():
    rng = np.random.default_rng(2)
    pts = rng.normal(scale=0.1, size=(100, 3))
    T_gt = _rigid(rng)
    d = 0.037
    direction = np.array([2.0, -1.0, 2.0]) / 3.0
    T_est = T_gt.copy()
    T_est[:3, 3] += d * direction
    assert metrics.add(T_est, T_gt, pts) == pytest.approx(d, rel=1e-12)
    assert metrics.translation_error(T_est, T_gt) == pytest.approx(d, rel=1e-12)
    assert metrics.rotation_error_deg(T_est, T_gt) == pytest.approx(0.0, abs=1e-5)


def test_add_s_zero_under_symmetry():
    # a square's 4 corners are invariant under a 90 degree rotation about z
    pts = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]]) * 0.05
    T_gt = np.eye(4)
    T_est = np.eye(4)
    T_est[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    assert metrics.add_s(T_est, T_gt, pts) == pytest.approx(0.0, abs=1e-12)
    # ADD: each corner moves to its neighbour, distance sqrt(2) * 0.05
    assert metrics.add(T_est, T_gt, pts) == pytest.approx(np.sqrt(2) * 0.05, rel=1e-12)
    assert metrics.rotation_error_deg(T_est, T_gt) == pytest.approx(90.0, rel=1e-9)


def test_add_or_add_s_dispatch():
    pts = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]]) * 0.05
    T_est = np.eye(4)
    T_est[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    sym = SimpleNamespace(points=pts, is_symmetric=True)
    asym = SimpleNamespace(points=pts, is_symmetric=False)
    assert metrics.add_or_add_s(T_est, np.eye(4), sym) == pytest.approx(0.0, abs=1e-12)
    assert metrics.add_or_add_s(T_est, np.eye(4), asym) == pytest.approx(np.sqrt(2) * 0.05)


def test_add_success():
    assert metrics.add_success(0.009, 0.1) is True
    assert metrics.add_success(0.011, 0.1) is False
    assert metrics.add_success(0.011, 0.1, k=0.2) is True
    out = metrics.add_success(np.array([0.0, 0.01, 0.02, np.nan]), 0.15)
    np.testing.assert_array_equal(out, [True, True, False, False])
    with pytest.raises(ValueError, match="diameter"):
        metrics.add_success(0.01, 0.0)
    with pytest.raises(ValueError, match="k"):
        metrics.add_success(0.01, 0.1, k=-1)


def test_keypoint_error():
    kp = np.zeros((9, 3))
    kp2 = kp.copy()
    kp2[:, 2] = 0.02
    kp2[0, 2] = 0.11  # one at 0.11, eight at 0.02
    assert metrics.keypoint_error(kp2, kp) == pytest.approx((0.11 + 8 * 0.02) / 9)
    with pytest.raises(ValueError, match="kp_gt"):
        metrics.keypoint_error(kp, kp[:8])


def test_occlusion_bin():
    edges = np.linspace(0, 100, 11)  # 10 bins of invisible percentage
    idx = metrics.occlusion_bin(np.array([1.0, 0.95, 0.9, 0.05, 0.0, 1.2, np.nan]), edges)
    np.testing.assert_array_equal(idx, [0, 0, 1, 9, 9, -1, -1])
    with pytest.raises(ValueError, match="edges"):
        metrics.occlusion_bin(0.5, np.array([0.0, 50.0, 40.0]))


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((np.eye(3), np.eye(4), np.zeros((3, 3))), "T_est"),
        ((np.eye(4), np.full((4, 4), np.nan), np.zeros((3, 3))), "T_gt"),
        ((np.eye(4), np.eye(4), np.zeros((3, 2))), "points"),
        ((np.eye(4), np.eye(4), np.zeros((0, 3))), "points"),
        ((np.eye(4), np.eye(4), np.array([[np.inf, 0, 0]])), "points"),
    ],
)
def test_input_checks(args, name):
    for fn in (metrics.add, metrics.add_s):
        with pytest.raises(ValueError, match=name):
            fn(*args)


def test_rotation_translation_checks():
    with pytest.raises(ValueError, match="R_est"):
        metrics.rotation_error_deg(np.eye(2), np.eye(3))
    with pytest.raises(ValueError, match="t_gt"):
        metrics.translation_error(np.zeros(3), np.zeros(2))


# --- property tests ---
_finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
_points = arrays(np.float64, st.tuples(st.integers(1, 30), st.just(3)), elements=_finite)
_quat = arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(
    lambda q: np.linalg.norm(q) > 1e-3
)
_trans = arrays(np.float64, (3,), elements=_finite)


def _pose(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = t
    return T


@settings(max_examples=60, deadline=None)
@given(pts=_points, q1=_quat, t1=_trans, q2=_quat, t2=_trans)
def test_property_finite_and_add_s_le_add(pts, q1, t1, q2, t2):
    T_est, T_gt = _pose(q1, t1), _pose(q2, t2)
    a = metrics.add(T_est, T_gt, pts)
    s = metrics.add_s(T_est, T_gt, pts)
    assert np.isfinite(a) and np.isfinite(s)
    assert 0.0 <= s <= a + 1e-9


@settings(max_examples=60, deadline=None)
@given(pts=_points, q1=_quat, t1=_trans, q2=_quat, t2=_trans, q3=_quat, t3=_trans)
def test_property_invariance_to_common_motion(pts, q1, t1, q2, t2, q3, t3):
    T_est, T_gt, M = _pose(q1, t1), _pose(q2, t2), _pose(q3, t3)
    scale = 1.0 + np.abs(pts).max() + np.abs(t1).max() + np.abs(t2).max() + np.abs(t3).max()
    for fn in (metrics.add, metrics.add_s):
        before = fn(T_est, T_gt, pts)
        after = fn(M @ T_est, M @ T_gt, pts)
        assert after == pytest.approx(before, abs=1e-9 * scale)


def test_eval_points_match_the_written_bop_model(tmp_path):
    # the toolkit scores on the .ply's vertices: ours must be the same set for a model we write
    import trimesh

    from estimator import bop
    from estimator.objects import ObjectModel

    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    seams = trimesh.Trimesh(
        box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(12, 3), process=False
    )
    obj = ObjectModel.from_mesh(seams, name="box")  # 36 vertices, 8 positions
    bop.write_models(tmp_path / "models", [obj], obj_ids=[3])
    ply = trimesh.load(tmp_path / "models" / "obj_000003.ply", process=False)
    raw = np.asarray(ply.vertices) / 1000.0  # what the toolkit's load_ply reads
    assert len(raw) == 8
    np.testing.assert_allclose(metrics.eval_points(obj), np.unique(raw, axis=0), atol=1e-9)


def test_depth_lateral_error_splits_the_translation_error_along_the_optical_axis():
    T_gt = np.eye(4)
    T_gt[:3, 3] = [0.1, -0.05, 0.8]
    T_est = T_gt.copy()
    T_est[:3, 3] += [0.03, -0.04, -0.12]
    dz, dxy = metrics.depth_lateral_error(T_est, T_gt)
    assert dz == pytest.approx(0.12) and dxy == pytest.approx(0.05)
    assert np.hypot(dz, dxy) == pytest.approx(metrics.translation_error(T_est, T_gt))
    with pytest.raises(ValueError, match="t_est"):
        metrics.depth_lateral_error(np.full(3, np.nan), T_gt)
