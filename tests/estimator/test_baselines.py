import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from estimator.baselines import (
    late_fusion,
    monocular_pnp,
    triangulate_keypoints,
    vote_keypoints_2d,
)
from estimator.features import vertex_field_target
from estimator.geometry import make_transform, project, transform_points

K = np.array([[300.0, 0.0, 79.5], [0.0, 300.0, 59.5], [0.0, 0.0, 1.0]])
H, W = 120, 160


def _keypoints_obj():
    rng = np.random.default_rng(3)
    kp = rng.uniform(-0.05, 0.05, (8, 3))
    return np.vstack([kp, np.zeros((1, 3))])  # (9, 3) metres


def _pose(seed=0, z=0.6):
    rng = np.random.default_rng(seed)
    R = Rotation.from_rotvec(rng.normal(size=3) * 0.7).as_matrix()
    return make_transform(R, np.array([0.02, -0.01, z]))


def _field(kp_uv, mask):
    """Exact PVNet field toward kp_uv (N, 2) and logits of ``mask`` (H, W)."""
    field = vertex_field_target(torch.tensor(kp_uv, dtype=torch.float32)[None], H, W)[0]
    seg = torch.where(torch.as_tensor(mask), 5.0, -5.0)[None]  # (1, H, W)
    return seg, field


def test_vote_recovers_known_keypoints_from_exact_field():
    mask = np.zeros((H, W), bool)
    mask[30:90, 40:120] = True
    kp_uv = np.array([[37.3, 22.7], [80.6, 61.2], [150.1, 100.9], [60.0, 60.0]])
    seg, field = _field(kp_uv, mask)
    res = vote_keypoints_2d(seg, field, num_hypotheses=64)
    assert res.found
    assert res.keypoints.shape == (4, 2)
    np.testing.assert_array_less(np.linalg.norm(res.keypoints - kp_uv, axis=1), 0.5)
    assert np.all(res.confidence > 0.9)


def test_vote_resists_corrupted_pixels():
    mask = np.zeros((H, W), bool)
    mask[30:90, 40:120] = True
    kp_uv = np.array([[70.2, 44.9]])
    seg, field = _field(kp_uv, mask)
    rng = torch.Generator().manual_seed(0)
    noise = torch.rand(field.shape, generator=rng) < 0.3  # 30 % of the vectors random
    field = torch.where(noise, torch.randn(field.shape, generator=rng), field)
    res = vote_keypoints_2d(seg, field, num_hypotheses=128)
    assert np.linalg.norm(res.keypoints[0] - kp_uv[0]) < 0.5


def test_vote_fails_on_empty_mask():
    mask = np.zeros((H, W), bool)
    mask[0, :3] = True  # 3 pixels < MIN_MASK_PIXELS
    seg, field = _field(np.array([[10.0, 10.0]]), mask)
    res = vote_keypoints_2d(seg, field)
    assert not res.found
    assert np.all(np.isfinite(res.keypoints)) and np.all(res.confidence == 0)


def test_vote_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="vertex_field"):
        vote_keypoints_2d(torch.zeros(1, H, W), torch.zeros(3, H, W))
    with pytest.raises(ValueError, match="seg_logits"):
        vote_keypoints_2d(torch.zeros(1, H, W + 1), torch.zeros(2, H, W))


def test_pnp_recovers_known_pose():
    kp_obj = _keypoints_obj()
    T = _pose(1)
    uv, _ = project(transform_points(T, kp_obj), K)
    res = monocular_pnp(uv, kp_obj, K)
    assert res.found
    np.testing.assert_allclose(res.T_cam_obj, T, atol=1e-6)


def test_pnp_fails_cleanly():
    kp_obj = _keypoints_obj()
    res = monocular_pnp(np.full((9, 2), np.nan), kp_obj, K)
    assert not res.found and np.all(np.isfinite(res.T_cam_obj))
    with pytest.raises(ValueError, match="kp2d"):
        monocular_pnp(np.zeros((3, 2)), kp_obj[:3], K)
    with pytest.raises(ValueError, match="keypoints_obj"):
        monocular_pnp(np.zeros((9, 2)), kp_obj[:5], K)


@pytest.mark.parametrize("solver", ["svd", "soft_ransac"])
def test_late_fusion_recovers_pose_from_two_known_cameras(solver):
    kp_obj = _keypoints_obj()
    T_ref_obj = _pose(2)
    R_q = Rotation.from_rotvec([0.0, -0.3, 0.05]).as_matrix()
    T_query_ref = make_transform(R_q, np.array([0.15, 0.01, 0.03]))
    kp_ref = transform_points(T_ref_obj, kp_obj)
    uv_ref, _ = project(kp_ref, K)
    uv_q, _ = project(transform_points(T_query_ref, kp_ref), K)
    res = late_fusion(uv_ref, uv_q, K, T_query_ref, kp_obj, solver=solver)
    assert res.found
    np.testing.assert_allclose(res.keypoints_ref, kp_ref, atol=1e-6)
    np.testing.assert_allclose(res.T_ref_obj, T_ref_obj, atol=1e-5)


def test_late_fusion_fails_on_points_behind_camera_and_bad_solver():
    kp_obj = _keypoints_obj()
    # Query camera = reference camera rotated by pi about y: nothing is in front of both.
    T_query_ref = make_transform(Rotation.from_rotvec([0, np.pi, 0]).as_matrix(), np.zeros(3))
    uv = np.tile([[80.0, 60.0]], (9, 1)) + np.arange(9)[:, None]
    res = late_fusion(uv, uv[::-1], K, T_query_ref, kp_obj)
    assert not res.found and np.all(np.isfinite(res.T_ref_obj))
    with pytest.raises(ValueError, match="solver"):
        late_fusion(uv, uv, K, np.eye(4), kp_obj, solver="ransac")
    with pytest.raises(ValueError, match="T_query_ref"):
        triangulate_keypoints(uv, uv, K, np.ones((4, 4)))


def _tiny_views():
    from tests.estimator.tiny_bop import make_views, tiny_object

    obj = tiny_object()
    return obj, make_views(obj, 2, seed=0)


@pytest.mark.parametrize("kind", ["pvnet-monocular", "late-fusion"])
def test_baselines_implement_the_protocol(kind):
    from estimator.baselines import LateFusionBaseline, MonocularBaseline
    from estimator.model import EstimatorConfig, TwoViewEstimator
    from estimator.types import Estimate, Pair, PoseEstimator

    obj, (ref_view, query_view) = _tiny_views()
    est = TwoViewEstimator(EstimatorConfig.preset("tiny"), obj).eval()
    with torch.no_grad():  # an untrained net localises nothing: force a whole-image mask
        est.feature_net.seg_head.weight.zero_()
        est.feature_net.seg_head.bias.fill_(10.0)
    b = (
        MonocularBaseline(est, 16)
        if kind == "pvnet-monocular"
        else LateFusionBaseline(est, "svd", 16)
    )
    assert isinstance(b, PoseEstimator) and b.kind == kind
    assert b.image_size == est.image_size and b.prior_depth == est.prior_depth
    pair = Pair.from_views(ref_view, query_view, obj.obj_id)
    ref = b.encode_reference(ref_view)
    assert ref.center_ref.shape == (3,) and ref.features is not None
    out = b.estimate(ref, query_view, pair.T_query_ref)
    assert isinstance(out, Estimate) and np.all(np.isfinite(out.T_ref_obj))
    if not out.found:  # untrained: the placeholder sits at the initial centre
        np.testing.assert_allclose(out.keypoints_ref[-1], ref.center_ref, atol=1e-9)
    c = np.array([0.01, -0.02, 0.5])
    again = b.estimate(ref, query_view, pair.T_query_ref, center=c)
    if not again.found:
        np.testing.assert_allclose(again.keypoints_ref[-1], c, atol=1e-9)
    with pytest.raises(ValueError, match="center"):
        b.estimate(ref, query_view, pair.T_query_ref, center=np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ValueError, match="T_query_ref"):
        b.estimate(ref, query_view, np.ones((4, 4)))
    import dataclasses

    K_big = ref_view.K * [[10], [10], [1]]  # intrinsics of a 10x larger image
    bad = ref._replace(view=dataclasses.replace(ref_view, K=K_big))
    with pytest.raises(ValueError, match="ref.view.K: principal point"):
        b.estimate(bad, dataclasses.replace(query_view, K=K_big), pair.T_query_ref)


def test_late_fusion_checks_the_query_view():
    import dataclasses

    from estimator.baselines import LateFusionBaseline
    from estimator.model import EstimatorConfig, TwoViewEstimator
    from estimator.types import Pair

    obj, (ref_view, query_view) = _tiny_views()
    b = LateFusionBaseline(TwoViewEstimator(EstimatorConfig.preset("tiny"), obj).eval(), "svd", 8)
    T = Pair.from_views(ref_view, query_view).T_query_ref
    ref = b.encode_reference(ref_view)
    with pytest.raises(ValueError, match="query.K"):
        b.estimate(ref, dataclasses.replace(query_view, K=query_view.K * [[2], [2], [1]]), T)
    with pytest.raises(ValueError, match="query.rgb"):
        b.estimate(ref, dataclasses.replace(query_view, rgb=query_view.rgb[:-2]), T)
    with pytest.raises(ValueError, match="query.rgb"):
        b.estimate(ref, dataclasses.replace(query_view, rgb=query_view.rgb.astype(float)), T)
    with pytest.raises(ValueError, match="solver"):
        LateFusionBaseline(b.estimator, "ransac")
    with pytest.raises(ValueError, match="num_hypotheses"):
        LateFusionBaseline(b.estimator, "svd", 0)


def test_pvnet_validation_poses_use_the_maps_own_intrinsics():
    """Training validation of a PVNet votes in the network's maps, which may be coarser than
    the crop: exact half-resolution maps must give the true pose (they once went through the
    crop's intrinsics unscaled, so every validation scored 0 %)."""
    from types import SimpleNamespace

    from estimator.geometry import scale_intrinsics
    from estimator.model import EstimatorConfig, TwoViewEstimator
    from estimator.training.validation import _pvnet_poses
    from tests.estimator.tiny_bop import tiny_object

    cfg = EstimatorConfig.preset("tiny", objective="pvnet")
    model = TwoViewEstimator(cfg, tiny_object())
    w, h = cfg.image_width, cfg.image_height
    K_img = np.array([[1.6 * w, 0.0, (w - 1) / 2], [0.0, 1.6 * w, (h - 1) / 2], [0.0, 0.0, 1.0]])
    hf, wf = h // 2, w // 2
    K_map = scale_intrinsics(K_img, wf / w, hf / h)
    kp_obj = model.keypoints_obj.double().numpy()
    T = _pose(1, z=0.35)
    uv, _ = project(transform_points(T, kp_obj), K_map)
    mask = np.zeros((hf, wf), bool)
    mask[hf // 4 : 3 * hf // 4, wf // 4 : 3 * wf // 4] = True
    field = vertex_field_target(torch.tensor(uv, dtype=torch.float32)[None], hf, wf)[0]
    seg = torch.where(torch.as_tensor(mask), 5.0, -5.0)[None]
    out = SimpleNamespace(
        K=torch.as_tensor(K_img)[None], ref=SimpleNamespace(seg_logits=seg[None],
                                                          vertex_field=field[None]),
    )  # fmt: skip
    np.testing.assert_allclose(model.field_intrinsics(K_img, (wf, hf)), K_map, atol=1e-9)
    T_est = _pvnet_poses(model, out)[0]
    assert np.linalg.norm(T_est[:3, 3] - T[:3, 3]) < 2e-3, (T_est[:3, 3], T[:3, 3])
