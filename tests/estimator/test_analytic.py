"""The analytic SURROGATE error model: its formulas, baseline dependence and failure modes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from envs.camera import intrinsics_from_fovy, look_at
from envs.objects import builtin_object
from estimator import metrics
from estimator.analytic import AnalyticConfig, AnalyticStereoEstimator, center_from_mask
from estimator.geometry import invert_transform, make_transform, transform_points, unproject
from estimator.types import PoseEstimator, View

K = intrinsics_from_fovy(45.0, 160, 120)
TARGET = np.array([0.0, 0.0, 0.6])


@pytest.fixture(scope="module")
def mug():
    return builtin_object("mug")


def _pose(i: int) -> np.ndarray:
    return make_transform(Rotation.random(random_state=i).as_matrix(), TARGET)


def _query(baseline: float, direction=(1.0, 0.0, 0.0)) -> np.ndarray:
    """T_query_ref of a camera displaced by ``baseline`` along ``direction``, fixating TARGET."""
    eye = baseline * np.asarray(direction, float)
    return invert_transform(look_at(eye, TARGET, up=(0.0, -1.0, 0.0)))


def _errors(est, baseline, n=60, visib=(1.0, 1.0), seed=0, direction=(1.0, 0.0, 0.0)):
    rng = np.random.default_rng(seed)
    T_q = _query(baseline, direction)
    out = []
    for i in range(n):
        T_gt = _pose(i)
        e = est.predict_analytic(T_gt, T_q, visib[0], visib[1], rng)
        out.append(metrics.add(e.T_ref_obj, T_gt, est.object_model.points))
    return np.array(out)


def test_center_from_mask_closed_form():
    mask = np.zeros((120, 160), bool)
    mask[10:21, 30:41] = True  # centroid (u, v) = (35, 15)
    c = center_from_mask(mask, K, 0.5)
    expected = unproject(np.array([[35.0, 15.0]]), np.array([0.5]), K)[0]
    np.testing.assert_allclose(c, expected, atol=1e-12)
    assert c[2] == pytest.approx(0.5)
    assert center_from_mask(np.zeros((120, 160), bool), K, 0.5) is None
    with pytest.raises(ValueError, match="mask"):
        center_from_mask(np.zeros(5, bool), K, 0.5)


def test_spread_follows_the_stereo_formula(mug):
    """sigma_z = z^2 s / (f b_perp) and sigma_lat = s z / f, s = sigma_px (1 + (theta/theta0)^2)."""
    cfg = AnalyticConfig(outlier_rate=0.0, max_depth_sigma_m=10.0)
    est = AnalyticStereoEstimator(mug, K, cfg)
    T_gt, T_q = _pose(3), _query(0.1)
    e = est.predict_analytic(T_gt, T_q, 1.0, 1.0, np.random.default_rng(0))
    kp = transform_points(T_gt, mug.keypoints)
    c_q = invert_transform(T_q)[:3, 3]
    f = K[0, 0]
    for i, X in enumerate(kp):
        ray = X / np.linalg.norm(X)
        ray_q = (X - c_q) / np.linalg.norm(X - c_q)
        theta = np.degrees(np.arccos(ray @ ray_q))
        s = cfg.sigma_px * (1 + (theta / cfg.convergence_deg) ** 2)
        b = np.linalg.norm(np.cross(c_q, ray))
        z = X[2]
        sz, sl = z**2 * s / (f * b), s * z / f
        assert e.keypoint_spread[i] == pytest.approx(np.sqrt(sz**2 + 2 * sl**2), rel=1e-9)


def test_empirical_depth_noise_matches_sigma_z(mug):
    cfg = AnalyticConfig(outlier_rate=0.0, convergence_deg=1e6, max_depth_sigma_m=10.0)
    est = AnalyticStereoEstimator(mug, K, cfg)
    T_gt, T_q = _pose(1), _query(0.05)
    kp = transform_points(T_gt, mug.keypoints)
    ray = kp / np.linalg.norm(kp, axis=1, keepdims=True)
    rng = np.random.default_rng(1)
    along = np.array(
        [
            ((est.predict_analytic(T_gt, T_q, 1.0, 1.0, rng).keypoints_ref - kp) * ray).sum(1)
            for _ in range(600)
        ]
    )  # (600, N)
    c_q = invert_transform(T_q)[:3, 3]
    b = np.linalg.norm(np.cross(c_q, ray), axis=1)
    sigma_z = kp[:, 2] ** 2 * cfg.sigma_px / (K[0, 0] * b)
    np.testing.assert_allclose(along.std(0), sigma_z, rtol=0.1)


def test_accuracy_depends_on_the_baseline(mug):
    est = AnalyticStereoEstimator(mug, K)
    tiny = np.median(_errors(est, 0.005))
    good = np.median(_errors(est, 0.15))
    wide = np.median(_errors(est, 0.5))
    assert tiny > 3 * good  # no depth from a tiny baseline
    assert wide > 1.5 * good  # grazing convergence angles
    assert np.mean(_errors(est, 0.15) < 0.1 * mug.diameter) > 0.6


def test_forward_motion_gives_no_depth(mug):
    """Moving along the viewing ray has no perpendicular baseline: floored, large depth noise."""
    est = AnalyticStereoEstimator(mug, K)
    sideways = np.median(_errors(est, 0.15))
    forward = np.median(_errors(est, 0.15, direction=(0.0, 0.0, 1.0)))
    assert forward > 3 * sideways


def test_occlusion_dropout_hurts(mug):
    est = AnalyticStereoEstimator(mug, K)
    seen = np.mean(_errors(est, 0.15) < 0.1 * mug.diameter)
    occluded = np.mean(_errors(est, 0.15, visib=(0.4, 0.4)) < 0.1 * mug.diameter)
    assert occluded < seen - 0.3


def test_out_of_frame_query_gives_outliers(mug):
    est = AnalyticStereoEstimator(mug, K)
    T_gt = _pose(0)
    T_away = invert_transform(look_at([0.1, 0.0, 0.0], [0.1, 0.0, -1.0], up=(0.0, -1.0, 0.0)))
    rng = np.random.default_rng(0)
    e_away = est.predict_analytic(T_gt, T_away, 1.0, 1.0, rng)
    e_ok = est.predict_analytic(T_gt, _query(0.15), 1.0, 1.0, rng)
    assert np.all(e_away.keypoint_spread >= est.config.outlier_sigma * mug.diameter)
    assert e_away.confidence < e_ok.confidence


def test_unseen_reference_is_not_found(mug):
    est = AnalyticStereoEstimator(mug, K)
    center = np.array([0.01, 0.02, 0.55])
    e = est.predict_analytic(
        _pose(0), _query(0.1), 0.0, 1.0, np.random.default_rng(0), center=center
    )
    assert not e.found and e.confidence == 0.0
    np.testing.assert_allclose(e.T_ref_obj[:3, 3], center)


def _views(T_gt, T_q, visib=(0.9, 0.8)):
    """Reference and query Views carrying the ground truth the surrogate reads."""
    img = np.zeros((120, 160, 3), np.uint8)
    mask = np.zeros((120, 160), bool)
    mask[50:70, 70:90] = True
    ref = View(img, K, np.eye(4), mask_visib=mask, T_cam_obj=T_gt, visib_fract=visib[0])
    query = View(img, K, T_q, mask_visib=mask, T_cam_obj=T_q @ T_gt, visib_fract=visib[1])
    return ref, query


def test_estimate_matches_predict_analytic_and_is_deterministic(mug):
    est = AnalyticStereoEstimator(mug, K)
    assert isinstance(est, PoseEstimator) and est.kind == "analytic-surrogate"
    T_gt, T_q = _pose(5), _query(0.12)
    ref_view, query = _views(T_gt, T_q)
    ref = est.encode_reference(ref_view)
    assert ref.features is None
    np.testing.assert_allclose(ref.center_ref, center_from_mask(ref_view.mask_visib, K, 0.6))
    a = est.estimate(ref, query, T_q, rng=np.random.default_rng(7))
    b = est.predict_analytic(
        T_gt, T_q, 0.9, 0.8, np.random.default_rng(7), K=K, center=ref.center_ref
    )
    np.testing.assert_array_equal(a.T_ref_obj, b.T_ref_obj)
    np.testing.assert_array_equal(a.keypoints_ref, b.keypoints_ref)
    assert a.confidence == b.confidence and a.found
    assert 0.0 <= a.confidence <= 1.0


def test_bad_input(mug):
    est = AnalyticStereoEstimator(mug, K)
    ref_view, query = _views(_pose(0), _query(0.1))
    ref = est.encode_reference(ref_view)
    with pytest.raises(ValueError, match="rng"):
        est.estimate(ref, query, _query(0.1))
    with pytest.raises(ValueError, match="ref.view.T_cam_obj"):
        no_truth = View(ref_view.rgb, K, np.eye(4), mask_visib=ref_view.mask_visib)
        est.estimate(
            est.encode_reference(no_truth), query, _query(0.1), rng=np.random.default_rng()
        )
    with pytest.raises(ValueError, match="mask_visib"):
        est.encode_reference(View(ref_view.rgb, K, np.eye(4)))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="visib_query"):
        est.predict_analytic(_pose(0), _query(0.1), 1.0, 1.5, rng)
    bad = _query(0.1).copy()
    bad[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="T_query_ref"):
        est.predict_analytic(_pose(0), bad, 1.0, 1.0, rng)
    with pytest.raises(ValueError, match="sigma_px"):
        AnalyticConfig(sigma_px=-1.0)
    with pytest.raises(ValueError, match="outlier_rate"):
        AnalyticConfig(outlier_rate=2.0)
    with pytest.raises(ValueError, match="prior_depth"):
        AnalyticStereoEstimator(mug, K, prior_depth=0.0)
