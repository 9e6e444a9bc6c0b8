"""The numpy boundary of :class:`TwoViewEstimator`: input checks, resizing, confidence, ``found``.

Functions of the model; the class exposes each as a thin method (``predict``,
``encode_view``, ``encode_reference``, ``estimate``, ``confidence``). Images of any size are
resized to the config size with ``estimator.imaging.resize_rgb`` and ``K`` rescaled with
them; a reference without a mask, or a non-finite result, gives ``Estimate.not_found``.
Every call runs in eval mode without gradients and restores the model's mode.
Conventions: metres, the reference camera's OpenCV frame, ``T_a_b`` maps frame b to frame a.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from estimator import geometry
from estimator.features import ViewFeatures, normalize_rgb
from estimator.imaging import (
    as_array,
    check_K,
    check_point,
    check_rgb,
    check_same_camera,
    resize_rgb,
)
from estimator.model.records import EstimatorOutput
from estimator.types import Estimate, Reference, View

if TYPE_CHECKING:
    from estimator.model.network import TwoViewEstimator

__all__ = [
    "confidence",
    "encode_reference",
    "encode_view",
    "estimate",
    "predict",
]


def _device(model: TwoViewEstimator) -> torch.device:
    return model.keypoints_obj.device


def _not_found(model: TwoViewEstimator, center: np.ndarray) -> Estimate:
    """The placeholder at ``center`` (3,), reference camera, metres (spread inf)."""
    return Estimate.not_found(model.keypoints_obj.double().cpu().numpy(), center)


def encode_view(model: TwoViewEstimator, rgb: np.ndarray) -> ViewFeatures:
    """Features of one image, to reuse as ``predict(..., ref_features=...)``.

    Args:
        model: the estimator.
        rgb: (H, W, 3) uint8 image of any size (resized to the config size).

    Returns:
        ViewFeatures with batch size 1 at the config size (eval mode, no gradient).
    """
    a = resize_rgb(check_rgb("rgb", rgb), model.image_size)
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            return model.features(normalize_rgb(a).to(_device(model)))
    finally:
        model.train(was_training)


def encode_reference(model: TwoViewEstimator, ref: View) -> Reference:
    """Encode the reference view once: features and the initial centre from its mask.

    Args:
        model: the estimator.
        ref: the reference view (``rgb`` (H, W, 3) uint8 of any size, ``K`` of it).

    Returns:
        ``Reference`` whose ``center_ref`` is the predicted mask's centroid at the prior
        depth (the principal point when the mask is empty) and whose ``features`` are
        :func:`encode_view`'s.
    """
    rgb = check_rgb("ref.rgb", ref.rgb)
    K = check_K(ref.K, rgb.shape, "ref.K")
    feats = encode_view(model, rgb)
    W, H = model.image_size
    K_net = geometry.scale_intrinsics(K, W / rgb.shape[1], H / rgb.shape[0])
    K_t = torch.as_tensor(K_net, dtype=torch.float32, device=_device(model))[None]
    with torch.no_grad():
        c = model.initial_center(feats.seg_logits, K_t)[0].double().cpu().numpy()
    return Reference(ref, c, feats)


def estimate(
    model: TwoViewEstimator,
    ref: Reference,
    query: View,
    T_query_ref: np.ndarray,
    center: np.ndarray | None = None,
) -> Estimate:
    """:func:`predict` on an encoded reference and a query view (the protocol's form).

    Args:
        model: the estimator.
        ref: from :func:`encode_reference`.
        query: the query view, same image size and ``K`` as the reference.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres.
        center: (3,) initial centre, reference camera, metres; None: ``ref.center_ref``.

    Returns:
        Estimate (see :func:`predict`).
    """
    K = np.asarray(ref.view.K, np.float64)
    check_same_camera(query.K, K)
    return predict(
        model,
        ref.view.rgb,
        query.rgb,
        K,
        T_query_ref,
        center=ref.center_ref if center is None else center,
        ref_features=ref.features,
    )


def confidence(model: TwoViewEstimator, out: EstimatorOutput) -> torch.Tensor:
    """Confidence in [0, 1] of each estimate, from the volumes and the soft inliers.

    ``confidence = inlier_fraction * exp(-mean_spread / (0.2 * diameter))`` where the
    inlier fraction is ``mean_i sigmoid(gamma1 * (gamma2 - d_i))`` of the keypoints under
    the final pose and ``mean_spread`` the mean std of the last level's distributions.

    Args:
        model: the estimator.
        out: from ``model.forward``.

    Returns:
        (B,) confidences.
    """
    level = out.fine if out.fine is not None else out.coarse
    inliers = model._soft_inliers(out.T_ref_obj, level.keypoints) / model.config.num_keypoints
    peaked = torch.exp(-level.spread.mean(-1) / (0.2 * model.diameter))  # (B,)
    conf = torch.nan_to_num(inliers * peaked, nan=0.0)
    return conf.clamp(0.0, 1.0)


def predict(
    model: TwoViewEstimator,
    ref_rgb: np.ndarray,
    query_rgb: np.ndarray,
    K: np.ndarray,
    T_query_ref: np.ndarray,
    center: np.ndarray | None = None,
    ref_features: ViewFeatures | None = None,
) -> Estimate:
    """Estimate the object pose in the reference camera from two images.

    Args:
        model: the estimator.
        ref_rgb: (H, W, 3) uint8 reference image (any size; resized to the config size).
        query_rgb: (H, W, 3) uint8 query image of the same size.
        K: (3, 3) intrinsics of those images (rescaled with ``scale_intrinsics``).
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres; the
            baseline must exceed 1 mm.
        center: (3,) initial centre in the reference camera, metres, or None (mask
            centroid at the prior depth).
        ref_features: ``encode_view(ref_rgb)`` computed before, or None.

    Returns:
        Estimate; ``found=False`` (confidence 0, placeholder pose at the prior centre or
        ``center``) when the predicted reference mask is empty or the result is not finite.

    Raises:
        ValueError: naming the argument, on a bad image, K, T_query_ref or center.
    """
    ref = check_rgb("ref_rgb", ref_rgb)
    query = check_rgb("query_rgb", query_rgb)
    if ref.shape != query.shape:
        raise ValueError(f"query_rgb: expected the shape of ref_rgb {ref.shape}, got {query.shape}")
    K = check_K(K, ref.shape)
    T_query_ref = as_array(T_query_ref, "T_query_ref").astype(np.float64)
    if T_query_ref.shape != (4, 4):
        raise ValueError(f"T_query_ref: expected shape (4, 4), got {T_query_ref.shape}")
    geometry.check_rigid("T_query_ref", T_query_ref)
    baseline = float(np.linalg.norm(T_query_ref[:3, 3]))
    if baseline <= 1e-3:
        raise ValueError(
            f"T_query_ref: expected a baseline > 1 mm between the cameras, got {baseline:.2e} m"
        )
    if center is not None:
        center = check_point("center", center)
    W, H = model.image_size
    if ref_features is not None:
        want = (1, model.config.full_channels, H, W)
        if tuple(ref_features.full.shape) != want:
            raise ValueError(
                f"ref_features: expected full features {want} (encode_view at the config "
                f"size), got {tuple(ref_features.full.shape)}"
            )
    K_net = geometry.scale_intrinsics(K, W / ref.shape[1], H / ref.shape[0])
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            return _predict(model, ref, query, K_net, T_query_ref, center, ref_features)
    finally:
        model.train(was_training)


def _predict(
    model: TwoViewEstimator,
    ref: np.ndarray,
    query: np.ndarray,
    K_net: np.ndarray,
    T_query_ref: np.ndarray,
    center: np.ndarray | None,
    ref_features: ViewFeatures | None,
) -> Estimate:
    """:func:`predict` after the checks (eval mode, inference mode; K at the config size)."""
    dev = _device(model)
    ref_small = resize_rgb(ref, model.image_size)
    query_small = resize_rgb(query, model.image_size)
    if ref_features is None:
        feats = model.features(normalize_rgb(np.stack([ref_small, query_small])).to(dev))
        ref_f = ViewFeatures(*(f[:1] for f in feats))
        query_f = ViewFeatures(*(f[1:] for f in feats))
    else:
        ref_f = ref_features
        query_f = model.features(normalize_rgb(query_small).to(dev))
    K_t = torch.as_tensor(K_net, dtype=torch.float32, device=dev)[None]  # (1, 3, 3)
    T_t = torch.as_tensor(T_query_ref, dtype=torch.float32, device=dev)[None]  # (1, 4, 4)
    if center is None:
        center_t = model.initial_center(ref_f.seg_logits, K_t)  # (1, 3)
    else:
        center_t = torch.as_tensor(center, dtype=torch.float32, device=dev)[None]
    n_mask = int((ref_f.seg_logits[0, 0] > 0).sum())  # sigmoid > 0.5
    if n_mask < model.config.min_mask_pixels:
        return _not_found(model, center_t[0].double().cpu().numpy())
    out = model.forward_features(ref_f, query_f, K_t, T_t, center_t)
    level = out.fine if out.fine is not None else out.coarse
    T = out.T_ref_obj[0].double().cpu().numpy()
    kp = level.keypoints[0].double().cpu().numpy()
    spread = level.spread[0].double().cpu().numpy()
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(kp))):
        return _not_found(model, center_t[0].double().cpu().numpy())
    T[:3, :3] = geometry.project_to_so3(torch.from_numpy(T[:3, :3])).numpy()  # float64
    conf = float(confidence(model, out)[0])
    return Estimate(T, kp, spread, conf, True)
