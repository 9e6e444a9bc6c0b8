"""The paper's baselines, sharing the two-view estimator's feature network.

* Monocular (PVNet): 2D keypoints from the predicted vector field by RANSAC voting inside the
  predicted mask (:func:`vote_keypoints_2d`), then ``cv2.solvePnP`` (EPnP, then iterative
  refinement) against the object's 3D keypoints (:func:`monocular_pnp`).
* Late fusion: the same 2D keypoints in both views, triangulated with ``cv2.triangulatePoints``
  and the two projection matrices ``P_ref = K [I | 0]``, ``P_query = K [R | t]``
  (``T_query_ref``), then the same solver as ours, plain SVD or soft RANSAC
  (:func:`late_fusion`).

:class:`MonocularBaseline` and :class:`LateFusionBaseline` wrap a :class:`TwoViewEstimator`
(its feature net: segmentation + vector-field heads) with the same ``predict`` signature as the
estimator, so the evaluation calls every method the same way. A failure (empty mask, PnP or
triangulation failing) gives ``Estimate(found=False)`` with a finite placeholder pose, never NaN.

Conventions: pixels (u, v) with the origin at the top-left pixel centre; OpenCV camera frame;
metres; ``T_a_b`` maps points in frame b to frame a.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, NamedTuple

import cv2
import numpy as np
import torch

from estimator.geometry import (
    check_intrinsics,
    check_rigid,
    make_transform,
    scale_intrinsics,
    transform_points,
)
from estimator.solver import GAMMA1, GAMMA2, soft_ransac, svd_pose
from estimator.types import Estimate

if TYPE_CHECKING:
    from estimator.features import ViewFeatures
    from estimator.model import TwoViewEstimator

__all__ = [
    "LateFusionBaseline",
    "LateFusionResult",
    "MonocularBaseline",
    "PnPResult",
    "VoteResult",
    "late_fusion",
    "monocular_pnp",
    "triangulate_keypoints",
    "vote_keypoints_2d",
]

MIN_MASK_PIXELS = 10
"""Fewest predicted-mask pixels for which voting is attempted (fewer: ``found=False``)."""


class VoteResult(NamedTuple):
    """2D keypoints voted from a vector field.

    Attributes:
        keypoints: (N, 2) float64 keypoints, pixels of the vector field's resolution.
        confidence: (N,) float64 inlier fraction of each keypoint's best hypothesis, in [0, 1].
        found: False when the mask had fewer than ``min_pixels`` pixels (keypoints are zeros).
    """

    keypoints: np.ndarray
    confidence: np.ndarray
    found: bool


class PnPResult(NamedTuple):
    """A monocular pose.

    Attributes:
        T_cam_obj: (4, 4) float64 object pose in the camera; identity when not found.
        found: False when PnP failed or gave a non-finite pose or one behind the camera.
    """

    T_cam_obj: np.ndarray
    found: bool


class LateFusionResult(NamedTuple):
    """A pose from triangulated 2D keypoints.

    Attributes:
        T_ref_obj: (4, 4) float64 object pose in the reference camera; identity when not found.
        keypoints_ref: (N, 3) float64 triangulated keypoints, reference camera frame, metres
            (zeros when triangulation failed).
        found: False when triangulation or the solver failed.
    """

    T_ref_obj: np.ndarray
    keypoints_ref: np.ndarray
    found: bool


def _mask_from_logits(seg_logits: torch.Tensor) -> torch.Tensor:
    """(H, W) bool mask from (H, W), (1, H, W) or (2, H, W) logits."""
    if seg_logits.ndim == 2:
        return seg_logits > 0
    if seg_logits.ndim == 3 and seg_logits.shape[0] == 1:
        return seg_logits[0] > 0
    if seg_logits.ndim == 3 and seg_logits.shape[0] == 2:
        return seg_logits.argmax(0) == 1
    raise ValueError(
        f"seg_logits: expected (H, W), (1, H, W) or (2, H, W), got {tuple(seg_logits.shape)}"
    )


def vote_keypoints_2d(
    seg_logits: torch.Tensor | np.ndarray,
    vertex_field: torch.Tensor | np.ndarray,
    num_hypotheses: int = 128,
    inlier_cos: float = 0.99,
    max_score_pixels: int = 4096,
    min_pixels: int = MIN_MASK_PIXELS,
    seed: int = 0,
) -> VoteResult:
    """PVNet RANSAC voting of 2D keypoints inside the predicted mask.

    For every keypoint: ``num_hypotheses`` random pairs of mask pixels are drawn and their
    direction lines intersected; each hypothesis is scored by the number of mask pixels whose
    unit vector points at it (``cos > inlier_cos``); the best one is refined by the
    least-squares intersection of its inliers' lines (each weighted by its cosine). Vectorised
    over keypoints and hypotheses (torch).

    Args:
        seg_logits: (1, H, W), (2, H, W) or (H, W) segmentation logits of one image (a leading
            batch dimension of 1 is accepted); foreground is ``logit > 0`` (or argmax = 1).
        vertex_field: (2N, H, W) vector field, channels (2i, 2i+1) the (x, y) direction from
            each pixel toward keypoint i (need not be normalised).
        num_hypotheses: hypotheses per keypoint.
        inlier_cos: cosine above which a pixel's vector votes for a hypothesis.
        max_score_pixels: at most this many (random) mask pixels score the hypotheses; all mask
            pixels are used for the final inliers and refinement.
        min_pixels: fewest mask pixels to vote at all.
        seed: seed of the pixel-pair sampling (deterministic results).

    Returns:
        VoteResult with (N, 2) keypoints in pixels of the field's resolution, (N,) confidence.
    """
    seg = torch.as_tensor(seg_logits).detach().float().cpu()
    field = torch.as_tensor(vertex_field).detach().float().cpu()
    if seg.ndim == 4 and seg.shape[0] == 1:
        seg = seg[0]
    if field.ndim == 4 and field.shape[0] == 1:
        field = field[0]
    if field.ndim != 3 or field.shape[0] % 2 != 0 or field.shape[0] == 0:
        raise ValueError(f"vertex_field: expected (2N, H, W), got {tuple(field.shape)}")
    mask = _mask_from_logits(seg)
    if tuple(mask.shape) != tuple(field.shape[1:]):
        raise ValueError(
            f"seg_logits: expected spatial size {tuple(field.shape[1:])} (as vertex_field), "
            f"got {tuple(mask.shape)}"
        )
    if num_hypotheses < 1:
        raise ValueError(f"num_hypotheses: expected >= 1, got {num_hypotheses}")
    N = field.shape[0] // 2
    vs, us = torch.nonzero(mask, as_tuple=True)
    M = int(us.numel())
    if M < max(min_pixels, 2):
        return VoteResult(np.zeros((N, 2)), np.zeros(N), False)
    pix = torch.stack([us, vs], -1).float()  # (M, 2) pixels (u, v)
    d = field.reshape(N, 2, *mask.shape)[:, :, vs, us].permute(0, 2, 1)  # (N, M, 2)
    norm = d.norm(dim=-1, keepdim=True)  # (N, M, 1)
    valid = norm[..., 0] > 1e-6  # (N, M)
    d = d / norm.clamp_min(1e-6)  # (N, M, 2) unit directions

    gen = torch.Generator().manual_seed(int(seed))
    H = int(num_hypotheses)
    ij = torch.randint(0, M, (N, H, 2), generator=gen)  # (N, H, 2) pixel-pair indices
    p1, p2 = pix[ij[..., 0]], pix[ij[..., 1]]  # (N, H, 2)
    n_idx = torch.arange(N)[:, None]
    d1, d2 = d[n_idx, ij[..., 0]], d[n_idx, ij[..., 1]]  # (N, H, 2)
    # p1 + s d1 = p2 + t d2  ->  [d1, -d2] [s, t]^T = p2 - p1; Cramer's rule for s.
    det = d1[..., 0] * (-d2[..., 1]) - d1[..., 1] * (-d2[..., 0])  # (N, H)
    rhs = p2 - p1  # (N, H, 2)
    s = (rhs[..., 0] * (-d2[..., 1]) - rhs[..., 1] * (-d2[..., 0])) / torch.where(
        det.abs() < 1e-6, torch.ones_like(det), det
    )  # (N, H)
    hyp = p1 + s[..., None] * d1  # (N, H, 2)
    hyp_ok = (det.abs() >= 1e-6) & torch.isfinite(hyp).all(-1)  # (N, H)

    if M > max_score_pixels:
        sub = torch.randperm(M, generator=gen)[:max_score_pixels]
    else:
        sub = torch.arange(M)
    ps, ds, vals = pix[sub], d[:, sub], valid[:, sub]  # (S, 2), (N, S, 2), (N, S)
    to_h = hyp[:, :, None, :] - ps[None, None]  # (N, H, S, 2)
    cos = (to_h * ds[:, None]).sum(-1) / to_h.norm(dim=-1).clamp_min(1e-6)  # (N, H, S)
    score = ((cos > inlier_cos) & vals[:, None]).sum(-1).float()  # (N, H)
    score = torch.where(hyp_ok, score, torch.full_like(score, -1.0))
    best = hyp[torch.arange(N), score.argmax(-1)]  # (N, 2)

    to_b = best[:, None, :] - pix[None]  # (N, M, 2)
    cos_b = (to_b * d).sum(-1) / to_b.norm(dim=-1).clamp_min(1e-6)  # (N, M)
    inl = (cos_b > inlier_cos) & valid  # (N, M)
    conf = inl.float().mean(-1)  # (N,)
    keypoints = best.double().clone()
    # Weighted least-squares intersection: min_x sum_i w_i |(I - d_i d_i^T)(x - p_i)|^2.
    w = (cos_b.clamp_min(0) * inl).double()  # (N, M)
    dd = d.double()
    proj = torch.eye(2, dtype=torch.float64) - dd[..., :, None] * dd[..., None, :]  # (N, M, 2, 2)
    A = (w[..., None, None] * proj).sum(1)  # (N, 2, 2)
    b = (w[..., None, None] * proj @ pix.double()[None, :, :, None]).sum(1)[..., 0]  # (N, 2)
    well = (inl.sum(-1) >= 2) & (torch.linalg.det(A).abs() > 1e-9)  # (N,)
    if bool(well.any()):
        refined = torch.linalg.solve(A[well], b[well])  # (n, 2)
        keypoints[well] = refined
    kp = keypoints.numpy()
    if not np.all(np.isfinite(kp)):
        return VoteResult(np.zeros((N, 2)), np.zeros(N), False)
    return VoteResult(kp, conf.double().numpy(), True)


def monocular_pnp(kp2d: np.ndarray, keypoints_obj: np.ndarray, K: np.ndarray) -> PnPResult:
    """Object pose from 2D-3D keypoint correspondences: EPnP, then iterative refinement.

    Args:
        kp2d: (N, 2) keypoint projections, pixels of the image ``K`` belongs to, N >= 4.
        keypoints_obj: (N, 3) the keypoints in the object frame, metres.
        K: (3, 3) intrinsics.

    Returns:
        PnPResult with ``T_cam_obj`` (4, 4); ``found=False`` (identity) when PnP fails, the
        pose is not finite, or the object centre lands behind the camera.
    """
    kp2d = np.asarray(kp2d, dtype=np.float64)
    keypoints_obj = np.asarray(keypoints_obj, dtype=np.float64)
    if kp2d.ndim != 2 or kp2d.shape[1] != 2 or kp2d.shape[0] < 4:
        raise ValueError(f"kp2d: expected (N, 2) with N >= 4, got {kp2d.shape}")
    if keypoints_obj.shape != (kp2d.shape[0], 3):
        raise ValueError(f"keypoints_obj: expected {(kp2d.shape[0], 3)}, got {keypoints_obj.shape}")
    K = np.asarray(K, dtype=np.float64)
    check_intrinsics("K", K)
    fail = PnPResult(np.eye(4), False)
    if not np.all(np.isfinite(kp2d)):
        return fail
    try:
        ok, rvec, tvec = cv2.solvePnP(keypoints_obj, kp2d, K, None, flags=cv2.SOLVEPNP_EPNP)
        if not ok:
            return fail
        ok, rvec, tvec = cv2.solvePnP(
            keypoints_obj, kp2d, K, None, rvec, tvec, True, flags=cv2.SOLVEPNP_ITERATIVE
        )
    except cv2.error:
        return fail
    if not ok or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        return fail
    R, _ = cv2.Rodrigues(rvec)
    T = make_transform(R, tvec.reshape(3))
    centre = transform_points(T, keypoints_obj.mean(0, keepdims=True))[0]
    if not np.all(np.isfinite(T)) or centre[2] <= 0:
        return fail
    return PnPResult(T, True)


def triangulate_keypoints(
    kp2d_ref: np.ndarray, kp2d_query: np.ndarray, K: np.ndarray, T_query_ref: np.ndarray
) -> tuple[np.ndarray, bool]:
    """Triangulate 2D keypoints of two views with ``cv2.triangulatePoints``.

    Args:
        kp2d_ref: (N, 2) keypoints in the reference image, pixels.
        kp2d_query: (N, 2) keypoints in the query image, pixels.
        K: (3, 3) intrinsics of both images.
        T_query_ref: (4, 4) reference-camera to query-camera transform, metres.

    Returns:
        (N, 3) points in the reference camera frame, metres, and whether all are finite and in
        front of both cameras.
    """
    kp2d_ref = np.asarray(kp2d_ref, dtype=np.float64)
    kp2d_query = np.asarray(kp2d_query, dtype=np.float64)
    if kp2d_ref.ndim != 2 or kp2d_ref.shape[1] != 2:
        raise ValueError(f"kp2d_ref: expected (N, 2), got {kp2d_ref.shape}")
    if kp2d_query.shape != kp2d_ref.shape:
        raise ValueError(
            f"kp2d_query: expected {kp2d_ref.shape} (as kp2d_ref), got {kp2d_query.shape}"
        )
    K = np.asarray(K, dtype=np.float64)
    check_intrinsics("K", K)
    T_query_ref = np.asarray(T_query_ref, dtype=np.float64)
    check_rigid("T_query_ref", T_query_ref)
    P_ref = K @ np.hstack([np.eye(3), np.zeros((3, 1))])  # (3, 4)
    P_query = K @ T_query_ref[:3, :]  # (3, 4)
    X = cv2.triangulatePoints(P_ref, P_query, kp2d_ref.T.copy(), kp2d_query.T.copy())  # (4, N)
    w = X[3]
    ok = bool(np.all(np.isfinite(X)) and np.all(np.abs(w) > 1e-12))
    if not ok:
        return np.zeros((kp2d_ref.shape[0], 3)), False
    pts = (X[:3] / w).T  # (N, 3) reference camera frame
    z_query = transform_points(T_query_ref, pts)[:, 2]
    ok = bool(np.all(np.isfinite(pts)) and np.all(pts[:, 2] > 0) and np.all(z_query > 0))
    return pts, ok


def late_fusion(
    kp2d_ref: np.ndarray,
    kp2d_query: np.ndarray,
    K: np.ndarray,
    T_query_ref: np.ndarray,
    keypoints_obj: np.ndarray,
    solver: Literal["svd", "soft_ransac"] = "svd",
    gamma1: float = GAMMA1,
    gamma2: float = GAMMA2,
) -> LateFusionResult:
    """Late fusion: triangulate both views' 2D keypoints, then fit the pose with our solver.

    Args:
        kp2d_ref: (N, 2) keypoints in the reference image, pixels.
        kp2d_query: (N, 2) keypoints in the query image, pixels.
        K: (3, 3) intrinsics of both images.
        T_query_ref: (4, 4) reference-camera to query-camera transform, metres.
        keypoints_obj: (N, 3) keypoints in the object frame, metres.
        solver: ``"svd"`` (Kabsch over all keypoints) or ``"soft_ransac"`` (as ours).
        gamma1: soft-RANSAC sigmoid sharpness, 1 / metres (use the estimator's value).
        gamma2: soft-RANSAC inlier threshold, metres (use the estimator's value).

    Returns:
        LateFusionResult with ``T_ref_obj`` (4, 4) and the (N, 3) triangulated keypoints.
    """
    if solver not in ("svd", "soft_ransac"):
        raise ValueError(f"solver: expected 'svd' or 'soft_ransac', got {solver!r}")
    keypoints_obj = np.asarray(keypoints_obj, dtype=np.float64)
    pts, ok = triangulate_keypoints(kp2d_ref, kp2d_query, K, T_query_ref)
    if keypoints_obj.shape != pts.shape:
        raise ValueError(f"keypoints_obj: expected {pts.shape}, got {keypoints_obj.shape}")
    if not ok:
        return LateFusionResult(np.eye(4), pts, False)
    T = fit_pose(pts, keypoints_obj, solver, gamma1, gamma2)
    if T is None:
        return LateFusionResult(np.eye(4), pts, False)
    return LateFusionResult(T, pts, True)


def fit_pose(
    keypoints_ref: np.ndarray,
    keypoints_obj: np.ndarray,
    solver: Literal["svd", "soft_ransac"],
    gamma1: float = GAMMA1,
    gamma2: float = GAMMA2,
) -> np.ndarray | None:
    """``T_ref_obj`` from 3D-3D keypoints with the estimator's solver (``estimator.solver``).

    Args:
        keypoints_ref: (N, 3) keypoints in the reference camera frame, metres.
        keypoints_obj: (N, 3) the same keypoints in the object frame, metres.
        solver: ``"svd"`` or ``"soft_ransac"``.
        gamma1: soft-RANSAC sigmoid sharpness, 1 / metres.
        gamma2: soft-RANSAC inlier threshold, metres.

    Returns:
        (4, 4) float64 pose, or None when it is not finite.
    """
    kr = torch.as_tensor(keypoints_ref, dtype=torch.float64)[None]  # (1, N, 3)
    ko = torch.as_tensor(keypoints_obj, dtype=torch.float64)[None]  # (1, N, 3)
    with torch.no_grad():
        if solver == "svd":
            T = svd_pose(kr, ko)
        else:
            T = soft_ransac(kr, ko, gamma1, gamma2).T_ref_obj
    T = T[0].detach().cpu().double().numpy()
    if not np.all(np.isfinite(T)):
        return None
    return T


def _resize_to(
    rgb: np.ndarray, K: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """Resize an image to (width, height) and rescale its intrinsics accordingly."""
    h, w = rgb.shape[:2]
    if (w, h) == (width, height):
        return rgb, K
    out = cv2.resize(
        rgb, (width, height), interpolation=cv2.INTER_AREA if width < w else cv2.INTER_LINEAR
    )
    return out, scale_intrinsics(K, width / w, height / h)


def _check_rgb(name: str, rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"{name}: expected (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    return rgb


def _field_intrinsics(
    feats: ViewFeatures, K_img: np.ndarray, width: int, height: int
) -> np.ndarray:
    """Intrinsics of the vector field's resolution, from those of the (width, height) image."""
    fh, fw = feats.vertex_field.shape[-2:]
    if (fw, fh) == (width, height):
        return K_img
    return scale_intrinsics(K_img, fw / width, fh / height)


def _failed_estimate(keypoints_obj: np.ndarray, depth: float) -> Estimate:
    T = np.eye(4)
    T[2, 3] = depth
    return Estimate(T, transform_points(T, keypoints_obj), np.zeros(len(keypoints_obj)), 0.0, False)


class _FeatureBaseline:
    """Shared plumbing: resize, encode one view with the estimator's feature net, vote."""

    def __init__(self, estimator: TwoViewEstimator, num_hypotheses: int = 128, seed: int = 0):
        self.estimator = estimator
        self.num_hypotheses = int(num_hypotheses)
        self.seed = int(seed)
        cfg = estimator.config
        self.width, self.height = int(cfg.image_width), int(cfg.image_height)
        self.keypoints_obj = np.asarray(_to_numpy(estimator.keypoints_obj), dtype=np.float64)
        self.prior_depth = float(getattr(cfg, "prior_depth", 0.6))

    def _vote(
        self, rgb: np.ndarray, K: np.ndarray, features: ViewFeatures | None
    ) -> tuple[VoteResult, np.ndarray]:
        rgb, K_img = _resize_to(rgb, K, self.width, self.height)
        if features is None:
            with torch.no_grad():
                features = self.estimator.encode_view(rgb)
        vote = vote_keypoints_2d(
            features.seg_logits[0], features.vertex_field[0], self.num_hypotheses, seed=self.seed
        )
        return vote, _field_intrinsics(features, K_img, self.width, self.height)


def _to_numpy(x: np.ndarray | torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


class MonocularBaseline(_FeatureBaseline):
    """PVNet on the reference view alone: voted 2D keypoints + EPnP/iterative PnP.

    Args:
        estimator: a trained :class:`TwoViewEstimator`; only its feature net is used.
        num_hypotheses: voting hypotheses per keypoint.
        seed: voting seed.
    """

    name = "monocular"

    def predict(
        self,
        ref_rgb: np.ndarray,
        query_rgb: np.ndarray,
        K: np.ndarray,
        T_query_ref: np.ndarray,
        ref_features: ViewFeatures | None = None,
        query_features: ViewFeatures | None = None,
    ) -> Estimate:
        """Pose from the reference view (the query view is ignored).

        Args:
            ref_rgb: (H, W, 3) uint8 reference image (any size; resized to the config's).
            query_rgb: (H', W', 3) uint8 query image (unused).
            K: (3, 3) intrinsics of ``ref_rgb``.
            T_query_ref: (4, 4) reference-to-query transform (checked, unused).
            ref_features: features of the resized reference image, if already computed.
            query_features: unused.

        Returns:
            Estimate in the reference camera; ``keypoint_spread`` is not estimated (zeros).
        """
        ref_rgb = _check_rgb("ref_rgb", ref_rgb)
        K = np.asarray(K, dtype=np.float64)
        check_intrinsics("K", K)
        check_rigid("T_query_ref", np.asarray(T_query_ref, dtype=np.float64))
        vote, K_f = self._vote(ref_rgb, K, ref_features)
        if not vote.found:
            return _failed_estimate(self.keypoints_obj, self.prior_depth)
        pnp = monocular_pnp(vote.keypoints, self.keypoints_obj, K_f)
        if not pnp.found:
            return _failed_estimate(self.keypoints_obj, self.prior_depth)
        kp = transform_points(pnp.T_cam_obj, self.keypoints_obj)
        return Estimate(pnp.T_cam_obj, kp, np.zeros(len(kp)), float(vote.confidence.mean()), True)


class LateFusionBaseline(_FeatureBaseline):
    """PVNet 2D keypoints in both views, triangulated, then SVD or soft RANSAC.

    Args:
        estimator: a trained :class:`TwoViewEstimator`; its feature net and solver settings
            (``gamma1``, ``gamma2`` of its config, where present) are used.
        solver: ``"svd"`` or ``"soft_ransac"``.
        num_hypotheses: voting hypotheses per keypoint.
        seed: voting seed.
    """

    def __init__(
        self,
        estimator: TwoViewEstimator,
        solver: Literal["svd", "soft_ransac"] = "svd",
        num_hypotheses: int = 128,
        seed: int = 0,
    ):
        super().__init__(estimator, num_hypotheses, seed)
        if solver not in ("svd", "soft_ransac"):
            raise ValueError(f"solver: expected 'svd' or 'soft_ransac', got {solver!r}")
        self.solver = solver
        self.name = f"late_fusion_{solver}"
        cfg = estimator.config
        self.gamma1 = float(getattr(cfg, "gamma1", GAMMA1))
        self.gamma2 = float(getattr(cfg, "gamma2", GAMMA2))

    def predict(
        self,
        ref_rgb: np.ndarray,
        query_rgb: np.ndarray,
        K: np.ndarray,
        T_query_ref: np.ndarray,
        ref_features: ViewFeatures | None = None,
        query_features: ViewFeatures | None = None,
    ) -> Estimate:
        """Pose in the reference camera from both views' voted keypoints.

        Args:
            ref_rgb: (H, W, 3) uint8 reference image (any size; resized to the config's).
            query_rgb: (H, W, 3) uint8 query image, same size and intrinsics as ``ref_rgb``.
            K: (3, 3) intrinsics of both images.
            T_query_ref: (4, 4) reference-camera to query-camera transform, metres.
            ref_features: features of the resized reference image, if already computed.
            query_features: features of the resized query image, if already computed.

        Returns:
            Estimate whose ``keypoints_ref`` are the triangulated keypoints.
        """
        ref_rgb = _check_rgb("ref_rgb", ref_rgb)
        query_rgb = _check_rgb("query_rgb", query_rgb)
        if query_rgb.shape != ref_rgb.shape:
            raise ValueError(
                f"query_rgb: expected shape {ref_rgb.shape} (as ref_rgb), got {query_rgb.shape}"
            )
        K = np.asarray(K, dtype=np.float64)
        check_intrinsics("K", K)
        T_query_ref = np.asarray(T_query_ref, dtype=np.float64)
        check_rigid("T_query_ref", T_query_ref)
        v_ref, K_f = self._vote(ref_rgb, K, ref_features)
        v_query, _ = self._vote(query_rgb, K, query_features)
        if not (v_ref.found and v_query.found):
            return _failed_estimate(self.keypoints_obj, self.prior_depth)
        res = late_fusion(
            v_ref.keypoints,
            v_query.keypoints,
            K_f,
            T_query_ref,
            self.keypoints_obj,
            self.solver,
            self.gamma1,
            self.gamma2,
        )
        if not res.found:
            return _failed_estimate(self.keypoints_obj, self.prior_depth)
        conf = float(np.sqrt(v_ref.confidence.mean() * v_query.confidence.mean()))
        return Estimate(
            res.T_ref_obj, res.keypoints_ref, np.zeros(len(res.keypoints_ref)), conf, True
        )
