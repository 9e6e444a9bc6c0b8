"""The numpy boundary of :class:`TwoViewEstimator`: localise, zoom, estimate, ``found``.

Functions of the model; the class exposes each as a thin method (``predict``, ``localise``,
``encode_view``, ``encode_reference``, ``encode_query``, ``estimate``, ``confidence``).

The pipeline (``estimator.roi``): the whole reference image, resized to the config size,
is segmented (:func:`localise`); the most probable mask component gives the initial centre
(its centroid at the depth its apparent size gives); both views are then cut around that
centre at full resolution and resampled to the config size with their intrinsics
(:func:`encode_reference`, :func:`encode_query`), and the volume is built from the crops.
Nothing found on the reference (fewer than ``min_mask_pixels`` pixels), a centre behind the
query camera or a non-finite result gives ``Estimate.not_found``. Every call runs in eval
mode without gradients and restores the model's mode.
Conventions: metres, the reference camera's OpenCV frame, ``T_a_b`` maps frame b to frame a.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from estimator import geometry, roi
from estimator.features import ViewFeatures, normalize_rgb
from estimator.imaging import (
    as_array,
    check_K,
    check_point,
    check_rgb,
    check_same_camera,
    crop_with_K,
    resize_rgb,
    resize_with_K,
)
from estimator.model.records import EstimatorOutput, Localisation, RoiView
from estimator.stereo_localisation import (
    COMPONENTS,
    DEFAULT_SPEC,
    StereoSpec,
    fused_center,
    rank_regions,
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


def _device(model: TwoViewEstimator) -> torch.device:
    return model.keypoints_obj.device


def _not_found(model: TwoViewEstimator, center: np.ndarray) -> Estimate:
    """The placeholder at ``center`` (3,), reference camera, metres (spread inf)."""
    return Estimate.not_found(model.keypoints_obj.double().cpu().numpy(), center)


class _EvalMode:
    """``with _EvalMode(model):`` eval mode and inference mode, the model's mode restored."""

    def __init__(self, model: TwoViewEstimator):
        self.model = model

    def __enter__(self) -> None:
        self.was_training = self.model.training
        self.model.eval()
        self.inference = torch.inference_mode()
        self.inference.__enter__()

    def __exit__(self, *exc) -> None:
        self.inference.__exit__(*exc)
        self.model.train(self.was_training)


def encode_view(model: TwoViewEstimator, rgb: np.ndarray) -> ViewFeatures:
    """Features of one image resized (not cropped) to the config size.

    Args:
        model: the estimator.
        rgb: (H, W, 3) uint8 image of any size.

    Returns:
        ViewFeatures with batch size 1 at the config size (eval mode, no gradient).
    """
    a = resize_rgb(check_rgb("rgb", rgb), model.image_size)
    with _EvalMode(model):
        return model.features(normalize_rgb(a).to(_device(model)))


def localise(
    model: TwoViewEstimator, rgb: np.ndarray, K: np.ndarray, scale: float | None = None
) -> Localisation:
    """Find the object on a whole image: its mask, its largest component, the initial centre.

    The image is resized to ``model.localisation_size`` (the input size times the first of
    ``model.localisation_scales``), or to ``scale`` times the input size, and segmented.

    Args:
        model: the estimator.
        rgb: (H, W, 3) uint8 image of any size.
        K: (3, 3) intrinsics of it.
        scale: the multiple of the input size; None: the model's first scale.

    Returns:
        Localisation (mask probabilities at the localisation size, the component, the
        centre); ``region`` is None when fewer pixels have p > 0.5 than
        ``config.min_mask_pixels`` scaled to that size (:func:`_min_pixels`).
    """
    rgb = check_rgb("rgb", rgb)
    K = check_K(K, rgb.shape)
    size = model.localisation_size if scale is None else model.localisation_size_at(scale)
    small, K_small = resize_with_K(rgb, K, size)
    with _EvalMode(model):
        seg = model.features(normalize_rgb(small).to(_device(model))).seg_logits
    prob = torch.sigmoid(seg[0, 0].float()).cpu().numpy()
    region = roi.mask_region(prob)
    if region is not None and region.pixels < _min_pixels(model, prob):
        region = None
    if region is None:
        pp = K_small[:2, 2][None]
        center = geometry.unproject(pp, np.array([model.prior_depth]), K_small)[0]
    else:
        center = roi.center_from_region(region, K_small, model.roi_spec)
    return Localisation(prob, region, center, K_small)


def _min_pixels(model: TwoViewEstimator, prob: np.ndarray) -> float:
    """``config.min_mask_pixels`` (counted at the input size) at the size of ``prob`` (H, W)."""
    W, H = model.image_size
    return model.config.min_mask_pixels * prob.shape[0] * prob.shape[1] / (W * H)


def _encode_crop(
    model: TwoViewEstimator,
    rgb: np.ndarray,
    K: np.ndarray,
    box: tuple,
    localisation: Localisation | None = None,
) -> RoiView:
    crop, K_crop = crop_with_K(rgb, K, box, model.image_size)
    with _EvalMode(model):
        feats = model.features(normalize_rgb(crop).to(_device(model)))
    return RoiView(feats, K_crop, tuple(float(b) for b in box), localisation)


def encode_reference(
    model: TwoViewEstimator, ref: View, center: np.ndarray | None = None
) -> Reference:
    """Localise the object on the reference view, then encode the crop around it.

    Args:
        model: the estimator.
        ref: the reference view (``rgb`` (H, W, 3) uint8 of any size, ``K`` of it).
        center: (3,) initial centre to crop around instead of the localised one, metres.

    Returns:
        ``Reference`` whose ``center_ref`` is the initial centre and whose ``features`` are
        the crop's ``RoiView``; ``features`` is None when nothing was found (then every
        ``estimate`` is ``not_found``).
    """
    rgb = check_rgb("ref.rgb", ref.rgb)
    K = check_K(ref.K, rgb.shape, "ref.K")
    loc = None
    if center is None:
        for scale in model.localisation_scales:  # several: the first that finds the object
            loc = localise(model, rgb, K, scale)
            if loc.region is not None:
                break
        if loc.region is None:
            return Reference(ref, loc.center_ref, None)
        center = loc.center_ref
    return _reference_at(model, ref, rgb, K, check_point("center", center), loc)


def _reference_at(
    model: TwoViewEstimator,
    ref: View,
    rgb: np.ndarray,
    K: np.ndarray,
    center: np.ndarray,
    loc: Localisation | None,
) -> Reference:
    """The reference cut around ``center`` (3,) and encoded (no crop within 5 cm of it)."""
    if center[2] <= 0.05:
        return Reference(ref, center, None)
    box = roi.reference_box(center, K, model.roi_spec)
    return Reference(ref, center, _encode_crop(model, rgb, K, box, loc))


def recentre_with_query(
    model: TwoViewEstimator,
    ref: Reference,
    query: View,
    T_query_ref: np.ndarray,
    spec: StereoSpec = DEFAULT_SPEC,
) -> Reference:
    """The reference re-cut around the mask component the query agrees with.

    ``estimator.stereo_localisation``: the query image is localised too, and of the
    reference mask's components (at least ``config.min_mask_pixels`` pixels each) the one
    that triangulates consistently with a query component, at the depths both masks' sizes
    give, is taken; with a partner on the query, the centre's depth fuses the triangulated
    and the size-given depth (``fused_center``). Used by :func:`estimate_views` (and the
    late-fusion baseline) when ``model.localisation == "two-view"``.

    Args:
        model: the estimator.
        ref: from :func:`encode_reference` (its crop's ``localisation`` is used).
        query: the query view (``rgb``, ``K``), checked by the caller.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres, checked.
        spec: the matching's scales.

    Returns:
        ``ref`` itself when it was cut around a given centre, nothing was localised, or its
        most probable component is the one chosen and has no partner on the query; else a
        new ``Reference`` around the new initial centre (with the same ``localisation``).
    """
    return stereo_component_references(model, ref, query, T_query_ref, limit=1, spec=spec)[0]


def stereo_component_references(
    model: TwoViewEstimator,
    ref: Reference,
    query: View,
    T_query_ref: np.ndarray,
    limit: int = COMPONENTS,
    spec: StereoSpec = DEFAULT_SPEC,
) -> list[Reference]:
    """The reference cut around each of the mask components both views agree on best.

    The ``"two-view-components"`` localisation: the reference's components ranked as the
    ``"two-view"`` localisation ranks them (``stereo_localisation.rank_regions``), each cut
    around its two-view centre (``fused_center``: the size-given depth fused with the
    triangulated one where it has a partner on the query); the estimate runs from each and
    the most confident one is kept (:func:`estimate_views`), as under ``"components"``. With
    several ``model.localisation_scales`` both views are localised at each scale and the
    ``limit`` best of every scale are tried, the reference's own scale first.

    Args:
        model: the estimator.
        ref: from :func:`encode_reference` (its crop's ``localisation`` is used).
        query: the query view (``rgb``, ``K``), checked by the caller.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres, checked.
        limit: at most this many components (at least ``config.min_mask_pixels`` pixels
            each) of each scale, the best agreed on first.
        spec: the matching's scales.

    Returns:
        ``[ref]`` when it was cut around a given centre or nothing was localised; else one
        ``Reference`` per component, the best agreed on first: ``ref`` itself for the most
        probable component of its own mask without a partner on the query, else a re-cut
        around the component's centre (with the same ``localisation``).
    """
    loc = None if ref.features is None else ref.features.localisation
    if loc is None or loc.K is None:
        return [ref]
    starts = []
    for scale, r_loc in _scale_localisations(model, ref, loc):
        regions = _mask_components(model, r_loc.prob, spec.max_regions)
        if not regions:
            continue
        q_loc = localise(model, query.rgb, query.K, scale)
        q_regions = _mask_components(model, q_loc.prob, spec.max_regions)
        size = (r_loc.prob.shape[1], r_loc.prob.shape[0])  # (W, H) of both masks at ``scale``
        args = (r_loc.K, q_loc.K, T_query_ref, model.roi_spec, size, spec)
        for i, j in rank_regions(regions, q_regions, *args)[: max(int(limit), 1)]:
            if r_loc is loc and i == 0 and j is None:
                starts.append(ref)
            else:
                partner = None if j is None else q_regions[j]
                starts.append(_recut(model, ref, fused_center(regions[i], partner, *args)))
    return starts or [ref]


def _scale_localisations(
    model: TwoViewEstimator, ref: Reference, loc: Localisation
) -> list[tuple[float, Localisation]]:
    """``(scale, localisation)`` of the reference at each ``model.localisation_scales``.

    ``loc`` (the one the reference was cut from) comes first and is reused at its own scale
    (the scale whose size its mask has); the reference image is localised again at the others.
    """
    own = (loc.prob.shape[1], loc.prob.shape[0])
    scales = model.localisation_scales
    sizes = [model.localisation_size_at(s) for s in scales]
    own_scale = scales[sizes.index(own)] if own in sizes else own[0] / model.image_size[0]
    rgb, K = np.asarray(ref.view.rgb), np.asarray(ref.view.K, np.float64)
    others = [
        (s, localise(model, rgb, K, s))
        for s, size in zip(scales, sizes, strict=True)
        if size != own
    ]
    return [(own_scale, loc), *others]


def localisation_starts(
    model: TwoViewEstimator, ref: Reference, query: View, T_query_ref: np.ndarray
) -> list[Reference]:
    """The reference crops an estimate starts from under ``model.localisation``.

    One dispatch for ours (:func:`estimate_views`) and the late-fusion baseline:
    ``"reference"``: ``[ref]``; ``"two-view"``: ``[recentre_with_query(...)]``;
    ``"components"``: :func:`component_references`; ``"two-view-components"``:
    :func:`stereo_component_references`. A reference cut around a given centre (or with
    nothing localised) gives ``[ref]`` under every mode.

    Args:
        model: the estimator.
        ref: from :func:`encode_reference`.
        query: the (first) query view, checked by the caller.
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres, checked.

    Returns:
        The starts, at least one; the estimate from each is made and the most confident kept.
    """
    mode = model.localisation
    if mode == "two-view":
        return [recentre_with_query(model, ref, query, T_query_ref)]
    if mode == "components":
        return component_references(model, ref)
    if mode == "two-view-components":
        return stereo_component_references(model, ref, query, T_query_ref)
    return [ref]


def component_references(
    model: TwoViewEstimator, ref: Reference, limit: int = COMPONENTS
) -> list[Reference]:
    """The reference cut around each of its mask's most probable components.

    The ``"components"`` localisation: on a cluttered real frame the most probable component
    is often another object; the estimate runs from each of these and the most confident
    one is kept (:func:`estimate_views`).

    Args:
        model: the estimator.
        ref: from :func:`encode_reference` (its crop's ``localisation`` is used).
        limit: at most this many components (at least ``config.min_mask_pixels`` pixels
            each), the most probable first.

    Returns:
        ``[ref, ...]``: ``ref`` itself first (cut around the most probable component), then
        the reference re-cut around each further component's size-given centre
        (``roi.center_from_region``), then (with several ``model.localisation_scales``) around
        each of the ``limit`` most probable components at every other scale; ``[ref]`` when it
        was cut around a given centre or nothing was localised.
    """
    loc = None if ref.features is None else ref.features.localisation
    if loc is None or loc.K is None:
        return [ref]
    starts = [ref]
    for _, r_loc in _scale_localisations(model, ref, loc):
        regions = _mask_components(model, r_loc.prob, int(limit))
        if r_loc is loc:
            regions = regions[1:]  # its most probable one is ``ref`` itself
        centres = [roi.center_from_region(r, r_loc.K, model.roi_spec) for r in regions]
        starts += [_recut(model, ref, c) for c in centres]
    return starts


def _mask_components(model: TwoViewEstimator, prob: np.ndarray, limit: int) -> list[roi.Region]:
    """The (H, W) mask ``prob``'s components of at least ``config.min_mask_pixels`` pixels.

    The pixels counted at the input size (:func:`_min_pixels`); of its ``limit`` most
    probable ones (``roi.mask_regions``), the most probable first.
    """
    min_px = _min_pixels(model, prob)
    return [r for r in roi.mask_regions(prob, limit=limit) if r.pixels >= min_px]


def _recut(model: TwoViewEstimator, ref: Reference, center: np.ndarray) -> Reference:
    """The reference view cut again around ``center`` (3,), keeping its localisation."""
    rgb, K = np.asarray(ref.view.rgb), np.asarray(ref.view.K, np.float64)
    loc = None if ref.features is None else ref.features.localisation
    return _reference_at(model, ref.view, rgb, K, center, loc)


def encode_query(
    model: TwoViewEstimator, ref: Reference, query: View, T_query_ref: np.ndarray
) -> RoiView | None:
    """The query view cut where the reference says the object can be, encoded.

    Args:
        model: the estimator.
        ref: from :func:`encode_reference`.
        query: the query view (``rgb`` of any size, its ``K``).
        T_query_ref: (4, 4) rigid reference-to-query camera transform, metres.

    Returns:
        The query crop's ``RoiView``, or None when the centre is behind the query camera.
    """
    rgb = check_rgb("query.rgb", query.rgb)
    K = check_K(query.K, rgb.shape, "query.K")
    box = roi.query_box(ref.center_ref, T_query_ref, K, model.roi_spec)
    if box is None:
        return None
    return _encode_crop(model, rgb, K, box)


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
            at = start if factor == 1.0 else _recut(model, start, c)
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
    dev = _device(model)

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, dtype=torch.float32, device=dev)[None]

    r = ref.features
    (q, T), rest = encoded[0], encoded[1:]
    one = torch.ones(1, dtype=torch.bool, device=dev)
    extra = [(qe.features, t(qe.K), t(Te), one) for qe, Te in rest] or None
    with _EvalMode(model):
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
