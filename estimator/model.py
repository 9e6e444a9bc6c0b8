"""``TwoViewEstimator``: the paper's coarse-to-fine two-view estimator (Section III).

Pipeline of :meth:`TwoViewEstimator.forward` (identical in train and eval mode; only BatchNorm
differs):

1. ``FeatureNet`` on both images -> full/quarter features, segmentation, vector field.
2. Initial centre: the centroid of the predicted reference mask (pixels weighted by
   ``relu(p - 0.5)``, detached), unprojected at ``config.prior_depth``; or ``center_ref`` when
   the caller gives one (training may pass the ground-truth centre jittered by a few cm so
   the coarse level sees the object while the segmentation is still untrained).
3. Coarse volume (``config.coarse_shape`` cells of ``config.coarse_spacing``) around the centre,
   3D head -> per-keypoint log-probabilities -> soft-argmax keypoints -> solver.
4. Fine volume around the coarse estimate's object centre (``T_ref_obj`` applied to the
   object's centre keypoint, detached), range ``config.fine_range_factor * diameter``, a head
   with one conv layer fewer -> keypoints -> solver.

:meth:`predict` is the numpy boundary (checks, resizing, confidence, ``found``);
:meth:`save` / :meth:`load` keep weights, config and the object's keypoints/diameter/symmetries
in a file that ``torch.load(path, weights_only=True)`` reads.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from estimator import geometry, keypoints, manifest, solver, volume
from estimator.features import FeatureNet, ViewFeatures, normalize_rgb
from estimator.types import Estimate, same_object

CHECKPOINT_FORMAT = "stereopose.estimator/1"


# ----------------------------------------------------------------------------- config


@dataclass(frozen=True)
class EstimatorConfig:
    """Every setting of the estimator (sizes in pixels, lengths in metres)."""

    image_width: int = 160
    """W of the network input, pixels; ``predict`` resizes any image to it."""
    image_height: int = 120
    """H of the network input, pixels."""
    prior_depth: float = 0.6
    """Depth (metres) at which the mask centroid is unprojected: the dataset's mean object depth."""
    num_keypoints: int = 9
    """N keypoints per object (8 FPS + centre), must match the object's keypoints."""

    feature_width: int = 16
    """Channels of the first ResNet stage (64 = ResNet-18)."""
    feature_blocks: tuple[int, int, int, int] = (2, 2, 2, 2)
    """BasicBlocks per ResNet stage ((2, 2, 2, 2) = ResNet-18)."""
    feature_output_stride: int = 8
    """Output stride of the encoder, 8 (PVNet) or 16."""
    quarter_channels: int = 16
    """C_q, channels of the quarter-resolution features sampled into the volume."""
    full_channels: int = 16
    """C_f, channels of the full-resolution features sampled into the volume."""

    coarse_shape: tuple[int, int, int] = (16, 16, 16)
    """(D, H, W) cells of the coarse grid (along the reference camera's z, y, x)."""
    coarse_spacing: float = 0.03
    """Coarse cell edge, metres (the grid spans ``coarse_shape * coarse_spacing``)."""
    use_fine: bool = True
    """Run the fine level; False gives the coarse-only ablation."""
    fine_range_factor: float = 1.5
    """Edge of the fine cube = ``fine_range_factor * diameter`` (metres)."""
    fine_shape: tuple[int, int, int] | None = (16, 16, 16)
    """Fine cells; None: ``ceil(range / fine_spacing)`` per axis for the object."""
    fine_spacing: float | None = None
    """Fine cell edge, metres; None: ``range / fine_shape`` (one of the two must be None)."""
    coarse_sigma_cells: float = 1.0
    """Std of the coarse Gaussian target heatmaps, in coarse cells."""
    fine_sigma_cells: float = 1.0
    """Std of the fine Gaussian target heatmaps, in fine cells."""
    head_hidden: int = 32
    """Channels of the hidden 3D conv layers of the keypoint heads."""
    coarse_head_layers: int = 3
    """Conv3d + BN + ReLU layers of the coarse head (the paper: 3)."""
    fine_head_layers: int = 2
    """Conv3d + BN + ReLU layers of the fine head (the paper: one fewer)."""
    fill_value: float = 0.0
    """Feature value of cells projecting outside an image or behind a camera."""

    solver: str = "soft_ransac"
    """Pose from the keypoints: "soft_ransac" (paper) or "svd" (all keypoints, ablation)."""
    gamma1: float = 300.0
    """Soft-inlier sharpness, 1/metres: ``sigmoid(gamma1 * (gamma2 - d))``."""
    gamma2: float = 0.02
    """Soft-inlier distance threshold, metres."""

    beta1: float = 1.0
    """Weight of the pose loss (per level)."""
    beta2: float = 10.0
    """Weight of the smooth-L1 keypoint loss (per level; keypoints in metres)."""
    beta3: float = 1.0
    """Weight of the KL heatmap loss (per level)."""
    alpha: float = 0.1
    """Weight of the rotation term ``|R_hat R^T - I|_F`` inside the pose loss."""
    keypoint_l1_beta: float = 0.01
    """Smooth-L1 transition of the keypoint loss, metres."""
    seg_weight: float = 1.0
    """Weight of the segmentation BCE (both views)."""
    vertex_weight: float = 1.0
    """Weight of PVNet's vector-field smooth-L1 inside the mask (both views)."""
    min_mask_pixels: int = 8
    """``predict`` reports ``found=False`` when fewer reference pixels have p > 0.5."""

    PRESETS: ClassVar[tuple[str, ...]] = ("paper", "fast", "tiny")

    def __post_init__(self) -> None:
        for name in ("image_width", "image_height", "num_keypoints", "feature_width"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected a positive int, got {getattr(self, name)}")
        for name in ("prior_depth", "coarse_spacing", "fine_range_factor", "gamma1"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a positive value, got {getattr(self, name)}")
        if len(self.coarse_shape) != 3 or min(self.coarse_shape) < 1:
            raise ValueError(f"coarse_shape: expected (D, H, W) positive, got {self.coarse_shape}")
        if (self.fine_shape is None) == (self.fine_spacing is None):
            raise ValueError(
                "fine_shape, fine_spacing: expected exactly one to be None, got "
                f"{self.fine_shape}, {self.fine_spacing}"
            )
        if self.solver not in ("soft_ransac", "svd"):
            raise ValueError(f"solver: expected 'soft_ransac' or 'svd', got {self.solver!r}")
        if self.fine_head_layers < 1 or self.coarse_head_layers < 1:
            raise ValueError("coarse_head_layers, fine_head_layers: expected >= 1")

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> EstimatorConfig:
        """A named configuration, optionally with fields replaced.

        Args:
            name: "paper" (640x480, ResNet-18 width, coarse 1 cm over a 0.6 m cube = 60^3,
                fine 0.5 cm over ``1.5 * diameter``), "fast" (sized for a 2-core CPU: 160x120,
                coarse 16^3 at 3 cm (a 0.48 m cube: 3.4x fewer cells than 24^3 at 2.5 cm, so a
                training step is affordable on the CPU), fine 16^3 over ``1.5 * diameter``,
                16-channel features)
                or "tiny" (64x48, 8^3 grids; for tests).
            **overrides: fields to replace.

        Returns:
            The config.
        """
        if name == "paper":
            base = cls(
                image_width=640,
                image_height=480,
                feature_width=64,
                quarter_channels=64,
                full_channels=32,
                coarse_shape=(60, 60, 60),
                coarse_spacing=0.01,
                fine_shape=None,
                fine_spacing=0.005,
                head_hidden=32,
                gamma2=0.01,
            )
        elif name == "fast":
            base = cls()
        elif name == "tiny":
            base = cls(
                image_width=64,
                image_height=48,
                feature_width=8,
                feature_blocks=(1, 1, 1, 1),
                quarter_channels=8,
                full_channels=8,
                coarse_shape=(8, 8, 8),
                coarse_spacing=0.05,
                fine_shape=(8, 8, 8),
                head_hidden=8,
                min_mask_pixels=2,
            )
        else:
            raise ValueError(f"name: expected one of {cls.PRESETS}, got {name!r}")
        return dataclasses.replace(base, **overrides)

    def fine_grid(self, diameter: float) -> tuple[tuple[int, int, int], float]:
        """Shape and spacing of the fine grid for an object.

        Args:
            diameter: the object's diameter, metres.

        Returns:
            ((D, H, W), spacing in metres) covering ``fine_range_factor * diameter`` per axis.
        """
        extent = self.fine_range_factor * diameter
        if self.fine_spacing is None:
            shape = tuple(int(s) for s in self.fine_shape)
            return shape, extent / max(shape)
        n = max(2, math.ceil(extent / self.fine_spacing - 1e-6))  # no extra cell from rounding
        return (n, n, n), float(self.fine_spacing)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the fields (tuples as lists) for checkpoints."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EstimatorConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"config: unknown fields {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


# ----------------------------------------------------------------------------- records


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
    """A batch of pairs at the config size.

    Attributes:
        ref_rgb: (B, 3, H, W) reference images, float, :func:`normalize_rgb`-normalised.
        query_rgb: (B, 3, H, W) query images, same normalisation.
        K: (B, 3, 3) intrinsics of both images at the config size (W x H).
        T_query_ref: (B, 4, 4) reference-camera to query-camera transform, metres.
        center_ref: (B, 3) initial centre in the reference camera, metres, or None (then the
            mask centroid at the prior depth).
    """

    ref_rgb: torch.Tensor
    query_rgb: torch.Tensor
    K: torch.Tensor
    T_query_ref: torch.Tensor
    center_ref: torch.Tensor | None = None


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
        coarse: the coarse level.
        fine: the fine level, or None when ``config.use_fine`` is False.
        T_ref_obj: (B, 4, 4) final object pose in the reference camera.
        K: (B, 3, 3) the input intrinsics (for the vector-field targets).
        T_query_ref: (B, 4, 4) the input relative pose.
    """

    ref: ViewFeatures
    query: ViewFeatures
    center_ref: torch.Tensor
    coarse: LevelOutput
    fine: LevelOutput | None
    T_ref_obj: torch.Tensor
    K: torch.Tensor
    T_query_ref: torch.Tensor


class EstimatorTargets(NamedTuple):
    """Ground truth of a batch at the config size.

    Attributes:
        T_ref_obj: (B, 4, 4) object pose in the reference camera, metres.
        mask_ref: (B, H, W) bool object mask of the reference image (the visible mask is
            what PVNet trains on).
        mask_query: (B, H, W) bool object mask of the query image.
    """

    T_ref_obj: torch.Tensor
    mask_ref: torch.Tensor
    mask_query: torch.Tensor


class LossTerms(NamedTuple):
    """Every loss term (scalars); ``total`` is the weighted sum that is minimised.

    Attributes:
        total: beta1 * pose + beta2 * keypoint + beta3 * kl (both levels)
            + seg_weight * seg + vertex_weight * vertex.
        pose_coarse, keypoint_coarse, kl_coarse: the coarse level's unweighted terms.
        pose_fine, keypoint_fine, kl_fine: the fine level's (0 without the fine level).
        seg: BCE of the segmentation logits, mean over both views.
        vertex: PVNet vector-field smooth-L1 inside the mask, mean over both views.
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


# ----------------------------------------------------------------------------- model


def _as_array(x: Any, name: str) -> np.ndarray:
    try:
        return np.asarray(x)
    except Exception as e:  # noqa: BLE001 - any conversion failure is a bad argument
        raise ValueError(f"{name}: expected an array, got {type(x).__name__}") from e


class TwoViewEstimator(nn.Module):
    """The two-view geometric-volume pose estimator for one object.

    Args:
        config: the settings.
        object_model: an ``ObjectModel`` (or anything with ``name``, ``obj_id``, ``keypoints``
            (N, 3) metres, ``points`` (M, 3), ``diameter``, ``symmetries`` (S, 4, 4),
            ``is_symmetric``).
    """

    def __init__(self, config: EstimatorConfig, object_model: Any):
        super().__init__()
        kp = np.array(object_model.keypoints, dtype=np.float64)  # a writable copy
        if kp.shape != (config.num_keypoints, 3):
            raise ValueError(
                f"object_model.keypoints: expected ({config.num_keypoints}, 3), got {kp.shape}"
            )
        self.config = config
        self.object_model = object_model
        self.diameter = float(object_model.diameter)
        self.register_buffer("keypoints_obj", torch.as_tensor(kp, dtype=torch.float32))
        sym = np.array(object_model.symmetries, dtype=np.float64).reshape(-1, 4, 4)
        self.register_buffer("symmetries", torch.as_tensor(sym, dtype=torch.float32))
        self.feature_net = FeatureNet(
            num_keypoints=config.num_keypoints,
            width=config.feature_width,
            blocks=tuple(config.feature_blocks),
            output_stride=config.feature_output_stride,
            quarter_channels=config.quarter_channels,
            full_channels=config.full_channels,
        )
        per_view = config.full_channels + config.quarter_channels + 1  # features + mask
        self.coarse_head = keypoints.KeypointHead(
            2 * per_view, config.num_keypoints, config.head_hidden, config.coarse_head_layers
        )
        self.fine_shape, self.fine_spacing = config.fine_grid(self.diameter)
        self.fine_head = (
            keypoints.KeypointHead(
                2 * per_view, config.num_keypoints, config.head_hidden, config.fine_head_layers
            )
            if config.use_fine
            else None
        )
        for head in (self.coarse_head, self.fine_head):  # NDHWC: oneDNN's layout, no reorders
            if head is not None:
                head.to(memory_format=torch.channels_last_3d)

    # ------------------------------------------------------------------ forward

    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H) of the network input, pixels."""
        return self.config.image_width, self.config.image_height

    def initial_center(self, seg_logits: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
        """Centroid of the predicted mask unprojected at the prior depth (no gradient).

        Pixels are weighted by ``relu(sigmoid(logit) - 0.5)``, so background pixels below
        0.5 do not pull the centroid; with an empty mask the principal point is used.

        Args:
            seg_logits: (B, 1, H, W) segmentation logits of the reference view.
            K: (B, 3, 3) intrinsics at that size.

        Returns:
            center_ref: (B, 3) reference camera frame, metres.
        """
        with torch.no_grad():
            B, _, H, W = seg_logits.shape
            w = (torch.sigmoid(seg_logits[:, 0].float()) - 0.5).clamp_min(0)  # (B, H, W)
            v, u = torch.meshgrid(
                torch.arange(H, dtype=w.dtype, device=w.device),
                torch.arange(W, dtype=w.dtype, device=w.device),
                indexing="ij",
            )
            total = w.sum((1, 2))  # (B,)
            uc = (w * u).sum((1, 2)) / total.clamp_min(1e-6)  # (B,)
            vc = (w * v).sum((1, 2)) / total.clamp_min(1e-6)  # (B,)
            empty = total < 1e-6
            uc = torch.where(empty, K[:, 0, 2].to(w.dtype), uc)
            vc = torch.where(empty, K[:, 1, 2].to(w.dtype), vc)
            uv = torch.stack([uc, vc], -1)[:, None].to(K.dtype)  # (B, 1, 2)
            depth = torch.full_like(uv[..., 0], self.config.prior_depth)  # (B, 1)
            return geometry.unproject(uv, depth, K)[:, 0]  # (B, 3)

    def _head(self, head: nn.Module, vol: torch.Tensor) -> torch.Tensor:
        # PyTorch's CPU conv3d picks its slow native kernel instead of oneDNN when
        # N * C_in * D * H <= 20480 (ConvParams::use_mkldnn), e.g. batch 1 with 32 channels on
        # 24^3 cells; a batch of 2 takes oneDNN and is ~2.5x faster in total (measured, 1 thread:
        # 116 ms -> 43 ms for the 24^3 coarse head). Duplicating the sample changes no result
        # (eval BN uses running stats; train BN sees the same mean and variance), only the kernel.
        vol = vol.contiguous(memory_format=torch.channels_last_3d)  # layout only
        B, _, D, H, _ = vol.shape
        if B == 1 and vol.device.type == "cpu":
            c_min = min(m.in_channels for m in head.modules() if isinstance(m, nn.Conv3d))
            if c_min * D * H <= 20480:
                return head(vol.expand(2, -1, -1, -1, -1))[:1]
        return head(vol)

    def _soft_inliers(self, T_ref_obj: torch.Tensor, keypoints_ref: torch.Tensor) -> torch.Tensor:
        """Soft inlier count (B,) in [0, N] of poses (B, 4, 4) against keypoints (B, N, 3)."""
        kp_obj = self.keypoints_obj.to(T_ref_obj.dtype).expand(T_ref_obj.shape[0], -1, -1)
        d = (geometry.transform_points(T_ref_obj, kp_obj) - keypoints_ref).norm(dim=-1)  # (B, N)
        return torch.sigmoid(self.config.gamma1 * (self.config.gamma2 - d)).sum(-1)

    def _level(
        self,
        head: nn.Module,
        center_ref: torch.Tensor,
        shape: tuple[int, int, int],
        spacing: float,
        views: list,
    ) -> LevelOutput:
        cells = volume.make_grid(center_ref, shape, spacing)  # (B, D, H, W, 3)
        vol = volume.build_volume(views, self.image_size, cells, self.config.fill_value)
        log_probs = self._head(head, vol)  # (B, N, D, H, W)
        kps, spread = keypoints.soft_argmax(log_probs, cells)  # (B, N, 3), (B, N)
        kp_obj = self.keypoints_obj.to(kps.dtype).expand(kps.shape[0], -1, -1)  # (B, N, 3)
        if self.config.solver == "soft_ransac":
            sol = solver.soft_ransac(kps, kp_obj, self.config.gamma1, self.config.gamma2)
        else:
            T = solver.svd_pose(kps, kp_obj)  # (B, 4, 4)
            inl = self._soft_inliers(T, kps)  # (B,)
            ones = inl.new_ones(inl.shape[0], 1)
            sol = solver.SolverOutput(T, T[:, None], inl[:, None], ones, inl)
        return LevelOutput(cells, log_probs, kps, spread, sol, float(spacing))

    def forward(self, batch: EstimatorInput) -> EstimatorOutput:
        """Coarse-to-fine estimate for a batch of pairs at the config size.

        Args:
            batch: the input (see :class:`EstimatorInput`).

        Returns:
            EstimatorOutput with every intermediate the losses need.
        """
        B = batch.ref_rgb.shape[0]
        H, W = self.config.image_height, self.config.image_width
        for name in ("ref_rgb", "query_rgb"):
            x = getattr(batch, name)
            if tuple(x.shape) != (B, 3, H, W):
                raise ValueError(f"batch.{name}: expected ({B}, 3, {H}, {W}), got {tuple(x.shape)}")
        feats = self.feature_net(torch.cat([batch.ref_rgb, batch.query_rgb], 0))
        ref = ViewFeatures(*(f[:B] for f in feats))
        query = ViewFeatures(*(f[B:] for f in feats))
        return self.forward_features(ref, query, batch.K, batch.T_query_ref, batch.center_ref)

    def forward_features(
        self,
        ref: ViewFeatures,
        query: ViewFeatures,
        K: torch.Tensor,
        T_query_ref: torch.Tensor,
        center_ref: torch.Tensor | None = None,
    ) -> EstimatorOutput:
        """The 3D part of :meth:`forward` on already computed features (same arguments)."""
        B = K.shape[0]
        eye = torch.eye(4, dtype=K.dtype, device=K.device).expand(B, 4, 4)
        views = [
            ([ref.full, ref.quarter, torch.sigmoid(ref.seg_logits)], K, eye),
            ([query.full, query.quarter, torch.sigmoid(query.seg_logits)], K, T_query_ref),
        ]
        center = self.initial_center(ref.seg_logits, K) if center_ref is None else center_ref
        center = center.to(K.dtype)
        coarse = self._level(
            self.coarse_head,
            center,
            tuple(self.config.coarse_shape),
            self.config.coarse_spacing,
            views,
        )
        fine = None
        T_final = coarse.solver.T_ref_obj
        if self.fine_head is not None:
            c_obj = self.keypoints_obj[-1].to(K.dtype).expand(B, 1, 3)  # (B, 1, 3)
            fine_center = geometry.transform_points(T_final.detach(), c_obj)[:, 0]  # (B, 3)
            fine = self._level(
                self.fine_head, fine_center, self.fine_shape, self.fine_spacing, views
            )
            T_final = fine.solver.T_ref_obj
        return EstimatorOutput(ref, query, center, coarse, fine, T_final, K, T_query_ref)

    # ------------------------------------------------------------------ loss

    def _keypoint_targets(self, T_gt: torch.Tensor, keypoints_pred: torch.Tensor) -> torch.Tensor:
        """True keypoints (B, N, 3) under the symmetry closest to the prediction.

        For an object with symmetries ``S_s`` every ``T_gt @ S_s`` is a correct pose; its
        keypoints differ, so each level is supervised with the set nearest (mean distance) to
        its own (detached) prediction. With only the identity this is ``T_gt`` applied to the
        object keypoints.
        """
        B = T_gt.shape[0]
        T_sym = T_gt[:, None] @ self.symmetries.to(T_gt.dtype)  # (B, S, 4, 4)
        kp_obj = self.keypoints_obj.to(T_gt.dtype).expand(*T_sym.shape[:2], -1, -1)  # (B,S,N,3)
        kp_sym = geometry.transform_points(T_sym, kp_obj)  # (B, S, N, 3)
        if kp_sym.shape[1] == 1:
            return kp_sym[:, 0]
        d = (kp_sym - keypoints_pred.detach()[:, None]).norm(dim=-1).mean(-1)  # (B, S)
        return kp_sym[torch.arange(B, device=d.device), d.argmin(1)]  # (B, N, 3)

    def _level_loss(
        self, level: LevelOutput, T_gt: torch.Tensor, sigma_cells: float
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        c = self.config
        kp_gt = self._keypoint_targets(T_gt, level.keypoints)  # (B, N, 3)
        target = keypoints.gaussian_heatmap(level.cells, kp_gt, sigma_cells * level.spacing)
        kl = keypoints.kl_loss(level.log_probs, target)
        kpt = keypoints.keypoint_loss(level.keypoints, kp_gt, c.keypoint_l1_beta)
        pose = solver.pose_loss(level.solver.T_ref_obj, T_gt, c.alpha, self.symmetries).mean()
        return pose, kpt, kl

    def _view_losses(
        self, feats: ViewFeatures, mask: torch.Tensor, kp_cam: torch.Tensor, K: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Segmentation BCE and PVNet's vector-field smooth-L1 over the mask's pixels.

        The field loss is evaluated at the mask's pixels only (the same value as PVNet's
        masked mean over the whole image, without building the (B, 2N, H, W) target).
        """
        m = mask.to(feats.seg_logits.dtype)  # (B, H, W)
        seg = F.binary_cross_entropy_with_logits(feats.seg_logits[:, 0], m)
        uv, _ = geometry.project(kp_cam, K)  # (B, N, 2)
        b, v, u = mask.nonzero(as_tuple=True)  # (P,) each
        if b.numel() == 0:
            return seg, feats.vertex_field.sum() * 0.0
        pix = torch.stack([u, v], -1).to(uv.dtype)  # (P, 2)
        d = uv[b] - pix[:, None]  # (P, N, 2)
        target = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-6)  # (P, N, 2) unit vectors
        pred = feats.vertex_field.permute(0, 2, 3, 1)[b, v, u]  # (P, 2N)
        vertex = F.smooth_l1_loss(pred, target.reshape(pred.shape))  # mean over P and 2N
        return seg, vertex

    def loss(self, outputs: EstimatorOutput, targets: EstimatorTargets) -> LossTerms:
        """The paper's joint loss of both levels plus the segmentation and vector-field losses.

        Per level: pose loss (``solver.pose_loss``, minimum over the object's symmetries),
        smooth-L1 keypoint loss and KL to Gaussian heatmaps of ``sigma_cells * spacing``, the
        keypoint targets taken under the symmetry nearest to that level's prediction. Per view:
        segmentation BCE and the vector-field smooth-L1 inside the target mask.

        Args:
            outputs: from :meth:`forward`.
            targets: ground truth at the config size.

        Returns:
            LossTerms (scalars).
        """
        c = self.config
        T_gt = targets.T_ref_obj.to(outputs.T_ref_obj.dtype)
        B = T_gt.shape[0]
        kp_gt = geometry.transform_points(T_gt, self.keypoints_obj.to(T_gt.dtype).expand(B, -1, -1))
        pose_c, kpt_c, kl_c = self._level_loss(outputs.coarse, T_gt, c.coarse_sigma_cells)
        zero = kp_gt.new_zeros(())
        pose_f = kpt_f = kl_f = zero
        if outputs.fine is not None:
            pose_f, kpt_f, kl_f = self._level_loss(outputs.fine, T_gt, c.fine_sigma_cells)
        kp_query = geometry.transform_points(outputs.T_query_ref, kp_gt)  # (B, N, 3)
        seg_r, vert_r = self._view_losses(outputs.ref, targets.mask_ref, kp_gt, outputs.K)
        seg_q, vert_q = self._view_losses(outputs.query, targets.mask_query, kp_query, outputs.K)
        seg = 0.5 * (seg_r + seg_q)
        vertex = 0.5 * (vert_r + vert_q)
        total = (
            c.beta1 * (pose_c + pose_f)
            + c.beta2 * (kpt_c + kpt_f)
            + c.beta3 * (kl_c + kl_f)
            + c.seg_weight * seg
            + c.vertex_weight * vertex
        )
        return LossTerms(total, pose_c, kpt_c, kl_c, pose_f, kpt_f, kl_f, seg, vertex)

    # ------------------------------------------------------------------ numpy boundary

    def _check_image(self, name: str, rgb: Any) -> np.ndarray:
        a = _as_array(rgb, name)
        if a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"{name}: expected an (H, W, 3) uint8 image, got shape {a.shape}")
        if a.dtype != np.uint8:
            raise ValueError(f"{name}: expected dtype uint8, got {a.dtype}")
        if a.shape[0] < 2 or a.shape[1] < 2:
            raise ValueError(f"{name}: expected an image of at least 2x2 pixels, got {a.shape}")
        return a

    def _resize(self, rgb: np.ndarray) -> np.ndarray:
        W, H = self.image_size
        if rgb.shape[:2] == (H, W):
            return rgb
        shrink = rgb.shape[1] > W or rgb.shape[0] > H
        interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        return cv2.resize(np.ascontiguousarray(rgb), (W, H), interpolation=interp)

    def _device(self) -> torch.device:
        return self.keypoints_obj.device

    def encode_view(self, rgb: np.ndarray) -> ViewFeatures:
        """Features of one image, to reuse as ``predict(..., ref_features=...)``.

        Args:
            rgb: (H, W, 3) uint8 image of any size (resized to the config size).

        Returns:
            ViewFeatures with batch size 1 at the config size (eval mode, no gradient).
        """
        a = self._resize(self._check_image("rgb", rgb))
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                return self.feature_net(normalize_rgb(a).to(self._device()))
        finally:
            self.train(was_training)

    def _placeholder(self, center: np.ndarray) -> Estimate:
        T = np.eye(4)
        T[:3, 3] = center - self.keypoints_obj[-1].double().cpu().numpy()
        kp = self.keypoints_obj.double().cpu().numpy() + T[:3, 3]
        n = self.config.num_keypoints
        return Estimate(T, kp, np.full(n, float("inf")), 0.0, False)

    def confidence(self, out: EstimatorOutput) -> torch.Tensor:
        """Confidence in [0, 1] of each estimate, from the volumes and the soft inliers.

        ``confidence = inlier_fraction * exp(-mean_spread / (0.2 * diameter))`` where the
        inlier fraction is ``mean_i sigmoid(gamma1 * (gamma2 - d_i))`` of the keypoints under
        the final pose and ``mean_spread`` the mean std of the last level's distributions.

        Args:
            out: from :meth:`forward`.

        Returns:
            (B,) confidences.
        """
        level = out.fine if out.fine is not None else out.coarse
        inliers = self._soft_inliers(out.T_ref_obj, level.keypoints) / self.config.num_keypoints
        peaked = torch.exp(-level.spread.mean(-1) / (0.2 * self.diameter))  # (B,)
        conf = torch.nan_to_num(inliers * peaked, nan=0.0)
        return conf.clamp(0.0, 1.0)

    def predict(
        self,
        ref_rgb: np.ndarray,
        query_rgb: np.ndarray,
        K: np.ndarray,
        T_query_ref: np.ndarray,
        center: np.ndarray | None = None,
        ref_features: ViewFeatures | None = None,
    ) -> Estimate:
        """Estimate the object pose in the reference camera from two images.

        Args:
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
        ref = self._check_image("ref_rgb", ref_rgb)
        query = self._check_image("query_rgb", query_rgb)
        if ref.shape != query.shape:
            raise ValueError(
                f"query_rgb: expected the shape of ref_rgb {ref.shape}, got {query.shape}"
            )
        K = _as_array(K, "K").astype(np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K: expected shape (3, 3), got {K.shape}")
        geometry.check_intrinsics("K", K)
        if abs(np.linalg.det(K)) < 1e-12:
            raise ValueError(f"K: expected a non-singular matrix, got det(K) = {np.linalg.det(K)}")
        h, w = ref.shape[:2]
        if not (-0.5 <= K[0, 2] <= w - 0.5 and -0.5 <= K[1, 2] <= h - 0.5):
            raise ValueError(
                f"K: principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) lies outside the {w}x{h} "
                "images: K is probably for another resolution (rescale it with "
                "geometry.scale_intrinsics)"
            )
        T_query_ref = _as_array(T_query_ref, "T_query_ref").astype(np.float64)
        if T_query_ref.shape != (4, 4):
            raise ValueError(f"T_query_ref: expected shape (4, 4), got {T_query_ref.shape}")
        geometry.check_rigid("T_query_ref", T_query_ref)
        baseline = float(np.linalg.norm(T_query_ref[:3, 3]))
        if baseline <= 1e-3:
            raise ValueError(
                f"T_query_ref: expected a baseline > 1 mm between the cameras, got {baseline:.2e} m"
            )
        if center is not None:
            center = _as_array(center, "center").astype(np.float64)
            if center.shape != (3,) or not np.all(np.isfinite(center)):
                raise ValueError(f"center: expected a finite (3,) point, got {center!r}")
        W, H = self.image_size
        if ref_features is not None:
            want = (1, self.config.full_channels, H, W)
            if tuple(ref_features.full.shape) != want:
                raise ValueError(
                    f"ref_features: expected full features {want} (encode_view at the config "
                    f"size), got {tuple(ref_features.full.shape)}"
                )
        K_net = geometry.scale_intrinsics(K, W / ref.shape[1], H / ref.shape[0])
        dev = self._device()
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                return self._predict(ref, query, K_net, T_query_ref, center, ref_features, dev)
        finally:
            self.train(was_training)

    def _predict(self, ref, query, K_net, T_query_ref, center, ref_features, dev) -> Estimate:
        ref_small, query_small = self._resize(ref), self._resize(query)
        if ref_features is None:
            feats = self.feature_net(normalize_rgb(np.stack([ref_small, query_small])).to(dev))
            ref_f = ViewFeatures(*(f[:1] for f in feats))
            query_f = ViewFeatures(*(f[1:] for f in feats))
        else:
            ref_f = ref_features
            query_f = self.feature_net(normalize_rgb(query_small).to(dev))
        K_t = torch.as_tensor(K_net, dtype=torch.float32, device=dev)[None]  # (1, 3, 3)
        T_t = torch.as_tensor(T_query_ref, dtype=torch.float32, device=dev)[None]  # (1, 4, 4)
        if center is None:
            center_t = self.initial_center(ref_f.seg_logits, K_t)  # (1, 3)
        else:
            center_t = torch.as_tensor(center, dtype=torch.float32, device=dev)[None]
        n_mask = int((ref_f.seg_logits[0, 0] > 0).sum())  # sigmoid > 0.5
        if n_mask < self.config.min_mask_pixels:
            return self._placeholder(center_t[0].double().cpu().numpy())
        out = self.forward_features(ref_f, query_f, K_t, T_t, center_t)
        level = out.fine if out.fine is not None else out.coarse
        T = out.T_ref_obj[0].double().cpu().numpy()
        kp = level.keypoints[0].double().cpu().numpy()
        spread = level.spread[0].double().cpu().numpy()
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(kp))):
            return self._placeholder(center_t[0].double().cpu().numpy())
        T[:3, :3] = geometry.project_to_so3(torch.from_numpy(T[:3, :3])).numpy()  # float64
        conf = float(self.confidence(out)[0])
        return Estimate(T, kp, spread, conf, True)

    # ------------------------------------------------------------------ checkpoints

    def save(self, path: str | os.PathLike) -> None:
        """Write weights, config and the object's data atomically (temp file + rename).

        The file holds only tensors, ints, floats, bools, strings, lists and dicts, so
        ``torch.load(path, weights_only=True)`` reads it.

        Args:
            path: destination file.
        """
        obj = self.object_model
        points = np.asarray(obj.points, dtype=np.float64)
        if len(points) > 2000:
            points = points[np.linspace(0, len(points) - 1, 2000).astype(int)]
        payload = {
            "format": CHECKPOINT_FORMAT,
            "config": self.config.to_dict(),
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()},
            "object": {
                "name": str(obj.name),
                "obj_id": int(obj.obj_id),
                "keypoints": torch.tensor(np.asarray(obj.keypoints, dtype=np.float64)),
                "points": torch.tensor(points),
                "diameter": float(obj.diameter),
                "symmetries": torch.tensor(
                    np.asarray(obj.symmetries, dtype=np.float64).reshape(-1, 4, 4)
                ),
                "is_symmetric": bool(obj.is_symmetric),
            },
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                torch.save(payload, f)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        object_model: Any = None,
        map_location: str | torch.device = "cpu",
    ) -> TwoViewEstimator:
        """Rebuild an estimator from :meth:`save`'s file (read with ``weights_only=True``).

        Args:
            path: the checkpoint.
            object_model: the object to use; must match the stored keypoints and diameter.
                None: a :class:`StoredObject` built from the stored arrays.
            map_location: device for the weights.

        Returns:
            The estimator in eval mode.

        Raises:
            ValueError: for a missing, truncated or foreign file, or a mismatching object.
        """
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"path: no checkpoint file at {path}")
        manifest.verify(path)  # a shipped file must match its recorded SHA-256
        try:
            ckpt = torch.load(path, map_location=map_location, weights_only=True)
        except Exception as e:  # noqa: BLE001 - torch raises several types for a bad file
            raise ValueError(
                f"path: cannot read {path} as a torch checkpoint (truncated or not a "
                f"{CHECKPOINT_FORMAT} file): {type(e).__name__}: {e}"
            ) from e
        fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
        if fmt != CHECKPOINT_FORMAT:
            raise ValueError(
                f"path: expected a {CHECKPOINT_FORMAT!r} checkpoint, got format {fmt!r}"
            )
        config = EstimatorConfig.from_dict(ckpt["config"])
        o = ckpt["object"]
        stored = StoredObject(
            name=o["name"],
            obj_id=int(o["obj_id"]),
            keypoints=o["keypoints"].double().numpy(),
            points=o["points"].double().numpy(),
            diameter=float(o["diameter"]),
            symmetries=o["symmetries"].double().numpy(),
            is_symmetric=bool(o["is_symmetric"]),
        )
        if object_model is None:
            object_model = stored
        else:
            if not same_object(object_model, stored):
                raise ValueError(
                    f"object_model: checkpoint is for object {stored.name!r} "
                    f"(obj_id {stored.obj_id}, diameter {stored.diameter:.4f} m), got "
                    f"{getattr(object_model, 'name', '?')!r} with other keypoints/diameter"
                )
        model = cls(config, object_model)
        model.load_state_dict(ckpt["state_dict"])
        model.to(map_location)
        return model.eval()
