"""PairDataset over written BOP scenes: geometry, rescaled K, augmentation, bad files."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from estimator import bop
from estimator.data import AugmentConfig, PairDataset, PairSample, augment_image, pairs_from_views
from estimator.geometry import invert_transform, scale_intrinsics
from tests.estimator.test_bop import LMO_SCENE, needs_lmo, synthetic_views


@pytest.fixture
def split(tmp_path):
    views = {s: synthetic_views(4, seed=s) for s in (0, 1)}
    for s, vs in views.items():
        bop.write_scene(tmp_path / "train", s, vs, obj_id=5)
    return tmp_path / "train", views


def test_pairs_geometry_and_rescaled_K(split):
    root, views = split
    ds = PairDataset(root, obj_id=5, image_size=(32, 24))
    assert len(ds) == 6  # 2 scenes x 3 adjacent pairs
    item = ds[4]  # scene 1, pair (1, 2)
    assert isinstance(item, PairSample)
    assert (int(item.scene_id), int(item.im_id), int(item.im_id_query)) == (1, 1, 2)
    ref, query = views[1][1], views[1][2]
    np.testing.assert_allclose(item.K.numpy(), scale_intrinsics(ref.K, 0.5), atol=1e-5)
    T_qr = query.T_cam_world @ invert_transform(ref.T_cam_world)
    np.testing.assert_allclose(item.T_query_ref.numpy(), T_qr, atol=1e-5)
    np.testing.assert_allclose(item.T_ref_obj.numpy(), ref.T_cam_obj, atol=1e-5)
    # frames cancel: T_query_ref @ T_ref_obj is the query's object pose
    np.testing.assert_allclose(
        (item.T_query_ref.double() @ item.T_ref_obj.double()).numpy(), query.T_cam_obj, atol=1e-5
    )
    assert float(item.baseline_m) == pytest.approx(
        np.linalg.norm(ref.T_world_cam[:3, 3] - query.T_world_cam[:3, 3]), rel=1e-5
    )
    assert item.ref_rgb.shape == (3, 24, 32) and item.ref_rgb.dtype == torch.float32
    assert 0.0 <= float(item.ref_rgb.min()) and float(item.ref_rgb.max()) <= 1.0
    assert item.mask_ref.shape == (24, 32) and item.mask_ref.dtype == torch.bool
    np.testing.assert_array_equal(item.mask_ref.numpy(), ref.mask_visib[::2, ::2])
    assert float(item.visib_fract_ref) == pytest.approx(ref.visib_fract)
    assert ds.mean_object_depth == pytest.approx(
        np.mean([vs[i].T_cam_obj[2, 3] for vs in views.values() for i in range(3)])
    )


def test_native_size_and_max_gap(split):
    root, views = split
    ds = PairDataset([root / "000000"], obj_id=5, image_size=(64, 48), max_gap=2)
    assert len(ds) == 5  # (0,1) (0,2) (1,2) (1,3) (2,3)
    item = ds[1]
    assert (int(item.im_id), int(item.im_id_query)) == (0, 2)
    np.testing.assert_allclose(item.K.numpy(), views[0][0].K, atol=1e-6)
    np.testing.assert_array_equal(
        (item.ref_rgb * 255).round().byte().permute(1, 2, 0).numpy(), views[0][0].rgb
    )


def test_augmentation_changes_pixels_not_geometry(split):
    root, _ = split
    plain = PairDataset(root, obj_id=5, image_size=(32, 24))[0]
    aug_ds = PairDataset(root, obj_id=5, image_size=(32, 24), augment=True)
    torch.manual_seed(0)
    a = aug_ds[0]
    torch.manual_seed(0)
    b = aug_ds[0]
    torch.testing.assert_close(a.ref_rgb, b.ref_rgb)  # seeded: reproducible
    assert (a.ref_rgb - plain.ref_rgb).abs().mean() > 1e-3
    assert (a.query_rgb - plain.query_rgb).abs().mean() > 1e-3
    assert 0.0 <= float(a.ref_rgb.min()) and float(a.ref_rgb.max()) <= 1.0
    for name in ("K", "T_query_ref", "T_ref_obj", "mask_ref", "mask_query", "baseline_m"):
        torch.testing.assert_close(getattr(a, name), getattr(plain, name))


def test_augment_image_checks_and_keeps_a_constant_image_flat():
    with pytest.raises(ValueError, match="rgb"):
        augment_image(np.zeros((8, 8, 4), np.float32))
    torch.manual_seed(1)
    flat = np.full((8, 8, 3), 0.5, np.float32)
    out = augment_image(flat, AugmentConfig(noise_std=0.0, blur_prob=1.0))
    assert out.shape == (8, 8, 3) and out.dtype == np.float32
    assert float(out.std()) < 1e-6  # no noise, blur of a constant: still constant


def test_dataloader_batches(split):
    root, _ = split
    loader = DataLoader(PairDataset(root, obj_id=5, image_size=(32, 24)), batch_size=4)
    batch = next(iter(loader))
    assert batch.ref_rgb.shape == (4, 3, 24, 32)
    assert batch.T_query_ref.shape == (4, 4, 4) and batch.scene_id.shape == (4,)


@needs_lmo
def test_lmo_pairs_from_object_poses():
    ds = PairDataset(LMO_SCENE, obj_id=1, image_size=(320, 240))
    assert len(ds) == 1
    item = ds[0]
    views = bop.read_scene(LMO_SCENE, obj_id=1)
    np.testing.assert_allclose(
        item.T_query_ref.numpy(), bop.relative_pose_from_objects(*views), atol=1e-5
    )
    assert not item.mask_ref.any() and torch.isnan(item.visib_fract_ref)
    np.testing.assert_allclose(item.K.numpy(), scale_intrinsics(views[0].K, 0.5), atol=1e-4)


def test_corrupt_image_error_or_skip(split):
    root, _ = split
    bad = root / "000000" / "rgb" / "000001.png"
    bad.write_bytes(b"garbage")
    ds = PairDataset(root, obj_id=5, image_size=(32, 24))
    with pytest.raises(ValueError, match="000001.png"):
        ds[0]
    ds = PairDataset(root, obj_id=5, image_size=(32, 24), skip_bad=True)
    with pytest.warns(UserWarning, match="000001.png"):
        item = ds[0]  # pair (0, 1) is bad, (1, 2) also: the next good one is (2, 3)
    assert (int(item.scene_id), int(item.im_id)) == (0, 2)
    assert ds.num_skipped == 2


def test_corrupt_json_error_or_skip(split):
    root, _ = split
    (root / "000001" / "scene_gt.json").write_text("{")
    with pytest.raises(ValueError, match="scene_gt.json"):
        PairDataset(root, obj_id=5)
    with pytest.warns(UserWarning, match="scene_gt.json"):
        ds = PairDataset(root, obj_id=5, skip_bad=True)
    assert len(ds) == 3 and ds.num_skipped == 1


def test_argument_checks(split, tmp_path):
    root, _ = split
    with pytest.raises(ValueError, match="image_size"):
        PairDataset(root, obj_id=5, image_size=(0, 10))
    with pytest.raises(ValueError, match="max_gap"):
        PairDataset(root, obj_id=5, max_gap=0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="roots"):
        PairDataset(tmp_path / "empty", obj_id=5)
    with pytest.raises(ValueError, match="obj_id"):
        PairDataset(root, obj_id=99)


def test_pairs_from_views():
    views = synthetic_views(3)
    pairs = pairs_from_views(views, obj_id=5)
    assert len(pairs) == 2 and pairs[0].obj_id == 5
    for p in pairs:
        np.testing.assert_allclose(p.T_query_ref @ p.T_ref_obj, p.query.T_cam_obj, atol=1e-9)
    assert len(pairs_from_views(views, max_gap=2)) == 3
    # no world frame: the object poses give the same relative pose
    from dataclasses import replace

    no_world = [replace(v, T_cam_world=np.eye(4)) for v in views]
    for p, q in zip(pairs_from_views(no_world), pairs, strict=True):
        np.testing.assert_allclose(p.T_query_ref, q.T_query_ref, atol=1e-9)


def _noisy_image(seed=0):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.random((48, 64, 3)).astype(np.float32), (0, 0), 2.0)


def test_sensor_augmentations_are_off_by_default_and_keep_the_random_stream():
    """The new options draw random numbers only when on, so the shipped recipe's
    augmentation is unchanged, and each does what it says when on."""
    img = _noisy_image()
    torch.manual_seed(3)
    a = augment_image(img)
    torch.manual_seed(3)
    b = augment_image(img, AugmentConfig(channel_gain=0.0, jpeg_prob=0.0, motion_blur_prob=0.0))
    np.testing.assert_array_equal(a, b)
    plain = AugmentConfig(brightness=0, contrast=0, saturation=0, noise_std=0, blur_prob=0)
    torch.manual_seed(0)
    g = augment_image(img, dataclasses.replace(plain, channel_gain=0.3))
    ratios = (g / img).reshape(-1, 3).mean(0)
    assert np.ptp(ratios) > 0.02 and np.all(np.abs(ratios - 1) <= 0.3 + 1e-4)
    torch.manual_seed(0)
    j = augment_image(img, dataclasses.replace(plain, jpeg_prob=1.0, jpeg_quality=(10, 10)))
    assert 0.002 < float(np.abs(j - img).mean()) < 0.1
    torch.manual_seed(0)
    m = augment_image(img, dataclasses.replace(plain, motion_blur_prob=1.0))
    grad = lambda x: float(np.abs(np.diff(x, axis=1)).mean() + np.abs(np.diff(x, axis=0)).mean())  # noqa: E731
    assert grad(m) < 0.8 * grad(img)
    assert abs(float(m.mean()) - float(img.mean())) < 0.01  # a normalised kernel


def test_augment_config_checks_its_ranges():
    with pytest.raises(ValueError, match="channel_gain"):
        AugmentConfig(channel_gain=1.5)
    with pytest.raises(ValueError, match="jpeg_quality"):
        AugmentConfig(jpeg_quality=(90, 30))
    with pytest.raises(ValueError, match="jpeg_prob"):
        AugmentConfig(jpeg_prob=2.0)
