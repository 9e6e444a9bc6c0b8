"""Tests of soft RANSAC, plain SVD and the pose loss."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from estimator.geometry import make_transform, transform_points
from estimator.solver import pose_loss, soft_ransac, svd_pose

F64 = torch.float64


def _model_keypoints(seed: int, dtype=F64) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    kp = (torch.rand(9, 3, generator=g, dtype=dtype) - 0.5) * 0.12  # a ~12 cm object
    kp[-1] = 0.0  # the centre
    return kp


def _pose(seed: int, batch: int = 1, dtype=F64) -> torch.Tensor:
    R = torch.tensor(Rotation.random(batch, random_state=seed).as_matrix(), dtype=dtype)
    t = torch.tensor(
        np.random.default_rng(seed).uniform([-0.1, -0.1, 0.4], [0.1, 0.1, 0.8], size=(batch, 3)),
        dtype=dtype,
    )
    return make_transform(R, t)


def _error(T_est: torch.Tensor, T_gt: torch.Tensor) -> torch.Tensor:
    return pose_loss(T_est, T_gt)  # translation (m) + rotation (Frobenius)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_exact_keypoints_recover_the_pose(dtype):
    obj = _model_keypoints(0, dtype)
    T = _pose(1, batch=4, dtype=dtype)
    kp = transform_points(T, obj.expand(4, 9, 3))
    out = soft_ransac(kp, obj)
    assert out.hypotheses.shape == (4, 84, 4, 4) and out.weights.shape == (4, 84)
    torch.testing.assert_close(out.weights.sum(-1), torch.ones(4, dtype=dtype))
    assert (out.T_ref_obj - T).abs().max().item() < 1e-5
    assert (svd_pose(kp, obj) - T).abs().max().item() < 1e-5
    # every hypothesis is exact, so every keypoint is a (soft) inlier
    assert out.inlier_count.min().item() > 9 * 0.997


def test_soft_ransac_rejects_two_displaced_keypoints():
    for seed in range(5):
        obj = _model_keypoints(seed)
        T = _pose(seed)
        kp = transform_points(T, obj[None])
        g = torch.Generator().manual_seed(100 + seed)
        dirs = torch.nn.functional.normalize(torch.randn(2, 3, generator=g, dtype=F64), dim=-1)
        kp[0, [2, 6]] += 0.10 * dirs  # 2 of 9 keypoints displaced by 10 cm
        err_soft = _error(soft_ransac(kp, obj).T_ref_obj, T).item()
        err_svd = _error(svd_pose(kp, obj), T).item()
        assert err_soft * 5 <= err_svd, (seed, err_soft, err_svd)


def test_collinear_keypoints_give_finite_pose_and_gradients():
    line = torch.linspace(-0.05, 0.05, 9, dtype=F64)[:, None] * torch.tensor([1.0, 2.0, 0.5])
    for kp_ref in (line + torch.tensor([0.0, 0.0, 0.6]), torch.full((9, 3), 0.3, dtype=F64)):
        for obj in (_model_keypoints(3), line):  # collinear prediction, or both collinear
            kp = kp_ref[None].clone().requires_grad_()
            out = soft_ransac(kp, obj)
            assert torch.isfinite(out.T_ref_obj).all()
            (out.T_ref_obj.sum() + out.inlier_count.sum()).backward()
            assert torch.isfinite(kp.grad).all()
            assert abs(torch.linalg.det(out.T_ref_obj[0, :3, :3]).item() - 1.0) < 1e-9


def test_degenerate_triplets_get_zero_weight_and_pose_stays_exact():
    obj = _model_keypoints(4)
    obj[1] = 0.5 * (obj[0] + obj[2])  # keypoints 0, 1, 2 collinear in the model
    T = _pose(4)
    kp = transform_points(T, obj[None]).requires_grad_()
    out = soft_ransac(kp, obj)
    assert out.weights[0, 0].item() == 0.0  # triplet (0, 1, 2) is the first one
    assert (out.weights[0, 1:] > 0).all()
    assert (out.T_ref_obj - T).abs().max().item() < 1e-9
    out.T_ref_obj.sum().backward()
    assert torch.isfinite(kp.grad).all()


def test_soft_ransac_gradcheck_float64():
    obj = _model_keypoints(5)
    T = _pose(5)
    g = torch.Generator().manual_seed(5)
    kp = transform_points(T, obj[None]) + 0.01 * torch.randn(1, 9, 3, generator=g, dtype=F64)
    kp.requires_grad_()

    def f(k):
        out = soft_ransac(k, obj, gamma1=20.0, gamma2=0.05)
        return out.T_ref_obj, out.inlier_count

    assert torch.autograd.gradcheck(f, (kp,))


def test_weights_only_keeps_value_and_changes_gradient():
    obj = _model_keypoints(6)
    g = torch.Generator().manual_seed(6)
    noise = 0.01 * torch.randn(1, 9, 3, generator=g, dtype=F64)
    kp = transform_points(_pose(6), obj[None]) + noise
    full, part = kp.clone().requires_grad_(), kp.clone().requires_grad_()
    a = soft_ransac(full, obj)
    b = soft_ransac(part, obj, weights_only=True)
    torch.testing.assert_close(a.T_ref_obj, b.T_ref_obj)
    a.T_ref_obj[0, :3, 3].sum().backward()
    b.T_ref_obj[0, :3, 3].sum().backward()
    assert not torch.allclose(full.grad, part.grad)


def test_batched_model_keypoints_and_bad_input():
    obj = _model_keypoints(7)
    T = _pose(7, batch=2)
    kp = transform_points(T, obj.expand(2, 9, 3))
    out = soft_ransac(kp, obj.expand(2, 9, 3))
    assert (out.T_ref_obj - T).abs().max().item() < 1e-9
    with pytest.raises(ValueError, match="keypoints_obj"):
        soft_ransac(kp, obj[:8])
    with pytest.raises(ValueError, match="keypoints_ref"):
        svd_pose(kp[:, :2], obj[:2])
    with pytest.raises(ValueError, match="temperature"):
        soft_ransac(kp, obj, temperature=0.0)


def test_pose_loss_hand_values_and_symmetry():
    T_gt = _pose(8, batch=2)
    torch.testing.assert_close(pose_loss(T_gt, T_gt), torch.zeros(2, dtype=F64))
    # translation offset of 3 cm plus a rotation of theta about z, composed in the camera
    theta = 0.3
    Rz = torch.tensor(Rotation.from_rotvec([0, 0, theta]).as_matrix(), dtype=F64)
    dT = make_transform(Rz, torch.zeros(3, dtype=F64))
    T_est = dT @ T_gt
    T_est[:, :3, 3] = T_gt[:, :3, 3] + torch.tensor([0.0, 0.03, 0.0], dtype=F64)
    expected = 0.03 + 2.0 * 2 * math.sqrt(2) * math.sin(theta / 2)
    torch.testing.assert_close(
        pose_loss(T_est, T_gt, alpha=2.0), torch.full((2,), expected, dtype=F64)
    )
    # a 180-degree symmetry about the object's z axis
    S = make_transform(torch.diag(torch.tensor([-1.0, -1.0, 1.0], dtype=F64)), torch.zeros(3))
    syms = torch.stack([torch.eye(4, dtype=F64), S])
    T_flip = T_gt @ S
    assert pose_loss(T_flip, T_gt).min().item() == pytest.approx(2 * math.sqrt(2), abs=1e-9)
    torch.testing.assert_close(pose_loss(T_flip, T_gt, symmetries=syms), torch.zeros(2, dtype=F64))
    with pytest.raises(ValueError, match="symmetries"):
        pose_loss(T_gt, T_gt, symmetries=S)
