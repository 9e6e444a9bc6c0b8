"""Two-view training pairs over BOP scene folders, as tensors for a ``DataLoader``.

The pairs are those of :func:`estimator.data.pairs.split_pairs` (adjacent views of each
scene); images are loaded per item, resized with their ``K`` (``estimator.imaging``) and,
for training, augmented photometrically (:mod:`estimator.data.augment`). No MuJoCo here.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch.utils.data import Dataset

from estimator import bop
from estimator.data.augment import AugmentConfig, augment_image
from estimator.data.pairs import BAD_INPUT, MetaPair, scene_pairs
from estimator.geometry import invert_transform
from estimator.imaging import resize_mask, resize_with_K
from estimator.types import View

__all__ = ["PairDataset", "PairSample"]


class PairSample(NamedTuple):
    """One training pair as tensors (``default_collate`` stacks these into a batch).

    Attributes:
        ref_rgb: (3, H, W) float32 reference image, RGB in [0, 1].
        query_rgb: (3, H, W) float32 query image, RGB in [0, 1].
        K: (3, 3) float32 intrinsics of the resized images (both views share them).
        T_query_ref: (4, 4) float32 reference-camera to query-camera transform, metres.
        T_ref_obj: (4, 4) float32 ground-truth object pose in the reference camera, metres.
        mask_ref: (H, W) bool visible mask of the target in the reference view (zeros if absent).
        mask_query: (H, W) bool visible mask in the query view (zeros if absent).
        visib_fract_ref: () float32 visible fraction in the reference view (NaN if unknown).
        baseline_m: () float32 distance between the two camera centres, metres.
        scene_id: () int64 BOP scene id.
        im_id: () int64 image id of the reference view.
        im_id_query: () int64 image id of the query view.
    """

    ref_rgb: torch.Tensor
    query_rgb: torch.Tensor
    K: torch.Tensor
    T_query_ref: torch.Tensor
    T_ref_obj: torch.Tensor
    mask_ref: torch.Tensor
    mask_query: torch.Tensor
    visib_fract_ref: torch.Tensor
    baseline_m: torch.Tensor
    scene_id: torch.Tensor
    im_id: torch.Tensor
    im_id_query: torch.Tensor


class PairDataset(Dataset):
    """Adjacent-view pairs of one object over BOP scene folders.

    Scenes are indexed (JSONs only) at construction; images are loaded per item, so the
    dataset's memory does not grow with its size.

    Pairs are kept only where the reference view has the object's pose and the relative
    camera pose is known (world poses, or the object's pose in both views).

    Args:
        roots: BOP scene folders or split folders holding them (e.g. ``data/mug/train``).
        obj_id: the target's BOP object id.
        image_size: (W, H) of the returned images; ``K`` is rescaled to match.
        augment: apply photometric augmentation (``augment_config``) to both views.
        max_gap: pair positions ``i`` and ``i + k`` for ``1 <= k <= max_gap``.
        skip_bad: on a corrupt or missing file, warn, count it (``num_skipped``, per process)
            and skip the scene (metadata) or the pair (pixels; the next pair is returned)
            instead of raising an error naming the file.
        augment_config: augmentation ranges.
    """

    def __init__(
        self,
        roots: Sequence[Path | str] | Path | str,
        obj_id: int,
        image_size: tuple[int, int] = (320, 240),
        augment: bool = False,
        max_gap: int = 1,
        skip_bad: bool = False,
        augment_config: AugmentConfig = AugmentConfig(),  # noqa: B008 - frozen, immutable
    ) -> None:
        if isinstance(roots, (str, Path)):
            roots = [roots]
        if len(image_size) != 2 or min(image_size) <= 0:
            raise ValueError(f"image_size: expected (W, H) with positive sizes, got {image_size}")
        if int(max_gap) != max_gap or max_gap < 1:
            raise ValueError(f"max_gap: expected an integer >= 1, got {max_gap}")
        self.obj_id = int(obj_id)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.augment = bool(augment)
        self.augment_config = augment_config
        self.skip_bad = bool(skip_bad)
        self.num_skipped = 0
        self.pairs: list[MetaPair] = []
        scene_dirs = [d for r in roots for d in bop.list_scene_dirs(r)]
        if not scene_dirs:
            raise ValueError(f"roots: no BOP scene folder (with scene_camera.json) under {roots}")
        for scene_dir in scene_dirs:
            try:
                metas = bop.read_scene_meta(scene_dir, self.obj_id)
            except BAD_INPUT as e:
                self._bad(e)
                continue
            self.pairs += scene_pairs(metas, max_gap)

    def _bad(self, error: Exception) -> None:
        if not self.skip_bad:
            raise error
        self.num_skipped += 1
        warnings.warn(f"skipped (skip_bad, {self.num_skipped} so far): {error}", stacklevel=3)

    def __len__(self) -> int:
        return len(self.pairs)

    @property
    def mean_object_depth(self) -> float:
        """Mean depth of the object centre (origin) in the reference views, metres."""
        if not self.pairs:
            raise ValueError("dataset is empty")
        return float(np.mean([p.ref.T_cam_obj[2, 3] for p in self.pairs]))

    def _resize(self, view: View) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h, w = view.rgb.shape[:2]
        mask = view.mask_visib if view.mask_visib is not None else np.zeros((h, w), bool)
        rgb, K = resize_with_K(view.rgb, view.K, self.image_size)
        return rgb, resize_mask(mask, self.image_size), K

    def _load(self, index: int) -> PairSample:
        p = self.pairs[index]
        ref = bop.load_view(p.ref, load_depth=False)
        query = bop.load_view(p.query, load_depth=False)
        rgb_r, mask_r, K = self._resize(ref)
        rgb_q, mask_q, K_q = self._resize(query)
        if not np.allclose(K, K_q, atol=1e-6):
            warnings.warn(
                f"scene {p.ref.scene_dir}: images {p.ref.im_id} and {p.query.im_id} have "
                "different intrinsics; the reference K is returned",
                stacklevel=2,
            )
        imgs = []
        for rgb in (rgb_r, rgb_q):
            x = rgb.astype(np.float32) * np.float32(1.0 / 255.0)  # (H, W, 3)
            if self.augment:
                x = augment_image(x, self.augment_config)
            imgs.append(torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1))))  # (3, H, W)
        vf = p.ref.visib_fract
        return PairSample(
            ref_rgb=imgs[0],
            query_rgb=imgs[1],
            K=torch.as_tensor(K, dtype=torch.float32),
            T_query_ref=torch.as_tensor(p.T_query_ref, dtype=torch.float32),
            T_ref_obj=torch.as_tensor(p.ref.T_cam_obj, dtype=torch.float32),
            mask_ref=torch.from_numpy(np.ascontiguousarray(mask_r)),
            mask_query=torch.from_numpy(np.ascontiguousarray(mask_q)),
            visib_fract_ref=torch.tensor(float("nan") if vf is None else vf, dtype=torch.float32),
            baseline_m=torch.tensor(
                float(np.linalg.norm(invert_transform(p.T_query_ref)[:3, 3])), dtype=torch.float32
            ),
            scene_id=torch.tensor(p.ref.scene_id, dtype=torch.int64),
            im_id=torch.tensor(p.ref.im_id, dtype=torch.int64),
            im_id_query=torch.tensor(p.query.im_id, dtype=torch.int64),
        )

    def __getitem__(self, index: int) -> PairSample:
        """The pair ``index``; with ``skip_bad``, the next loadable pair after a bad one."""
        if not 0 <= index < len(self):
            raise IndexError(f"index: expected 0 <= index < {len(self)}, got {index}")
        for attempt in range(len(self)):
            try:
                return self._load((index + attempt) % len(self))
            except BAD_INPUT as e:
                self._bad(e)
        raise RuntimeError(f"no loadable pair in the dataset ({self.num_skipped} bad files)")
