"""``TwoViewEstimator``: the paper's coarse-to-fine two-view estimator (Section III).

Before the network sees a pair, the object is localised on the whole reference image and
both views are cut around it (``estimator.roi``, ``model.inference``): the inputs are two
crops at the config size with their own intrinsics and the initial centre they were cut
around. Pipeline of :meth:`TwoViewEstimator.forward` (identical in train and eval mode; only
BatchNorm differs):

1. ``FeatureNet`` on both crops (and, in training, on the whole reference image for the
   localisation loss) -> full/quarter features, segmentation, vector field.
2. Initial centre: ``center_ref`` (the RoI's; in training drawn from the true mask with the
   test-time error, ``estimator.roi.RoiJitter``); without one, the crop mask's centroid at
   ``config.prior_depth``.
3. Coarse volume (``config.coarse_shape`` cells of ``config.coarse_spacing``) around the centre,
   3D head -> per-keypoint log-probabilities -> soft-argmax keypoints -> solver.
4. Fine volume around the coarse estimate's object centre (``T_ref_obj`` applied to the
   object's centre keypoint; detached unless ``config.fine_center_grad``), range
   ``config.fine_range_factor * diameter``, a head with one conv layer fewer -> keypoints -> solver.

The losses are in :mod:`estimator.model.losses`, the numpy boundary (``predict``, the
``PoseEstimator`` protocol) in :mod:`estimator.model.inference`, the exported file in
:mod:`estimator.model.checkpoint`; the methods here are thin calls into them.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from estimator import depth_hypotheses as depth_hypotheses_lib
from estimator import geometry, keypoints, solver, volume
from estimator import precision as precision_lib
from estimator.calibration import Calibration
from estimator.features import FeatureNet, ViewFeatures
from estimator.model import checkpoint, encoding, inference, losses
from estimator.model.config import EstimatorConfig
from estimator.model.fused import FusedCache
from estimator.model.records import (
    EstimatorInput,
    EstimatorOutput,
    EstimatorTargets,
    LevelOutput,
    Localisation,
    LossTerms,
    RoiView,
)
from estimator.roi import RoiSpec
from estimator.stereo_localisation import (
    check_localisation,
    check_localisation_scale,
    check_scales_and_localisation,
    localisation_scales,
)
from estimator.types import Estimate, Reference, View

__all__ = ["TwoViewEstimator"]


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
            registered_upsampling=config.feature_registration == "strided",
            encoder=config.feature_encoder,
            encoder_frozen=config.feature_encoder_frozen,
            encoder_stages=config.feature_encoder_stages,
        )
        per_view = config.full_channels + config.quarter_channels + 1  # features + mask
        # concat: reference + query; mean_var: reference + the queries' mean and variance
        in_channels = (2 if config.query_fusion == "concat" else 3) * per_view
        joint = config.objective == "joint"
        self.coarse_head = (
            keypoints.KeypointHead(
                in_channels, config.num_keypoints, config.head_hidden, config.coarse_head_layers
            )
            if joint
            else None
        )
        self.fine_shape, self.fine_spacing = config.fine_grid(self.diameter)
        self.fine_head = (
            keypoints.KeypointHead(
                in_channels, config.num_keypoints, config.head_hidden, config.fine_head_layers
            )
            if config.use_fine and joint
            else None
        )
        for head in (self.coarse_head, self.fine_head):  # NDHWC: oneDNN's layout, no reorders
            if head is not None:
                head.to(memory_format=torch.channels_last_3d)
        self.confidence_calibration: Calibration | None = None
        """The map from the raw confidence to the probability of success that
        ``Estimate.confidence`` reports (:meth:`set_confidence_calibration`); None: raw."""
        self.precision_request = "auto"
        """``"auto"``, ``"bf16"`` or ``"fp32"`` (run-time; the machine's, not saved)."""
        self.localisation = "reference"
        """Which views pick the object's mask component: ``"reference"`` (the most probable
        one), ``"two-view"`` (the one the query agrees with, ``estimator.stereo_localisation``),
        ``"components"`` (each of the most probable ones, the most confident estimate
        kept, ``starts.component_references``) or ``"two-view-components"`` (each of
        those the query agrees with best, from its two-view centre, the most confident kept,
        ``starts.stereo_component_references``); a run-time setting
        (:meth:`set_localisation`), kept in the exported file (``checkpoint.save``)."""
        self.localisation_scale: float | tuple[float, ...] = 1.0
        """The whole-image localisation runs at this multiple of the input size
        (:attr:`localisation_size`; 1: the size the segmentation was trained at), or at each
        of several (a tuple, :attr:`localisation_scales`, under a components localisation); a
        run-time setting (:meth:`set_localisation_scale`), kept in the exported file."""
        self.depth_hypotheses = depth_hypotheses_lib.DEFAULT
        """Factors of the initial centre's depth to estimate at, the most confident kept
        (``estimator.depth_hypotheses``); a run-time setting (:meth:`set_depth_hypotheses`),
        kept in the exported file."""
        self._fused = FusedCache()  # bf16 inference copies (BatchNorm folded), see model.fused

    kind = "two-view"
    """The estimator's label in the env's ``info["estimator_kind"]``."""

    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H) of the network input, pixels."""
        return self.config.image_width, self.config.image_height

    @property
    def localisation_scales(self) -> tuple[float, ...]:
        """The localisation's scales as a tuple, the first the reference's crop comes from."""
        return localisation_scales(self.localisation_scale)

    @property
    def localisation_size(self) -> tuple[int, int]:
        """(W, H) the whole image is resized to for the localisation at the first scale."""
        return self.localisation_size_at(self.localisation_scales[0])

    def localisation_size_at(self, scale: float) -> tuple[int, int]:
        """(W, H) of the whole image at ``scale`` times the input size, pixels (at least 8 x 8)."""
        W, H = self.image_size
        return max(round(W * scale), 8), max(round(H * scale), 8)

    @property
    def max_query_views(self) -> int | None:
        """How many query views one estimate can fuse: 1 ("concat"), None: any ("mean_var")."""
        return 1 if self.config.query_fusion == "concat" else None

    @property
    def prior_depth(self) -> float:
        """Depth of the initial centre when nothing is localised (a placeholder), metres."""
        return float(self.config.prior_depth)

    @property
    def precision(self) -> str:
        """The precision the convolutions run in on the model's device: ``"bf16"`` or ``"fp32"``.

        See :mod:`estimator.precision` (what stays float32 under bf16).
        """
        return precision_lib.resolve_precision(self.precision_request, self.keypoints_obj.device)

    def set_precision(self, precision: str) -> TwoViewEstimator:
        """Run the convolutions in ``"bf16"``, ``"fp32"`` or ``"auto"`` (bf16 where supported).

        Args:
            precision: the setting.

        Returns:
            self.
        """
        precision_lib.resolve_precision(precision, self.keypoints_obj.device)  # validates, warns
        self.precision_request = precision
        return self

    def set_localisation(self, localisation: str) -> TwoViewEstimator:
        """Pick the reference mask's component (``stereo_localisation.LOCALISATIONS``).

        Args:
            localisation: one of ``stereo_localisation.LOCALISATIONS`` (see :attr:`localisation`).

        Returns:
            self.
        """
        localisation = check_localisation(localisation)
        check_scales_and_localisation(self.localisation_scale, localisation)
        self.localisation = localisation
        return self

    def set_localisation_scale(self, scale: float) -> TwoViewEstimator:
        """Localise on the whole image resized to ``scale`` times the input size.

        Far objects are a few pixels at the input size; at ``scale`` 2 an object at 1.4 m
        looks as large as one at 0.7 m does at 1. The crops the pose is estimated from are
        unchanged (``estimator.roi``).

        Several scales, e.g. ``(1, 2, 3)``, localise at each of them; the ``"components"`` and
        ``"two-view-components"`` localisations try the components of every one (the most
        confident estimate kept), the others take one component and refuse several scales.

        Args:
            scale: in (0, 8], or a sequence of distinct such numbers
                (``stereo_localisation.check_localisation_scale``); 1 is the default.

        Returns:
            self.

        Raises:
            ValueError: naming ``scale``, for a bad value or several scales under the
                ``"reference"`` or ``"two-view"`` localisation.
        """
        scale = check_localisation_scale(scale, "scale")
        check_scales_and_localisation(scale, self.localisation, "scale")
        self.localisation_scale = scale
        return self

    def run_settings(self) -> dict[str, Any]:
        """The run-time settings, :meth:`set_run_settings`'s keywords.

        An exported file keeps all of them but the precision (``checkpoint.save``).

        Returns:
            ``{"precision", "localisation", "localisation_scale", "depth_hypotheses"}`` as set.
        """
        return {
            "precision": self.precision_request,
            "localisation": self.localisation,
            "localisation_scale": self.localisation_scale,
            "depth_hypotheses": self.depth_hypotheses,
        }

    def set_run_settings(
        self,
        *,
        precision: str | None = None,
        localisation: str | None = None,
        localisation_scale: float | Sequence[float] | None = None,
        depth_hypotheses: Sequence[float] | None = None,
    ) -> TwoViewEstimator:
        """Set the given run-time settings (None keeps one as it is), checked as the setters do.

        Returns:
            self.

        Raises:
            ValueError: naming the setting, for a bad value or several localisation scales
                with a one-component localisation (checked on the settings as they end up).
        """
        if precision is not None:
            self.set_precision(precision)
        loc = self.localisation if localisation is None else check_localisation(localisation)
        scale = (
            self.localisation_scale
            if localisation_scale is None
            else check_localisation_scale(localisation_scale)
        )
        check_scales_and_localisation(scale, loc)
        self.localisation, self.localisation_scale = loc, scale
        if depth_hypotheses is not None:
            self.set_depth_hypotheses(depth_hypotheses)
        return self

    def set_depth_hypotheses(self, factors: Sequence[float]) -> TwoViewEstimator:
        """Estimate at several initial depths, ``factor * centre``, and keep the most confident.

        Args:
            factors: e.g. ``(0.8, 1.0, 1.25)``; ``(1.0,)`` is the plain estimate (see
                :mod:`estimator.depth_hypotheses`).

        Returns:
            self.
        """
        self.depth_hypotheses = depth_hypotheses_lib.check_depth_hypotheses(factors, "factors")
        return self

    # ------------------------------------------------------------------ forward

    def features(self, images: torch.Tensor) -> ViewFeatures:
        """The feature network on a batch, in :attr:`precision`; the maps come back float32.

        Args:
            images: (B, 3, H, W) float, :func:`~estimator.features.normalize_rgb`-normalised.

        Returns:
            ViewFeatures, float32 (the volume samples them at float32 positions); in bf16
            inference (:meth:`_use_fused`) the vertex field stays bf16.
        """
        if self._use_fused():
            net = self._fused.get(self, "feature_net")
            f = net(images.to(torch.bfloat16))
            # the vector field is only voted on (baselines, in float32 there): left in bf16
            return ViewFeatures(
                f.full.float(), f.quarter.float(), f.seg_logits.float(), f.vertex_field
            )
        with precision_lib.autocast(self.precision, images.device.type):
            feats = self.feature_net(images)
        return ViewFeatures(*(f.float() for f in feats))

    def _use_fused(self) -> bool:
        """bf16 inference without gradients: the folded bf16 copies (``model.fused``)."""
        return not self.training and not torch.is_grad_enabled() and self.precision == "bf16"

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
        if self._use_fused():  # bf16 takes oneDNN at batch 1 too: no duplication (1.45 vs 2.61 ms)
            head = self._fused.get(self, "coarse_head" if head is self.coarse_head else "fine_head")
            return head(vol.to(torch.bfloat16, memory_format=torch.channels_last_3d))
        vol = vol.contiguous(memory_format=torch.channels_last_3d)  # layout only
        B, _, D, H, _ = vol.shape
        with precision_lib.autocast(self.precision, vol.device.type):  # log-probs in float32
            if B == 1 and vol.device.type == "cpu":
                c_min = min(m.in_channels for m in head.modules() if isinstance(m, nn.Conv3d))
                if c_min * D * H <= 20480:
                    return head(vol.expand(2, -1, -1, -1, -1))[:1]
            return head(vol)

    def _soft_inliers(self, T_ref_obj: torch.Tensor, keypoints_ref: torch.Tensor) -> torch.Tensor:
        """Soft inlier count (B,) in [0, N] of poses (B, 4, 4) against keypoints (B, N, 3)."""
        kp_obj = self.keypoints_obj.to(T_ref_obj.dtype).expand(T_ref_obj.shape[0], -1, -1)
        c = self.config
        return solver.soft_inlier_count(
            T_ref_obj[:, None], keypoints_ref, kp_obj, c.gamma1, c.gamma2
        )[:, 0]  # (B,)

    def field_intrinsics(self, K: np.ndarray, field_size: tuple[int, int]) -> np.ndarray:
        """Intrinsics in the pixels of the segmentation and vector-field maps.

        Args:
            K: (3, 3) intrinsics of the network's input image (``config.image_width`` x
                ``image_height``, e.g. a crop's ``K``).
            field_size: (W_f, H_f) of the maps (the feature net's full-resolution output).

        Returns:
            (3, 3) float64 intrinsics of the map grid (``volume.map_intrinsics`` with the
            registration the volume samples that map with).
        """
        reg = self.sampled_registration()
        size = (self.config.image_width, self.config.image_height)
        if reg is not None and tuple(field_size) != size:
            raise ValueError(
                f"field_size: the registered ('strided') maps are at the input size {size}, "
                f"got {tuple(field_size)}"
            )
        Kt = torch.as_tensor(np.asarray(K, np.float64))
        return volume.map_intrinsics(Kt, size, tuple(field_size), reg and reg[0]).numpy()

    def sampled_registration(self) -> list[tuple[float, float] | None] | None:
        """Per sampled map of a view (full, quarter, mask): its ``(stride, offset)``.

        None with ``config.feature_registration == "resized"``; see ``volume.map_intrinsics``.
        """
        if self.config.feature_registration == "resized":
            return None
        reg = self.feature_net.registration  # "strided": the registered decoder's exact grid
        return [reg["full"], reg["quarter"], reg["full"]]

    def _level(
        self,
        head: nn.Module,
        center_ref: torch.Tensor,
        shape: tuple[int, int, int],
        spacing: float,
        views: list,
        query_weights: torch.Tensor | None = None,
    ) -> LevelOutput:
        cells = volume.make_grid(center_ref, shape, spacing)  # (B, D, H, W, 3)
        build = volume.build_volume
        kwargs = {}
        if self.config.query_fusion == "mean_var":
            build, kwargs = volume.build_fused_volume, {"query_weights": query_weights}
        vol = build(
            views,
            self.image_size,
            cells,
            self.config.fill_value,
            dtype=torch.bfloat16 if self._use_fused() else None,  # what the bf16 heads take
            channels_last=True,  # NDHWC: oneDNN's layout, no reorder before the heads
            registration=self.sampled_registration(),
            **kwargs,
        )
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
        names = ["ref_rgb", "query_rgb"] + (["loc_rgb"] if batch.loc_rgb is not None else [])
        for name in names:
            x = getattr(batch, name)
            if tuple(x.shape) != (B, 3, H, W):
                raise ValueError(f"batch.{name}: expected ({B}, 3, {H}, {W}), got {tuple(x.shape)}")
        images = [getattr(batch, n) for n in names]
        extra, valid = batch.extra, None
        if extra is not None:
            E = extra.rgb.shape[1]
            if tuple(extra.rgb.shape) != (B, E, 3, H, W) or tuple(extra.valid.shape) != (B, E):
                raise ValueError(
                    f"batch.extra: expected rgb ({B}, E, 3, {H}, {W}) and valid ({B}, E), got "
                    f"{tuple(extra.rgb.shape)} and {tuple(extra.valid.shape)}"
                )
            valid = extra.valid.to(torch.bool)
            images.append(extra.rgb[valid])  # (M, 3, H, W): only the views that exist
        feats = self.features(torch.cat(images, 0))
        ref = ViewFeatures(*(f[:B] for f in feats))
        query = ViewFeatures(*(f[B : 2 * B] for f in feats))
        n_loc = B if batch.loc_rgb is not None else 0
        loc = ViewFeatures(*(f[2 * B : 2 * B + n_loc] for f in feats)) if n_loc else None
        extra_views = None
        if extra is not None:
            flat = [f[2 * B + n_loc :] for f in feats]  # (M, ...) per map
            extra_views = []
            # row of slot (b, e) in ``flat`` (rows are the valid slots, row-major); -1: none
            index = torch.cumsum(valid.flatten().long(), 0).view(valid.shape) - 1  # (B, E)
            for e in range(extra.rgb.shape[1]):
                rows = valid[:, e]  # (B,)
                # slot e of every item: its features where valid, zeros elsewhere (weight 0)
                maps = [
                    torch.where(
                        rows.view(B, *([1] * (f.ndim - 1))), f[index[:, e].clamp_min(0)], 0.0
                    )
                    if f.shape[0]
                    else f.new_zeros(B, *f.shape[1:])
                    for f in flat
                ]
                extra_views.append(
                    (ViewFeatures(*maps), extra.K[:, e], extra.T_query_ref[:, e], rows)
                )
        return self.forward_features(
            ref, query, batch.K, batch.T_query_ref, batch.center_ref, batch.K_query, loc,
            extra_views,
        )  # fmt: skip

    def forward_features(
        self,
        ref: ViewFeatures,
        query: ViewFeatures,
        K: torch.Tensor,
        T_query_ref: torch.Tensor,
        center_ref: torch.Tensor | None = None,
        K_query: torch.Tensor | None = None,
        loc: ViewFeatures | None = None,
        extra: list[tuple[ViewFeatures, torch.Tensor, torch.Tensor, torch.Tensor]] | None = None,
    ) -> EstimatorOutput:
        """The 3D part of :meth:`forward` on already computed features (same arguments).

        ``extra``: more query views, one ``(features, K (B, 3, 3), T_query_ref (B, 4, 4),
        valid (B,) bool)`` each, fused with the first query (``config.query_fusion ==
        "mean_var"`` only); None or empty: the first query alone.
        """
        B = K.shape[0]
        K_query = K if K_query is None else K_query
        if extra and self.config.query_fusion != "mean_var":
            raise ValueError(
                f"extra: this model fuses one query view (query_fusion="
                f"{self.config.query_fusion!r}); {len(extra)} more were given"
            )
        if self.config.objective == "pvnet":  # the feature network alone: no volume, no pose
            center = self.initial_center(ref.seg_logits, K) if center_ref is None else center_ref
            return EstimatorOutput(
                ref, query, center, None, None, None, K, T_query_ref, K_query, loc
            )  # fmt: skip
        eye = torch.eye(4, dtype=K.dtype, device=K.device).expand(B, 4, 4)
        views = [
            ([ref.full, ref.quarter, torch.sigmoid(ref.seg_logits)], K, eye),
            ([query.full, query.quarter, torch.sigmoid(query.seg_logits)], K_query, T_query_ref),
        ]
        weights = None
        if self.config.query_fusion == "mean_var":
            for f, K_e, T_e, _ in extra or []:
                views.append(([f.full, f.quarter, torch.sigmoid(f.seg_logits)], K_e, T_e))
            if extra:
                ones = K.new_ones(B, 1)
                weights = torch.cat([ones] + [v.to(K.dtype)[:, None] for *_, v in extra], 1)
        center = self.initial_center(ref.seg_logits, K) if center_ref is None else center_ref
        center = center.to(K.dtype)
        coarse = self._level(
            self.coarse_head,
            center,
            tuple(self.config.coarse_shape),
            self.config.coarse_spacing,
            views,
            weights,
        )
        fine = None
        T_final = coarse.solver.T_ref_obj
        if self.fine_head is not None:
            c_obj = self.keypoints_obj[-1].to(K.dtype).expand(B, 1, 3)  # (B, 1, 3)
            T_c = T_final if self.config.fine_center_grad else T_final.detach()
            fine_center = geometry.transform_points(T_c, c_obj)[:, 0]  # (B, 3)
            fine = self._level(
                self.fine_head, fine_center, self.fine_shape, self.fine_spacing, views, weights
            )
            T_final = fine.solver.T_ref_obj
        return EstimatorOutput(
            ref, query, center, coarse, fine, T_final, K, T_query_ref, K_query, loc
        )

    def loss(self, outputs: EstimatorOutput, targets: EstimatorTargets) -> LossTerms:
        """The paper's joint loss (see :func:`estimator.model.losses.joint_loss`).

        Args:
            outputs: from :meth:`forward`.
            targets: ground truth at the config size.

        Returns:
            LossTerms (scalars).
        """
        return losses.joint_loss(self.config, self.keypoints_obj, self.symmetries, outputs, targets)

    # ------------------------------------------------------------------ numpy boundary

    def predict(
        self,
        ref_rgb: np.ndarray,
        query_rgb: np.ndarray,
        K: np.ndarray,
        T_query_ref: np.ndarray,
        center: np.ndarray | None = None,
    ) -> Estimate:
        """Estimate the object pose in the reference camera from two images.

        See :func:`estimator.model.inference.predict` (same arguments after ``self``).

        Args:
            ref_rgb: (H, W, 3) uint8 reference image (any size).
            query_rgb: (H, W, 3) uint8 query image of the same size.
            K: (3, 3) intrinsics of those images.
            T_query_ref: (4, 4) rigid reference-to-query camera transform, metres (baseline
                > 1 mm).
            center: (3,) initial centre in the reference camera, metres, or None (localised
                on the reference image).

        Returns:
            Estimate; ``found=False`` when nothing is localised on the reference or the
            result is not finite.

        Raises:
            ValueError: naming the argument, on a bad image, K, T_query_ref or center.
        """
        return inference.predict(self, ref_rgb, query_rgb, K, T_query_ref, center)

    def localise(self, rgb: np.ndarray, K: np.ndarray) -> Localisation:
        """The object's mask and initial centre on a whole image (``encoding.localise``)."""
        return encoding.localise(self, rgb, K)

    def encode_view(self, rgb: np.ndarray) -> ViewFeatures:
        """Features of one (H, W, 3) uint8 image resized to the config size."""
        return encoding.encode_view(self, rgb)

    def confidence(self, out: EstimatorOutput) -> torch.Tensor:
        """(B,) raw confidences in [0, 1] (:func:`estimator.model.inference.confidence`).

        ``Estimate.confidence`` is this through :attr:`confidence_calibration` when set.
        """
        return inference.confidence(self, out)

    def set_confidence_calibration(self, calibration: Calibration | None) -> TwoViewEstimator:
        """Report calibrated confidences (``estimator.calibration``), saved with the weights.

        Args:
            calibration: a map fitted on validation pairs (``fit_calibration``), or None for
                the raw confidence (:meth:`confidence`).

        Returns:
            self.
        """
        if calibration is not None and not isinstance(calibration, Calibration):
            raise ValueError(
                f"calibration: expected an estimator.calibration.Calibration or None, got "
                f"{type(calibration).__name__}"
            )
        self.confidence_calibration = calibration
        return self

    @property
    def roi_spec(self) -> RoiSpec:
        """The region-of-interest settings for this object (``estimator.roi``)."""
        return self.config.roi_spec(self.diameter)

    # ------------------------------------------------------------------ PoseEstimator

    def encode_reference(self, ref: View) -> Reference:
        """Localise, then encode the reference crop (see ``encoding.encode_reference``)."""
        return encoding.encode_reference(self, ref)

    def encode_query(self, ref: Reference, query: View, T_query_ref: np.ndarray) -> RoiView | None:
        """The query crop where the reference says the object is, encoded (or None)."""
        return encoding.encode_query(self, ref, query, T_query_ref)

    def estimate(
        self,
        ref: Reference,
        query: View,
        T_query_ref: np.ndarray,
        *,
        center: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Estimate:
        """The pose from an encoded reference and a query view (the protocol's form).

        Args:
            ref: from :meth:`encode_reference`.
            query: the query view, same image size and ``K`` as the reference.
            T_query_ref: (4, 4) rigid reference-to-query camera transform, metres.
            center: (3,) initial centre, reference camera, metres; None: ``ref.center_ref``.
            rng: unused (the network is deterministic).

        Returns:
            Estimate (see :func:`estimator.model.inference.estimate`).
        """
        return inference.estimate(self, ref, query, T_query_ref, center)

    def estimate_views(
        self,
        ref: Reference,
        queries: list[View],
        T_query_refs: list[np.ndarray],
        *,
        center: np.ndarray | None = None,
    ) -> Estimate:
        """The pose from an encoded reference and K >= 1 query views in one volume.

        See :func:`estimator.model.inference.estimate_views`; a "concat" model takes one
        query (:attr:`max_query_views`).

        Args:
            ref: from :meth:`encode_reference`.
            queries: the query views (the reference's image size and ``K``).
            T_query_refs: (4, 4) rigid reference-to-query transform per query, metres.
            center: (3,) initial centre, reference camera, metres; None: ``ref.center_ref``.

        Returns:
            Estimate.
        """
        return inference.estimate_views(self, ref, queries, T_query_refs, center)

    # ------------------------------------------------------------------ checkpoints

    def save(self, path: str | os.PathLike) -> None:
        """Write the exported file atomically (see :func:`estimator.model.checkpoint.save`).

        Args:
            path: destination file; ``torch.load(path, weights_only=True)`` reads it.
        """
        checkpoint.save(self, path)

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
                None: a ``StoredObject`` built from the stored arrays.
            map_location: device for the weights.

        Returns:
            The estimator in eval mode.

        Raises:
            ValueError: for a missing, truncated or foreign file, or a mismatching object.
        """
        return checkpoint.load(cls, path, object_model, map_location)
