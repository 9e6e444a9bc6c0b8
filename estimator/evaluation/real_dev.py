"""Real two-view pairs listed in a ``pairs.json`` (LM-O development frames): success, mask, centre.

``../shared/data/lmo/real_dev/000002`` holds real 640 x 480 frames in the BOP format and
``pairs.json``: ``[{ref, query, T_query_ref (4x4, metres), baseline_m, agree}]``. A pair is
scored for an object only where the object's own ground-truth motion
``T_query_obj @ inv(T_ref_obj)`` agrees with ``T_query_ref`` within ``agree_m`` (its README:
otherwise the annotation, or the object, moved). There are no masks: the mask IoU is against
the object's full silhouette (its mesh projected at the true pose, occlusion ignored), at
the estimator's input size, and the centre error is the localised mask's centroid against
the projection of the object's centre, in pixels at 160 x 120.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np

from estimator import bop, metrics
from estimator.evaluation.splits import motion_agrees
from estimator.geometry import (
    project,
    scale_intrinsics,
    transform_points,
)
from estimator.model.inference import estimate_with_start
from estimator.types import View

__all__ = ["LocalisationView", "RealPairResult", "evaluate_real_pairs", "silhouette"]

PIXEL_SIZE = (160, 120)
"""Centre errors are reported at this (W, H)."""


class RealPairResult(NamedTuple):
    """One scored pair.

    Attributes:
        ref: reference image id.
        query: query image id.
        baseline_m: distance between the cameras, metres.
        found: the estimator's ``found``.
        error_m: ADD(-S) of the estimate, metres.
        success: ``error_m < 0.1 * diameter``.
        mask_iou: IoU of the localised reference mask and the object's silhouette.
        center_px: the localised component's centroid (the initial centre projected; under
            two-view localisation the component chosen with the query) to the projected
            object centre, pixels at 160 x 120 (inf where nothing was localised).
        depth_m: the object's true depth in the reference view, metres.
        center_depth_err_m: initial centre's depth minus the true depth, metres (NaN where
            nothing was localised).
    """

    ref: int
    query: int
    baseline_m: float
    found: bool
    error_m: float
    success: bool
    mask_iou: float
    center_px: float
    depth_m: float
    center_depth_err_m: float


class LocalisationView(NamedTuple):
    """What a pair's reference localisation looked like, for a figure.

    Attributes:
        ref: reference image id.
        rgb: (H, W, 3) uint8 reference image at the localisation size (the estimator's
            input size times its ``localisation_scale``).
        prob: (H, W) mask probability of the localisation.
        silhouette: (H, W) bool, the object's full silhouette at the true pose.
        center_true: (2,) projected object centre, pixels of ``prob``.
        centroid: (2,) the chosen component's centroid (the initial centre projected),
            pixels of ``prob``, or None where nothing was found.
    """

    ref: int
    rgb: np.ndarray
    prob: np.ndarray
    silhouette: np.ndarray
    center_true: np.ndarray
    centroid: np.ndarray | None


def silhouette(obj: Any, T_cam_obj: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The object's full silhouette: its mesh's triangles projected at a pose.

    Args:
        obj: an ``ObjectModel`` (``mesh`` in metres).
        T_cam_obj: (4, 4) object pose in the camera.
        K: (3, 3) intrinsics at ``size``.
        size: (W, H) pixels.

    Returns:
        (H, W) bool mask.
    """
    W, H = size
    pts = transform_points(np.asarray(T_cam_obj, np.float64), np.asarray(obj.mesh.vertices))
    uv, z = project(pts, K)
    faces = np.asarray(obj.mesh.faces)
    faces = faces[(z[faces] > 1e-3).all(1)]
    mask = np.zeros((H, W), np.uint8)
    tri = np.round(uv[faces] * 16).astype(np.int32)  # 4 fractional bits
    for t in tri:  # one by one: fillPoly's even-odd rule would cancel overlapping faces
        cv2.fillConvexPoly(mask, t, 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def evaluate_real_pairs(
    estimator: Any,
    scene_dir: str | Path,
    obj: Any,
    agree_m: float = 0.01,
    views: list[LocalisationView] | None = None,
) -> list[RealPairResult]:
    """Score a two-view estimator on the real pairs of one scene folder.

    Args:
        estimator: a ``TwoViewEstimator`` (its ``localise`` and ``inference.estimate_with_start``).
        scene_dir: a BOP scene folder with ``pairs.json``.
        obj: the ``ObjectModel`` (its ``obj_id`` selects the ground truth).
        agree_m: a pair counts for the object where its own motion agrees within this.
        views: where given, one ``LocalisationView`` per scored pair is appended to it.

    Returns:
        One result per pair that counts (in ``pairs.json`` order).
    """
    scene_dir = Path(scene_dir)
    pairs = bop.load_json(scene_dir / "pairs.json")
    metas = {m.im_id: m for m in bop.read_scene_meta(scene_dir, int(obj.obj_id))}
    scorer = metrics.PoseScorer.for_object(obj)
    W, H = estimator.image_size
    out = []
    for p in pairs:
        m_ref, m_q = metas[int(p["ref"])], metas[int(p["query"])]
        T_qr = np.asarray(p["T_query_ref"], np.float64)
        if m_ref.T_cam_obj is None or m_q.T_cam_obj is None:
            continue
        if not motion_agrees(m_ref, m_q, T_qr, np.asarray(obj.points)[::10], agree_m):
            continue
        ref = bop.load_view(m_ref, load_depth=False)
        query = bop.load_view(m_q, load_depth=False)
        ref_v = View(ref.rgb, ref.K, np.eye(4))
        enc = estimator.encode_reference(ref_v)
        loc = None if enc.features is None else enc.features.localisation
        if loc is None:  # nothing found: the mask is still scored
            loc = estimator.localise(ref.rgb, ref.K)
        h, w = ref.rgb.shape[:2]
        K_net = scale_intrinsics(ref.K, W / w, H / h)
        mh, mw = loc.prob.shape  # the localisation size (the estimator's localisation_scale)
        sil = silhouette(obj, m_ref.T_cam_obj, loc.K, (mw, mh))
        pred = loc.prob > 0.5
        union = np.logical_or(pred, sil).sum()
        iou = float(np.logical_and(pred, sil).sum() / union) if union else 0.0
        c_true = transform_points(m_ref.T_cam_obj, np.asarray(obj.center)[None])
        uv_true, _ = project(c_true, K_net)
        query_v = View(query.rgb, query.K, np.eye(4))
        # one estimate in the estimator's own localisation; its start is the component kept
        est, enc = estimate_with_start(estimator, enc, [query_v], [T_qr])
        centroid = None  # the chosen component's centroid (its centre projected), config pixels
        if enc.features is not None:
            centroid = project(np.asarray(enc.center_ref)[None], K_net)[0][0]
        scale = np.array([PIXEL_SIZE[0] / W, PIXEL_SIZE[1] / H])
        center_px = (
            float(np.linalg.norm((centroid - uv_true[0]) * scale))
            if centroid is not None
            else float("inf")
        )
        if views is not None:
            small = cv2.resize(ref.rgb, (mw, mh), interpolation=cv2.INTER_AREA)
            in_mask = None  # the chosen component's centroid, pixels of the mask
            if enc.features is not None:
                in_mask = project(np.asarray(enc.center_ref)[None], loc.K)[0][0]
            uv_mask = project(c_true, loc.K)[0][0]
            views.append(LocalisationView(int(p["ref"]), small, loc.prob, sil, uv_mask, in_mask))
        err = scorer.error(est.T_ref_obj, m_ref.T_cam_obj)
        out.append(
            RealPairResult(
                int(p["ref"]),
                int(p["query"]),
                float(p["baseline_m"]),
                bool(est.found),
                float(err),
                bool(scorer.success(err)),
                iou,
                center_px,
                float(c_true[0, 2]),
                float(enc.center_ref[2] - c_true[0, 2]),
            )  # fmt: skip
        )
    return out
