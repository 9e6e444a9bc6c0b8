"""The project's currency: a rendered or real ``View``, a two-view ``Pair`` and an ``Estimate``.

The dataset writer, the training loader, the env and the evaluation all pass these types.
Conventions: metres, OpenCV camera frame, ``T_a_b`` maps points in frame b to frame a.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from estimator.geometry import invert_transform


@dataclass(frozen=True, eq=False)
class View:
    """One camera image with what is known about it.

    Attributes:
        rgb: (H, W, 3) uint8 image.
        K: (3, 3) float64 intrinsics of ``rgb``.
        T_cam_world: (4, 4) float64 world-to-camera transform (OpenCV camera frame);
            identity when no world frame is known.
        depth: (H, W) float32 depth in metres (0 where empty), or None.
        mask: (H, W) bool full (amodal) mask of the target object, or None.
        mask_visib: (H, W) bool visible mask of the target object, or None.
        T_cam_obj: (4, 4) float64 ground-truth target pose in this camera, or None.
        visib_fract: visible fraction of the target in [0, 1], or None.
        scene_id: BOP scene id, or None.
        im_id: BOP image id, or None.
    """

    rgb: np.ndarray
    K: np.ndarray
    T_cam_world: np.ndarray
    depth: np.ndarray | None = None
    mask: np.ndarray | None = None
    mask_visib: np.ndarray | None = None
    T_cam_obj: np.ndarray | None = None
    visib_fract: float | None = None
    scene_id: int | None = None
    im_id: int | None = None

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return int(self.rgb.shape[1])

    @property
    def T_world_cam(self) -> np.ndarray:
        """(4, 4) camera-to-world transform (the camera pose in the world)."""
        return invert_transform(self.T_cam_world)


@dataclass(frozen=True, eq=False)
class Pair:
    """A reference and a query view of the same static scene.

    Attributes:
        ref: the reference view (the estimate is expressed in its camera frame).
        query: the query view.
        T_query_ref: (4, 4) reference-camera to query-camera transform.
        T_ref_obj: (4, 4) ground-truth object pose in the reference camera, or None.
        obj_id: the target object's id (BOP) or 0.
    """

    ref: View
    query: View
    T_query_ref: np.ndarray
    T_ref_obj: np.ndarray | None = None
    obj_id: int = 0

    @classmethod
    def from_views(cls, ref: View, query: View, obj_id: int = 0) -> Pair:
        """Pair two views by their world poses: ``T_query_ref = T_query_world @ T_world_ref``."""
        T_query_ref = query.T_cam_world @ invert_transform(ref.T_cam_world)
        return cls(ref, query, T_query_ref, ref.T_cam_obj, obj_id)

    @property
    def baseline_m(self) -> float:
        """Distance between the two camera centres, metres."""
        return float(np.linalg.norm(invert_transform(self.T_query_ref)[:3, 3]))


class Estimate(NamedTuple):
    """An object pose estimate in the reference camera, from any estimator.

    Attributes:
        T_ref_obj: (4, 4) float64 estimated object pose in the reference camera frame.
        keypoints_ref: (N, 3) float64 estimated 3D keypoints, reference camera frame, metres.
        keypoint_spread: (N,) float64 standard deviation of each keypoint's distribution, metres.
        confidence: in [0, 1]; higher means more trustworthy (no ground truth used).
        found: False when the object was not found (e.g. an empty reference mask); the pose
            is then a placeholder (identity rotation at the prior centre) and must not be used.
    """

    T_ref_obj: np.ndarray
    keypoints_ref: np.ndarray
    keypoint_spread: np.ndarray
    confidence: float
    found: bool


def same_object(a: object, b: object, atol: float = 1e-6) -> bool:
    """Whether two object records (``ObjectModel``, a checkpoint's stored object) agree.

    Compares the keypoints (metres, object frame) and the diameter, which is what a trained
    estimator depends on.
    """
    kp_a = np.asarray(a.keypoints, dtype=np.float64)
    kp_b = np.asarray(b.keypoints, dtype=np.float64)
    return (
        kp_a.shape == kp_b.shape
        and bool(np.allclose(kp_a, kp_b, atol=atol))
        and abs(float(a.diameter) - float(b.diameter)) < atol
    )
