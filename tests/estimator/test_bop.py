"""BOP writer/reader: round trip, the real LM-O sample, corrupt and inconsistent input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from estimator import bop
from estimator.geometry import invert_transform
from estimator.types import View

LMO = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "lmo"
LMO_SCENE = LMO / "test_sample" / "000002"
needs_lmo = pytest.mark.skipif(not LMO_SCENE.is_dir(), reason=f"LM-O sample not found at {LMO}")


def _rigid(rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    T[:3, 3] = t
    return T


def synthetic_views(n: int = 3, W: int = 64, H: int = 48, seed: int = 0) -> list[View]:
    """Views of a static scene with random poses, a disc mask and random depth."""
    rng = np.random.default_rng(seed)
    K = np.array([[60.0, 0, 31.5], [0, 61.0, 23.5], [0, 0, 1]])
    T_world_obj = _rigid(rng, np.array([0.1, -0.05, 0.02]))
    views = []
    yy, xx = np.mgrid[:H, :W]
    for i in range(n):
        T_cam_world = _rigid(rng, rng.normal(scale=0.3, size=3) + [0, 0, 0.6])
        mask = (xx - 30 - 3 * i) ** 2 + (yy - 22) ** 2 < 12**2
        mask_visib = mask & (xx < 34)
        depth = np.where(mask, rng.uniform(0.3, 1.5, size=(H, W)), 0).astype(np.float32)
        views.append(
            View(
                rgb=rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8),
                K=K,
                T_cam_world=T_cam_world,
                depth=depth,
                mask=mask,
                mask_visib=mask_visib,
                T_cam_obj=T_cam_world @ T_world_obj,
                visib_fract=float(mask_visib.sum() / mask.sum()),
            )
        )
    return views


def test_round_trip(tmp_path):
    views = synthetic_views()
    scene_dir = bop.write_scene(tmp_path / "train", 7, views, obj_id=3)
    assert scene_dir == tmp_path / "train" / "000007"
    assert bop.is_scene_complete(tmp_path / "train", 7)
    for sub in ("rgb/000002.png", "depth/000002.png", "mask/000002_000000.png",
                "mask_visib/000002_000000.png"):  # fmt: skip
        assert (scene_dir / sub).is_file(), sub
    back = bop.read_scene(scene_dir)  # one object in the scene: obj_id not needed
    assert [v.im_id for v in back] == [0, 1, 2]
    for v, w in zip(views, back, strict=True):
        np.testing.assert_array_equal(w.rgb, v.rgb)
        np.testing.assert_allclose(w.K, v.K, atol=1e-6)
        np.testing.assert_allclose(w.T_cam_obj, v.T_cam_obj, atol=1e-6)
        np.testing.assert_allclose(w.T_cam_world, v.T_cam_world, atol=1e-6)
        np.testing.assert_array_equal(w.mask, v.mask)
        np.testing.assert_array_equal(w.mask_visib, v.mask_visib)
        # 0.1 mm quantisation (depth_scale=0.1): error <= half a step
        assert np.abs(w.depth - v.depth).max() <= 0.5e-4 + 1e-7
        assert w.visib_fract == pytest.approx(v.visib_fract)
        assert w.scene_id == 7
    info = json.loads((scene_dir / "scene_gt_info.json").read_text())["0"][0]
    v = views[0]
    assert info["px_count_all"] == v.mask.sum() and info["px_count_visib"] == v.mask_visib.sum()
    ys, xs = np.nonzero(v.mask)
    assert info["bbox_obj"] == [
        xs.min(),
        ys.min(),
        xs.max() - xs.min() + 1,
        ys.max() - ys.min() + 1,
    ]
    cam = json.loads((scene_dir / "scene_camera.json").read_text())["1"]
    np.testing.assert_allclose(np.array(cam["cam_t_w2c"]), views[1].T_cam_world[:3, 3] * 1000)
    assert cam["depth_scale"] == 0.1
    # no depth requested
    assert bop.read_scene(scene_dir, load_depth=False)[0].depth is None


def test_rewrite_replaces_stale_files(tmp_path):
    bop.write_scene(tmp_path, 0, synthetic_views(3), obj_id=1)
    (tmp_path / "000000" / ".done").unlink()  # an interrupted writer
    assert not bop.is_scene_complete(tmp_path, 0)
    bop.write_scene(tmp_path, 0, synthetic_views(2, seed=5), obj_id=1)
    assert not (tmp_path / "000000" / "rgb" / "000002.png").exists()
    assert len(bop.read_scene(tmp_path / "000000")) == 2
    assert not list((tmp_path / "000000").rglob("*.tmp"))


def test_views_without_depth_or_masks(tmp_path):
    v = synthetic_views(1)[0]
    bare = View(rgb=v.rgb, K=v.K, T_cam_world=v.T_cam_world, T_cam_obj=v.T_cam_obj)
    scene_dir = bop.write_scene(tmp_path, 1, [bare], obj_id=2)
    w = bop.read_scene(scene_dir, obj_id=2)[0]
    assert w.depth is None and w.mask is None and w.mask_visib is None and w.visib_fract is None


def test_write_checks(tmp_path):
    v = synthetic_views(1)[0]
    no_gt = View(rgb=v.rgb, K=v.K, T_cam_world=v.T_cam_world)
    with pytest.raises(ValueError, match="T_cam_obj"):
        bop.write_scene(tmp_path, 0, [no_gt], obj_id=1)
    with pytest.raises(ValueError, match="scene_id"):
        bop.write_scene(tmp_path, -1, [v], obj_id=1)
    with pytest.raises(ValueError, match="views"):
        bop.write_scene(tmp_path, 0, [], obj_id=1)


@needs_lmo
def test_read_lmo_sample():
    with pytest.raises(ValueError, match="obj_id"):
        bop.read_scene(LMO_SCENE)  # 8 objects in scene_gt.json
    with pytest.raises(ValueError, match="obj_id"):
        bop.read_scene(LMO_SCENE, obj_id=2)  # not in this scene
    views = bop.read_scene(LMO_SCENE, obj_id=1)
    assert [v.im_id for v in views] == [3, 8]
    cam = json.loads((LMO_SCENE / "scene_camera.json").read_text())
    for v in views:
        assert v.rgb.shape == (480, 640, 3) and v.rgb.dtype == np.uint8
        assert v.depth is None and v.mask is None and v.mask_visib is None
        np.testing.assert_allclose(v.K, np.array(cam[str(v.im_id)]["cam_K"]).reshape(3, 3))
        np.testing.assert_array_equal(v.T_cam_world, np.eye(4))
        assert v.scene_id == 2
    gt = json.loads((LMO_SCENE / "scene_gt.json").read_text())["3"][0]
    np.testing.assert_allclose(views[0].T_cam_obj[:3, 3], np.array(gt["cam_t_m2c"]) / 1000)
    # the camera moves in a static scene: two objects give the same relative camera pose
    T_a = bop.relative_pose_from_objects(*views)
    T_b = bop.relative_pose_from_objects(*bop.read_scene(LMO_SCENE, obj_id=8, load_depth=False))
    assert np.abs(T_a[:3, :3] - T_b[:3, :3]).max() < 2e-3
    assert np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) < 2e-3  # metres (annotation noise)
    # and it maps one view's object pose onto the other's
    np.testing.assert_allclose(T_a @ views[0].T_cam_obj, views[1].T_cam_obj, atol=1e-9)


def test_relative_pose_from_objects_needs_poses():
    v = synthetic_views(1)[0]
    bare = View(rgb=v.rgb, K=v.K, T_cam_world=v.T_cam_world)
    with pytest.raises(ValueError, match="view_b"):
        bop.relative_pose_from_objects(v, bare)


def test_relative_pose_matches_world_poses(tmp_path):
    views = bop.read_scene(bop.write_scene(tmp_path, 0, synthetic_views(2), obj_id=1))
    T_from_world = views[1].T_cam_world @ invert_transform(views[0].T_cam_world)
    np.testing.assert_allclose(bop.relative_pose_from_objects(*views), T_from_world, atol=1e-6)


@pytest.fixture
def scene(tmp_path) -> Path:
    return bop.write_scene(tmp_path, 0, synthetic_views(2), obj_id=1)


@pytest.mark.parametrize("name", ["scene_camera.json", "scene_gt.json", "scene_gt_info.json"])
def test_corrupt_json_names_file(scene, name):
    (scene / name).write_text('{"0": [')
    with pytest.raises(ValueError, match=name):
        bop.read_scene(scene)


def test_missing_rgb_names_file(scene):
    (scene / "rgb" / "000001.png").unlink()
    with pytest.raises(FileNotFoundError, match="000001.png"):
        bop.read_scene(scene)


def test_corrupt_image_names_file(scene):
    (scene / "rgb" / "000001.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="000001.png"):
        bop.read_scene(scene)


def test_corrupt_mask_names_file(scene):
    (scene / "mask_visib" / "000000_000000.png").write_bytes(b"\x89PNG broken")
    with pytest.raises(ValueError, match="mask_visib/000000_000000.png"):
        bop.read_scene(scene)


def test_inconsistent_ids_names_file(scene):
    gt = json.loads((scene / "scene_gt.json").read_text())
    gt["5"] = gt["0"]
    (scene / "scene_gt.json").write_text(json.dumps(gt))
    with pytest.raises(ValueError, match="scene_gt.json"):
        bop.read_scene(scene)


def test_bad_image_id_names_file(scene):
    cam = json.loads((scene / "scene_camera.json").read_text())
    cam["../../etc"] = cam["0"]
    (scene / "scene_camera.json").write_text(json.dumps(cam))
    with pytest.raises(ValueError, match="scene_camera.json"):
        bop.read_scene(scene)


def test_wrong_image_size_names_file(scene):
    img = cv2.imread(str(scene / "rgb" / "000000.png"))
    cv2.imwrite(str(scene / "rgb" / "000000.png"), cv2.resize(img, (16, 12)))
    with pytest.raises(ValueError, match="000000.png"):
        bop.read_scene(scene)


def test_mask_size_mismatch_names_file(scene):
    cv2.imwrite(str(scene / "mask" / "000001_000000.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="000001_000000.png"):
        bop.read_scene(scene)


def test_non_rigid_pose_names_file(scene):
    gt = json.loads((scene / "scene_gt.json").read_text())
    gt["0"][0]["cam_R_m2c"] = [2.0, 0, 0, 0, 1, 0, 0, 0, 1]
    (scene / "scene_gt.json").write_text(json.dumps(gt))
    with pytest.raises(ValueError, match="scene_gt.json"):
        bop.read_scene(scene)


def test_missing_scene_camera(tmp_path):
    (tmp_path / "000000").mkdir()
    with pytest.raises(FileNotFoundError, match="scene_camera.json"):
        bop.read_scene(tmp_path / "000000")


def test_list_scene_dirs(tmp_path):
    for s in (3, 1):
        bop.write_scene(tmp_path / "train", s, synthetic_views(1), obj_id=1)
    assert bop.list_scene_dirs(tmp_path / "train") == [
        tmp_path / "train" / "000001",
        tmp_path / "train" / "000003",
    ]
    assert bop.list_scene_dirs(tmp_path / "train" / "000003") == [tmp_path / "train" / "000003"]


def test_results_csv_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    rows = [
        bop.ResultRow(2, 3 + k, 1, 0.5 + k, _rigid(rng, [0, 0, 1])[:3, :3], rng.normal(size=3), 0.1)
        for k in range(3)
    ]
    path = tmp_path / "res_lmo-test.csv"
    assert bop.write_results_csv(path, rows) == 3
    lines = path.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    fields = lines[1].split(",")
    assert len(fields) == 7 and len(fields[4].split()) == 9 and len(fields[5].split()) == 3
    np.testing.assert_allclose(np.array(fields[5].split(), float), rows[0].t * 1000, rtol=1e-8)
    back = bop.read_results_csv(path)
    for r, b in zip(rows, back, strict=True):
        assert (b.scene_id, b.im_id, b.obj_id) == (r.scene_id, r.im_id, r.obj_id)
        np.testing.assert_allclose(b.R, r.R, atol=1e-8)
        np.testing.assert_allclose(b.t, r.t, atol=1e-9)
    with pytest.raises(ValueError, match=r"rows\[0\].R"):
        bop.write_results_csv(path, [rows[0]._replace(R=np.eye(2))])


def _toolkit_parse_result_name(filename):
    # eval_calc_errors.py of the BOP toolkit: method, then dataset-split[-split_type]
    info = Path(filename).stem.split("_")
    dataset_info = info[1].split("-")
    split_type = dataset_info[2] if len(dataset_info) > 2 else None
    return info[0], dataset_info[0], dataset_info[1], split_type, len(info)


def _toolkit_check_times(path):
    # inout.check_bop_results: every estimate of one image carries the same time
    times = {}
    for r in bop.read_results_csv(path):
        key = (r.scene_id, r.im_id)
        if key in times and abs(times[key] - r.time_s) > 0.001:
            return False
        times.setdefault(key, r.time_s)
    return True


def test_results_file_names_parse_as_the_toolkit_does():
    name = bop.results_filename(
        "latefusionsvd", bop.bop_dataset_name("data/lmo-ape"), "test_occluded"
    )
    assert name == "latefusionsvd_lmoape-test-occluded.csv"
    assert _toolkit_parse_result_name(name) == ("latefusionsvd", "lmoape", "test", "occluded", 2)
    assert _toolkit_parse_result_name(bop.results_filename("ours", "lmo", "test")) == (
        "ours",
        "lmo",
        "test",
        None,
        2,
    )
    for bad in (
        ("late_fusion", "lmo", "test"),
        ("ours", "lmo-ape", "test"),
        ("ours", "lmo", "a_b_c"),
    ):
        with pytest.raises(ValueError, match="method|dataset|split"):
            bop.results_filename(*bad)


def test_one_time_per_image_round_trip(tmp_path):
    # two objects in one image, each estimate timed on its own: BOP wants their sum on both
    R = np.eye(3)
    rows = [
        bop.ResultRow(2, 3, 1, 0.9, R, np.array([0.0, 0.0, 0.5]), 0.10),
        bop.ResultRow(2, 3, 5, 0.8, R, np.array([0.1, 0.0, 0.6]), 0.25),
        bop.ResultRow(2, 4, 1, 0.7, R, np.array([0.0, 0.1, 0.5]), 0.20),
    ]
    path = tmp_path / bop.results_filename("ours", "lmo", "test")
    with pytest.raises(ValueError, match="one time per image"):
        bop.write_results_csv(path, rows)
    assert not path.exists()
    assert bop.write_results_csv(path, bop.per_image_times(rows)) == 3
    assert _toolkit_check_times(path)
    back = bop.read_results_csv(path)
    assert [r.time_s for r in back] == pytest.approx([0.35, 0.35, 0.20])
    assert [(r.scene_id, r.im_id, r.obj_id) for r in back] == [(2, 3, 1), (2, 3, 5), (2, 4, 1)]
    np.testing.assert_allclose(back[1].t, [0.1, 0.0, 0.6], atol=1e-12)
    unknown = bop.per_image_times([rows[0], rows[1]._replace(time_s=-1.0)])
    assert [r.time_s for r in unknown] == [-1.0, -1.0]


def test_write_models_round_trip(tmp_path):
    from estimator.objects import ObjectModel

    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    sym = np.eye(4)
    sym[:3, :3] = Rotation.from_euler("z", 180, degrees=True).as_matrix()
    obj = ObjectModel.from_mesh(box, name="box", symmetries=np.stack([np.eye(4), sym]))
    with pytest.raises(ValueError, match="obj_ids"):
        bop.write_models(tmp_path / "models", [obj])  # built-in id 0 is not a BOP id
    bop.write_models(tmp_path / "models", [obj], obj_ids=[4])
    info = json.loads((tmp_path / "models" / "models_info.json").read_text())["4"]
    assert info["diameter"] == pytest.approx(obj.diameter * 1000)
    assert info["size_x"] == pytest.approx(100.0) and info["min_z"] == pytest.approx(-20.0)
    assert len(info["symmetries_discrete"]) == 1
    back = ObjectModel.from_bop(tmp_path / "models", 4)
    np.testing.assert_allclose(back.mesh.bounds, box.bounds, atol=1e-9)
    assert back.is_symmetric and back.diameter == pytest.approx(obj.diameter)


def test_write_models_keeps_the_object_name(tmp_path):
    import trimesh

    from estimator import bop
    from estimator.objects import ObjectModel

    obj = ObjectModel.from_mesh(trimesh.creation.box((0.1, 0.06, 0.04)), name="crate")
    bop.write_models(tmp_path / "models", [obj], obj_ids=[8])  # id 8 is LM-O's driller
    assert ObjectModel.from_bop(tmp_path / "models", 8).name == "crate"
