"""Two-view training pairs over BOP scene folders, with photometric augmentation.

Pairs are views adjacent in a scene's image-id order (positions ``i`` and ``i + k`` of the
sorted ids, ``1 <= k <= max_gap``), as in the paper, where each scene is a short camera
trajectory. The relative camera pose comes from the cameras' world poses when
``scene_camera.json`` has them (``cam_R_w2c``/``cam_t_w2c``, as written by this project) and
otherwise from the target's two poses in a static scene (real LM/LM-O).

Only photometric augmentation is applied (colour jitter, Gaussian noise, blur), independently
to each view: geometric augmentation would break the two-view geometry (``K``, ``T_query_ref``).
Randomness comes from torch's default generator, which ``torch.utils.data.DataLoader`` seeds
per worker (``base_seed + worker_id``), so ``torch.manual_seed`` makes a run reproducible.
No MuJoCo here.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from estimator import bop
from estimator.geometry import invert_transform, scale_intrinsics
from estimator.types import Pair, View

__all__ = ["AugmentConfig", "PairDataset", "PairSample", "augment_image", "pairs_from_views"]

_BAD_INPUT = (bop.BopFormatError, FileNotFoundError, OSError)


@dataclass(frozen=True)
class AugmentConfig:
    """Photometric augmentation of one image (values for images in [0, 1])."""

    brightness: float = 0.3
    """Brightness factor drawn uniformly from ``[1 - brightness, 1 + brightness]``."""
    contrast: float = 0.3
    """Contrast factor (around the mean grey level) from ``[1 - contrast, 1 + contrast]``."""
    saturation: float = 0.3
    """Saturation factor (blend with the grey image) from ``[1 - s, 1 + s]``."""
    noise_std: float = 0.03
    """Gaussian pixel noise; its standard deviation is drawn from ``[0, noise_std]``."""
    blur_prob: float = 0.3
    """Probability of a Gaussian blur."""
    blur_sigma: tuple[float, float] = (0.3, 1.2)
    """Range of the blur's standard deviation, pixels."""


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


class _PairIndex(NamedTuple):
    ref: bop.ViewMeta
    query: bop.ViewMeta
    T_query_ref: np.ndarray  # (4, 4) float64


def _relative_pose(ref: bop.ViewMeta, query: bop.ViewMeta) -> np.ndarray | None:
    if ref.has_world_pose and query.has_world_pose:
        return query.T_cam_world @ invert_transform(ref.T_cam_world)
    if ref.T_cam_obj is not None and query.T_cam_obj is not None:
        return query.T_cam_obj @ invert_transform(ref.T_cam_obj)  # static scene
    return None


def _uniform(lo: float, hi: float) -> float:
    return float(lo + (hi - lo) * torch.rand(()))


def augment_image(rgb: np.ndarray, config: AugmentConfig = AugmentConfig()) -> np.ndarray:
    """Photometric augmentation of one image (random numbers from torch's default generator).

    The arithmetic is NumPy/OpenCV on one thread, which keeps it fast where torch's intra-op
    threads would oversubscribe the cores (the main process of a 2-core machine).

    Args:
        rgb: (H, W, 3) float32 image, RGB in [0, 1].
        config: augmentation ranges.

    Returns:
        (H, W, 3) float32 augmented image, clamped to [0, 1]; pixel geometry unchanged.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb: expected shape (H, W, 3), got {tuple(rgb.shape)}")
    weights = np.array([0.299, 0.587, 0.114], dtype=np.float32)
    x = rgb.astype(np.float32) * np.float32(_uniform(1 - config.brightness, 1 + config.brightness))
    mean = float((x @ weights).mean())
    x = (x - mean) * np.float32(_uniform(1 - config.contrast, 1 + config.contrast)) + mean
    gray = (x @ weights)[..., None]  # (H, W, 1)
    x = gray + (x - gray) * np.float32(_uniform(1 - config.saturation, 1 + config.saturation))
    if float(torch.rand(())) < config.blur_prob:
        x = cv2.GaussianBlur(x, (0, 0), sigmaX=_uniform(*config.blur_sigma))
    noise_std = _uniform(0.0, config.noise_std)
    if noise_std > 0:
        x = x + torch.randn(x.shape).numpy() * np.float32(noise_std)
    return np.clip(x, 0.0, 1.0, out=x)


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
        augment_config: AugmentConfig = AugmentConfig(),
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
        self.pairs: list[_PairIndex] = []
        scene_dirs = [d for r in roots for d in bop.list_scene_dirs(r)]
        if not scene_dirs:
            raise ValueError(f"roots: no BOP scene folder (with scene_camera.json) under {roots}")
        for scene_dir in scene_dirs:
            try:
                metas = bop.read_scene_meta(scene_dir, self.obj_id)
            except _BAD_INPUT as e:
                self._bad(e)
                continue
            for i, ref in enumerate(metas):
                if ref.T_cam_obj is None:
                    continue
                for query in metas[i + 1 : i + 1 + int(max_gap)]:
                    T_query_ref = _relative_pose(ref, query)
                    if T_query_ref is not None:
                        self.pairs.append(_PairIndex(ref, query, T_query_ref))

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
        W, H = self.image_size
        h, w = view.rgb.shape[:2]
        mask = view.mask_visib if view.mask_visib is not None else np.zeros((h, w), bool)
        if (w, h) == (W, H):
            return view.rgb, mask, view.K
        interp = cv2.INTER_AREA if W < w and H < h else cv2.INTER_LINEAR
        rgb = cv2.resize(view.rgb, (W, H), interpolation=interp)
        mask = cv2.resize(mask.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
        return rgb, mask, scale_intrinsics(view.K, W / w, H / h)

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
            except _BAD_INPUT as e:
                self._bad(e)
        raise RuntimeError(f"no loadable pair in the dataset ({self.num_skipped} bad files)")


def pairs_from_views(
    views: Sequence[View],
    obj_id: int = 0,
    max_gap: int = 1,
    world_poses: bool | None = None,
) -> list[Pair]:
    """Adjacent-view pairs of a trajectory (views in order), as ``Pair`` objects.

    Args:
        views: the views of one static scene, in trajectory order.
        obj_id: the target's object id stored in each ``Pair``.
        max_gap: pair ``views[i]`` with ``views[i + k]`` for ``1 <= k <= max_gap``.
        world_poses: take ``T_query_ref`` from ``T_cam_world`` (``Pair.from_views``);
            False: from the object's poses (``bop.relative_pose_from_objects``); None (default):
            world poses unless every ``T_cam_world`` is the identity (no world frame known).

    Returns:
        The pairs.
    """
    if int(max_gap) != max_gap or max_gap < 1:
        raise ValueError(f"max_gap: expected an integer >= 1, got {max_gap}")
    if world_poses is None:
        world_poses = not all(np.allclose(v.T_cam_world, np.eye(4)) for v in views)
    pairs = []
    for i, ref in enumerate(views):
        for query in views[i + 1 : i + 1 + int(max_gap)]:
            if world_poses:
                pairs.append(Pair.from_views(ref, query, obj_id))
            else:
                T_query_ref = bop.relative_pose_from_objects(ref, query)
                pairs.append(Pair(ref, query, T_query_ref, ref.T_cam_obj, obj_id))
    return pairs
