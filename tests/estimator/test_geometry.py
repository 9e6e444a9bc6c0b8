"""Tests of the torch geometry: transforms, projection, Kabsch, SO(3) projection, triplets."""

import itertools
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from estimator.geometry import (
    invert_transform,
    kabsch,
    make_transform,
    project,
    project_to_so3,
    transform_points,
    triplet_indices,
    unproject,
)


def _random_T(n: int, seed: int, dtype=torch.float64) -> torch.Tensor:
    R = torch.tensor(Rotation.random(n, random_state=seed).as_matrix(), dtype=dtype)
    t = torch.tensor(np.random.default_rng(seed).normal(size=(n, 3)), dtype=dtype)
    return make_transform(R, t)


def test_project_unproject_round_trip():
    K = torch.tensor([[500.0, 0.0, 319.5], [0.0, 480.0, 239.5], [0.0, 0.0, 1.0]]).expand(2, 3, 3)
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(2, 50, 3, generator=g) - 0.5
    pts[..., 2] += 1.0  # in front of the camera
    uv, z = project(pts, K)
    back = unproject(uv, z, K)
    torch.testing.assert_close(back, pts, atol=1e-6, rtol=0)
    # closed form: the principal point is the image of the optical axis
    uv0, _ = project(torch.tensor([[0.0, 0.0, 2.0]]), K[0])
    torch.testing.assert_close(uv0, torch.tensor([[319.5, 239.5]]))


def test_invert_and_compose():
    T_ab, T_bc = _random_T(4, 1), _random_T(4, 2)
    eye = torch.eye(4, dtype=torch.float64).expand(4, 4, 4)
    torch.testing.assert_close(T_ab @ invert_transform(T_ab), eye)
    p_c = torch.randn(4, 7, 3, dtype=torch.float64)
    torch.testing.assert_close(
        transform_points(T_ab @ T_bc, p_c), transform_points(T_ab, transform_points(T_bc, p_c))
    )


def test_kabsch_recovers_exact_pose_batched():
    T = _random_T(5, 3)
    src = torch.randn(5, 9, 3, dtype=torch.float64) * 0.1
    T_est = kabsch(src, transform_points(T, src))
    torch.testing.assert_close(T_est, T, atol=1e-10, rtol=0)


def test_kabsch_matches_scipy_align_vectors_weighted():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(12, 3))
    R_true = Rotation.random(random_state=4).as_matrix()
    dst = src @ R_true.T + np.array([0.3, -0.1, 0.7]) + 0.05 * rng.normal(size=(12, 3))
    w = rng.uniform(0.1, 2.0, size=12)
    T = kabsch(torch.tensor(src), torch.tensor(dst), torch.tensor(w)).numpy()
    wn = w / w.sum()
    c_src, c_dst = wn @ src, wn @ dst
    # scipy: R such that (dst - c_dst) ~ R (src - c_src) in the weighted least-squares sense
    R_ref, _ = Rotation.align_vectors(dst - c_dst, src - c_src, weights=w)
    np.testing.assert_allclose(T[:3, :3], R_ref.as_matrix(), atol=1e-10)
    np.testing.assert_allclose(T[:3, 3], c_dst - R_ref.as_matrix() @ c_src, atol=1e-10)
    assert not np.allclose(T[:3, :3], R_true, atol=1e-6)  # noise really changed the answer


def test_project_to_so3_fixed_point_and_reflection():
    R = _random_T(6, 5)[:, :3, :3]
    torch.testing.assert_close(project_to_so3(R), R, atol=1e-12, rtol=0)
    torch.testing.assert_close(project_to_so3(3.0 * R), R, atol=1e-12, rtol=0)
    # a reflection maps to a proper rotation (det +1), here diag(1, 1, -1) -> a rotation
    out = project_to_so3(torch.diag(torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)))
    assert torch.linalg.det(out).item() == pytest.approx(1.0)
    torch.testing.assert_close(out, torch.eye(3, dtype=torch.float64), atol=1e-12, rtol=0)


def test_kabsch_gradcheck_float64():
    g = torch.Generator().manual_seed(6)
    src = torch.randn(2, 6, 3, generator=g, dtype=torch.float64).requires_grad_()
    dst = torch.randn(2, 6, 3, generator=g, dtype=torch.float64).requires_grad_()
    w = (torch.rand(2, 6, generator=g, dtype=torch.float64) + 0.5).requires_grad_()
    assert torch.autograd.gradcheck(kabsch, (src, dst, w))
    M = torch.randn(3, 3, 3, generator=g, dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(project_to_so3, (M,))


def test_kabsch_gradient_finite_for_equilateral_triplet():
    # Equal singular values (1.5, 1.5, 0): the generic SVD backward divides by
    # s_i^2 - s_j^2 = 0 here; the rotation is still unique and its gradient must be correct.
    a = [2 * math.pi * k / 3 for k in range(3)]
    tri = torch.tensor([[math.cos(x), math.sin(x), 0.0] for x in a], dtype=torch.float64)
    src, dst = tri.clone().requires_grad_(), (tri @ _random_T(1, 7)[0, :3, :3].T).requires_grad_()
    assert torch.autograd.gradcheck(kabsch, (src, dst))


def test_triplet_indices_order_and_errors():
    idx = triplet_indices(9)
    assert idx.shape == (84, 3) and idx.dtype == torch.long
    assert idx.tolist() == [list(c) for c in itertools.combinations(range(9), 3)]
    with pytest.raises(ValueError, match="n"):
        triplet_indices(2)


def test_kabsch_rejects_bad_shapes():
    with pytest.raises(ValueError, match="points_src"):
        kabsch(torch.zeros(2, 3), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="weights"):
        kabsch(torch.zeros(4, 3), torch.zeros(4, 3), torch.ones(5))
