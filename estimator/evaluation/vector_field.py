"""How well a PVNet vector field points at the true keypoints (a check of the baselines).

PVNet's pose is as good as its voted 2D keypoints, and those are as good as the predicted
unit vectors inside the mask. A field whose horizontal components are shrunk toward zero
(an under-trained field, or a symmetric object whose keypoints are ambiguous left to right)
votes every keypoint onto nearly one column: the voted keypoints' spread in ``u`` collapses,
and EPnP's depth goes far off although the mask is right. :func:`check_view` measures each
link of that chain on one view with a known pose: the mask's IoU, the voted keypoints' error
and spread against the true projections, and, inside the true mask, the correlation and the
shrinkage of the predicted field's x and y components against PVNet's target.

Pixels ``(u, v)`` with the origin at the top-left pixel centre, in the field's resolution.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch

from estimator.baselines.voting import vote_keypoints_2d
from estimator.features import vertex_field_target

__all__ = ["FieldCheck", "check_view", "summarise"]


class FieldCheck(NamedTuple):
    """One view's vector field against the truth.

    Attributes:
        mask_iou: IoU of the predicted mask (logit > 0) with the true mask.
        found: whether voting found keypoints (enough mask pixels).
        keypoint_error_px: median distance of the voted keypoints to the true projections
            (NaN when not found).
        spread_true: (2,) standard deviation of the true keypoints' ``u`` and ``v``.
        spread_voted: (2,) the same for the voted keypoints (NaN when not found).
        corr: (2,) correlation of the predicted field's x and y components with the target's,
            over the true mask's pixels and all keypoints.
        shrink: (2,) mean ``|predicted|`` over mean ``|target|`` of the x and y components
            (1: the field's scale is right; toward 0: shrunk toward the mean).
    """

    mask_iou: float
    found: bool
    keypoint_error_px: float
    spread_true: np.ndarray
    spread_voted: np.ndarray
    corr: np.ndarray
    shrink: np.ndarray


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    if a.size < 2 or a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def check_view(
    seg_logits: torch.Tensor,
    vertex_field: torch.Tensor,
    mask: torch.Tensor,
    keypoints_uv: torch.Tensor | np.ndarray,
) -> FieldCheck:
    """Check one view's predicted mask and vector field against its true mask and keypoints.

    Args:
        seg_logits: (1, H, W) segmentation logits of the view.
        vertex_field: (2N, H, W) predicted field, channels (2i, 2i+1) = (x, y) toward keypoint i.
        mask: (H, W) bool true mask of the view.
        keypoints_uv: (N, 2) true keypoint projections, pixels of the field's resolution.

    Returns:
        FieldCheck.

    Raises:
        ValueError: on shapes that do not match (named).
    """
    field = torch.as_tensor(vertex_field).detach().float().cpu()
    seg = torch.as_tensor(seg_logits).detach().float().cpu()
    gt_mask = torch.as_tensor(mask).bool().cpu()
    kp = torch.as_tensor(np.asarray(keypoints_uv, np.float64)).float()
    if field.ndim != 3 or field.shape[0] % 2 or field.shape[0] == 0:
        raise ValueError(f"vertex_field: expected (2N, H, W), got {tuple(field.shape)}")
    N, (H, W) = field.shape[0] // 2, field.shape[1:]
    if tuple(gt_mask.shape) != (H, W):
        raise ValueError(f"mask: expected {(H, W)} (as vertex_field), got {tuple(gt_mask.shape)}")
    if tuple(seg.shape) != (1, H, W):
        raise ValueError(f"seg_logits: expected {(1, H, W)}, got {tuple(seg.shape)}")
    if tuple(kp.shape) != (N, 2):
        raise ValueError(f"keypoints_uv: expected ({N}, 2) for this field, got {tuple(kp.shape)}")
    pred_mask = seg[0] > 0
    union = int((pred_mask | gt_mask).sum())
    iou = float((pred_mask & gt_mask).sum()) / union if union else float("nan")
    vote = vote_keypoints_2d(seg, field)
    kp_np = kp.double().numpy()
    if vote.found:
        err = float(np.median(np.linalg.norm(vote.keypoints - kp_np, axis=1)))
        spread_voted = vote.keypoints.std(0)
    else:
        err, spread_voted = float("nan"), np.full(2, np.nan)
    target = vertex_field_target(kp[None], H, W)[0]  # (2N, H, W)
    P = field.reshape(N, 2, H, W)[:, :, gt_mask].double().numpy()  # (N, 2, M)
    G = target.reshape(N, 2, H, W)[:, :, gt_mask].double().numpy()
    corr = np.array([_corr(P[:, c].ravel(), G[:, c].ravel()) for c in (0, 1)])
    shrink = np.full(2, np.nan)  # NaN for an empty true mask (a view hidden entirely)
    if P.shape[-1]:
        with np.errstate(invalid="ignore", divide="ignore"):
            shrink = np.abs(P).mean(axis=(0, 2)) / np.abs(G).mean(axis=(0, 2))
    return FieldCheck(iou, bool(vote.found), err, kp_np.std(0), spread_voted, corr, shrink)


def summarise(checks: Sequence[FieldCheck]) -> dict[str, float]:
    """Medians over views (the voted figures over the views where voting found keypoints).

    Args:
        checks: one FieldCheck per view (at least one).

    Returns:
        ``views``, ``found`` (fraction), ``mask_iou``, ``keypoint_error_px``,
        ``spread_true_u``/``_v``, ``spread_voted_u``/``_v``, ``corr_x``/``_y``,
        ``shrink_x``/``_y``.
    """
    if not checks:
        raise ValueError("checks: expected at least one view, got none")
    found = [c for c in checks if c.found]

    def med(values) -> float:
        v = np.asarray(list(values), np.float64)
        v = v[np.isfinite(v)]
        return float(np.median(v)) if v.size else float("nan")

    out = {"views": float(len(checks)), "found": len(found) / len(checks)}
    out["mask_iou"] = med(c.mask_iou for c in checks)
    out["keypoint_error_px"] = med(c.keypoint_error_px for c in found)
    for i, axis in enumerate("uv"):
        out[f"spread_true_{axis}"] = med(c.spread_true[i] for c in checks)
        out[f"spread_voted_{axis}"] = med(c.spread_voted[i] for c in found)
    for i, axis in enumerate("xy"):
        out[f"corr_{axis}"] = med(c.corr[i] for c in checks)
        out[f"shrink_{axis}"] = med(c.shrink[i] for c in checks)
    return out
