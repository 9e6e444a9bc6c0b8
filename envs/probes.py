"""Probes that fail if the estimator learns the camera instead of the object.

Each probe renders controlled views of one tabletop scene and asks the estimator (through
the ``PoseEstimator`` protocol, plus ``localise`` where the estimator has one) something a
shortcut would get wrong:

* :func:`aim_probe` (a): the camera aimed at the object, then so that the object appears
  10, 25, 40 % of the image width from the centre; the predicted mask's centroid must follow
  the object (error in pixels at 160 x 120).
* :func:`fixation_probe` (b): the same pairs with the query camera looking at the true centre
  and 10 cm off it; the success rates must agree.
* :func:`absent_probe` (c): blank, noise and object-absent reference images must give
  ``found=False``.
* :func:`depth_probe` (d): the object at 0.35 m and at 1.2 m must be found and scored.

Figures, not pass/fail: ``scripts/probe_estimator.py`` prints them with 95 % bootstrap
intervals; ``tests/envs/test_probes.py`` holds the shipped estimator to the issue's bounds on
a few scenes. Ground truth is read only to score. Metres, OpenCV camera frames.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, NamedTuple

import numpy as np

from envs.camera import look_at, look_at_pixel
from envs.scene import SceneConfig, TabletopScene
from estimator import metrics, roi
from estimator.geometry import relative_pose, transform_points
from estimator.objects import ObjectModel
from estimator.types import View

__all__ = [
    "PROBE_SIZE",
    "absent_probe",
    "aim_probe",
    "depth_probe",
    "fixation_probe",
]

PROBE_SIZE = (160, 120)
"""Pixel errors are reported at this (W, H), whatever the render size."""


class ProbeScene(NamedTuple):
    """A scene and the estimator under probe."""

    scene: TabletopScene
    estimator: Any
    scorer: metrics.PoseScorer


@contextmanager
def _open(
    estimator: Any, scene_config: SceneConfig | None, object_model: Any
) -> Iterator[ProbeScene]:
    """The probe's scene (closed on exit), the estimator and a scorer for the object."""
    obj = estimator.object_model if object_model is None else object_model
    if not isinstance(obj, ObjectModel):
        raise ValueError(
            f"object_model: the estimator keeps a {type(obj).__name__}, not a renderable "
            "ObjectModel; pass object_model (e.g. envs.objects.resolve_object('mug'))"
        )
    scene = TabletopScene(obj, scene_config or SceneConfig(width=320, height=240))
    try:
        yield ProbeScene(scene, estimator, metrics.PoseScorer.for_object(obj))
    finally:
        scene.close()


def _eye(rng: np.random.Generator, target: np.ndarray, distance: float) -> np.ndarray:
    e = math.radians(rng.uniform(25.0, 55.0))
    a = rng.uniform(-math.pi, math.pi)
    return target + distance * np.array(
        [math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]
    )


def _centroid_at_probe_size(mask: np.ndarray) -> np.ndarray | None:
    """The true visible mask's centroid, measured at full resolution, in PROBE_SIZE pixels."""
    region = roi.mask_region(mask)
    if region is None:
        return None
    h, w = mask.shape
    return (region.centroid + 0.5) * np.array([PROBE_SIZE[0] / w, PROBE_SIZE[1] / h]) - 0.5


def _predicted_centroid(estimator: Any, view: View) -> np.ndarray | None:
    """The localised mask's centroid in :data:`PROBE_SIZE` pixels (None: nothing found)."""
    loc = estimator.localise(view.rgb, view.K)
    if loc.region is None:
        return None
    h, w = loc.prob.shape  # the localisation size (the estimator's input size x its scale)
    scale = np.array([PROBE_SIZE[0] / w, PROBE_SIZE[1] / h])
    return (loc.region.centroid + 0.5) * scale - 0.5  # pixel centres at integers


def aim_probe(
    estimator: Any,
    seeds: Sequence[int],
    offsets: Sequence[float] = (0.0, 0.10, 0.25, 0.40),
    distance: float = 0.6,
    scene_config: SceneConfig | None = None,
    object_model: Any = None,
) -> dict[float, np.ndarray]:
    """Probe (a): does the predicted mask follow the object as the camera's aim moves?

    For each scene one camera position; the camera is aimed so that the target's centre
    appears at ``offset * W`` from the image centre (left or right at random).

    Args:
        estimator: a two-view estimator with ``localise``.
        seeds: scene seeds.
        offsets: fractions of the image width.
        distance: camera distance from the target, metres.
        scene_config: render settings (default 320 x 240).
        object_model: the object to render (None: the estimator's, if an ``ObjectModel``).

    Returns:
        offset -> (len(seeds),) centroid errors at 160 x 120 (inf where nothing was found or
        the target is hidden).
    """
    out = {float(o): np.full(len(seeds), np.inf) for o in offsets}
    with _open(estimator, scene_config, object_model) as p:
        K, (W, H) = p.scene.K, (p.scene.config.width, p.scene.config.height)
        for i, seed in enumerate(seeds):
            p.scene.reset(int(seed))
            rng = np.random.default_rng([int(seed), 7])
            target = p.scene.target_center_world
            eye = _eye(rng, target, distance)
            sign = rng.choice([-1.0, 1.0])
            for o in offsets:
                uv = np.array([(W - 1) / 2 + sign * o * W, (H - 1) / 2])
                view = p.scene.render(look_at_pixel(eye, target, K, uv), with_depth=False)
                true = _centroid_at_probe_size(view.mask_visib)
                pred = _predicted_centroid(estimator, view)
                if true is not None and pred is not None:
                    out[float(o)][i] = float(np.linalg.norm(pred - true))
    return out


def _query_camera(
    rng: np.random.Generator, T_world_ref: np.ndarray, fixation: np.ndarray, move: float
) -> np.ndarray:
    """Sideways or up/down by ``move`` metres in the reference frame, looking at ``fixation``."""
    axis = np.zeros(3)
    axis[rng.integers(2)] = rng.choice([-1.0, 1.0])
    eye = transform_points(T_world_ref, (move * axis)[None])[0]
    eye[2] = max(eye[2], 0.05)
    return look_at(eye, fixation)


def fixation_probe(
    estimator: Any,
    seeds: Sequence[int],
    fixation_offset_m: float = 0.10,
    move_m: tuple[float, float] = (0.10, 0.30),
    distance: tuple[float, float] = (0.45, 0.9),
    scene_config: SceneConfig | None = None,
    object_model: Any = None,
) -> dict[str, np.ndarray]:
    """Probe (b): does the estimate depend on where the query camera looks?

    Per scene: a reference camera looking at the target; a query camera moved sideways or
    up/down by ``move_m``, once looking at the true centre and once at a point
    ``fixation_offset_m`` away from it (random direction). Same reference, same position.

    Args:
        estimator: any ``PoseEstimator``.
        seeds: scene seeds (one pair each).
        fixation_offset_m: the off-target fixation distance, metres.
        move_m: range of the query move, metres.
        distance: range of the reference camera's distance, metres.
        scene_config: render settings (default 320 x 240).
        object_model: the object to render (None: the estimator's, if an ``ObjectModel``).

    Returns:
        ``{"true": (S,) bool success, "off": (S,) bool success}``.
    """
    ok = {"true": np.zeros(len(seeds), bool), "off": np.zeros(len(seeds), bool)}
    with _open(estimator, scene_config, object_model) as p:
        for i, seed in enumerate(seeds):
            p.scene.reset(int(seed))
            rng = np.random.default_rng([int(seed), 8])
            target = p.scene.target_center_world
            ref = p.scene.render(look_at(_eye(rng, target, rng.uniform(*distance)), target))
            enc = estimator.encode_reference(ref)
            move = rng.uniform(*move_m)
            d = rng.normal(size=3)
            off = target + fixation_offset_m * d / np.linalg.norm(d)
            state = rng.bit_generator.state
            for key, fix in (("true", target), ("off", off)):
                rng.bit_generator.state = state  # the same move for both fixations
                query = p.scene.render(_query_camera(rng, ref.T_world_cam, fix, move))
                T_qr = relative_pose(query.T_cam_world, ref.T_cam_world)
                est = estimator.estimate(enc, query, T_qr, rng=np.random.default_rng(seed))
                err = p.scorer.error(est.T_ref_obj, ref.T_cam_obj)
                ok[key][i] = bool(p.scorer.success(err))
    return ok


def absent_probe(
    estimator: Any,
    seeds: Sequence[int],
    scene_config: SceneConfig | None = None,
    object_model: Any = None,
) -> dict[str, np.ndarray]:
    """Probe (c): blank, noise and object-absent reference views must not be "found".

    Per seed: a uniform grey image (random level), uniform noise, and a rendered view of
    the scene whose camera looks 0.5 m away from the target so that it is not in view
    (re-drawn until its visible fraction is 0). The query view is a real view of the scene.

    Args:
        estimator: any ``PoseEstimator``.
        seeds: seeds (one image of each kind each).
        scene_config: render settings (default 320 x 240).
        object_model: the object to render (None: the estimator's, if an ``ObjectModel``).

    Returns:
        ``{kind: (S,) bool found}`` and ``{kind + "_confidence": (S,) float}`` for the kinds
        "blank", "noise", "absent".
    """
    kinds = ("blank", "noise", "absent")
    out: dict[str, np.ndarray] = {}
    for k in kinds:
        out[k] = np.zeros(len(seeds), bool)
        out[k + "_confidence"] = np.zeros(len(seeds))
    with _open(estimator, scene_config, object_model) as p:
        K, (W, H) = p.scene.K, (p.scene.config.width, p.scene.config.height)
        for i, seed in enumerate(seeds):
            p.scene.reset(int(seed))
            rng = np.random.default_rng([int(seed), 9])
            target = p.scene.target_center_world
            absent = None
            for _ in range(50):
                away = target + np.r_[rng.normal(size=2), 0.0]
                away = target + 0.5 * (away - target) / np.linalg.norm(away - target)
                view = p.scene.render(look_at(_eye(rng, away, 0.6), away), with_depth=False)
                if not view.visib_fract:
                    absent = view
                    break
            if absent is None:
                raise RuntimeError(f"seed {seed}: no camera without the target in 50 draws")
            query = p.scene.render(look_at(_eye(rng, target, 0.6), target), with_depth=False)
            images = {
                "blank": np.full((H, W, 3), rng.integers(0, 256), np.uint8),
                "noise": rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
                "absent": absent.rgb,
            }
            for k in kinds:
                ref = View(images[k], K, absent.T_cam_world)
                enc = estimator.encode_reference(ref)
                T_qr = relative_pose(query.T_cam_world, absent.T_cam_world)
                est = estimator.estimate(enc, query, T_qr, rng=np.random.default_rng(seed))
                out[k][i] = bool(est.found)
                out[k + "_confidence"][i] = float(est.confidence)
    return out


def depth_probe(
    estimator: Any,
    seeds: Sequence[int],
    depths: Sequence[float] = (0.35, 1.2),
    move_m: tuple[float, float] = (0.10, 0.25),
    scene_config: SceneConfig | None = None,
    object_model: Any = None,
    true_center: bool = False,
) -> dict[float, dict[str, np.ndarray]]:
    """Probe (d): is the object found and scored near and far?

    Per seed and depth: a reference camera at that distance looking at the target and a
    query camera moved sideways or up/down by ``move_m`` (scaled with the depth / 0.6, so the
    angle between the views stays alike), looking at the target. ``true_center`` gives the
    estimator the target's true centre instead of its own localisation: what is left of a
    failure then is the network's, not the initial centre's.

    Args:
        estimator: any ``PoseEstimator``.
        seeds: scene seeds.
        depths: camera distances, metres.
        move_m: query move range at 0.6 m, metres.
        scene_config: render settings (default 320 x 240).
        object_model: the object to render (None: the estimator's, if an ``ObjectModel``).
        true_center: pass ``center=`` the target's centre in the reference camera (metres).

    Returns:
        depth -> ``{"found": (S,) bool, "success": (S,) bool, "error": (S,) metres,
        "center_depth_error": (S,) metres}``, the last ``|z|`` of the reference's own initial
        centre minus the true one (NaN where it localised nothing).
    """
    out = {
        float(z): {
            "found": np.zeros(len(seeds), bool),
            "success": np.zeros(len(seeds), bool),
            "error": np.zeros(len(seeds)),
            "center_depth_error": np.full(len(seeds), np.nan),
        }
        for z in depths
    }
    with _open(estimator, scene_config, object_model) as p:
        for i, seed in enumerate(seeds):
            p.scene.reset(int(seed))
            for z in depths:
                rng = np.random.default_rng([int(seed), 10])
                target = p.scene.target_center_world
                ref = p.scene.render(look_at(_eye(rng, target, z), target))
                enc = estimator.encode_reference(ref)
                move = rng.uniform(*move_m) * z / 0.6
                query = p.scene.render(_query_camera(rng, ref.T_world_cam, target, move))
                T_qr = relative_pose(query.T_cam_world, ref.T_cam_world)
                truth = transform_points(ref.T_cam_world, target[None])[0]
                center = truth if true_center else None
                est = estimator.estimate(
                    enc, query, T_qr, center=center, rng=np.random.default_rng(seed)
                )
                err = p.scorer.error(est.T_ref_obj, ref.T_cam_obj)
                r = out[float(z)]
                if enc.center_ref is not None:
                    r["center_depth_error"][i] = abs(float(enc.center_ref[2]) - truth[2])
                r["found"][i], r["success"][i], r["error"][i] = (
                    bool(est.found),
                    bool(p.scorer.success(err)),
                    float(err),
                )
    return out
