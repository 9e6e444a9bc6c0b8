"""Photometric augmentation of one image: colour jitter, Gaussian noise, blur.

Photometric only, independently to each view of a pair; the geometric augmentation, which
must change each view's camera with its image, is :mod:`estimator.data.geometric`.
Randomness comes from torch's default generator, which ``torch.utils.data.DataLoader``
seeds per worker (``base_seed + worker_id``), so ``torch.manual_seed`` makes a run
reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

__all__ = ["AugmentConfig", "augment_image"]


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
