"""Property-based tests (hypothesis) of geometry, solver and metrics."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from estimator import geometry, metrics, solver

torch.set_num_threads(1)
SETTINGS = settings(
    max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, width=64)
small = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def rigid(draw, max_t: float = 1.0):
    q = np.array(draw(st.lists(small, min_size=4, max_size=4)))
    if np.linalg.norm(q) < 1e-3:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    t = np.array(draw(st.lists(small, min_size=3, max_size=3))) * max_t
    return geometry.make_transform(Rotation.from_quat(q).as_matrix(), t)


@st.composite
def points(draw, n_min=1, n_max=30, scale=0.2):
    n = draw(st.integers(n_min, n_max))
    return draw(arrays(np.float64, (n, 3), elements=small)) * scale


# ----------------------------------------------------------------------------- geometry


@SETTINGS
@given(rigid(), rigid(), points())
def test_invert_compose_round_trip(T_ab, T_bc, p_c):
    T_ac = T_ab @ T_bc
    np.testing.assert_allclose(geometry.invert_transform(T_ab) @ T_ab, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(
        geometry.invert_transform(T_ac),
        geometry.invert_transform(T_bc) @ geometry.invert_transform(T_ab),
        atol=1e-12,
    )
    back = geometry.transform_points(
        geometry.invert_transform(T_ac), geometry.transform_points(T_ac, p_c)
    )
    np.testing.assert_allclose(back, p_c, atol=1e-12)
    geometry.check_rigid("T_ac", T_ac)


@SETTINGS
@given(
    points(),
    st.floats(10.0, 2000.0),
    st.floats(10.0, 2000.0),
    st.floats(-100.0, 700.0),
    st.floats(-100.0, 500.0),
    st.floats(0.05, 10.0),
)
def test_project_unproject_round_trip(p, fx, fy, cx, cy, z0):
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    p = p + np.array([0.0, 0.0, z0 + 0.25])  # in front of the camera (z >= 0.05)
    uv, z = geometry.project(p, K)
    assert np.all(np.isfinite(uv))
    np.testing.assert_allclose(geometry.unproject(uv, z, K), p, rtol=1e-9, atol=1e-12)


@SETTINGS
@given(arrays(np.float64, (5, 3), elements=finite), arrays(np.float64, (3, 3), elements=finite))
def test_project_finite_on_any_finite_input(p, K):
    uv, z = geometry.project(p, K)
    assert np.all(np.isfinite(uv)) and np.all(np.isfinite(z))


@SETTINGS
@given(arrays(np.float64, (3, 3), elements=finite))
def test_project_to_so3_finite_and_rotation(M):
    R = geometry.project_to_so3(torch.from_numpy(M)).numpy()
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) > 0


@SETTINGS
@given(rigid(), points(n_min=3))
def test_kabsch_recovers_exact_motion(T, p):
    if np.linalg.svd(p - p.mean(0), compute_uv=False)[1] < 1e-3:
        return  # (nearly) collinear: the rotation about the line is not determined
    q = geometry.transform_points(T, p)
    T_est = geometry.kabsch(torch.from_numpy(p), torch.from_numpy(q)).numpy()
    np.testing.assert_allclose(T_est, T, atol=1e-6)


# ----------------------------------------------------------------------------- solver


@SETTINGS
@given(arrays(np.float64, (9, 3), elements=finite), arrays(np.float64, (9, 3), elements=small))
def test_solver_finite_on_any_finite_input(kp_ref, kp_obj):
    out = solver.soft_ransac(torch.from_numpy(kp_ref)[None], torch.from_numpy(kp_obj))
    for x in out:
        assert torch.isfinite(x).all()
    assert torch.isfinite(
        solver.svd_pose(torch.from_numpy(kp_ref)[None], torch.from_numpy(kp_obj))
    ).all()
    geometry.check_rigid("T_ref_obj", out.T_ref_obj, atol=1e-6)


@SETTINGS
@given(rigid(), arrays(np.float64, (9, 3), elements=small))
def test_soft_ransac_equals_svd_on_exact_keypoints(T, kp_obj):
    kp_obj = kp_obj * 0.1  # a ~10-20 cm object
    sv = np.linalg.svd(kp_obj - kp_obj.mean(0), compute_uv=False)
    if sv[1] < 0.02:
        return  # degenerate model (almost collinear): no unique pose
    kp_ref = geometry.transform_points(T, kp_obj)
    ko, kr = torch.from_numpy(kp_obj), torch.from_numpy(kp_ref)[None]
    T_ransac = solver.soft_ransac(kr, ko).T_ref_obj[0].numpy()
    T_svd = solver.svd_pose(kr, ko)[0].numpy()
    np.testing.assert_allclose(T_ransac, T_svd, atol=1e-5)
    np.testing.assert_allclose(T_svd, T, atol=1e-6)


# ----------------------------------------------------------------------------- metrics


@SETTINGS
@given(rigid(), points())
def test_add_of_identical_poses_is_zero(T, p):
    assert metrics.add(T, T, p) == 0.0
    assert metrics.add_s(T, T, p) == 0.0


@SETTINGS
@given(rigid(), rigid(), points())
def test_add_s_at_most_add_and_finite(T_est, T_gt, p):
    a, s = metrics.add(T_est, T_gt, p), metrics.add_s(T_est, T_gt, p)
    assert np.isfinite(a) and np.isfinite(s)
    assert 0.0 <= s <= a + 1e-12


@SETTINGS
@given(rigid(), rigid(), rigid(max_t=5.0), points())
def test_metrics_invariant_to_common_rigid_motion(T_est, T_gt, M, p):
    # the same camera motion applied to both poses: T' = M T
    for fn in (metrics.add, metrics.add_s):
        np.testing.assert_allclose(fn(M @ T_est, M @ T_gt, p), fn(T_est, T_gt, p), atol=1e-9)
    np.testing.assert_allclose(
        metrics.rotation_error_deg(M @ T_est, M @ T_gt),
        metrics.rotation_error_deg(T_est, T_gt),
        atol=1e-5,
    )


@SETTINGS
@given(rigid(), rigid(), arrays(np.float64, (9, 3), elements=finite))
def test_metrics_finite_on_any_finite_input(T_est, T_gt, p):
    assert np.isfinite(metrics.add(T_est, T_gt, p))
    assert np.isfinite(metrics.add_s(T_est, T_gt, p))
    assert np.isfinite(metrics.keypoint_error(p, p + 1.0))
    assert 0.0 <= metrics.rotation_error_deg(T_est, T_gt) <= 180.0
