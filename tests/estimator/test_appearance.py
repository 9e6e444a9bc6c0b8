"""The colour of an object's visible pixels (``estimator.evaluation.appearance``)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import trimesh

from estimator import bop
from estimator.evaluation.appearance import summarise, visible_pixels
from estimator.evaluation.real_dev import silhouette
from estimator.objects import ObjectModel
from tests.estimator.test_bop import LMO
from tests.scripts import load_script

W, H = 80, 60
K = np.array([[100.0, 0, 39.5], [0, 100.0, 29.5], [0, 0, 1]])
RED, GREEN, GREY = (200, 40, 40), (30, 200, 30), (128, 128, 128)


def _box(obj_id: int, size: float) -> ObjectModel:
    return ObjectModel.from_mesh(trimesh.creation.box(extents=(size,) * 3), f"box{obj_id}", obj_id)


def _pose(x: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, 0.0, z)
    return T


def _scene(root, far, near, T_far, T_near, mask_visib=None):
    """A scene with one view: ``far`` painted red, ``near`` green over it, on grey."""
    root.mkdir(parents=True)
    (root / "rgb").mkdir()
    rgb = np.full((H, W, 3), GREY, np.uint8)
    rgb[silhouette(far, T_far, K, (W, H))] = RED
    rgb[silhouette(near, T_near, K, (W, H))] = GREEN
    cv2.imwrite(str(root / "rgb" / "000000.png"), rgb[..., ::-1])
    cam = {"0": {"cam_K": K.ravel().tolist(), "depth_scale": 1.0}}
    R = np.eye(3).ravel().tolist()
    entries = [
        {"obj_id": o.obj_id, "cam_R_m2c": R, "cam_t_m2c": (1000 * T[:3, 3]).tolist()}
        for o, T in ((far, T_far), (near, T_near))
    ]
    gt = {"0": entries}
    (root / "scene_camera.json").write_text(json.dumps(cam))
    (root / "scene_gt.json").write_text(json.dumps(gt))
    if mask_visib is not None:
        (root / "mask_visib").mkdir()
        mask = 255 * mask_visib.astype(np.uint8)
        cv2.imwrite(str(root / "mask_visib" / "000000_000000.png"), mask)
    return root


def test_visible_pixels_remove_nearer_annotated_objects_and_keep_unannotated_ones(tmp_path):
    far, near = _box(1, 0.10), _box(2, 0.06)
    T_far, T_near = _pose(0.0, 0.5), _pose(0.03, 0.3)  # the near box covers the far one's right
    scene = _scene(tmp_path / "000000", far, near, T_far, T_near)
    sil = silhouette(far, T_far, K, (W, H))
    cover = silhouette(near, T_near, K, (W, H))
    assert (sil & cover).sum() > 50 and (sil & ~cover).sum() > 50  # partly covered

    (px,) = visible_pixels([scene], far, occluders=[near], erode_px=0)
    assert len(px) == (sil & ~cover).sum()
    assert (px == RED).all()  # nothing of the occluder
    (px_all,) = visible_pixels([scene], far, occluders=[], erode_px=0)  # the near box unannotated
    assert len(px_all) == sil.sum() and (px_all == GREEN).all(1).any()
    s = summarise([px_all])
    assert s.views == 1 and s.pixels == sil.sum()
    assert s.saturated == pytest.approx(1.0)  # both colours are saturated
    (px_near,) = visible_pixels([scene], near, occluders=[far], erode_px=0)  # farther: no effect
    assert len(px_near) == cover.sum() and (px_near == GREEN).all()
    (eroded,) = visible_pixels([scene], far, occluders=[near], erode_px=2)
    assert 0 < len(eroded) < len(px)


def test_visible_pixels_use_the_visible_mask_where_a_view_has_one(tmp_path):
    far, near = _box(1, 0.10), _box(2, 0.06)
    T_far, T_near = _pose(0.0, 0.5), _pose(0.5, 0.3)  # apart
    given = np.zeros((H, W), bool)
    given[:10, :10] = True  # grey background only: the mask is read as it is
    scene = _scene(tmp_path / "000000", far, near, T_far, T_near, mask_visib=given)
    (px,) = visible_pixels([scene], far, occluders=[near], erode_px=0)
    assert len(px) == 100 and (px == GREY).all()
    s = summarise([px])
    assert s.rgb.tolist() == list(GREY) and s.saturation == 0.0 and s.saturated == 0.0
    assert s.value == 128.0
    assert visible_pixels([scene], _box(7, 0.1)) == []  # an object the scene does not hold
    assert len(visible_pixels([scene, scene], far, max_views=1)) == 1


def test_appearance_refuses_bad_arguments(tmp_path):
    obj = _box(1, 0.1)
    with pytest.raises(ValueError, match="erode_px"):
        visible_pixels([tmp_path], obj, erode_px=-1)
    with pytest.raises(ValueError, match="max_views"):
        visible_pixels([tmp_path], obj, max_views=0)
    with pytest.raises(ValueError, match="pixels: expected at least one view"):
        summarise([np.zeros((0, 3), np.uint8)])
    scene = _scene(tmp_path / "000000", obj, _box(2, 0.06), _pose(0, 0.5), _pose(0.5, 0.3))
    (scene / "scene_gt.json").write_text(json.dumps({"0": "not a list"}))
    with pytest.raises(bop.BopFormatError, match="expected a list"):  # not skipped as absent
        visible_pixels([scene], obj)


REAL_DEV = LMO / "real_dev"


@pytest.mark.skipif(not REAL_DEV.is_dir(), reason=f"LM-O development frames not found at {LMO}")
def test_appearance_gap_prints_a_row_per_object_and_source(tmp_path, capsys):
    script = load_script("appearance_gap")
    script.main(["--objects", "lmo:10", "--max-views", "2", "--rendered", str(tmp_path / "{name}")])
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| eggbox")]
    assert len(rows) == 1 and rows[0].startswith("| eggbox | real | 2 |")  # missing folder skipped
    with pytest.raises(SystemExit):
        script.main(["--max-views", "0"])
