"""Localising the object on a whole image and encoding the crops around it.

Functions of :class:`TwoViewEstimator` at the numpy boundary (``estimator.roi``): the whole
reference image, resized to the localisation size, is segmented (:func:`localise`); the most
probable mask component gives the initial centre (its centroid at the depth its apparent
size gives); both views are then cut around that centre at full resolution and resampled to
the config size with their intrinsics (:func:`encode_reference`, :func:`encode_query`).
Nothing found on the reference (fewer than ``config.min_mask_pixels`` pixels) gives a
``Reference`` without features. Every call runs in eval mode without gradients and restores
the model's mode (:class:`EvalMode`).
Conventions: metres, the reference camera's OpenCV frame, ``T_a_b`` maps frame b to frame a.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from estimator import geometry, roi
from estimator.features import ViewFeatures, normalize_rgb
from estimator.imaging import (
    check_K,
    check_point,
    check_rgb,
    crop_with_K,
    resize_rgb,
    resize_with_K,
)
from estimator.model.records import Localisation, RoiView
from estimator.types import Reference, View

if TYPE_CHECKING:
    from estimator.model.network import TwoViewEstimator

__all__ = [
    "EvalMode",
    "encode_query",
    "encode_reference",
    "encode_view",
    "localise",
    "min_mask_pixels",
    "model_device",
    "recut",
]


def model_device(model: TwoViewEstimator) -> torch.device:
    """The device the model's parameters are on."""
    return model.keypoints_obj.device


class EvalMode:
    """``with EvalMode(model):`` eval mode and inference mode, the model's mode restored."""

    def __init__(self, model: TwoViewEstimator):
        self.model = model

    def __enter__(self) -> None:
        self.was_training = self.model.training
        self.model.eval()
        self.inference = torch.inference_mode()
        self.inference.__enter__()

    def __exit__(self, *exc) -> None:
        self.inference.__exit__(*exc)
        self.model.train(self.was_training)


def encode_view(model: TwoViewEstimator, rgb: np.ndarray) -> ViewFeatures:
    """Features of one image resized (not cropped) to the config size.

    Args:
        model: the estimator.
        rgb: (H, W, 3) uint8 image of any size.

    Returns:
        ViewFeatures with batch size 1 at the config size (eval mode, no gradient).
    """
    a = resize_rgb(check_rgb("rgb", rgb), model.image_size)
    with EvalMode(model):
        return model.features(normalize_rgb(a).to(model_device(model)))


def localise(
    model: TwoViewEstimator, rgb: np.ndarray, K: np.ndarray, scale: float | None = None
) -> Localisation:
    """Find the object on a whole image: its mask, its largest component, the initial centre.

    The image is resized to ``model.localisation_size`` (the input size times the first of
    ``model.localisation_scales``), or to ``scale`` times the input size, and segmented.

    Args:
        model: the estimator.
        rgb: (H, W, 3) uint8 image of any size.
        K: (3, 3) intrinsics of it.
        scale: the multiple of the input size; None: the model's first scale.

    Returns:
        Localisation (mask probabilities at the localisation size, the component, the
        centre); ``region`` is None when fewer pixels have p > 0.5 than
        ``config.min_mask_pixels`` scaled to that size (:func:`min_mask_pixels`).
    """
    rgb = check_rgb("rgb", rgb)
    K = check_K(K, rgb.shape)
    size = model.localisation_size if scale is None else model.localisation_size_at(scale)
    small, K_small = resize_with_K(rgb, K, size)
    with EvalMode(model):
        seg = model.features(normalize_rgb(small).to(model_device(model))).seg_logits
    prob = torch.sigmoid(seg[0, 0].float()).cpu().numpy()
    region = roi.mask_region(prob)
    if region is not None and region.pixels < min_mask_pixels(model, prob):
        region = None
    if region is None:
        pp = K_small[:2, 2][None]
        center = geometry.unproject(pp, np.array([model.prior_depth]), K_small)[0]
    else:
        center = roi.center_from_region(region, K_small, model.roi_spec)
    return Localisation(prob, region, center, K_small)


def min_mask_pixels(model: TwoViewEstimator, prob: np.ndarray) -> float:
    """``config.min_mask_pixels`` (counted at the input size) at the size of ``prob`` (H, W)."""
    W, H = model.image_size
    return model.config.min_mask_pixels * prob.shape[0] * prob.shape[1] / (W * H)


def _encode_crop(
    model: TwoViewEstimator,
    rgb: np.ndarray,
    K: np.ndarray,
    box: tuple,
    localisation: Localisation | None = None,
) -> RoiView:
    crop, K_crop = crop_with_K(rgb, K, box, model.image_size)
    with EvalMode(model):
        feats = model.features(normalize_rgb(crop).to(model_device(model)))
    return RoiView(feats, K_crop, tuple(float(b) for b in box), localisation)


def encode_reference(
    model: TwoViewEstimator, ref: View, center: np.ndarray | None = None
) -> Reference:
    """Localise the object on the reference view, then encode the crop around it.

    Args:
        model: the estimator.
        ref: the reference view (``rgb`` (H, W, 3) uint8 of any size, ``K`` of it).
        center: (3,) initial centre to crop around instead of the localised one, metres.

    Returns:
        ``Reference`` whose ``center_ref`` is the initial centre and whose ``features`` are
        the crop's ``RoiView``; ``features`` is None when nothing was found (then every
        ``estimate`` is ``not_found``).
    """
    rgb = check_rgb("ref.rgb", ref.rgb)
    K = check_K(ref.K, rgb.shape, "ref.K")
    loc = None
    if center is None:
        for scale in model.localisation_scales:  # several: the first that finds the object
            loc = localise(model, rgb, K, scale)
            if loc.region is not None:
                break
        if loc.region is None:
            return Reference(ref, loc.center_ref, None)
        center = loc.center_ref
    return _reference_at(model, ref, rgb, K, check_point("center", center), loc)


def _reference_at(
    model: TwoViewEstimator,
    ref: View,
    rgb: np.ndarray,
    K: np.ndarray,
    center: np.ndarray,
    loc: Localisation | None,
) -> Reference:
    """The reference cut around ``center`` (3,) and encoded (no crop within 5 cm of it)."""
    if center[2] <= 0.05:
        return Reference(ref, center, None)
    box = roi.reference_box(center, K, model.roi_spec)
    return Reference(ref, center, _encode_crop(model, rgb, K, box, loc))


def recut(model: TwoViewEstimator, ref: Reference, center: np.ndarray) -> Reference:
    """The reference view cut again around ``center`` (3,), keeping its localisation."""
    rgb, K = np.asarray(ref.view.rgb), np.asarray(ref.view.K, np.float64)
    loc = None if ref.features is None else ref.features.localisation
    return _reference_at(model, ref.view, rgb, K, center, loc)


def encode_query(
    model: TwoViewEstimator, ref: Reference, query: View, T_query_ref: np.ndarray
) -> RoiView | None:
    """The query view cut where the reference says the object can be, encoded.

    Args:
        model: the estimator.
        ref: from :func:`encode_reference`.
        query: the query view (``rgb`` of any size, its ``K``).
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres.

    Returns:
        The query crop's ``RoiView``, or None when the centre is behind the query camera.
    """
    rgb = check_rgb("query.rgb", query.rgb)
    K = check_K(query.K, rgb.shape, "query.K")
    box = roi.query_box(ref.center_ref, T_query_ref, K, model.roi_spec)
    if box is None:
        return None
    return _encode_crop(model, rgb, K, box)
