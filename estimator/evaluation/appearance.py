"""The colour of an object's visible pixels, in real frames and in renders (the appearance gap).

Renders carry visible masks (``mask_visib``), which are used as they are. Real frames
without masks (the LM-O development frames) get the object's silhouette (its mesh projected
at the annotated pose, :func:`estimator.evaluation.real_dev.silhouette`) less the
silhouettes of the other annotated objects nearer the camera. Objects that are not
annotated still cover it there (a red toy car in front of the LM-O eggbox); for an
unsaturated object the fraction of saturated pixels shows how much of them. Every mask is
eroded by ``erode_px`` so that the object's edge does not mix the background in.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np

from estimator import bop
from estimator.evaluation.real_dev import silhouette

__all__ = ["SATURATED", "ColourSummary", "summarise", "visible_pixels"]

SATURATED = 100
"""HSV saturation (OpenCV's 0-255) above which a pixel counts as saturated."""


class ColourSummary(NamedTuple):
    """The colour of an object's visible pixels over a set of views.

    Attributes:
        views: views with at least one visible pixel.
        pixels: visible pixels in all.
        rgb: (3,) median RGB, 0-255.
        value: median HSV value (brightness), 0-255.
        saturation: median HSV saturation, 0-255.
        saturated: fraction of the pixels with saturation above ``SATURATED``.
    """

    views: int
    pixels: int
    rgb: np.ndarray
    value: float
    saturation: float
    saturated: float


def _erode(mask: np.ndarray, erode_px: int) -> np.ndarray:
    if erode_px == 0:
        return mask
    k = np.ones((2 * erode_px + 1, 2 * erode_px + 1), np.uint8)
    return cv2.erode(mask.astype(np.uint8), k).astype(bool)


def visible_pixels(
    scene_dirs: Sequence[str | Path],
    obj: Any,
    occluders: Sequence[Any] = (),
    erode_px: int = 2,
    max_views: int | None = None,
) -> list[np.ndarray]:
    """The RGB of the object's visible pixels, one array per view that shows it.

    Args:
        scene_dirs: BOP scene folders (read in order; a scene without the object adds none).
        obj: the ``ObjectModel`` (``obj_id`` selects the ground truth, ``mesh`` in metres).
        occluders: the other annotated objects' models, used where a view has no
            ``mask_visib``: their silhouettes are removed where they are nearer the camera
            (the depths of the models' origins, their centres in BOP models).
        erode_px: pixels eroded from each mask (>= 0).
        max_views: stop after this many views (None: all).

    Returns:
        (N_i, 3) uint8 RGB arrays, one per view with a visible pixel.
    """
    if int(erode_px) != erode_px or erode_px < 0:
        raise ValueError(f"erode_px: expected an integer >= 0, got {erode_px!r}")
    if max_views is not None and max_views < 1:
        raise ValueError(f"max_views: expected >= 1 or None, got {max_views!r}")
    erode_px = int(erode_px)
    out: list[np.ndarray] = []
    for scene in scene_dirs:
        metas = list(_metas_of(scene, obj.obj_id).values())  # none where it is not annotated
        others = None  # {obj_id: {im_id: ViewMeta}}, read only when a view has no mask_visib
        for m in metas:
            if max_views is not None and len(out) >= max_views:
                return out
            view = bop.load_view(m, load_depth=False)
            H, W = view.rgb.shape[:2]
            if view.mask_visib is not None:
                visible = view.mask_visib
            else:
                if others is None:
                    others = {o.obj_id: _metas_of(scene, o.obj_id) for o in occluders}
                visible = silhouette(obj, m.T_cam_obj, m.K, (W, H))
                depth = m.T_cam_obj[2, 3]
                for o in occluders:
                    mo = others[o.obj_id].get(m.im_id)
                    if mo is not None and mo.T_cam_obj[2, 3] < depth:
                        visible &= ~silhouette(o, mo.T_cam_obj, m.K, (W, H))
            visible = _erode(visible, erode_px)
            if visible.any():
                out.append(view.rgb[visible])
    return out


def _metas_of(scene: str | Path, obj_id: int) -> dict[int, bop.ViewMeta]:
    try:
        metas = bop.read_scene_meta(scene, int(obj_id))
    except bop.BopFormatError:
        raise
    except ValueError:  # the object is not annotated in this scene
        return {}
    return {m.im_id: m for m in metas if m.T_cam_obj is not None}


def summarise(pixels: Sequence[np.ndarray]) -> ColourSummary:
    """The median colour and saturation of the pixels of :func:`visible_pixels`.

    Args:
        pixels: (N_i, 3) uint8 RGB arrays.

    Returns:
        A ``ColourSummary`` over all the pixels.
    """
    pixels = [np.asarray(p) for p in pixels if len(p)]
    if not pixels:
        raise ValueError("pixels: expected at least one view with visible pixels, got none")
    rgb = np.concatenate(pixels).astype(np.uint8).reshape(-1, 3)
    hsv = cv2.cvtColor(rgb[:, None, :], cv2.COLOR_RGB2HSV)[:, 0, :]
    return ColourSummary(
        views=len(pixels),
        pixels=len(rgb),
        rgb=np.median(rgb, axis=0),
        value=float(np.median(hsv[:, 2])),
        saturation=float(np.median(hsv[:, 1])),
        saturated=float(np.mean(hsv[:, 1] > SATURATED)),
    )
