"""The numpy boundary of :class:`TwoViewEstimator`: estimate, ``found``, confidence.

Functions of the model; the class exposes each as a thin method (``predict``, ``localise``,
``encode_view``, ``encode_reference``, ``encode_query``, ``estimate``, ``confidence``).

The pipeline: the reference is localised and its crop encoded (``estimator.model.encoding``:
:func:`localise`, :func:`encode_reference`); ``model.localisation`` gives the crops the
estimate starts from (``estimator.model.starts``: :func:`localisation_starts`); each query
is cut where the start says the object can be (:func:`encode_query`), the volume built from
the crops and the most confident estimate kept (:func:`estimate_views`). Nothing found on the
reference, a centre behind the query camera or a non-finite result gives
``Estimate.not_found``. The functions of ``encoding`` and ``starts`` are importable from here
too. Every call runs in eval mode without gradients and restores the model's mode.
Conventions: metres, the reference camera's OpenCV frame, ``T_a_b`` maps frame b to frame a.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from estimator import geometry
from estimator.imaging import as_array, check_K, check_point, check_rgb, check_same_camera
from estimator.model.encoding import (
    EvalMode,
    encode_query,
    encode_reference,
    encode_view,
    localise,
    model_device,
    recut,
)
from estimator.model.records import EstimatorOutput, RoiView
from estimator.model.starts import (
    component_references,
    localisation_starts,
    recentre_with_query,
    stereo_component_references,
)
from estimator.types import Estimate, Reference, View

if TYPE_CHECKING:
    from estimator.model.network import TwoViewEstimator

__all__ = [
    "component_references",
    "confidence",
    "encode_query",
    "encode_reference",
    "encode_view",
    "estimate",
    "estimate_encoded",
    "estimate_views",
    "estimate_with_start",
    "localisation_starts",
    "localise",
    "predict",
    "recentre_with_query",
    "stereo_component_references",
]


def _not_found(model: TwoViewEstimator, center: np.ndarray) -> Estimate:
    """The placeholder at ``center`` (3,), reference camera, metres (spread inf)."""
    return Estimate.not_found(model.keypoints_obj.double().cpu().numpy(), center)


def _check_pose(T_query_ref: np.ndarray, name: str = "T_query_ref") -> np.ndarray:
    T_query_ref = as_array(T_query_ref, name).astype(np.float64)
    if T_query_ref.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4), got {T_query_ref.shape}")
    geometry.check_rigid(name, T_query_ref)
    baseline = float(np.linalg.norm(T_query_ref[:3, 3]))
    if baseline <= 1e-3:
        raise ValueError(
            f"{name}: expected a baseline > 1 mm between the cameras, got {baseline:.2e} m"
        )
    return T_query_ref


def estimate(
    model: TwoViewEstimator,
    ref: Reference,
    query: View,
    T_query_ref: np.ndarray,
    center: np.ndarray | None = None,
) -> Estimate:
    """The pose from an encoded reference and a query view (the protocol's form).

    Args:
        model: the estimator.
        ref: from :func:`encode_reference`.
        query: the query view, same image size and ``K`` as the reference.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres (baseline
            > 1 mm).
        center: (3,) initial centre, reference camera, metres; None or ``ref.center_ref``:
            the reference's crop is used, another centre re-crops the reference around it.

    Returns:
        Estimate; ``found=False`` (confidence 0, placeholder pose at the initial centre) when
        nothing was localised, the centre is behind the query camera or the result is not
        finite.

    Raises:
        ValueError: naming the argument, on a bad image, K, T_query_ref or center.
    """
    return estimate_views(model, ref, [query], [T_query_ref], center)


def _check_query_count(model: TwoViewEstimator, n: int, name: str) -> None:
    """A ``ValueError`` naming ``name`` when the model cannot fuse ``n`` query views."""
    limit = model.max_query_views
    if limit is not None and n > limit:
        raise ValueError(
            f"{name}: this model fuses at most {limit} query view (query_fusion="
            f"{model.config.query_fusion!r}), got {n}"
        )


def estimate_views(
    model: TwoViewEstimator,
    ref: Reference,
    queries: Sequence[View],
    T_query_refs: Sequence[np.ndarray],
    center: np.ndarray | None = None,
) -> Estimate:
    """The pose from an encoded reference and K >= 1 query views fused in one volume.

    A model with ``config.query_fusion == "concat"`` takes one query; ``"mean_var"`` any
    number (``volume.build_fused_volume``). A query whose crop is undefined (the initial
    centre behind its camera) is left out; with none left the estimate is ``not_found``.
    With ``center`` None or the reference's own, ``model.localisation`` picks where the
    estimate starts (:func:`localisation_starts`): under ``"two-view"`` the first query picks
    the reference's mask component and refines its depth (:func:`recentre_with_query`); under
    ``"components"`` the estimate runs from each of the reference mask's most probable
    components (:func:`component_references`); under ``"two-view-components"`` from each of
    the components the first query agrees with best, at its two-view centre
    (:func:`stereo_component_references`); another ``center`` is used as it is. With
    ``model.depth_hypotheses`` other than ``(1.0,)`` (and ``center`` None or the reference's
    own) it runs at each factor of each initial centre's depth; the most confident estimate
    is returned (:mod:`estimator.depth_hypotheses`).

    Args:
        model: the estimator.
        ref: from :func:`encode_reference`.
        queries: the query views, each of the reference image's size and ``K``.
        T_query_refs: (4, 4) rigid reference-to-query camera transform per query, metres
            (baseline > 1 mm each).
        center: (3,) initial centre, reference camera, metres; None or ``ref.center_ref``:
            the reference's crop is used, another centre re-crops the reference around it.

    Returns:
        Estimate (see :func:`estimate`).

    Raises:
        ValueError: naming the argument, on a bad image, K, pose or centre, on a count of
            queries the model cannot fuse, or on ``queries`` and ``T_query_refs`` of
            different lengths.
    """
    return estimate_with_start(model, ref, queries, T_query_refs, center)[0]


def estimate_with_start(
    model: TwoViewEstimator,
    ref: Reference,
    queries: Sequence[View],
    T_query_refs: Sequence[np.ndarray],
    center: np.ndarray | None = None,
) -> tuple[Estimate, Reference]:
    """:func:`estimate_views`, and the reference crop the returned estimate started from.

    A tool that scores the localisation as well as the pose (``evaluation.real_dev``) reads
    which mask component was kept without estimating again.

    Args:
        model: the estimator.
        ref: from :func:`encode_reference`.
        queries: the query views, each of the reference image's size and ``K``.
        T_query_refs: (4, 4) rigid reference-to-query camera transform per query, metres.
        center: (3,) initial centre, reference camera, metres, or None (see
            :func:`estimate_views`).

    Returns:
        ``(estimate, start)``: ``start`` is the ``Reference`` cut around the initial centre
        the estimate ran from, before any depth factor: under ``"two-view"`` the component
        the query agreed with, under ``"components"`` and ``"two-view-components"`` the most
        confident component, else ``ref`` (or its re-cut around a given ``center``); when
        nothing was found, the first start.

    Raises:
        ValueError: as :func:`estimate_views`.
    """
    if model.config.objective != "joint":
        raise ValueError(
            f"model: a {model.config.objective!r} network has no pose head; wrap it in "
            "estimator.baselines.MonocularBaseline or LateFusionBaseline"
        )
    queries, T_query_refs = list(queries), list(T_query_refs)
    if not queries or len(queries) != len(T_query_refs):
        raise ValueError(
            f"queries, T_query_refs: expected the same number >= 1 of views and poses, got "
            f"{len(queries)} and {len(T_query_refs)}"
        )
    _check_query_count(model, len(queries), "queries")  # before any encoding
    poses = []
    for i, (query, T) in enumerate(zip(queries, T_query_refs, strict=True)):
        name = "query" if len(queries) == 1 else f"queries[{i}]"
        check_rgb(f"{name}.rgb", query.rgb)
        check_same_camera(query.K, np.asarray(ref.view.K, np.float64))
        if np.asarray(query.rgb).shape != np.asarray(ref.view.rgb).shape:
            raise ValueError(
                f"{name}.rgb: expected the shape of the reference image {ref.view.rgb.shape}, "
                f"got {query.rgb.shape}"
            )
        poses.append(_check_pose(T, "T_query_ref" if len(queries) == 1 else f"T_query_refs[{i}]"))
    factors = model.depth_hypotheses
    own = True  # the reference's own localised centre (None, or given as it is)
    if center is not None:
        center = check_point("center", center)
        if not np.allclose(center, ref.center_ref, atol=1e-9):
            ref = encode_reference(model, ref.view, center)
            factors, own = (1.0,), False  # another centre is used as it is
    if ref.features is None:
        return _not_found(model, ref.center_ref), ref
    starts = localisation_starts(model, ref, queries[0], poses[0]) if own else [ref]
    ref = starts[0]  # where a not-found placeholder goes: the first start's centre
    best, kept = None, ref  # the most confident (raw) over starts and factors, first on a tie
    for start in starts:
        for factor in factors:
            c = np.asarray(start.center_ref) * factor
            at = start if factor == 1.0 else recut(model, start, c)
            if at.features is None:
                continue
            encoded = [
                (encode_query(model, at, q, T), T) for q, T in zip(queries, poses, strict=True)
            ]
            est = _estimate_raw(model, at, encoded)
            if best is None or (est.found and (not best.found or est.confidence > best.confidence)):
                best, kept = est, start
    if best is None:
        return _not_found(model, ref.center_ref), ref
    if best.found:
        best = best._replace(confidence=_calibrated(model, best.confidence))
    return best, kept


def estimate_encoded(
    model: TwoViewEstimator,
    ref: Reference,
    encoded: Sequence[tuple[RoiView | None, np.ndarray]],
) -> Estimate:
    """The pose from an encoded reference and already encoded query views.

    What :func:`estimate_views` does after :func:`encode_query`: a tool that scores many
    subsets of the same views (``agents.sequential_replay``) encodes each view once. The
    inputs are not checked again (use :func:`estimate_views` for that).

    Args:
        model: the estimator.
        ref: from :func:`encode_reference` (the centre the queries were cut around).
        encoded: ``(encode_query(...), T_query_ref (4, 4))`` per query; a None crop (the
            centre behind that camera) is left out.

    Returns:
        Estimate (see :func:`estimate`).
    """
    est = _estimate_raw(model, ref, encoded)
    return est._replace(confidence=_calibrated(model, est.confidence)) if est.found else est


def _calibrated(model: TwoViewEstimator, conf: float) -> float:
    """The raw confidence through the model's calibration, where it has one."""
    if model.confidence_calibration is None:
        return conf
    return float(model.confidence_calibration.apply([conf])[0])  # the probability of success


def _estimate_raw(
    model: TwoViewEstimator,
    ref: Reference,
    encoded: Sequence[tuple[RoiView | None, np.ndarray]],
) -> Estimate:
    """:func:`estimate_encoded` with the raw confidence (no calibration)."""
    if ref.features is None:
        return _not_found(model, ref.center_ref)
    encoded = [(q, T) for q, T in encoded if q is not None]
    if not encoded:
        return _not_found(model, ref.center_ref)
    _check_query_count(model, len(encoded), "encoded")
    dev = model_device(model)

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, dtype=torch.float32, device=dev)[None]

    r = ref.features
    (q, T), rest = encoded[0], encoded[1:]
    one = torch.ones(1, dtype=torch.bool, device=dev)
    extra = [(qe.features, t(qe.K), t(Te), one) for qe, Te in rest] or None
    with EvalMode(model):
        out = model.forward_features(
            r.features, q.features, t(r.K), t(T), t(ref.center_ref), t(q.K), extra=extra
        )
        conf = float(confidence(model, out)[0])
    level = out.fine if out.fine is not None else out.coarse
    T = out.T_ref_obj[0].double().cpu().numpy()
    kp = level.keypoints[0].double().cpu().numpy()
    spread = level.spread[0].double().cpu().numpy()
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(kp))):
        return _not_found(model, ref.center_ref)
    T[:3, :3] = geometry.project_to_so3(torch.from_numpy(T[:3, :3])).numpy()  # float64
    return Estimate(T, kp, spread, conf, True)


def confidence(model: TwoViewEstimator, out: EstimatorOutput) -> torch.Tensor:
    """Confidence in [0, 1] of each estimate, from the volumes and the soft inliers.

    ``confidence = inlier_fraction * exp(-mean_spread / (0.2 * diameter))`` where the
    inlier fraction is ``mean_i sigmoid(gamma1 * (gamma2 - d_i))`` of the keypoints under
    the final pose and ``mean_spread`` the mean std of the last level's distributions.

    Args:
        model: the estimator.
        out: from ``model.forward``.

    Returns:
        (B,) confidences.
    """
    level = out.fine if out.fine is not None else out.coarse
    inliers = model._soft_inliers(out.T_ref_obj, level.keypoints) / model.config.num_keypoints
    peaked = torch.exp(-level.spread.mean(-1) / (0.2 * model.diameter))  # (B,)
    conf = torch.nan_to_num(inliers * peaked, nan=0.0)
    return conf.clamp(0.0, 1.0)


def predict(
    model: TwoViewEstimator,
    ref_rgb: np.ndarray,
    query_rgb: np.ndarray,
    K: np.ndarray,
    T_query_ref: np.ndarray,
    center: np.ndarray | None = None,
) -> Estimate:
    """Estimate the object pose in the reference camera from two images.

    :func:`encode_reference` then :func:`estimate`.

    Args:
        model: the estimator.
        ref_rgb: (H, W, 3) uint8 reference image (any size).
        query_rgb: (H, W, 3) uint8 query image of the same size.
        K: (3, 3) intrinsics of both images.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres; the
            baseline must exceed 1 mm.
        center: (3,) initial centre in the reference camera, metres, or None (localised).

    Returns:
        Estimate (see :func:`estimate`).

    Raises:
        ValueError: naming the argument, on a bad image, K, T_query_ref or center.
    """
    ref = check_rgb("ref_rgb", ref_rgb)
    query = check_rgb("query_rgb", query_rgb)
    if ref.shape != query.shape:
        raise ValueError(f"query_rgb: expected the shape of ref_rgb {ref.shape}, got {query.shape}")
    K = check_K(K, ref.shape)
    T_query_ref = _check_pose(T_query_ref)
    if center is not None:
        center = check_point("center", center)
    eye = np.eye(4)
    encoded = encode_reference(model, View(ref, K, eye), center)
    return estimate(model, encoded, View(query, K, eye), T_query_ref)
