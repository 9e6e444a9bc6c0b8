"""Bad input at the estimator's public boundaries: a clear ValueError or a documented recovery.

Each test name is cited by a row of docs/robustness.md.
"""

from __future__ import annotations

import json
import pickle
import warnings

import numpy as np
import pytest
import torch
import trimesh

from estimator import bop, geometry, metrics, solver
from estimator.mesh import mesh_diameter
from estimator.model import EstimatorConfig, TwoViewEstimator
from estimator.objects import ObjectModel
from estimator.training import TrainConfig, load_config
from estimator.training.checkpoints import atomic_torch_save, load_checkpoint
from estimator.types import View

torch.set_num_threads(1)

W, H = 64, 48
K_GOOD = np.array([[60.0, 0.0, (W - 1) / 2], [0.0, 60.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
T_GOOD = np.eye(4)
T_GOOD[0, 3] = 0.1  # 10 cm baseline


@pytest.fixture(scope="module")
def box() -> ObjectModel:
    return ObjectModel.from_mesh(trimesh.creation.box(extents=(0.1, 0.07, 0.05)), "box", obj_id=3)


@pytest.fixture(scope="module")
def est(box) -> TwoViewEstimator:
    torch.manual_seed(0)
    return TwoViewEstimator(EstimatorConfig.preset("tiny", prior_depth=0.5), box).eval()


def _img(seed=0, h=H, w=W):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


# ----------------------------------------------------------------------------- images


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((H, W), np.uint8), r"ref_rgb: expected an \(H, W, 3\) uint8 image"),
        (np.zeros((H, W, 4), np.uint8), r"ref_rgb: expected an \(H, W, 3\)"),
        (np.zeros((H, W, 3), np.float32) + 0.5, "ref_rgb: expected dtype uint8, got float32"),
        (np.zeros((H, W, 3), np.int64) + 300, "ref_rgb: expected dtype uint8, got int64"),
        (np.zeros((1, 1, 3), np.uint8), "ref_rgb: expected an image of at least 2x2"),
        ("not an image", "ref_rgb"),
    ],
    ids=["gray", "rgba", "float01", "int_out_of_range", "1x1", "string"],
)
def test_predict_rejects_bad_reference_image(est, bad, match):
    with pytest.raises(ValueError, match=match):
        est.predict(bad, _img(1), K_GOOD, T_GOOD)


def test_predict_rejects_query_of_other_size(est):
    with pytest.raises(ValueError, match=r"query_rgb: expected the shape of ref_rgb"):
        est.predict(_img(0), _img(1, h=2 * H, w=2 * W), K_GOOD, T_GOOD)


def test_predict_all_black_images_gives_finite_estimate(est):
    black = np.zeros((H, W, 3), np.uint8)
    out = est.predict(black, black, K_GOOD, T_GOOD)
    assert np.all(np.isfinite(out.T_ref_obj)) and np.all(np.isfinite(out.keypoints_ref))
    geometry.check_rigid("T_ref_obj", out.T_ref_obj)
    assert 0.0 <= out.confidence <= 1.0
    if not out.found:
        assert out.confidence == 0.0


def test_predict_other_image_size_is_resized_with_K(est):
    # a 2x larger image with its own K: accepted, resized, K rescaled (documented recovery)
    K2 = geometry.scale_intrinsics(K_GOOD, 2.0)
    out = est.predict(_img(0, 2 * H, 2 * W), _img(1, 2 * H, 2 * W), K2, T_GOOD)
    assert np.all(np.isfinite(out.T_ref_obj))


# ----------------------------------------------------------------------------- intrinsics


def _k(**entries):
    K = K_GOOD.copy()
    for key, v in entries.items():
        K[int(key[1]), int(key[2])] = v
    return K


@pytest.mark.parametrize(
    "K, match",
    [
        (_k(k22=0.0), "K: expected a pinhole matrix with last row"),  # singular
        (np.zeros((3, 3)), "K: expected positive focal lengths"),  # singular, all zero
        (_k(k00=-60.0), "K: expected positive focal lengths"),
        (_k(k11=-60.0), "K: expected positive focal lengths"),
        (_k(k02=np.nan), "K: expected finite intrinsics"),
        (_k(k00=np.inf), "K: expected finite intrinsics"),
        (np.eye(4), r"K: expected shape \(3, 3\)"),
    ],
    ids=["singular_last_row", "zeros", "negative_fx", "negative_fy", "nan", "inf", "4x4"],
)
def test_predict_rejects_bad_K(est, K, match):
    with pytest.raises(ValueError, match=match):
        est.predict(_img(0), _img(1), K, T_GOOD)


def test_bop_rejects_K_of_another_resolution(tmp_path, box):
    # images written at 64x48 with the K of a 640x480 camera (principal point outside)
    K_big = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    _write_scene(tmp_path, box, K=K_big)
    with pytest.raises(bop.BopFormatError, match=r"does not match cam_K.*resized"):
        bop.read_scene(tmp_path / "000000")


# ----------------------------------------------------------------------------- T_query_ref


def _t(scale=1.0, nan=False, baseline=0.1):
    T = np.eye(4)
    T[:3, :3] *= scale
    T[0, 3] = baseline
    if nan:
        T[1, 3] = np.nan
    return T


@pytest.mark.parametrize(
    "T, match",
    [
        (_t(scale=1.1), r"T_query_ref: expected a rigid transform.*R R\^T = I"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), r"T_query_ref: expected a rigid transform"),  # mirror
        (_t(nan=True), "T_query_ref: expected a finite rigid transform"),
        (_t(baseline=0.0), r"T_query_ref: expected a baseline > 1 mm"),
        (_t(baseline=1e-4), r"T_query_ref: expected a baseline > 1 mm"),
        (np.eye(4)[:3], r"T_query_ref: expected shape \(4, 4\)"),
    ],
    ids=["scaled", "mirror", "nan", "zero_baseline", "0.1mm_baseline", "3x4"],
)
def test_predict_rejects_bad_T_query_ref(est, T, match):
    with pytest.raises(ValueError, match=match):
        est.predict(_img(0), _img(1), K_GOOD, T)


def test_predict_rejects_non_finite_center(est):
    with pytest.raises(ValueError, match="center: expected a finite"):
        est.predict(_img(0), _img(1), K_GOOD, T_GOOD, center=np.array([0.0, np.nan, 0.5]))


# ----------------------------------------------------------------------------- solver


KP_OBJ = torch.tensor(np.random.default_rng(0).normal(scale=0.05, size=(9, 3)), dtype=torch.float64)


def test_solver_collinear_keypoints_give_finite_pose():
    kp = torch.zeros(1, 9, 3, dtype=torch.float64)
    kp[0, :, 0] = torch.linspace(0.0, 0.1, 9)
    kp[0, :, 2] = 0.5
    for T in (solver.soft_ransac(kp, KP_OBJ).T_ref_obj, solver.svd_pose(kp, KP_OBJ)):
        assert torch.isfinite(T).all()
        geometry.check_rigid("T", T)
    out = solver.soft_ransac(kp, KP_OBJ)
    assert torch.allclose(out.T_ref_obj[0, :3, :3], torch.eye(3, dtype=torch.float64))
    assert torch.allclose(out.weights.sum(-1), torch.ones(1, dtype=torch.float64))


def test_solver_coincident_keypoints_give_translation_only_pose():
    kp = torch.full((1, 9, 3), 0.3, dtype=torch.float64)
    out = solver.soft_ransac(kp, KP_OBJ)
    assert torch.isfinite(out.T_ref_obj).all()
    assert torch.allclose(out.T_ref_obj[0, :3, :3], torch.eye(3, dtype=torch.float64))
    # every hypothesis maps its model triplet's centroid onto the point; weighted mean of those
    centroids = KP_OBJ[geometry.triplet_indices(9)].mean(-2)  # (C, 3)
    expected_t = 0.3 - (out.weights[0, :, None] * centroids).sum(0)
    assert torch.allclose(out.T_ref_obj[0, :3, 3], expected_t, atol=1e-12)
    assert torch.isfinite(solver.svd_pose(kp, KP_OBJ)).all()


def test_solver_gradient_finite_on_degenerate_keypoints():
    kp = torch.full((1, 9, 3), 0.3, dtype=torch.float64, requires_grad=True)
    solver.soft_ransac(kp, KP_OBJ).T_ref_obj.sum().backward()
    assert torch.isfinite(kp.grad).all()


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_solver_rejects_non_finite_keypoints(value):
    kp = torch.zeros(1, 9, 3, dtype=torch.float64)
    kp[0, 4, 1] = value
    with pytest.raises(ValueError, match="keypoints_ref: expected finite values"):
        solver.soft_ransac(kp, KP_OBJ)
    with pytest.raises(ValueError, match="keypoints_ref: expected finite values"):
        solver.svd_pose(kp, KP_OBJ)


def test_solver_rejects_too_few_or_mismatched_keypoints():
    with pytest.raises(ValueError, match=r"keypoints_ref: expected \(B, N, 3\) with N >= 3"):
        solver.soft_ransac(torch.zeros(1, 2, 3), KP_OBJ[:2])
    with pytest.raises(ValueError, match="keypoints_obj: expected"):
        solver.soft_ransac(torch.zeros(1, 9, 3, dtype=torch.float64), KP_OBJ[:8])


# ----------------------------------------------------------------------------- metrics, geometry


def test_metrics_reject_non_finite_or_malformed_input():
    pts = np.zeros((5, 3))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="T_est: expected finite values"):
        metrics.add(bad, np.eye(4), pts)
    with pytest.raises(ValueError, match="T_gt: expected shape"):
        metrics.add_s(np.eye(4), np.eye(3), pts)
    with pytest.raises(ValueError, match="points: expected at least one point"):
        metrics.add(np.eye(4), np.eye(4), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="diameter: expected a positive finite"):
        metrics.add_success(0.01, 0.0)
    assert metrics.add_success(np.array([np.nan, 0.001]), 0.1).tolist() == [False, True]


def test_geometry_checks_name_the_argument():
    with pytest.raises(ValueError, match=r"T_a_b: expected shape \(\.\.\., 4, 4\)"):
        geometry.invert_transform(np.eye(3))
    with pytest.raises(ValueError, match="scale: expected positive finite"):
        geometry.scale_intrinsics(K_GOOD, 0.0)
    with pytest.raises(ValueError, match="x: expected a rigid transform"):
        geometry.check_rigid("x", 2 * np.eye(4))


# ----------------------------------------------------------------------------- meshes


def test_mesh_empty_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="expected a mesh with faces, got 0 faces"):
        ObjectModel.from_mesh(trimesh.Trimesh(), "empty")
    (tmp_path / "empty.ply").write_text("")
    with pytest.raises(ValueError, match="empty.ply"):
        ObjectModel.from_file(tmp_path / "empty.ply", units="m")
    (tmp_path / "garbage.ply").write_bytes(b"ply\nformat nonsense\n\x00\x01\x02")
    with pytest.raises(ValueError, match="garbage.ply"):
        ObjectModel.from_file(tmp_path / "garbage.ply", units="m")
    with pytest.raises(FileNotFoundError, match="missing.ply"):
        ObjectModel.from_file(tmp_path / "missing.ply", units="m")
    with pytest.raises(ValueError, match=r"units: expected one of \['cm', 'm', 'mm'\]"):
        ObjectModel.from_file(tmp_path / "garbage.ply", units="inch")


def test_mesh_non_manifold_is_accepted():
    # three triangles sharing one edge (a non-manifold edge), not watertight
    v = np.array([[0, 0, 0], [0, 0, 0.1], [0.1, 0, 0], [0, 0.1, 0], [-0.1, 0, 0.02]], float)
    fan = trimesh.Trimesh(v, [[0, 1, 2], [0, 1, 3], [0, 1, 4]], process=False)
    assert not fan.is_watertight
    obj = ObjectModel.from_mesh(fan, "fan")
    assert np.all(np.isfinite(obj.points)) and np.all(np.isfinite(obj.keypoints))
    from scipy.spatial.distance import pdist

    assert obj.diameter == pytest.approx(pdist(v).max())  # (0.1, 0, 0) to (-0.1, 0, 0.02)


def test_mesh_inside_out_is_flipped_with_warning():
    box = trimesh.creation.box(extents=(0.1, 0.08, 0.05))
    inv = box.copy()
    inv.invert()
    assert inv.volume < 0
    with pytest.warns(UserWarning, match="inside-out"):
        obj = ObjectModel.from_mesh(inv, "inv")
    assert obj.mesh.volume == pytest.approx(box.volume)
    assert inv.volume < 0  # the caller's mesh is not modified
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ObjectModel.from_mesh(box, "box")  # a correct mesh does not warn


def test_mesh_in_wrong_units_warns_with_a_hint(tmp_path):
    mesh = trimesh.creation.box(extents=(100.0, 80.0, 50.0))  # millimetres
    mesh.export(tmp_path / "mm_box.ply")
    with pytest.warns(UserWarning, match=r"implausible.*did you mean units='mm'"):
        obj = ObjectModel.from_file(tmp_path / "mm_box.ply", units="m")
    assert obj.diameter > 100  # loaded as asked, not silently rescaled
    good = ObjectModel.from_file(tmp_path / "mm_box.ply", units="mm")
    assert good.diameter == pytest.approx(np.linalg.norm([0.1, 0.08, 0.05]))


def test_mesh_with_non_finite_vertex_is_rejected():
    box = trimesh.creation.box(extents=(0.1, 0.08, 0.05))
    v = box.vertices.copy()
    v[0, 1] = np.nan
    with pytest.raises(ValueError, match="expected finite vertices, got 1 non-finite"):
        ObjectModel.from_mesh(trimesh.Trimesh(v, box.faces, process=False), "nan")


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # trimesh hull
def test_mesh_flat_or_single_triangle_is_rejected():
    flat = trimesh.Trimesh(
        [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]]
    )
    with pytest.raises(ValueError, match="collision part: expected vertices spanning a volume"):
        ObjectModel.from_mesh(flat, "flat")
    tri = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match=r"collision part: expected \(V>=4, 3\)"):
        ObjectModel.from_mesh(tri, "tri")


def test_mesh_diameter_of_large_hull_is_bounded_and_accurate():
    # 40962 hull vertices: the exact all-pairs maximum would need 8.4e8 distances (6.7 GB)
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.05)
    d = mesh_diameter(sphere)
    assert 0.995 * 0.1 <= d <= 0.1 + 1e-9
    ell = trimesh.creation.icosphere(subdivisions=4)
    ell.apply_scale((0.1, 0.05, 0.03))
    exact = mesh_diameter(ell, exact_max_vertices=10**6)
    assert mesh_diameter(ell, exact_max_vertices=10) == pytest.approx(exact, rel=5e-3)


@pytest.mark.slow
def test_mesh_of_a_million_faces_builds():
    big = trimesh.creation.icosphere(subdivisions=8, radius=0.05)  # 1.31e6 faces
    assert len(big.faces) > 1_000_000
    obj = ObjectModel.from_mesh(big, "big")
    assert 0.0995 <= obj.diameter <= 0.1 + 1e-9
    assert obj.points.shape == (1500, 3) and np.all(np.isfinite(obj.keypoints))
    assert all(len(p) <= 200 for p in obj.collision_parts)


# ----------------------------------------------------------------------------- BOP folders


def _write_scene(root, obj, K=K_GOOD, n=2):
    views = []
    for i in range(n):
        T = np.eye(4)
        T[:3, 3] = (0.01 * i, 0.0, 0.5)
        mask = np.zeros((H, W), bool)
        mask[10:30, 20:40] = True
        views.append(
            View(
                rgb=_img(i),
                K=K,
                T_cam_world=np.eye(4),
                mask=mask,
                mask_visib=mask,
                T_cam_obj=T,
                visib_fract=1.0,
                im_id=i,
            )
        )
    bop.write_scene(root, 0, views, obj.obj_id)
    return root / "000000"


def test_bop_missing_scene_camera_json(tmp_path, box):
    scene = _write_scene(tmp_path, box)
    (scene / "scene_camera.json").unlink()
    with pytest.raises(FileNotFoundError, match="scene_camera.json: required file not found"):
        bop.read_scene(scene)
    assert bop.list_scene_dirs(tmp_path) == []  # not listed as a scene


@pytest.mark.parametrize("name", ["scene_camera.json", "scene_gt.json", "scene_gt_info.json"])
def test_bop_malformed_json_names_the_file(tmp_path, box, name):
    scene = _write_scene(tmp_path, box)
    (scene / name).write_text('{"0": [1, 2,')  # truncated
    with pytest.raises(bop.BopFormatError, match=rf"{name}: corrupt JSON"):
        bop.read_scene(scene)


def test_bop_wrong_json_structure(tmp_path, box):
    scene = _write_scene(tmp_path, box)
    good_gt = (scene / "scene_gt.json").read_text()
    (scene / "scene_gt.json").write_text(json.dumps({"0": {"obj_id": 3}}))
    with pytest.raises(bop.BopFormatError, match=r"image 0: expected a list of \{obj_id"):
        bop.read_scene(scene)
    (scene / "scene_gt.json").write_text(good_gt)
    cam = json.loads((scene / "scene_camera.json").read_text())
    cam["0"]["cam_K"] = cam["0"]["cam_K"][:5]
    (scene / "scene_camera.json").write_text(json.dumps(cam))
    with pytest.raises(bop.BopFormatError, match=r"'cam_K' expected 9 finite numbers"):
        bop.read_scene(scene)


def test_bop_extra_json_files_and_keys_are_ignored(tmp_path, box):
    scene = _write_scene(tmp_path, box)
    (scene / "notes.json").write_text("{not json at all")
    gt = json.loads((scene / "scene_gt.json").read_text())
    gt["0"][0]["my_extra_key"] = [1, 2, 3]
    (scene / "scene_gt.json").write_text(json.dumps(gt))
    views = bop.read_scene(scene)
    assert len(views) == 2 and views[0].T_cam_obj is not None


def test_bop_gt_ids_missing_from_camera_json(tmp_path, box):
    scene = _write_scene(tmp_path, box)
    gt = json.loads((scene / "scene_gt.json").read_text())
    gt["7"] = gt["0"]
    (scene / "scene_gt.json").write_text(json.dumps(gt))
    with pytest.raises(bop.BopFormatError, match=r"image ids \[7\] are missing"):
        bop.read_scene(scene)


def test_bop_images_of_other_sizes(tmp_path, box):
    import cv2

    scene = _write_scene(tmp_path, box)
    mask_path = next((scene / "mask_visib").glob("000000_*.png"))
    cv2.imwrite(str(mask_path), np.zeros((H // 2, W // 2), np.uint8))
    with pytest.raises(bop.BopFormatError, match=r"size 32x24 differs from rgb 64x48"):
        bop.read_scene(scene)
    rgb_path = scene / "rgb" / "000001.png"
    cv2.imwrite(str(rgb_path), np.zeros((H // 4, W // 4, 3), np.uint8))  # resized, K not
    with pytest.raises(bop.BopFormatError, match="does not match cam_K"):
        bop.load_view(bop.read_scene_meta(scene)[1])


def test_bop_missing_or_corrupt_rgb(tmp_path, box):
    scene = _write_scene(tmp_path, box)
    (scene / "rgb" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    with pytest.raises(bop.BopFormatError, match="000001.png: unreadable or corrupt image"):
        bop.read_scene(scene)
    (scene / "rgb" / "000001.png").unlink()
    with pytest.raises(FileNotFoundError, match="rgb image not found"):
        bop.read_scene(scene)


def test_bop_models_info_without_the_object(tmp_path, box):
    bop.write_models(tmp_path / "models", [box])
    with pytest.raises(ValueError, match=r"obj_id: 99 not in .*models_info.json"):
        ObjectModel.from_bop(tmp_path / "models", 99)
    (tmp_path / "models" / "models_info.json").write_text("{")
    ObjectModel.from_bop.__func__  # noqa: B018 - (cached per folder: use a new folder below)
    bop.write_models(tmp_path / "m2", [box])
    (tmp_path / "m2" / "models_info.json").write_text("{")
    with pytest.raises(ValueError, match="models_info.json: not valid JSON"):
        ObjectModel.from_bop(tmp_path / "m2", 3)


# ----------------------------------------------------------------------------- checkpoints


@pytest.fixture(scope="module")
def saved(est, tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "est.pt"
    est.save(path)
    return path


def test_checkpoint_truncated(saved, tmp_path):
    data = saved.read_bytes()
    for frac in (0.0, 0.1, 0.5, 0.99):
        bad = tmp_path / f"trunc{frac}.pt"
        bad.write_bytes(data[: int(len(data) * frac)])
        with pytest.raises(ValueError, match="path: cannot read .* as a torch checkpoint"):
            TwoViewEstimator.load(bad)
        with pytest.raises(ValueError, match="not a readable checkpoint"):
            load_checkpoint(bad)


def test_checkpoint_of_another_format(saved, tmp_path):
    train_like = tmp_path / "last.pt"
    atomic_torch_save({"format": "stereopose.train/1", "model": {}}, train_like)
    with pytest.raises(ValueError, match=r"path: expected a 'stereopose.estimator.*got format"):
        TwoViewEstimator.load(train_like)
    atomic_torch_save([torch.zeros(3)], tmp_path / "list.pt")
    with pytest.raises(ValueError, match="expected a checkpoint dict, got list"):
        load_checkpoint(tmp_path / "list.pt")
    (tmp_path / "model.zip").write_bytes(b"PK\x03\x04 not a torch zip")
    with pytest.raises(ValueError, match="cannot read"):
        TwoViewEstimator.load(tmp_path / "model.zip")
    with pytest.raises(ValueError, match="path: no checkpoint file"):
        TwoViewEstimator.load(tmp_path / "nope.pt")


class _Evil:
    def __reduce__(self):
        return (print, ("this ran at load time",))


def test_checkpoint_with_pickled_code_is_refused(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"format": "x", "payload": _Evil()}, path)
    with pytest.raises(ValueError, match="Weights only load failed|weights_only"):
        TwoViewEstimator.load(path)
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_checkpoint(path)
    with open(tmp_path / "evil.pkl", "wb") as f:
        pickle.dump(_Evil(), f)
    with pytest.raises(ValueError):
        load_checkpoint(tmp_path / "evil.pkl")


def test_checkpoint_for_another_object(saved):
    other = ObjectModel.from_mesh(trimesh.creation.box(extents=(0.2, 0.1, 0.1)), "other")
    with pytest.raises(ValueError, match="object_model: checkpoint is for object 'box'"):
        TwoViewEstimator.load(saved, object_model=other)


def test_checkpoint_for_another_config(saved, tmp_path):
    ckpt = torch.load(saved, weights_only=True)
    ckpt["config"]["no_such_field"] = 1
    torch.save(ckpt, tmp_path / "cfg.pt")
    with pytest.raises(ValueError, match=r"unknown fields \['no_such_field'\]"):
        TwoViewEstimator.load(tmp_path / "cfg.pt")
    ckpt = torch.load(saved, weights_only=True)
    key = next(k for k in ckpt["state_dict"] if k.endswith("weight"))
    ckpt["state_dict"][key] = torch.zeros(1)  # a state dict of another architecture
    torch.save(ckpt, tmp_path / "arch.pt")
    with pytest.raises(RuntimeError, match="size mismatch"):
        TwoViewEstimator.load(tmp_path / "arch.pt")


# ----------------------------------------------------------------------------- YAML configs


def test_yaml_config_unknown_and_malformed(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("steps: 3\nlearnig_rate: 0.1\n")
    with pytest.raises(ValueError, match=r"unknown TrainConfig keys \['learnig_rate'\]"):
        load_config(p)
    p.write_text("estimator: {coarse_spacng: 0.03}\n")
    with pytest.raises(ValueError, match=r"unknown EstimatorConfig fields \['coarse_spacng'\]"):
        load_config(p)
    p.write_text("steps: [1, 2\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_config(p)
    p.write_text("- a\n- b\n")
    with pytest.raises(ValueError, match="expected a mapping of TrainConfig fields, got list"):
        load_config(p)
    p.write_text("steps: -5\n")
    with pytest.raises(ValueError, match="steps: expected a positive int, got -5"):
        load_config(p)
    with pytest.raises(ValueError, match="preset: expected one of"):
        TrainConfig(preset="huge")
