"""The late-fusion baseline: both views' voted 2D keypoints, triangulated, then our solver."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np

from estimator.baselines.base import FeatureBaseline
from estimator.baselines.pnp import late_fusion
from estimator.imaging import check_rgb, check_same_camera
from estimator.model.starts import localisation_starts
from estimator.solver import GAMMA1, GAMMA2
from estimator.types import Estimate, Reference, View

if TYPE_CHECKING:
    from estimator.model import TwoViewEstimator

__all__ = ["LateFusionBaseline"]


class LateFusionBaseline(FeatureBaseline):
    """PVNet 2D keypoints in both views, triangulated, then our solver (a ``PoseEstimator``).

    Args:
        estimator: a trained ``TwoViewEstimator``; its feature net and solver settings
            (``gamma1``, ``gamma2`` of its config; ``estimator.solver``'s defaults where absent).
        solver: ``"svd"`` or ``"soft_ransac"``.
        num_hypotheses: voting hypotheses per keypoint.
        seed: voting seed.
    """

    kind = "late-fusion"
    """The protocol's label."""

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

    def estimate(
        self,
        ref: Reference,
        query: View,
        T_query_ref: np.ndarray,
        *,
        center: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Estimate:
        """Pose in the reference camera from both views' voted, triangulated keypoints.

        Args:
            ref: from :meth:`encode_reference`.
            query: the query view (``rgb`` of the reference's size, the reference's ``K``);
                encoded here with the estimator's feature net.
            T_query_ref: (4, 4) rigid reference-to-query camera transform, metres.
            center: (3,) where a not-found placeholder is put, reference camera, metres;
                None: ``ref.center_ref``.
            rng: unused (voting is seeded by ``seed``).

        Returns:
            Estimate whose ``keypoints_ref`` are the triangulated keypoints (spread zeros);
            ``Estimate.not_found`` when a mask is empty or triangulation or the solver fails.
        """
        ref_rgb, K, T_query_ref = self._check(ref, T_query_ref, center)
        query_rgb = check_rgb("query.rgb", query.rgb)
        if query_rgb.shape != ref_rgb.shape:
            raise ValueError(
                f"query.rgb: expected shape {ref_rgb.shape} (as ref.view.rgb), "
                f"got {query_rgb.shape}"
            )
        check_same_camera(query.K, K)
        starts = localisation_starts(self.estimator, ref, query, T_query_ref)  # as ours
        best = None
        for start in starts:
            est = self._fuse(start, query, K, T_query_ref)
            if est is not None and (best is None or est.confidence > best.confidence):
                best = est
        return self._not_found(ref, center) if best is None else best

    def _fuse(
        self, ref: Reference, query: View, K: np.ndarray, T_query_ref: np.ndarray
    ) -> Estimate | None:
        """The estimate from the reference cut as ``ref`` is; None where a step fails."""
        v_ref = self._vote(ref.features, K)
        if v_ref is None or not v_ref.found:
            return None
        v_query = self._vote(self.estimator.encode_query(ref, query, T_query_ref), K)
        if v_query is None or not v_query.found:
            return None
        res = late_fusion(
            v_ref.keypoints,
            v_query.keypoints,
            K,
            T_query_ref,
            self.keypoints_obj,
            self.solver,
            self.gamma1,
            self.gamma2,
        )
        if not res.found:
            return None
        conf = float(np.sqrt(v_ref.confidence.mean() * v_query.confidence.mean()))
        return Estimate(
            res.T_ref_obj, res.keypoints_ref, np.zeros(len(res.keypoints_ref)), conf, True
        )
