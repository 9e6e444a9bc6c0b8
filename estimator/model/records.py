"""The records the estimator passes: its batched input and output, targets, loss terms.

``EstimatorInput`` / ``EstimatorTargets`` are what the training loader builds, ``LevelOutput``
and ``EstimatorOutput`` what :meth:`TwoViewEstimator.forward` returns, ``LossTerms`` what
:meth:`TwoViewEstimator.loss` returns, and ``StoredObject`` the object a checkpoint keeps.
Conventions: metres, the reference camera's OpenCV frame, ``T_a_b`` maps frame b to frame a.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

from estimator.features import ViewFeatures

__all__ = [
    "EstimatorInput",
    "EstimatorOutput",
    "EstimatorTargets",
    "ExtraQueries",
    "LevelOutput",
    "Localisation",
    "LossTerms",
    "RoiView",
    "StoredObject",
]


@dataclass(frozen=True, eq=False)
class StoredObject:
    """The part of an ``ObjectModel`` a checkpoint keeps (a stand-in when no model is given).

    Attributes:
        name: object name.
        obj_id: BOP object id.
        keypoints: (N, 3) float64 keypoints, object frame, metres (centre last).
        points: (M, 3) float64 model points, object frame, metres (possibly subsampled).
        diameter: metres.
        symmetries: (S, 4, 4) float64 symmetry transforms, identity first.
        is_symmetric: whether ADD-S is the object's metric.
    """

    name: str
    obj_id: int
    keypoints: np.ndarray
    points: np.ndarray
    diameter: float
    symmetries: np.ndarray
    is_symmetric: bool

    @property
    def center(self) -> np.ndarray:
        """(3,) object centre, object frame, metres (= ``keypoints[-1]``)."""
        return self.keypoints[-1]


class EstimatorInput(NamedTuple):
    """A batch of pairs at the config size: two crops and the whole reference image.

    The crops are cut around the initial centre (``estimator.roi``); the whole reference
    image is what the object was localised on.

    Attributes:
        ref_rgb: (B, 3, H, W) reference crops, float, :func:`normalize_rgb`-normalised.
        query_rgb: (B, 3, H, W) query crops, same normalisation.
        K: (B, 3, 3) intrinsics of the reference crops (W x H).
        T_query_ref: (B, 4, 4) reference-camera to query-camera transform, metres.
        center_ref: (B, 3) initial centre in the reference camera, metres (the crops are
            cut around it), or None (then the crop mask's centroid at the prior depth).
        K_query: (B, 3, 3) intrinsics of the query crops; None: ``K``.
        loc_rgb: (B, 3, H, W) whole reference images resized to the config size (trains
            the localisation), or None.
        extra: more query views for an N-view model (``config.query_fusion == "mean_var"``),
            or None: the pair's query alone.
    """

    ref_rgb: torch.Tensor
    query_rgb: torch.Tensor
    K: torch.Tensor
    T_query_ref: torch.Tensor
    center_ref: torch.Tensor | None = None
    K_query: torch.Tensor | None = None
    loc_rgb: torch.Tensor | None = None
    extra: ExtraQueries | None = None


class ExtraQueries(NamedTuple):
    """Query views beyond the first, E slots per item, some of them empty.

    An item with k extra views fills slots ``0 .. k-1`` and leaves the rest invalid, so a
    batch mixes items of different K; invalid slots never reach the feature network.

    Attributes:
        rgb: (B, E, 3, H, W) crops, normalised like ``query_rgb`` (invalid slots: any values).
        K: (B, E, 3, 3) intrinsics of the crops.
        T_query_ref: (B, E, 4, 4) reference-camera to that query camera, metres.
        valid: (B, E) bool, which slots hold a view.
    """

    rgb: torch.Tensor
    K: torch.Tensor
    T_query_ref: torch.Tensor
    valid: torch.Tensor


class Localisation(NamedTuple):
    """Where the localisation found the object on the whole reference image.

    Attributes:
        prob: (H, W) float32 mask probabilities at the localisation size (the config size
            times the estimator's ``localisation_scale``).
        region: the most probable component (``roi.Region``, pixels of ``prob``) or None.
        center_ref: (3,) initial centre, reference camera, metres (the principal point at
            the prior depth when nothing was found).
        K: (3, 3) intrinsics of ``prob`` (the image's, scaled to the localisation size).
    """

    prob: np.ndarray
    region: Any
    center_ref: np.ndarray
    K: np.ndarray | None = None


class RoiView(NamedTuple):
    """One view cut to the region of interest and encoded (``estimator.roi``).

    Attributes:
        features: ViewFeatures of the crop, batch 1, config size.
        K: (3, 3) float64 intrinsics of the crop.
        box: (u0, v0, u1, v1) the crop's box in the full image, pixels.
        localisation: the whole-image ``Localisation`` the reference crop was cut from
            (None for a query crop, or a reference cut around a given centre).
    """

    features: ViewFeatures
    K: np.ndarray
    box: tuple
    localisation: Localisation | None = None


class LevelOutput(NamedTuple):
    """One level (coarse or fine) of the forward pass.

    Attributes:
        cells: (B, D, H, W, 3) cell centres, reference camera frame, metres.
        log_probs: (B, N, D, H, W) per-keypoint log-probabilities over the cells.
        keypoints: (B, N, 3) soft-argmax keypoints, reference camera frame, metres.
        spread: (B, N) standard deviation of each keypoint distribution, metres.
        solver: ``solver.SolverOutput`` with ``T_ref_obj`` (B, 4, 4).
        spacing: cell edge, metres.
    """

    cells: torch.Tensor
    log_probs: torch.Tensor
    keypoints: torch.Tensor
    spread: torch.Tensor
    solver: Any
    spacing: float


class EstimatorOutput(NamedTuple):
    """Everything the losses and ``predict`` need.

    Attributes:
        ref: reference-view features.
        query: query-view features.
        center_ref: (B, 3) initial (coarse grid) centre, reference camera, metres.
        coarse: the coarse level (None for ``config.objective == "pvnet"``).
        fine: the fine level, or None when ``config.use_fine`` is False (or for "pvnet").
        T_ref_obj: (B, 4, 4) final object pose in the reference camera (None for "pvnet").
        K: (B, 3, 3) the reference crops' intrinsics (for the vector-field targets).
        T_query_ref: (B, 4, 4) the input relative pose.
        K_query: (B, 3, 3) the query crops' intrinsics.
        loc: features of the whole reference images (``loc_rgb``), or None.
    """

    ref: ViewFeatures
    query: ViewFeatures
    center_ref: torch.Tensor
    coarse: LevelOutput | None
    fine: LevelOutput | None
    T_ref_obj: torch.Tensor | None
    K: torch.Tensor
    T_query_ref: torch.Tensor
    K_query: torch.Tensor | None = None
    loc: ViewFeatures | None = None


class EstimatorTargets(NamedTuple):
    """Ground truth of a batch at the config size.

    Attributes:
        T_ref_obj: (B, 4, 4) object pose in the reference camera, metres.
        mask_ref: (B, H, W) bool object mask of the reference image (the visible mask is
            what PVNet trains on).
        mask_query: (B, H, W) bool object mask of the query image.
        mask_loc: (B, H, W) bool visible mask of the whole reference image, or None.
    """

    T_ref_obj: torch.Tensor
    mask_ref: torch.Tensor
    mask_query: torch.Tensor
    mask_loc: torch.Tensor | None = None


class LossTerms(NamedTuple):
    """Every loss term (scalars); ``total`` is the weighted sum that is minimised.

    Attributes:
        total: beta1 * pose + beta2 * keypoint + beta3 * kl (both levels)
            + seg_weight * (seg + seg_loc) + vertex_weight * vertex.
        pose_coarse, keypoint_coarse, kl_coarse: the coarse level's unweighted terms.
        pose_fine, keypoint_fine, kl_fine: the fine level's (0 without the fine level).
        seg: BCE of the segmentation logits, mean over both crops.
        vertex: PVNet vector-field smooth-L1 inside the mask, mean over both crops.
        seg_loc: BCE of the localisation (whole reference image; 0 without ``loc_rgb``).
    """

    total: torch.Tensor
    pose_coarse: torch.Tensor
    keypoint_coarse: torch.Tensor
    kl_coarse: torch.Tensor
    pose_fine: torch.Tensor
    keypoint_fine: torch.Tensor
    kl_fine: torch.Tensor
    seg: torch.Tensor
    vertex: torch.Tensor
    seg_loc: torch.Tensor
