"""Which mask component is the object: the one both views of a pair agree on.

On a cluttered real frame the localisation's mask often has several components: the target
and other things of its colour (on the LM-O development frames, the duck's mask also covers
a yellow sponge and a yellow box). The most probable component alone then picks the wrong one
(:func:`estimator.roi.mask_region`). A pair of views constrains it: the object's centre is
one 3D point, so the right component on the reference and its partner on the query must

1. triangulate, with the pair's ``T_query_ref``, to a point that reprojects onto both
   centroids (the epipolar constraint), and
2. lie at the depths the two masks' apparent sizes give (:func:`estimator.roi.center_from_region`).

Each pair (i, j) of the components on the reference and the query scores

    log m_i + log m_j - e_ij^2 / (2 sigma_px^2)
        - (log(z_ref / zs_i)^2 + log(z_query / zs_j)^2) / (2 sigma_log_depth^2)

with ``m`` a component's summed probability, ``e_ij`` the sum of both reprojection errors
(pixels at ``PIXEL_SIZE``), ``z_ref``, ``z_query`` the triangulated point's depth in each
camera and ``zs`` the size-given depths; a reference component that no query component
agrees with scores ``log m_i - miss_penalty``. The reference component with the best score is
the object. With one component on the reference, or none on the query, this is the most
probable component, as before. Where the chosen component has a partner on the query, the
initial centre's depth fuses the triangulated depth with the size-given one
(:func:`fused_center`): on the real duck pairs whose component is right the size-given
centre is 12.5 cm off (median), the triangulated one 2.0 cm. Pure numpy and OpenCV; pixels
``(u, v)``, metres, OpenCV camera frames, ``T_a_b`` maps frame b to frame a.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from estimator.geometry import project, transform_points
from estimator.roi import Region, RoiSpec, center_from_region

__all__ = [
    "COMPONENTS",
    "DEFAULT_SPEC",
    "LOCALISATIONS",
    "PIXEL_SIZE",
    "StereoSpec",
    "check_localisation",
    "MULTI_SCALE_LOCALISATIONS",
    "check_localisation_scale",
    "check_scales_and_localisation",
    "localisation_scales",
    "fused_center",
    "match_regions",
    "pair_scores",
    "rank_regions",
]

LOCALISATIONS = ("reference", "two-view", "components", "two-view-components")
"""Which views pick the object's mask component (``TwoViewEstimator.localisation``): the
reference's most probable one, the one both views agree on (this module), each of the
reference's :data:`COMPONENTS` most probable ones in turn, the most confident estimate kept
(``estimator.model.starts.component_references``), or each of the :data:`COMPONENTS`
both views agree on best, from its two-view centre, the most confident estimate kept
(``estimator.model.starts.stereo_component_references``)."""

COMPONENTS = 3
"""Components the ``"components"`` and ``"two-view-components"`` localisations try, the most
probable (the best agreed on) first. Set from a first look at the real development pairs with
the shipped models (an ad hoc script): the confidence picked the same component of the first
3 as of the first 5 on all eight objects."""


def check_localisation(localisation: str) -> str:
    """``localisation`` itself, or a ``ValueError`` naming it unless one of ``LOCALISATIONS``."""
    if localisation not in LOCALISATIONS:
        raise ValueError(f"localisation: expected one of {LOCALISATIONS}, got {localisation!r}")
    return localisation


MAX_LOCALISATION_SCALE = 8.0
"""The largest ``localisation_scale`` accepted (the whole image at 8x the config size)."""


def check_localisation_scale(
    scale: float | Sequence[float], name: str = "localisation_scale"
) -> float | tuple[float, ...]:
    """``scale`` checked: a float, or a tuple of distinct ones; ``ValueError`` naming ``name``.

    The whole-image localisation runs at ``scale`` times the network's input size
    (``TwoViewEstimator.localisation_size``): 1 is the size it was trained at; 2 shows an
    object twice as far away as large as at 1 (the real LM-O frames are 0.75-1.44 m away, the
    renders' cameras 0.30-1.30 m). Several scales (``(1, 2, 3)``) localise at each, and the
    ``"components"`` and ``"two-view-components"`` localisations try the components of every
    one (:func:`check_scales_and_localisation`); a one-element sequence is that scale.

    Returns:
        One float for one scale, else a tuple of floats in the order given.
    """
    expected = (
        f"{name}: expected a number in (0, {MAX_LOCALISATION_SCALE:g}] or a non-empty sequence "
        f"of distinct ones, got {scale!r}"
    )
    values = scale if isinstance(scale, (list, tuple, np.ndarray)) else [scale]
    try:
        out = [float(v) for v in np.asarray(values, dtype=object).ravel()]
    except (TypeError, ValueError):
        raise ValueError(expected) from None
    ok = out and len(set(out)) == len(out)
    if not ok or not all(np.isfinite(v) and 0 < v <= MAX_LOCALISATION_SCALE for v in out):
        raise ValueError(expected)
    return out[0] if len(out) == 1 else tuple(out)


def localisation_scales(scale: float | Sequence[float]) -> tuple[float, ...]:
    """A checked ``localisation_scale`` as a tuple (one element for one scale)."""
    return scale if isinstance(scale, tuple) else (float(scale),)


MULTI_SCALE_LOCALISATIONS = ("components", "two-view-components")
"""The localisations that try several components, and so the components of several scales."""


def check_scales_and_localisation(
    scale: float | tuple[float, ...], localisation: str, name: str = "localisation_scale"
) -> None:
    """``ValueError`` naming ``name`` for several scales under a one-component localisation.

    ``"reference"`` and ``"two-view"`` start from one component, so there is no way to try
    those of several scales; ``"components"`` and ``"two-view-components"`` pool them.

    Args:
        scale: a checked ``localisation_scale`` (:func:`check_localisation_scale`).
        localisation: a checked localisation.
        name: the scale's name in the message.
    """
    if isinstance(scale, tuple) and localisation not in MULTI_SCALE_LOCALISATIONS:
        raise ValueError(
            f"{name}: several scales {scale} need the localisation "
            f"{' or '.join(map(repr, MULTI_SCALE_LOCALISATIONS))} (their components are tried "
            f"in turn), got localisation {localisation!r}"
        )


PIXEL_SIZE = (160, 120)
"""Reprojection errors are measured in pixels at this (W, H), as the centre errors elsewhere."""


@dataclass(frozen=True)
class StereoSpec:
    """How the components are matched (set a priori, not fitted: docs/results/real-frames.md).

    Attributes:
        sigma_px: reprojection error scale, pixels at ``PIXEL_SIZE`` (a mask centroid's
            noise: a few pixels).
        sigma_log_depth: scale of ``log(triangulated / size-given depth)`` (the size-given
            depth is off by ~25 % on the real frames).
        miss_penalty: what a reference component without a partner on the query loses.
        max_regions: components considered per view, the most probable first.
    """

    sigma_px: float = 3.0
    sigma_log_depth: float = 0.3
    miss_penalty: float = 3.0
    max_regions: int = 5

    def __post_init__(self) -> None:
        for name in ("sigma_px", "sigma_log_depth"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, got {v}")
        if not (np.isfinite(self.miss_penalty) and self.miss_penalty >= 0):
            raise ValueError(f"miss_penalty: expected a number >= 0, got {self.miss_penalty}")
        if int(self.max_regions) < 1:
            raise ValueError(f"max_regions: expected >= 1, got {self.max_regions}")


DEFAULT_SPEC = StereoSpec()
"""The scales every estimator uses unless told otherwise."""


def _log_mass(regions: Sequence[Region]) -> np.ndarray:
    """(N,) log of each component's summed probability (a zero mass floored at 1e-9)."""
    return np.log(np.array([max(r.mass, 1e-9) for r in regions], np.float64))


def pair_scores(
    ref_regions: Sequence[Region],
    query_regions: Sequence[Region],
    K_ref: np.ndarray,
    K_query: np.ndarray,
    T_query_ref: np.ndarray,
    roi_spec: RoiSpec,
    image_size: tuple[int, int],
    spec: StereoSpec = DEFAULT_SPEC,
) -> np.ndarray:
    """The score of every (reference, query) component pair (see the module docstring).

    Args:
        ref_regions: R components on the reference (``mass`` > 0), in the pixels of ``K_ref``.
        query_regions: Q components on the query, in the pixels of ``K_query``.
        K_ref: (3, 3) intrinsics of the reference mask.
        K_query: (3, 3) intrinsics of the query mask.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres.
        roi_spec: the object's ``RoiSpec`` (its size-given depth).
        image_size: (W, H) of both masks, pixels.
        spec: the matching's scales.

    Returns:
        (R, Q) float64 scores; ``-inf`` where the triangulated point is behind a camera.
    """
    R, Q = len(ref_regions), len(query_regions)
    out = np.full((R, Q), -np.inf)
    if R == 0 or Q == 0:
        return out
    T = np.asarray(T_query_ref, np.float64)
    K_ref, K_query = np.asarray(K_ref, np.float64), np.asarray(K_query, np.float64)
    scale = np.array([PIXEL_SIZE[0] / image_size[0], PIXEL_SIZE[1] / image_size[1]])
    c_ref = np.array([r.centroid for r in ref_regions], np.float64)  # (R, 2)
    c_q = np.array([r.centroid for r in query_regions], np.float64)  # (Q, 2)
    zs_ref = np.array([center_from_region(r, K_ref, roi_spec)[2] for r in ref_regions])
    zs_q = np.array([center_from_region(r, K_query, roi_spec)[2] for r in query_regions])
    ii, jj = np.meshgrid(np.arange(R), np.arange(Q), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    X = cv2.triangulatePoints(
        K_ref @ np.eye(4)[:3], K_query @ T[:3], c_ref[ii].T.copy(), c_q[jj].T.copy()
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        X = (X[:3] / X[3]).T  # (R*Q, 3) reference frame
    X_q = transform_points(T, X)
    ok = np.isfinite(X).all(1) & (X[:, 2] > 1e-3) & (X_q[:, 2] > 1e-3)
    if not ok.any():
        return out
    X, X_q, ii, jj = X[ok], X_q[ok], ii[ok], jj[ok]
    uv_ref, _ = project(X, K_ref)
    uv_q, _ = project(X_q, K_query)
    err = np.linalg.norm((uv_ref - c_ref[ii]) * scale, axis=1)
    err += np.linalg.norm((uv_q - c_q[jj]) * scale, axis=1)
    depth = np.log(X[:, 2] / zs_ref[ii]) ** 2 + np.log(X_q[:, 2] / zs_q[jj]) ** 2
    out[ii, jj] = (
        _log_mass(ref_regions)[ii]
        + _log_mass(query_regions)[jj]
        - err**2 / (2 * spec.sigma_px**2)
        - depth / (2 * spec.sigma_log_depth**2)
    )
    return out


def rank_regions(
    ref_regions: Sequence[Region],
    query_regions: Sequence[Region],
    K_ref: np.ndarray,
    K_query: np.ndarray,
    T_query_ref: np.ndarray,
    roi_spec: RoiSpec,
    image_size: tuple[int, int],
    spec: StereoSpec = DEFAULT_SPEC,
) -> list[tuple[int, int | None]]:
    """Every reference component, the one both views agree on best first, with its partner.

    A reference component's score is its best pair's (:func:`pair_scores`) or, where that is
    lower, its miss score ``log m_i - miss_penalty``; ties keep the more probable first.

    Args:
        ref_regions: R >= 1 components on the reference, the most probable first.
        query_regions: components on the query (may be empty).
        K_ref: (3, 3) intrinsics of the reference mask.
        K_query: (3, 3) intrinsics of the query mask.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres.
        roi_spec: the object's ``RoiSpec`` (its size-given depth).
        image_size: (W, H) of both masks, pixels.
        spec: the matching's scales.

    Returns:
        R pairs ``(i, j)``, the best score first: ``i`` indexes ``ref_regions``, ``j`` its
        partner in ``query_regions``, None where its miss score won.
    """
    if not ref_regions:
        raise ValueError("ref_regions: expected at least one component")
    scores = pair_scores(
        ref_regions, query_regions, K_ref, K_query, T_query_ref, roi_spec, image_size, spec
    )
    miss = _log_mass(ref_regions) - spec.miss_penalty
    matched = scores.max(axis=1, initial=-np.inf)
    order = np.argsort(-np.maximum(matched, miss), kind="stable")
    return [(int(i), int(np.argmax(scores[i])) if matched[i] > miss[i] else None) for i in order]


def match_regions(
    ref_regions: Sequence[Region],
    query_regions: Sequence[Region],
    K_ref: np.ndarray,
    K_query: np.ndarray,
    T_query_ref: np.ndarray,
    roi_spec: RoiSpec,
    image_size: tuple[int, int],
    spec: StereoSpec = DEFAULT_SPEC,
) -> tuple[int, int | None]:
    """The reference component both views agree on, and its partner on the query.

    Args: as :func:`rank_regions` (``ref_regions`` R >= 1, the most probable first).

    Returns:
        ``(i, j)``: the index into ``ref_regions`` (0, the most probable, when nothing on the
        query agrees better than its miss penalty allows) and into ``query_regions``, ``j``
        None when the chosen reference component has no partner (its miss score won); the
        first of :func:`rank_regions`.

    Example:
        >>> from estimator.geometry import project
        >>> K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
        >>> T = np.eye(4); T[0, 3] = -0.1                     # the query 10 cm to the right
        >>> spec = RoiSpec(diameter=0.1, size_depth_factor=1.0)
        >>> def region(X, K, mass):                           # a 30 px mask at 1 m
        ...     c = project(np.array([X]), K)[0][0]
        ...     return Region(c, (c[0] - 15, c[1] - 15, c[0] + 15, c[1] + 15), 30.0, 700, mass)
        >>> target, lookalike = [0.0, 0.0, 1.0], [-0.3, 0.1, 1.0]
        >>> ref = [region(lookalike, K, 900.0), region(target, K, 500.0)]
        >>> target_q = (T @ np.array([*target, 1.0]))[:3]
        >>> match_regions(ref, [region(target_q, K, 600.0)], K, K, T, spec, (320, 240))
        (1, 0)
    """
    return rank_regions(
        ref_regions, query_regions, K_ref, K_query, T_query_ref, roi_spec, image_size, spec
    )[0]


def fused_center(
    ref_region: Region,
    query_region: Region | None,
    K_ref: np.ndarray,
    K_query: np.ndarray,
    T_query_ref: np.ndarray,
    roi_spec: RoiSpec,
    image_size: tuple[int, int],
    spec: StereoSpec = DEFAULT_SPEC,
) -> np.ndarray:
    """The initial centre on the reference centroid's ray, its depth from both views.

    Two estimates of the depth: the reference mask's size (``roi.center_from_region``, log
    error ``sigma_log_depth``) and the triangulation with the query's centroid (log error
    ``sigma_px`` over how far the query projection moves per unit of log depth: small for a
    short or a forward baseline). They are averaged in log depth with inverse-variance weights,
    so a wide sideways baseline trusts the triangulation and a short one the size.

    Args:
        ref_region: the reference component (pixels of ``K_ref``).
        query_region: its partner on the query, or None (the size-given centre).
        K_ref: (3, 3) intrinsics of the reference mask.
        K_query: (3, 3) intrinsics of the query mask.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres.
        roi_spec: the object's ``RoiSpec``.
        image_size: (W, H) of both masks, pixels.
        spec: the scales.

    Returns:
        (3,) the centre, reference camera, metres (within ``roi_spec.depth_limits``).
    """
    c_size = center_from_region(ref_region, K_ref, roi_spec)
    if query_region is None:
        return c_size
    T = np.asarray(T_query_ref, np.float64)
    X = cv2.triangulatePoints(
        np.asarray(K_ref, np.float64) @ np.eye(4)[:3],
        np.asarray(K_query, np.float64) @ T[:3],
        np.asarray(ref_region.centroid, np.float64)[:, None],
        np.asarray(query_region.centroid, np.float64)[:, None],
    ).ravel()
    z_tri = X[2] / X[3] if abs(X[3]) > 1e-12 else np.nan
    lo, hi = roi_spec.depth_limits
    if not (np.isfinite(z_tri) and lo <= z_tri <= hi):
        return c_size
    ray = c_size / c_size[2]  # the reference centroid's ray at depth 1
    scale = np.array([PIXEL_SIZE[0] / image_size[0], PIXEL_SIZE[1] / image_size[1]])
    eps = 0.01
    uv = project(transform_points(T, np.stack([ray * z_tri, ray * z_tri * np.exp(eps)])), K_query)[
        0
    ]
    px_per_log_depth = float(np.linalg.norm((uv[1] - uv[0]) * scale)) / eps
    var_tri = (spec.sigma_px / max(px_per_log_depth, 1e-9)) ** 2
    var_size = spec.sigma_log_depth**2
    log_z = (np.log(z_tri) / var_tri + np.log(c_size[2]) / var_size) / (1 / var_tri + 1 / var_size)
    return ray * float(np.clip(np.exp(log_z), lo, hi))
