"""estimator.stereo_localisation and the two-view localisation of the estimator."""

import numpy as np
import pytest

from estimator import roi
from estimator.geometry import project
from estimator.model import EstimatorConfig, TwoViewEstimator, inference
from estimator.model import starts as starts_module
from estimator.model.records import Localisation
from estimator.roi import Region, RoiSpec
from estimator.stereo_localisation import StereoSpec, match_regions, pair_scores, rank_regions
from estimator.types import View
from tests.conftest import patch_localise

K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
SPEC = RoiSpec(diameter=0.1, size_depth_factor=1.0)


def _pose(dx: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = -dx  # the query camera dx to the right of the reference
    return T


def _region(X, mass: float, T: np.ndarray | None = None) -> Region:
    """A 30-pixel mask of the 0.1 m object at X (the reference frame), seen from T."""
    X = np.asarray(X, float)
    if T is not None:
        X = (T @ np.array([*X, 1.0]))[:3]
    c = project(X[None], K)[0][0]
    ext = 300.0 * 0.1 / X[2]
    box = (c[0] - ext / 2, c[1] - ext / 2, c[0] + ext / 2, c[1] + ext / 2)
    return Region(c, box, ext, int(ext * ext), mass)


TARGET, LOOKALIKE = [0.0, 0.0, 1.0], [-0.3, 0.1, 1.0]


def test_the_component_the_query_agrees_with_wins_over_a_more_probable_lookalike():
    T = _pose(0.1)
    ref = [_region(LOOKALIKE, 900.0), _region(TARGET, 500.0)]
    # the query sees the target, and the lookalike at another place (it moved: no match)
    query = [_region([0.2, -0.1, 1.1], 950.0, T), _region(TARGET, 600.0, T)]
    assert match_regions(ref, query, K, K, T, SPEC, (320, 240))[0] == 1
    scores = pair_scores(ref, query, K, K, T, SPEC, (320, 240))
    assert scores.shape == (2, 2) and np.argmax(scores[1]) == 1
    assert scores[1, 1] > scores.max(axis=1)[0]


def test_rank_regions_orders_every_reference_component_the_best_agreed_on_first():
    T = _pose(0.1)
    ref = [_region(LOOKALIKE, 900.0), _region(TARGET, 500.0), _region([0.2, 0.1, 1.2], 100.0)]
    query = [_region([0.2, -0.1, 1.1], 950.0, T), _region(TARGET, 600.0, T)]
    ranked = rank_regions(ref, query, K, K, T, SPEC, (320, 240))
    assert ranked[0] == (1, 1) == match_regions(ref, query, K, K, T, SPEC, (320, 240))
    assert sorted(i for i, _ in ranked) == [0, 1, 2]  # each once
    assert dict(ranked)[0] is None and dict(ranked)[2] is None  # no partner: their miss scores
    assert [i for i, _ in ranked[1:]] == [0, 2]  # then by mass (miss = log m - penalty)
    assert rank_regions(ref, [], K, K, T, SPEC, (320, 240)) == [(0, None), (1, None), (2, None)]
    with pytest.raises(ValueError, match="ref_regions"):
        rank_regions([], query, K, K, T, SPEC, (320, 240))


def test_no_query_component_or_no_agreement_keeps_the_most_probable():
    T = _pose(0.1)
    ref = [_region(LOOKALIKE, 900.0), _region(TARGET, 500.0)]
    assert match_regions(ref, [], K, K, T, SPEC, (320, 240))[0] == 0
    far = [_region([0.4, 0.3, 1.5], 600.0, T)]  # agrees with neither
    assert match_regions(ref, far, K, K, T, SPEC, (320, 240))[0] == 0


def test_the_size_depth_term_separates_components_on_the_same_epipolar_line():
    """Along a sideways baseline both candidates triangulate consistently (same image row);
    only the depth their mask sizes give tells them apart."""
    T = _pose(0.1)
    near = [0.0, 0.0, 0.6]
    ref = [_region(TARGET, 500.0), _region(near, 450.0)]
    # the query's component is where the near candidate would be (its own size: 0.6 m)
    query = [_region(near, 500.0, T)]
    assert match_regions(ref, query, K, K, T, SPEC, (320, 240))[0] == 1


def test_points_behind_a_camera_score_minus_inf():
    T = _pose(0.1)
    ref = [_region(TARGET, 500.0)]
    bad = Region(np.array([2500.0, 119.5]), (0, 0, 1, 1), 30.0, 900, 500.0)  # rays diverge
    s = pair_scores(ref, [bad], K, K, T, SPEC, (320, 240))
    assert s.shape == (1, 1) and not np.isfinite(s[0, 0]) and s[0, 0] < 0


def test_stereo_spec_and_inputs_are_checked():
    with pytest.raises(ValueError, match="sigma_px"):
        StereoSpec(sigma_px=0.0)
    with pytest.raises(ValueError, match="max_regions"):
        StereoSpec(max_regions=0)
    with pytest.raises(ValueError, match="ref_regions"):
        match_regions([], [], K, K, _pose(0.1), SPEC, (320, 240))


def test_mask_regions_ranks_by_mass_and_limits():
    m = np.zeros((20, 20), np.float32)
    m[1:3, 1:3] = 0.9  # 4 px, mass 3.6
    m[10:13, 10:13] = 0.6  # 9 px, mass 5.4
    rs = roi.mask_regions(m)
    assert [r.pixels for r in rs] == [9, 4]
    assert rs[0].mass == pytest.approx(5.4, rel=1e-5)
    assert len(roi.mask_regions(m, limit=1)) == 1 and roi.mask_regions(np.zeros((4, 4))) == []
    assert roi.mask_region(m).pixels == 9
    with pytest.raises(ValueError, match="limit"):
        roi.mask_regions(m, limit=0)


@pytest.fixture()
def tiny(box):
    return TwoViewEstimator(EstimatorConfig.preset("tiny"), box).eval()


def _blob_prob(size, uvs, radius=6):
    W, H = size
    v, u = np.mgrid[0:H, 0:W]
    p = np.zeros((H, W), np.float32)
    for (cu, cv), val in uvs:
        p[(u - cu) ** 2 + (v - cv) ** 2 <= radius**2] = val
    return p


def test_two_view_estimator_recuts_the_reference_on_the_component_the_query_agrees_with(
    tiny, monkeypatch
):
    """The network's masks are replaced by two blobs on the reference (the lookalike more
    probable) and one on the query: under "two-view" the reference is re-cut around the
    blob the query agrees with; under "reference" nothing changes."""
    W, H = tiny.image_size
    K_img = np.array([[W * 0.9, 0, (W - 1) / 2], [0, W * 0.9, (H - 1) / 2], [0, 0, 1.0]])
    T = _pose(0.08)
    diameter = tiny.roi_spec.diameter
    z = 0.6
    target = np.array([0.0, 0.0, z])
    lookalike = np.array([-0.12, 0.05, z])
    uv_t = project(target[None], K_img)[0][0]
    uv_l = project(lookalike[None], K_img)[0][0]
    uv_tq = project((T @ np.array([*target, 1.0]))[:3][None], K_img)[0][0]
    # blobs whose extent gives the true depth: extent = size_depth_factor * f * d / z
    f = K_img[0, 0]
    radius = max(2, int(round(tiny.roi_spec.size_depth_factor * f * diameter / z / 2)))
    ref_prob = _blob_prob((W, H), [(uv_l, 0.95), (uv_t, 0.7)], radius)
    query_prob = _blob_prob((W, H), [(uv_tq, 0.9)], radius)
    rgb_ref = np.full((H, W, 3), 100, np.uint8)
    rgb_query = np.full((H, W, 3), 101, np.uint8)

    def fake_localise(model, rgb, K_, scale=None):
        prob = ref_prob if int(rgb[0, 0, 0]) == 100 else query_prob
        region = roi.mask_region(prob)
        return Localisation(prob, region, roi.center_from_region(region, K_, model.roi_spec), K_)

    patch_localise(monkeypatch, fake_localise)
    ref = inference.encode_reference(tiny, View(rgb_ref, K_img, np.eye(4)))
    c0 = project(np.asarray(ref.center_ref)[None], K_img)[0][0]
    assert np.linalg.norm(c0 - uv_l) < 1.0  # the most probable blob: the lookalike
    query = View(rgb_query, K_img, np.eye(4))
    assert inference.recentre_with_query(tiny, ref, query, T) is not ref
    moved = inference.recentre_with_query(tiny, ref, query, T)
    c1 = project(np.asarray(moved.center_ref)[None], K_img)[0][0]
    assert np.linalg.norm(c1 - uv_t) < 1.0
    assert moved.features.localisation is ref.features.localisation

    seen = []
    real_encode_query = inference.encode_query
    monkeypatch.setattr(
        inference, "encode_query",
        lambda m, r, q, T_: seen.append(np.asarray(r.center_ref)) or real_encode_query(m, r, q, T_),
    )  # fmt: skip
    est = tiny.set_localisation("two-view").estimate(ref, query, T)
    assert np.isfinite(est.T_ref_obj).all()
    assert np.allclose(seen[-1], moved.center_ref)
    tiny.estimate(ref, query, T, center=ref.center_ref)  # the reference's own centre given
    assert np.allclose(seen[-1], moved.center_ref)  # as the env gives it: still localised
    tiny.estimate(ref, query, T, center=ref.center_ref + [0.01, 0.0, 0.0])  # another: as is
    assert np.allclose(seen[-1], ref.center_ref + [0.01, 0.0, 0.0])
    tiny.set_localisation("reference").estimate(ref, query, T)
    assert np.allclose(seen[-1], ref.center_ref)
    with pytest.raises(ValueError, match="localisation"):
        tiny.set_localisation("both")


def _late_fusion_views(late_fusion, tiny):
    """The late-fusion baseline over ``tiny``, a reference it encoded and a query view."""
    W, H = tiny.image_size
    K_img = np.array([[W * 0.9, 0, (W - 1) / 2], [0, W * 0.9, (H - 1) / 2], [0, 0, 1.0]])
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    baseline = late_fusion.LateFusionBaseline(tiny)
    ref = baseline.encode_reference(View(rgb, K_img, np.eye(4)))
    return baseline, ref, View(rgb.copy(), K_img, np.eye(4))


def test_late_fusion_recentres_the_reference_like_ours_under_two_view(tiny, monkeypatch):
    import importlib

    late_fusion = importlib.import_module("estimator.baselines.late_fusion")  # the module
    calls = []
    monkeypatch.setattr(
        starts_module, "recentre_with_query", lambda m, r, q, T: calls.append(m) or r
    )  # fmt: skip  (looked up by starts.localisation_starts, which late fusion calls)
    baseline, ref, query = _late_fusion_views(late_fusion, tiny)
    baseline.estimate(ref, query, _pose(0.05))
    assert calls == []  # "reference": the reference's own component
    tiny.set_localisation("two-view")
    baseline.estimate(ref, query, _pose(0.05))
    assert calls == [tiny]


def test_components_localisation_keeps_the_most_confident_component(tiny, monkeypatch):
    """Two blobs on the reference, the lookalike more probable: "components" estimates from
    each (``component_references``: the most probable first) and keeps the most confident,
    with depth hypotheses at each; "reference" and a given centre estimate from one."""
    from estimator.types import Estimate

    W, H = tiny.image_size
    K_img = np.array([[W * 0.9, 0, (W - 1) / 2], [0, W * 0.9, (H - 1) / 2], [0, 0, 1.0]])
    z = 0.6
    target, lookalike = np.array([0.0, 0.0, z]), np.array([-0.12, 0.05, z])
    uv_t, uv_l = (project(X[None], K_img)[0][0] for X in (target, lookalike))
    radius = max(2, int(round(tiny.roi_spec.size_depth_factor * K_img[0, 0] * 0.1 / z / 2)))
    prob = _blob_prob((W, H), [(uv_l, 0.95), (uv_t, 0.7)], radius)

    def fake_localise(model, rgb, K_, scale=None):
        region = roi.mask_region(prob)
        return Localisation(prob, region, roi.center_from_region(region, K_, model.roi_spec), K_)

    patch_localise(monkeypatch, fake_localise)
    ref = inference.encode_reference(
        tiny, View(np.full((H, W, 3), 100, np.uint8), K_img, np.eye(4))
    )
    starts = inference.component_references(tiny, ref)
    assert len(starts) == 2 and starts[0] is ref
    uv = [project(np.asarray(r.center_ref)[None], K_img)[0][0] for r in starts]
    assert np.linalg.norm(uv[0] - uv_l) < 1.0 and np.linalg.norm(uv[1] - uv_t) < 1.0
    assert len(inference.component_references(tiny, ref, limit=1)) == 1

    tried = []

    def fake_raw(model, at, encoded):  # confident only where the crop is on the target
        c = np.asarray(at.center_ref, np.float64)
        tried.append(c)
        on = np.linalg.norm(project(c[None], K_img)[0][0] - uv_t) < 1.0 and abs(c[2] - z) < 0.2
        T = np.eye(4)
        T[:3, 3] = c
        kp = np.zeros((tiny.config.num_keypoints, 3))
        return Estimate(T, kp, np.zeros(len(kp)), 0.9 if on else 0.1, True)

    monkeypatch.setattr(inference, "_estimate_raw", fake_raw)
    query = View(np.full((H, W, 3), 101, np.uint8), K_img, np.eye(4))
    T = _pose(0.08)
    est = tiny.set_localisation("components").estimate(ref, query, T)
    assert len(tried) == 2 and np.allclose(est.T_ref_obj[:3, 3], starts[1].center_ref)
    tried.clear()
    kept_est, kept = inference.estimate_with_start(tiny, ref, [query], [T])
    assert np.allclose(kept.center_ref, starts[1].center_ref) and len(tried) == 2
    assert np.allclose(kept_est.T_ref_obj, est.T_ref_obj)
    tried.clear()
    tiny.set_depth_hypotheses((1.0, 1.25)).estimate(ref, query, T)
    assert len(tried) == 4  # each component at each depth factor
    tried.clear()
    est = tiny.estimate(ref, query, T, center=np.asarray(ref.center_ref))  # its own: as None
    assert len(tried) == 4
    tried.clear()
    tiny.set_depth_hypotheses((1.0,))
    tiny.estimate(ref, query, T, center=target)  # another centre: used as it is
    assert len(tried) == 1 and np.allclose(tried[0], target)
    tried.clear()
    est = tiny.set_localisation("reference").estimate(ref, query, T)
    assert len(tried) == 1 and np.allclose(est.T_ref_obj[:3, 3], ref.center_ref)


def test_two_view_components_tries_the_agreed_on_components_from_their_two_view_centres(
    tiny, monkeypatch
):
    """Two blobs on the reference (the lookalike more probable), the target's partner on the
    query: "two-view-components" ranks the target first (cut at its two-view centre, as
    "two-view" cuts it) and the lookalike second (``ref`` itself), estimates from each and
    keeps the most confident, here the lookalike; a given centre estimates from one."""
    from estimator.types import Estimate

    W, H = tiny.image_size
    K_img = np.array([[W * 0.9, 0, (W - 1) / 2], [0, W * 0.9, (H - 1) / 2], [0, 0, 1.0]])
    T = _pose(0.08)
    z = 0.6
    target, lookalike = np.array([0.0, 0.0, z]), np.array([-0.12, 0.05, z])
    uv_t, uv_l = (project(X[None], K_img)[0][0] for X in (target, lookalike))
    uv_tq = project((T @ np.array([*target, 1.0]))[:3][None], K_img)[0][0]
    radius = max(2, int(round(tiny.roi_spec.size_depth_factor * K_img[0, 0] * 0.1 / z / 2)))
    ref_prob = _blob_prob((W, H), [(uv_l, 0.95), (uv_t, 0.7)], radius)
    query_prob = _blob_prob((W, H), [(uv_tq, 0.9)], radius)

    def fake_localise(model, rgb, K_, scale=None):
        prob = ref_prob if int(rgb[0, 0, 0]) == 100 else query_prob
        region = roi.mask_region(prob)
        return Localisation(prob, region, roi.center_from_region(region, K_, model.roi_spec), K_)

    patch_localise(monkeypatch, fake_localise)
    ref = inference.encode_reference(
        tiny, View(np.full((H, W, 3), 100, np.uint8), K_img, np.eye(4))
    )
    query = View(np.full((H, W, 3), 101, np.uint8), K_img, np.eye(4))
    starts = inference.stereo_component_references(tiny, ref, query, T)
    assert len(starts) == 2 and starts[1] is ref
    assert np.allclose(
        starts[0].center_ref, inference.recentre_with_query(tiny, ref, query, T).center_ref
    )
    uv = [project(np.asarray(r.center_ref)[None], K_img)[0][0] for r in starts]
    assert np.linalg.norm(uv[0] - uv_t) < 1.0 and np.linalg.norm(uv[1] - uv_l) < 1.0
    assert len(inference.stereo_component_references(tiny, ref, query, T, limit=1)) == 1

    tried = []

    def fake_raw(model, at, encoded):  # confident only where the crop is on the lookalike
        c = np.asarray(at.center_ref, np.float64)
        tried.append(c)
        on = np.linalg.norm(project(c[None], K_img)[0][0] - uv_l) < 1.0
        T_ = np.eye(4)
        T_[:3, 3] = c
        kp = np.zeros((tiny.config.num_keypoints, 3))
        return Estimate(T_, kp, np.zeros(len(kp)), 0.9 if on else 0.1, True)

    monkeypatch.setattr(inference, "_estimate_raw", fake_raw)
    est, kept = inference.estimate_with_start(
        tiny.set_localisation("two-view-components"), ref, [query], [T]
    )
    assert len(tried) == 2 and kept is ref
    assert np.allclose(est.T_ref_obj[:3, 3], ref.center_ref)
    tried.clear()
    tiny.estimate(ref, query, T, center=ref.center_ref)  # its own centre, as the env gives it
    assert len(tried) == 2  # still every agreed-on component
    tried.clear()
    tiny.estimate(ref, query, T, center=target)  # a given centre: used as it is
    assert len(tried) == 1 and np.allclose(tried[0], target)
    tried.clear()
    est = tiny.set_localisation("two-view").estimate(ref, query, T)
    assert len(tried) == 1 and np.allclose(est.T_ref_obj[:3, 3], starts[0].center_ref)


def test_late_fusion_tries_the_components_like_ours(tiny, monkeypatch):
    import importlib

    late_fusion = importlib.import_module("estimator.baselines.late_fusion")  # the module
    calls = []
    monkeypatch.setattr(
        starts_module, "component_references", lambda m, r: calls.append(m) or [r, r]
    )  # fmt: skip
    baseline, ref, query = _late_fusion_views(late_fusion, tiny)
    one = baseline.estimate(ref, query, _pose(0.05))
    assert calls == []
    tiny.set_localisation("components")
    two = baseline.estimate(ref, query, _pose(0.05))
    assert calls == [tiny]
    np.testing.assert_allclose(two.T_ref_obj, one.T_ref_obj)  # the same start twice
    monkeypatch.setattr(
        starts_module, "stereo_component_references",
        lambda m, r, q, T: calls.append((m, q)) or [r, r],
    )  # fmt: skip
    tiny.set_localisation("two-view-components")
    three = baseline.estimate(ref, query, _pose(0.05))
    assert calls == [tiny, (tiny, query)]
    np.testing.assert_allclose(three.T_ref_obj, one.T_ref_obj)


def test_fused_center_trusts_the_triangulation_on_a_wide_baseline_and_the_size_on_a_short_one():
    from estimator.stereo_localisation import fused_center

    X = np.array([0.05, -0.02, 1.0])
    ref = _region(X, 500.0)
    ref = ref._replace(extent=ref.extent * 0.7)  # the mask's size says 1 / 0.7 = 1.43 m
    size_z = roi.center_from_region(ref, K, SPEC)[2]
    assert size_z == pytest.approx(1.0 / 0.7, rel=1e-6)
    wide, short = _pose(0.2), _pose(0.002)
    c_wide = fused_center(ref, _region(X, 500.0, wide), K, K, wide, SPEC, (320, 240))
    c_short = fused_center(ref, _region(X, 500.0, short), K, K, short, SPEC, (320, 240))
    assert abs(c_wide[2] - 1.0) < 0.05  # mostly triangulated (log sigma 0.1 vs the size 0.3)
    assert abs(c_short[2] - size_z) < 0.05  # 2 mm: the triangulation is worth nothing
    for c in (c_wide, c_short):  # on the reference centroid's ray
        assert np.allclose(project(c[None], K)[0][0], ref.centroid, atol=1e-6)
    assert np.allclose(
        fused_center(ref, None, K, K, wide, SPEC, (320, 240)), [*(X[:2] / X[2] * size_z), size_z]
    )
    i, j = match_regions([ref], [_region(X, 500.0, wide)], K, K, wide, SPEC, (320, 240))
    assert (i, j) == (0, 0)
    assert match_regions([ref], [], K, K, wide, SPEC, (320, 240)) == (0, None)


@pytest.mark.parametrize(
    "mode, helper",
    [("two-view", "recentre_with_query"), ("components", "component_references"),
     ("two-view-components", "stereo_component_references")],
)  # fmt: skip
def test_localisation_starts_dispatches_on_the_models_localisation(tiny, monkeypatch, mode, helper):
    """One dispatch for ours and late fusion: each mode calls its own helper, "reference"
    none, and the helper's starts come back as a list."""
    calls = []
    marker = object()
    for name in ("recentre_with_query", "component_references", "stereo_component_references"):
        monkeypatch.setattr(
            starts_module, name,
            lambda *a, _n=name: calls.append(_n) or (marker if _n == "recentre_with_query"
                                                     else [marker, marker]),
        )  # fmt: skip
    ref, query, T = object(), object(), np.eye(4)
    assert inference.localisation_starts(tiny.set_localisation("reference"), ref, query, T) == [ref]
    assert calls == []
    starts = inference.localisation_starts(tiny.set_localisation(mode), ref, query, T)
    assert calls == [helper]
    assert starts == ([marker] if mode == "two-view" else [marker, marker])
