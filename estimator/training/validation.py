"""Validation of the estimator during training: ADD(-S) < 0.1 d accuracy and mean losses.

Only rank 0 validates; :func:`validate` runs the network on held-out pairs with the initial
centre from the predicted mask (as at test time) and scores the coarse and the final poses;
a "pvnet" objective network is scored by PVNet's voting + PnP on the reference crop.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch.utils.data import DataLoader

from estimator import metrics
from estimator.model import TwoViewEstimator
from estimator.training.inputs import batch_to_model

__all__ = ["ValResult", "mean_found", "validate"]


class ValResult(NamedTuple):
    """One validation pass.

    Attributes:
        accuracy: fraction of pairs with ADD(-S) < 0.1 d (coarse + fine).
        accuracy_coarse: the same for the coarse level alone.
        mean_add: mean ADD(-S) of the pairs with a pose, metres (``inf`` where none has one;
            :func:`mean_found`).
        losses: mean of every loss term.
        num_pairs: pairs evaluated.
    """

    accuracy: float
    accuracy_coarse: float
    mean_add: float
    losses: dict[str, float]
    num_pairs: int


def mean_found(errors: np.ndarray) -> float:
    """Mean of the finite errors (the pairs with a pose); ``inf`` where none is finite.

    A pair without a pose is scored ``inf``; a plain mean would then be ``inf`` (or NaN) for
    every run that misses a pair, and the checkpoint ties it breaks would never break. It
    only breaks ties of accuracy, where a checkpoint that finds fewer pairs may look better.

    Args:
        errors: (N,) ADD(-S) errors, metres; ``inf`` where a pair has no pose.

    Example:
        >>> mean_found(np.array([0.5, np.inf, 1.5])), mean_found(np.array([np.inf]))
        (1.0, inf)
    """
    e = np.asarray(errors, np.float64)
    found = np.isfinite(e)
    return float(e[found].mean()) if found.any() else float("inf")


def _pvnet_poses(model: TwoViewEstimator, out) -> np.ndarray:
    """(B, 4, 4) PVNet poses of a batch (NaN where nothing is found).

    Keypoints voted in each reference crop's maps, then EPnP + iterative PnP through the
    intrinsics of those maps (``TwoViewEstimator.field_intrinsics``: the crop's, for this
    feature net's full-resolution maps; another net's maps could be coarser).
    """
    from estimator.baselines.pnp import monocular_pnp
    from estimator.baselines.voting import vote_keypoints_2d

    kp_obj = model.keypoints_obj.double().cpu().numpy()
    K = out.K.double().cpu().numpy()
    poses = np.full((len(K), 4, 4), np.nan)
    for b in range(len(K)):
        field = out.ref.vertex_field[b].float()
        vote = vote_keypoints_2d(out.ref.seg_logits[b].float(), field)
        if vote.found:
            K_field = model.field_intrinsics(K[b], (field.shape[-1], field.shape[-2]))
            pnp = monocular_pnp(vote.keypoints, kp_obj, K_field)
            if pnp.found:
                poses[b] = pnp.T_cam_obj
    return poses


@torch.no_grad()
def validate(
    model: TwoViewEstimator, loader: DataLoader, device: torch.device, k: float = 0.1
) -> ValResult:
    """ADD(-S) < k d accuracy and mean losses on a validation loader (predicted-mask centre).

    Args:
        model: the (unwrapped) estimator; put in eval mode for the pass, then restored.
        loader: batches of ``data.PairSample``.
        device: where to run.
        k: success threshold as a fraction of the diameter.

    Returns:
        ValResult.
    """
    was_training = model.training
    model.eval()
    obj = model.object_model
    # validation selects checkpoints only: the training subsample of surface points suffices
    # (the evaluation scores on all mesh vertices, as the BOP toolkit does)
    scorer = metrics.PoseScorer(obj.points, bool(obj.is_symmetric), float(obj.diameter))
    errs, errs_c, sums, n_batches = [], [], {}, 0
    try:
        for batch in loader:
            inp, tgt = batch_to_model(batch, model, device, None)
            out = model(inp)
            terms = model.loss(out, tgt)
            for name, v in terms._asdict().items():
                sums[name] = sums.get(name, 0.0) + float(v)
            n_batches += 1
            T_gt = tgt.T_ref_obj.double().cpu().numpy()
            if out.coarse is None:  # the "pvnet" objective: PVNet's voting + PnP on the crop
                T_pvnet = _pvnet_poses(model, out)
                levels = ((T_pvnet, errs), (T_pvnet, errs_c))
            else:
                levels = ((out.T_ref_obj, errs), (out.coarse.solver.T_ref_obj, errs_c))
            for T_est, dst in levels:
                T_np = T_est.double().cpu().numpy() if torch.is_tensor(T_est) else T_est
                for b in range(len(T_gt)):
                    ok = np.all(np.isfinite(T_np[b]))
                    dst.append(scorer.error(T_np[b], T_gt[b]) if ok else float("inf"))
    finally:
        model.train(was_training)
    if not errs:
        return ValResult(float("nan"), float("nan"), float("nan"), {}, 0)
    e, ec = np.asarray(errs), np.asarray(errs_c)
    return ValResult(
        float(np.mean(metrics.add_success(e, model.diameter, k))),
        float(np.mean(metrics.add_success(ec, model.diameter, k))),
        mean_found(e),
        {name: v / n_batches for name, v in sums.items()},
        len(errs),
    )
