"""The whole-image localisation at a multiple of the input size (``localisation_scale``)."""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from estimator import roi
from estimator.geometry import project, scale_intrinsics
from estimator.loading import load_estimator
from estimator.model import EstimatorConfig, TwoViewEstimator, encoding, inference
from estimator.model import starts as starts_module
from estimator.model.records import Localisation
from estimator.run_options import add_run_options, run_options
from estimator.stereo_localisation import check_localisation_scale
from estimator.types import View
from tests.conftest import patch_localise


@pytest.fixture
def tiny(box):
    return TwoViewEstimator(EstimatorConfig.preset("tiny"), box).eval()


def _K(W: int, H: int) -> np.ndarray:
    return np.array([[W * 0.9, 0, (W - 1) / 2], [0, W * 0.9, (H - 1) / 2], [0, 0, 1.0]])


def _blob(size, uv, radius, value=0.9):
    W, H = size
    v, u = np.mgrid[0:H, 0:W]
    p = np.zeros((H, W), np.float32)
    p[(u - uv[0]) ** 2 + (v - uv[1]) ** 2 <= radius**2] = value
    return p


@pytest.mark.parametrize("bad", [0, -1.0, 8.5, float("nan"), float("inf"), "two", None])
def test_a_bad_scale_names_the_argument(bad, tiny):
    with pytest.raises(ValueError, match="localisation_scale: expected a number in"):
        check_localisation_scale(bad)
    with pytest.raises(ValueError, match="scale: expected"):
        tiny.set_localisation_scale(bad)
    if bad is not None:  # None: load_estimator keeps the estimator's own
        with pytest.raises(ValueError, match="localisation_scale"):
            load_estimator(tiny, localisation_scale=bad)
    from estimator.evaluation.config import EvalConfig

    if bad is not None:  # None: each model's own
        with pytest.raises(ValueError, match="localisation_scale"):
            EvalConfig(localisation_scale=bad)
    assert tiny.localisation_scale == 1.0  # left as it was


def test_the_whole_image_is_segmented_at_the_scaled_size_with_its_intrinsics(tiny):
    W, H = tiny.image_size
    rgb = np.random.default_rng(0).integers(0, 255, (3 * H, 3 * W, 3), dtype=np.uint8)
    K = _K(3 * W, 3 * H)
    assert tiny.localisation_size == (W, H)  # the default: the size it was trained at
    loc1 = tiny.localise(rgb, K)
    assert loc1.prob.shape == (H, W)
    assert load_estimator(tiny, localisation_scale=2) is tiny
    assert tiny.localisation_scale == 2.0 and tiny.localisation_size == (2 * W, 2 * H)
    loc2 = tiny.localise(rgb, K)
    assert loc2.prob.shape == (2 * H, 2 * W)
    assert np.allclose(loc2.K, scale_intrinsics(K, 2 / 3, 2 / 3))
    tiny.set_localisation_scale(1.5)
    assert tiny.localisation_size == (round(1.5 * W), round(1.5 * H))


def test_a_scaled_mask_gives_the_same_centre_and_the_same_minimum_size(tiny, monkeypatch):
    """The initial centre comes from the mask in its own pixels, so a mask twice as large
    at twice the size gives the same centre; the minimum component size is counted at the
    input size (a component 4x the pixels at scale 2 is as large)."""
    W, H = tiny.image_size
    K_img = _K(W, H)
    X = np.array([0.03, -0.02, 0.6])
    r1 = 3
    min_px = tiny.config.min_mask_pixels
    centres = {}
    for s in (1, 2):
        size = (s * W, s * H)
        K_s = scale_intrinsics(K_img, s, s)
        uv = project(X[None], K_s)[0][0]
        prob = _blob(size, uv, s * r1)
        seen = []

        def fake_features(images, p=prob, seen=seen):
            seen.append(tuple(images.shape[-2:]))
            logits = torch.logit(torch.tensor(np.clip(p, 1e-6, 1 - 1e-6)))
            return SimpleNamespace(seg_logits=logits[None, None])

        monkeypatch.setattr(tiny, "features", fake_features)
        tiny.set_localisation_scale(s)
        loc = tiny.localise(np.full((H, W, 3), 90, np.uint8), K_img)
        assert seen == [(s * H, s * W)]  # the image the network saw
        assert loc.prob.shape == prob.shape and loc.region is not None
        centres[s] = loc.center_ref
        # the minimum size, counted at the input size
        assert encoding.min_mask_pixels(tiny, prob) == pytest.approx(min_px * s * s)
        small = _blob(size, uv, 0.45 * s * np.sqrt(min_px))  # ~0.6 min_px at the input size
        assert roi.mask_region(small).pixels < min_px * s * s
        assert starts_module._mask_components(tiny, small, 3) == []
    assert np.linalg.norm(centres[1][:2] / centres[1][2] - centres[2][:2] / centres[2][2]) < 0.01
    assert centres[2][2] == pytest.approx(centres[1][2], rel=0.1)


def test_two_view_components_rank_in_the_scaled_masks_pixels(tiny, monkeypatch):
    """At scale 2 both masks are twice the size; the two-view ranking gets that size, not the
    input size, and still picks the component the query agrees with."""
    W, H = tiny.image_size
    s = 2
    K_img = _K(W, H)
    K_s = scale_intrinsics(K_img, s, s)
    T = np.eye(4)
    T[0, 3] = -0.08
    target, lookalike = np.array([0.0, 0.0, 0.6]), np.array([-0.12, 0.05, 0.6])
    radius = max(2, int(round(s * tiny.roi_spec.size_depth_factor * K_img[0, 0] * 0.1 / 0.6 / 2)))
    uv_t, uv_l = (project(p[None], K_s)[0][0] for p in (target, lookalike))
    uv_tq = project((T @ np.array([*target, 1.0]))[:3][None], K_s)[0][0]
    ref_prob = np.maximum(_blob((s * W, s * H), uv_l, radius, 0.95),
                          _blob((s * W, s * H), uv_t, radius, 0.7))  # fmt: skip
    query_prob = _blob((s * W, s * H), uv_tq, radius)

    def fake_localise(model, rgb, K_, scale=None):
        prob = ref_prob if int(rgb[0, 0, 0]) == 100 else query_prob
        K_p = scale_intrinsics(K_, s, s)
        region = roi.mask_region(prob)
        return Localisation(prob, region, roi.center_from_region(region, K_p, model.roi_spec), K_p)

    sizes = []
    real_rank = starts_module.rank_regions
    monkeypatch.setattr(
        starts_module, "rank_regions", lambda *a: sizes.append(a[6]) or real_rank(*a)
    )
    patch_localise(monkeypatch, fake_localise)
    tiny.set_localisation_scale(s)
    rgb_ref = np.full((H, W, 3), 100, np.uint8)
    ref = inference.encode_reference(tiny, View(rgb_ref, K_img, np.eye(4)))
    query = View(np.full((H, W, 3), 101, np.uint8), K_img, np.eye(4))
    starts = inference.stereo_component_references(tiny, ref, query, T)
    assert sizes == [(s * W, s * H)]
    first = project(np.asarray(starts[0].center_ref)[None], K_img)[0][0]
    assert np.linalg.norm(first - uv_t / s) < 1.0  # the target, in input-size pixels


def test_the_flag_parses_and_a_bad_value_names_it(capsys):
    p = argparse.ArgumentParser()
    add_run_options(p, localisation=True)
    assert "localisation_scale" not in run_options(p, p.parse_args([]))  # the model's own
    parsed = run_options(p, p.parse_args(["--localisation-scale", "2.5"]))
    assert parsed["localisation_scale"] == 2.5
    with pytest.raises(SystemExit):
        run_options(p, p.parse_args(["--localisation-scale", "0"]))
    assert "--localisation-scale" in capsys.readouterr().err


def test_the_evaluations_variants_keep_every_run_time_setting(tiny):
    """``ours``, ``ours_coarse`` and ``ours_svd`` are copies of the estimator with a config
    change; each keeps the scale (and the other run-time settings) it was given."""
    from estimator.evaluation import EvalConfig
    from estimator.evaluation.methods import make_methods

    tiny.set_localisation("two-view-components").set_localisation_scale(2.5)
    tiny.set_depth_hypotheses((0.7, 1.0, 1.4))
    methods = make_methods(tiny, EvalConfig(num_hypotheses=8))
    for name in ("ours", "ours_coarse", "ours_svd"):
        m = methods[name]
        assert m.localisation_scale == 2.5, name
        assert m.localisation == "two-view-components", name
        assert m.depth_hypotheses == (0.7, 1.0, 1.4), name
    assert methods["late_fusion_soft_ransac"].estimator.localisation_scale == 2.5


# ------------------------------------------------------------------ several scales


def test_several_scales_check_to_a_tuple_and_bad_ones_name_the_argument():
    assert check_localisation_scale([2]) == 2.0  # one scale: the number
    assert check_localisation_scale([1, 2, 3]) == (1.0, 2.0, 3.0)
    assert check_localisation_scale(np.array([2.0, 1.0])) == (2.0, 1.0)  # the order given
    for bad in ([], [1, 1], [1, 9], [1, float("nan")], [1, "x"]):
        with pytest.raises(ValueError, match="localisation_scale: expected .* distinct"):
            check_localisation_scale(bad)


def test_several_scales_need_a_components_localisation(tiny):
    from estimator.evaluation.config import EvalConfig

    with pytest.raises(ValueError, match="scale: several scales .* got localisation 'reference'"):
        tiny.set_localisation_scale((1, 2))
    assert tiny.localisation_scale == 1.0
    tiny.set_localisation("components").set_localisation_scale([1, 2])
    assert tiny.localisation_scales == (1.0, 2.0) and tiny.localisation_size == tiny.image_size
    with pytest.raises(ValueError, match="several scales .* got localisation 'two-view'"):
        tiny.set_localisation("two-view")
    assert tiny.localisation == "components"
    # set together, the settings as they end up are checked, in either order
    tiny.set_run_settings(localisation="reference", localisation_scale=2)
    assert (tiny.localisation, tiny.localisation_scale) == ("reference", 2.0)
    tiny.set_run_settings(localisation="two-view-components", localisation_scale=(2, 1))
    assert tiny.localisation_scales == (2.0, 1.0)
    with pytest.raises(ValueError, match="several scales"):
        load_estimator(tiny, localisation="two-view", localisation_scale=(1, 3))
    with pytest.raises(ValueError, match="localisation_scale: several scales"):
        EvalConfig(localisation="reference", localisation_scale=(1, 2))
    assert EvalConfig(localisation_scale=(1, 2)).localisation_scale == (1.0, 2.0)  # models' own
    assert EvalConfig(localisation="components", localisation_scale=[1, 2]).localisation_scale == (
        1.0,
        2.0,
    )


def test_the_flag_takes_several_scales_with_a_components_localisation(capsys):
    p = argparse.ArgumentParser()
    add_run_options(p, localisation=True)
    args = p.parse_args(["--localisation", "two-view-components", "--localisation-scale", "1", "2"])
    assert run_options(p, args)["localisation_scale"] == (1.0, 2.0)
    with pytest.raises(SystemExit):
        run_options(
            p, p.parse_args(["--localisation", "two-view", "--localisation-scale", "1", "2"])
        )
    assert "--localisation-scale: several scales" in capsys.readouterr().err
    # without --localisation the model's own is checked when it is loaded
    assert run_options(p, p.parse_args(["--localisation-scale", "1", "2"])) == {
        "precision": "auto",
        "localisation_scale": (1.0, 2.0),
    }


def _scaled_localise(probs: dict[tuple, dict[int, np.ndarray]], calls: list):
    """A fake ``inference.localise``: the mask of the image (by its first pixel) at a scale."""

    def fake(model, rgb, K_, scale=None):
        s = model.localisation_scales[0] if scale is None else scale
        prob = probs[int(rgb[0, 0, 0])][s]
        calls.append((int(rgb[0, 0, 0]), s))
        K_p = scale_intrinsics(K_, s, s)
        region = roi.mask_region(prob)
        if region is None or region.pixels < encoding.min_mask_pixels(model, prob):
            return Localisation(prob, None, np.array([0.0, 0.0, model.prior_depth]), K_p)
        return Localisation(prob, region, roi.center_from_region(region, K_p, model.roi_spec), K_p)

    return fake


def test_two_view_components_try_the_best_of_every_scale(tiny, monkeypatch):
    """Scales (1, 2): both views are localised at each scale, each scale's masks ranked at
    their own size, and the best of every scale tried, the reference's own scale first."""
    W, H = tiny.image_size
    K_img = _K(W, H)
    X = np.array([0.05, 0.0, 0.9])
    T = np.eye(4)
    T[0, 3] = -0.1
    probs: dict = {100: {}, 101: {}}
    for s in (1, 2):
        K_s = scale_intrinsics(K_img, s, s)
        uv_r = project(X[None], K_s)[0][0]
        uv_q = project((T @ np.array([*X, 1.0]))[:3][None], K_s)[0][0]
        probs[100][s] = _blob((s * W, s * H), uv_r, 3 * s)
        probs[101][s] = _blob((s * W, s * H), uv_q, 3 * s)
    calls: list = []
    patch_localise(monkeypatch, _scaled_localise(probs, calls))
    sizes = []
    real_rank = starts_module.rank_regions
    monkeypatch.setattr(
        starts_module, "rank_regions", lambda *a: sizes.append(a[6]) or real_rank(*a)
    )
    tiny.set_run_settings(localisation="two-view-components", localisation_scale=(1, 2))
    ref = inference.encode_reference(tiny, View(np.full((H, W, 3), 100, np.uint8), K_img, T))
    query = View(np.full((H, W, 3), 101, np.uint8), K_img, np.eye(4))
    starts = inference.stereo_component_references(tiny, ref, query, T)
    assert sizes == [(W, H), (2 * W, 2 * H)]  # each scale ranked in its own pixels
    assert calls == [(100, 1.0), (100, 2.0), (101, 1.0), (101, 2.0)]
    assert len(starts) == 2  # one component a scale, both with a partner: both re-cut
    for start in starts:
        uv = project(np.asarray(start.center_ref)[None], K_img)[0][0]
        assert np.linalg.norm(uv - project(X[None], K_img)[0][0]) < 1.5
    tiny.set_run_settings(localisation_scale=1)  # one scale: one start, as before
    calls.clear()
    ref1 = inference.encode_reference(tiny, View(np.full((H, W, 3), 100, np.uint8), K_img, T))
    assert len(inference.stereo_component_references(tiny, ref1, query, T)) == 1
    assert calls == [(100, 1.0), (101, 1.0)]


def test_the_reference_is_cut_at_the_first_scale_that_finds_the_object(tiny, monkeypatch):
    """Scales (1, 2) where the object is too small at 1: the reference comes from scale 2,
    and the components localisation reuses that mask and tries scale 1's (none) too."""
    W, H = tiny.image_size
    K_img = _K(W, H)
    X = np.array([0.0, 0.02, 1.2])
    probs = {100: {}}
    for s, r in ((1, 0), (2, 4)):  # one pixel at scale 1: under the minimum size
        uv = project(X[None], scale_intrinsics(K_img, s, s))[0][0]
        probs[100][s] = _blob((s * W, s * H), uv, r)
    calls: list = []
    patch_localise(monkeypatch, _scaled_localise(probs, calls))
    tiny.set_run_settings(localisation="components", localisation_scale=(1, 2))
    ref = inference.encode_reference(
        tiny, View(np.full((H, W, 3), 100, np.uint8), K_img, np.eye(4))
    )
    assert ref.features is not None
    assert ref.features.localisation.prob.shape == (2 * H, 2 * W)
    assert calls == [(100, 1.0), (100, 2.0)]
    starts = inference.component_references(tiny, ref)
    assert starts == [ref]  # scale 1 has no component of the minimum size
    assert calls[2:] == [(100, 1.0)]  # scale 2's mask reused, scale 1's localised again


def test_several_scales_run_end_to_end(tiny):
    """The tiny network (untrained) gives an estimate or not-found, without an error."""
    W, H = tiny.image_size
    rng = np.random.default_rng(1)
    rgb_r = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    rgb_q = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    T = np.eye(4)
    T[0, 3] = -0.1
    est = load_estimator(tiny, localisation="two-view-components", localisation_scale=[1, 2])
    out = est.predict(rgb_r, rgb_q, _K(W, H), T)
    assert out.found in (True, False)
    if out.found:
        assert np.all(np.isfinite(out.T_ref_obj))
