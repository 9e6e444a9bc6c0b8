"""The compared methods, each a ``PoseEstimator`` around one trained two-view estimator.

=============================  =============================================================
``monocular``                  PVNet voting + EPnP/iterative PnP on the reference view
``late_fusion_svd``            voted 2D keypoints of both views, triangulated, plain SVD
``late_fusion_soft_ransac``    the same, soft RANSAC (our solver)
``ours_coarse``                ours, coarse level only (ablation)
``ours``                       ours, coarse + fine (the paper's method)
``ours_svd``                   ours with plain SVD instead of soft RANSAC at both levels
=============================  =============================================================

All share the trained estimator's weights (the baselines its feature net; the ablations are
copies with another config), so they see the same features.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from estimator.baselines import LateFusionBaseline, MonocularBaseline
from estimator.model import TwoViewEstimator
from estimator.types import PoseEstimator

if TYPE_CHECKING:
    from estimator.evaluation.config import EvalConfig

__all__ = ["METHODS", "make_methods"]

METHODS = (
    "monocular",
    "late_fusion_svd",
    "late_fusion_soft_ransac",
    "ours_coarse",
    "ours",
    "ours_svd",
)
"""Method names, in the order of the tables."""


def _variant(estimator: TwoViewEstimator, **changes: Any) -> TwoViewEstimator:
    """A copy of ``estimator`` with config ``changes``, its weights and run-time settings."""
    config = dataclasses.replace(estimator.config, **changes)
    model = TwoViewEstimator(config, estimator.object_model)
    missing, _ = model.load_state_dict(estimator.state_dict(), strict=False)
    if missing:
        raise RuntimeError(f"ablation {changes}: weights missing for {missing[:3]}")
    model.set_run_settings(**estimator.run_settings())
    return model.to(estimator.keypoints_obj.device).eval()


def make_methods(
    estimator: TwoViewEstimator, config: EvalConfig, pvnet: TwoViewEstimator | None = None
) -> dict[str, PoseEstimator]:
    """Every method of ``config.methods`` around one trained estimator.

    Args:
        estimator: the trained estimator.
        config: evaluation settings (methods, voting hypotheses, seed).
        pvnet: a separately trained PVNet (``objective="pvnet"``) the baselines run on, with
            its own localisation and crops; None: the baselines use ``estimator``'s feature
            network (the joint loss's segmentation and vector-field heads).

    Returns:
        ``{name: estimator}`` in the order of ``config.methods``; each is used through
        ``encode_reference(view)`` and ``estimate(ref, query_view, T_query_ref)``.
    """
    nh, seed = config.num_hypotheses, config.seed
    if pvnet is not None and pvnet.config.objective != "pvnet":
        raise ValueError(
            f"pvnet: expected a 'pvnet' objective network, got {pvnet.config.objective!r}"
        )
    if estimator.config.objective != "joint":
        raise ValueError("estimator: expected the two-view estimator; give a PVNet as pvnet=")
    base = estimator if pvnet is None else pvnet
    out: dict[str, PoseEstimator] = {}
    for name in config.methods:
        if name == "monocular":
            out[name] = MonocularBaseline(base, nh, seed)
        elif name == "late_fusion_svd":
            out[name] = LateFusionBaseline(base, "svd", nh, seed)
        elif name == "late_fusion_soft_ransac":
            out[name] = LateFusionBaseline(base, "soft_ransac", nh, seed)
        elif name == "ours":
            out[name] = _variant(estimator, use_fine=True)
        elif name == "ours_coarse":
            out[name] = _variant(estimator, use_fine=False)
        elif name == "ours_svd":
            out[name] = _variant(estimator, solver="svd", use_fine=True)
        else:
            raise ValueError(f"config.methods: unknown method {name!r}; expected one of {METHODS}")
    return out
