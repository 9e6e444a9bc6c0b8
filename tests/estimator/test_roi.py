"""The region of interest: mask components, the initial centre, the crop boxes, RoI pairs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from estimator import bop, roi
from estimator.data import PairDataset
from estimator.geometry import make_transform, project, transform_points
from estimator.imaging import crop_with_K

K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
SPEC = roi.RoiSpec(diameter=0.1, roi_scale=1.5, size_depth_factor=1.0, depth_rel_err=0.15)


def _disk(center_uv, radius, size=(320, 240)):
    m = np.zeros(size[::-1], np.uint8)
    cv2.circle(m, tuple(int(round(c)) for c in center_uv), int(radius), 1, -1)
    return m.astype(bool)


def test_mask_region_takes_the_most_probable_component():
    prob = np.zeros((40, 60), np.float32)
    prob[5:10, 5:10] = 0.9  # 25 pixels, mass 22.5
    prob[20:30, 30:34] = 0.6  # 40 pixels, mass 24: the larger mass wins
    r = roi.mask_region(prob)
    assert r.pixels == 40 and r.box == (29.5, 19.5, 33.5, 29.5) and r.extent == 10.0
    np.testing.assert_allclose(r.centroid, [31.5, 24.5])
    assert roi.mask_region(np.zeros((4, 4))) is None
    with pytest.raises(ValueError, match="prob"):
        roi.mask_region(np.zeros(4))


def test_center_from_region_unprojects_at_the_size_depth():
    # A ball of diameter d at depth z spans about f d / z pixels: factor 1 gives z back.
    z = 0.8
    uv = np.array([100.0, 150.0])
    mask = _disk(uv, 0.5 * 300 * 0.1 / z)
    c = roi.center_from_region(roi.mask_region(mask), K, SPEC)
    assert c[2] == pytest.approx(z, rel=0.05)
    uv_back, _ = project(c[None], K)
    np.testing.assert_allclose(uv_back[0], uv, atol=0.5)
    tiny = roi.mask_region(_disk(uv, 1))  # 3 px across -> 10 m, clipped to the limit
    assert roi.center_from_region(tiny, K, SPEC)[2] == pytest.approx(SPEC.depth_limits[1])


def test_reference_box_is_centred_and_sized_by_the_diameter():
    c = np.array([0.05, -0.03, 0.6])
    u0, v0, u1, v1 = roi.reference_box(c, K, SPEC)
    uv, _ = project(c[None], K)
    np.testing.assert_allclose([(u0 + u1) / 2, (v0 + v1) / 2], uv[0], atol=1e-9)
    assert v1 - v0 == pytest.approx(1.5 * 0.1 * 300 / 0.6)
    assert (u1 - u0) / (v1 - v0) == pytest.approx(4 / 3)


def test_query_box_covers_the_object_over_the_depth_error():
    rng = np.random.default_rng(0)
    for _ in range(50):
        c_true = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.4, 1.2)])
        c_init = c_true * rng.uniform(0.87, 1.13)  # a depth error inside depth_rel_err
        rot = cv2.Rodrigues(rng.normal(0, 0.15, 3))[0]
        T_qr = make_transform(rot, rng.normal(0, 0.15, 3))
        box = roi.query_box(c_init, T_qr, K, SPEC)
        if box is None:
            continue
        uv, _ = project(transform_points(T_qr, c_true[None]), K)
        u0, v0, u1, v1 = box
        assert u0 <= uv[0, 0] <= u1 and v0 <= uv[0, 1] <= v1
        assert (u1 - u0) / (v1 - v0) == pytest.approx(4 / 3)
    behind = make_transform(np.diag([-1.0, 1.0, -1.0]), np.zeros(3))  # turned around
    assert roi.query_box(np.array([0.0, 0.0, 0.6]), behind, K, SPEC) is None


def test_crop_mask_follows_the_image_crop():
    mask = _disk((200.0, 80.0), 20)
    box = (150.0, 40.0, 250.0, 115.0)
    crop_m = roi.crop_mask(mask, K, box, (80, 60))
    crop_i, _ = crop_with_K(mask.astype(np.uint8) * 255, K, box, (80, 60))
    np.testing.assert_array_equal(crop_m, crop_i >= 128)
    assert crop_m.sum() == pytest.approx(np.pi * 20**2 * (80 / 100) ** 2, rel=0.1)


def test_jitter_center_moves_within_its_ranges():
    c = np.array([0.02, 0.01, 0.7])
    j = roi.RoiJitter(shift=0.2, depth_scale=(0.8, 1.25))
    same = roi.jitter_center(c, K, 30.0, j, np.array([0.5, 0.5, 0.5]))
    np.testing.assert_allclose(same, c, atol=1e-12)  # mid-range: no shift, depth x 1
    far = roi.jitter_center(c, K, 30.0, j, np.array([1.0, 0.0, 1.0]))
    uv0, _ = project(c[None], K)
    uv1, _ = project(far[None], K)
    np.testing.assert_allclose(uv1[0] - uv0[0], [6.0, -6.0], atol=1e-9)
    assert far[2] == pytest.approx(0.7 * 1.25)


def test_roi_spec_rejects_bad_values():
    for kw, name in (
        (dict(diameter=0.0), "diameter"),
        (dict(diameter=0.1, roi_scale=-1.0), "roi_scale"),
        (dict(diameter=0.1, depth_limits=(1.0, 0.5)), "depth_limits"),
        (dict(diameter=0.1, depth_rel_err=1.0), "depth_rel_err"),
    ):
        with pytest.raises(ValueError, match=name):
            roi.RoiSpec(**kw)


def test_roi_pairs_are_cut_around_the_object(tmp_path):
    from tests.estimator.tiny_bop import make_views, tiny_object

    obj = tiny_object()
    bop.write_scene(tmp_path / "train", 0, make_views(obj, 5, seed=3), obj_id=obj.obj_id)
    plain = PairDataset(tmp_path / "train", obj_id=obj.obj_id, image_size=(32, 24))
    factor = plain.size_depth_factor(obj.diameter)
    assert 0.3 < factor < 2.0
    spec = roi.RoiSpec(diameter=obj.diameter, size_depth_factor=factor, aspect=4 / 3)
    ds = PairDataset(tmp_path / "train", obj_id=obj.obj_id, image_size=(32, 24), roi=spec)
    for i in range(len(ds)):
        s = ds[i]
        c_ref = transform_points(s.T_ref_obj.double().numpy(), obj.center[None])
        assert np.isfinite(s.center_ref.numpy()).all()
        # the object's centre projects into both crops through the crops' intrinsics
        uv, _ = project(c_ref, s.K.double().numpy())
        assert 0 <= uv[0, 0] < 32 and 0 <= uv[0, 1] < 24
        uv_q, _ = project(
            transform_points(s.T_query_ref.double().numpy(), c_ref), s.K_query.double().numpy()
        )
        assert 0 <= uv_q[0, 0] < 32 and 0 <= uv_q[0, 1] < 24
        assert s.mask_ref.any() and s.mask_ref.numpy()[int(uv[0, 1]), int(uv[0, 0])]
        assert s.loc_rgb.shape == s.ref_rgb.shape == (3, 24, 32)
        np.testing.assert_array_equal(s.mask_loc.numpy(), plain[i].mask_ref.numpy())
    assert not np.isfinite(plain[0].center_ref.numpy()).any()  # no RoI: NaN centre


def _sampled_colours(sample, cells_obj):
    """(2, 3, P) colours of both crops at the projections of object-frame points, and (P,)
    whether every point falls inside both crops."""
    from estimator.volume import sample_view

    T_ref_obj = sample.T_ref_obj.double()[None]
    cells = transform_points(T_ref_obj, cells_obj[None]).view(1, 1, 1, -1, 3)  # (1,1,1,P,3)
    views = [
        (sample.ref_rgb, sample.K, torch.eye(4, dtype=torch.float64)),
        (sample.query_rgb, sample.K_query, sample.T_query_ref),
    ]
    out, inside = [], torch.ones(cells.shape[3], dtype=torch.bool)
    for img, K, T in views:
        W, H = img.shape[2], img.shape[1]
        v = sample_view([img.double()[None]], K.double()[None], (W, H), T.double()[None], cells)
        out.append(v.view(3, -1))
        cam = transform_points(T.double()[None], cells.view(1, -1, 3))
        uv, _ = project(cam, K.double()[None])
        u, v = uv[0, :, 0], uv[0, :, 1]
        inside &= (u > 1) & (u < W - 2) & (v > 1) & (v < H - 2)
    return torch.stack(out), inside


def test_geometric_augmentation_samples_the_same_object_points(tmp_path):
    """A turned, zoomed and shifted crop of each view, with its K and poses changed to match,
    samples the same colours at the same object points as the plain crops (issue 19)."""
    from estimator.data import GeometricAugment
    from tests.estimator.tiny_bop import make_views, tiny_object

    obj = tiny_object()
    bop.write_scene(tmp_path / "train", 0, make_views(obj, 6, seed=5), obj_id=obj.obj_id)
    spec = roi.RoiSpec(diameter=obj.diameter, size_depth_factor=0.9, aspect=4 / 3)
    size = (64, 48)
    plain = PairDataset(tmp_path / "train", obj_id=obj.obj_id, image_size=size, roi=spec)
    geo = GeometricAugment(prob=1.0, rotation_deg=30.0, scale=(0.8, 1.25), shift=0.1)
    warped = PairDataset(
        tmp_path / "train", obj_id=obj.obj_id, image_size=size, roi=spec, geometric=geo
    )
    g = torch.linspace(-0.06, 0.06, 7, dtype=torch.float64)
    cells_obj = torch.stack(torch.meshgrid(g, g, g, indexing="ij"), -1).view(-1, 3)
    cells_obj = cells_obj + torch.tensor(np.array(obj.center), dtype=torch.float64)
    torch.manual_seed(0)
    for i in range(len(plain)):
        a, b = plain[i], warped[i]
        assert not torch.allclose(a.T_ref_obj, b.T_ref_obj, atol=1e-3)  # the frames did turn
        assert not torch.equal(a.ref_rgb, b.ref_rgb)
        ca, ia = _sampled_colours(a, cells_obj)
        cb, ib = _sampled_colours(b, cells_obj)
        both = ia & ib
        assert both.sum() > 50
        err = (ca - cb).abs()[..., both]  # (2, 3, P')
        assert float(err.median()) < 0.01 and float(err.mean()) < 0.05
        # control: the warped images read with the plain geometry do not match
        wrong = b._replace(
            K=a.K, K_query=a.K_query, T_ref_obj=a.T_ref_obj, T_query_ref=a.T_query_ref
        )
        cw, iw = _sampled_colours(wrong, cells_obj)
        assert float((ca - cw).abs()[..., ia & iw].mean()) > 5 * float(err.mean())
    # the baseline and the centre stay consistent: the camera centres do not move
    assert torch.allclose(a.baseline_m, b.baseline_m, atol=1e-5)
    c_true = transform_points(b.T_ref_obj.double().numpy(), obj.center[None])[0]
    assert np.linalg.norm(b.center_ref.double().numpy() - c_true) < 0.5 * obj.diameter
    with pytest.raises(ValueError, match="geometric"):
        PairDataset(tmp_path / "train", obj_id=obj.obj_id, image_size=size, geometric=geo)
    for kw, name in ((dict(prob=2.0), "prob"), (dict(scale=(1.2, 0.9)), "scale")):
        with pytest.raises(ValueError, match=name):
            GeometricAugment(**kw)


def test_jitter_from_measured_samples_and_suggested_ranges(tmp_path):
    from estimator.evaluation.centres import CentreErrors, suggest_jitter
    from estimator.training.config import TrainConfig

    K = np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]])
    c = np.array([0.05, -0.02, 0.6])
    j = roi.RoiJitter(samples=((0.1, -0.2, 0.9), (0.0, 0.0, 1.0)))
    moved = roi.jitter_center(c, K, 30.0, j, np.array([0.2, 0.9, 0.9]))  # u[0] < 0.5: sample 0
    uv0, z0 = project(c[None], K)
    uv1, z1 = project(moved[None], K)
    np.testing.assert_allclose(uv1[0] - uv0[0], [3.0, -6.0], atol=1e-9)
    assert z1[0] == pytest.approx(0.9 * z0[0])
    same = roi.jitter_center(c, K, 30.0, j, np.array([0.99, 0.0, 0.0]))
    np.testing.assert_allclose(same, c, atol=1e-12)
    with pytest.raises(ValueError, match="samples"):
        roi.RoiJitter(samples=((0.0, 0.0, -1.0),))
    rng = np.random.default_rng(0)
    shift = rng.uniform(-0.1, 0.1, (1000, 2))
    e = CentreErrors(shift, rng.uniform(0.9, 1.2, 1000), np.zeros(1000), np.zeros(1000), 0, 1000)
    s = suggest_jitter(e, 0.9)
    assert s.shift == pytest.approx(0.09, abs=0.01)
    assert s.depth_scale[0] == pytest.approx(0.915, abs=0.01)
    assert s.depth_scale[1] == pytest.approx(1.185, abs=0.01)
    # a training config reads the samples of scripts/measure_centre_error.py --json
    path = tmp_path / "errors.json"
    path.write_text('{"samples": [[0.1, -0.2, 0.9]]}')
    assert TrainConfig(roi_jitter_samples=str(path)).roi_jitter().samples == ((0.1, -0.2, 0.9),)
    with pytest.raises(ValueError, match="roi_jitter_samples"):
        TrainConfig(roi_jitter_samples=str(tmp_path / "missing.json"))
    with pytest.raises(ValueError, match="roi_jitter_samples"):
        TrainConfig(roi_jitter_samples=str(path), roi=False)
    path.write_text('{"samples": [[0.1, -0.2]]}')
    with pytest.raises(ValueError, match="triples"):
        TrainConfig(roi_jitter_samples=str(path))
    path.write_text('{"samples": []}')
    with pytest.raises(ValueError, match="no samples"):
        TrainConfig(roi_jitter_samples=str(path))
    with pytest.raises(ValueError, match="rotation"):  # a reflection is not a camera turn
        crop_with_K(np.zeros((8, 8, 3), np.uint8), K, (0, 0, 4, 4), (4, 4), np.diag([1.0, 1, -1]))
