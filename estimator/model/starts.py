"""Where an estimate starts: the reference crops of each localisation mode.

Under ``model.localisation`` (:func:`localisation_starts`, the one dispatch for ours and the
late-fusion baseline) the estimate starts from the reference's own crop (``"reference"``),
from the mask component the query agrees with (``"two-view"``, :func:`recentre_with_query`),
from each of the most probable components (``"components"``, :func:`component_references`)
or from each of the components both views agree on best (``"two-view-components"``,
:func:`stereo_component_references`); with several ``model.localisation_scales`` the
components of every scale are tried. The matching itself is ``estimator.stereo_localisation``.
Conventions: metres, the reference camera's OpenCV frame, ``T_a_b`` maps frame b to frame a.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from estimator import roi
from estimator.model.encoding import localise, min_mask_pixels, recut
from estimator.model.records import Localisation
from estimator.stereo_localisation import (
    COMPONENTS,
    DEFAULT_SPEC,
    StereoSpec,
    fused_center,
    rank_regions,
)
from estimator.types import Reference, View

if TYPE_CHECKING:
    from estimator.model.network import TwoViewEstimator

__all__ = [
    "component_references",
    "localisation_starts",
    "recentre_with_query",
    "stereo_component_references",
]


def localisation_starts(
    model: TwoViewEstimator, ref: Reference, query: View, T_query_ref: np.ndarray
) -> list[Reference]:
    """The reference crops an estimate starts from under ``model.localisation``.

    One dispatch for ours (``inference.estimate_views``) and the late-fusion baseline:
    ``"reference"``: ``[ref]``; ``"two-view"``: ``[recentre_with_query(...)]``;
    ``"components"``: :func:`component_references`; ``"two-view-components"``:
    :func:`stereo_component_references`. A reference cut around a given centre (or with
    nothing localised) gives ``[ref]`` under every mode.

    Args:
        model: the estimator.
        ref: from ``encoding.encode_reference``.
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
    and the size-given depth (``fused_center``). Used by ``inference.estimate_views`` (and the
    late-fusion baseline) when ``model.localisation == "two-view"``.

    Args:
        model: the estimator.
        ref: from ``encoding.encode_reference`` (its crop's ``localisation`` is used).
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
    the most confident one is kept (``inference.estimate_views``), as under ``"components"``. With
    several ``model.localisation_scales`` both views are localised at each scale and the
    ``limit`` best of every scale are tried, the reference's own scale first.

    Args:
        model: the estimator.
        ref: from ``encoding.encode_reference`` (its crop's ``localisation`` is used).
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
                starts.append(recut(model, ref, fused_center(regions[i], partner, *args)))
    return starts or [ref]


def component_references(
    model: TwoViewEstimator, ref: Reference, limit: int = COMPONENTS
) -> list[Reference]:
    """The reference cut around each of its mask's most probable components.

    The ``"components"`` localisation: on a cluttered real frame the most probable component
    is often another object; the estimate runs from each of these and the most confident
    one is kept (``inference.estimate_views``).

    Args:
        model: the estimator.
        ref: from ``encoding.encode_reference`` (its crop's ``localisation`` is used).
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
        starts += [recut(model, ref, c) for c in centres]
    return starts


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


def _mask_components(model: TwoViewEstimator, prob: np.ndarray, limit: int) -> list[roi.Region]:
    """The (H, W) mask ``prob``'s components of at least ``config.min_mask_pixels`` pixels.

    The pixels counted at the input size (``encoding.min_mask_pixels``); of its ``limit`` most
    probable ones (``roi.mask_regions``), the most probable first.
    """
    min_px = min_mask_pixels(model, prob)
    return [r for r in roi.mask_regions(prob, limit=limit) if r.pixels >= min_px]
