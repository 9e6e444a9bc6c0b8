"""scripts/pose_error_parts.py: the depth / image-plane / rotation split of the pose errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from estimator.bop.read import read_scene_meta
from tests.estimator.tiny_bop import OBJ_ID, make_tiny_bop
from tests.scripts import load_script


def _script():
    return load_script("pose_error_parts")


def test_error_parts_reads_the_ground_truth_and_splits_each_error(tmp_path, capsys):
    root = make_tiny_bop(tmp_path / "tiny", n_train=0, n_test=1, n_views=3)
    metas = read_scene_meta(root / "test" / "000000", OBJ_ID)
    diameter = json.loads((root / "models" / "models_info.json").read_text())[str(OBJ_ID)]
    d = float(diameter["diameter"]) / 1000.0
    rows = []
    for i, m in enumerate(metas):  # depth off by 0.2 d, 0.05 d, 0.3 d; 1 cm across; 10 deg
        T = m.T_cam_obj.copy()
        T[:3, 3] += [0.006, 0.008, (0.2, 0.05, 0.3)[i] * d]
        T[:3, :3] = Rotation.from_rotvec([0.0, 0.0, np.radians(10.0)]).as_matrix() @ T[:3, :3]
        rows.append(
            {
                "method": "m",
                "obj_id": OBJ_ID,
                "obj_name": "tinybox",
                "split": "test",
                "scene_id": 0,
                "im_id": m.im_id,
                "found": True,
                "add": (0.05, 0.12, 0.3)[i] * d,  # 0.5x, 1.2x, 3x the threshold 0.1 d
                "T_ref_obj": T.tolist(),
            }
        )
    rows.append(dict(rows[0], found=False, T_ref_obj=None))  # not found: left out
    res = tmp_path / "results.json"
    res.write_text(json.dumps({"data": [str(root / "test")], "per_pair": rows}))
    mod = _script()
    (row,) = mod.error_parts([str(res)], n_boot=100)
    assert row["found"] == 3
    assert row["median_dz_cm"] == pytest.approx(100 * 0.2 * d)
    assert row["median_dxy_cm"] == pytest.approx(1.0)
    assert row["median_rot_deg"] == pytest.approx(10.0, abs=1e-6)
    assert row["depth_alone_fails"].value == pytest.approx(2 / 3)
    (near,) = mod.near_misses([str(res)], n_boot=100)  # the not-found pair counts as worse
    assert near["pairs"] == 4 and near["success"] == pytest.approx(0.25)
    assert near["near_1_15"].value == pytest.approx(0.25) and near["near_15_2"].value == 0.0
    assert near["worse"] == pytest.approx(0.5)
    assert np.isnan(near["fine_cell_over_threshold"])  # no checkpoint record in this file
    fine = {"use_fine": True, "fine_range_factor": 1.5, "fine_shape": [16, 16, 16]}
    ck = {"object": "mug", "obj_id": OBJ_ID, "estimator_config": {**fine, "fine_spacing": None}}
    named = [dict(r, obj_name="mug") for r in rows]
    res.write_text(
        json.dumps({"data": [str(root / "test")], "per_pair": named, "checkpoints": [ck]})
    )
    (near,) = mod.near_misses([str(res)], n_boot=100)  # 1.5 d / 16 cells over 0.1 d
    assert near["fine_cell_over_threshold"] == pytest.approx(0.9375)
    res.write_text(json.dumps({"data": [str(root / "test")], "per_pair": rows}))
    mod.main([str(res), "--n-boot", "100"])
    out = capsys.readouterr().out
    assert "| tinybox | test | m | 3 |" in out and "| tinybox | test | m | 4 | 25.0 |" in out
    with pytest.raises(SystemExit):
        mod.main([str(tmp_path / "missing.json")])


def test_real_frames_without_a_render_record_group_by_the_pairs_own_groups(tmp_path):
    """Real pairs (evaluate_estimator.py on real_dev) carry no render record and one scene:
    the intervals resample the pairs' ``group`` (shared-image components), not the scene."""
    root = make_tiny_bop(tmp_path / "tiny", n_train=0, n_test=1, n_views=4)
    metas = read_scene_meta(root / "test" / "000000", OBJ_ID)
    rows = [
        {"method": "m", "obj_id": OBJ_ID, "obj_name": "tinybox", "split": "test",
         "scene_id": 0, "group": f"0/{i // 2}", "im_id": m.im_id, "found": True,
         "add": 0.0, "T_ref_obj": m.T_cam_obj.tolist()}
        for i, m in enumerate(metas)
    ]  # fmt: skip
    rows[0]["T_ref_obj"][2][3] += 1.0  # one pose 1 m too deep
    res = tmp_path / "results.json"
    res.write_text(json.dumps({"data": [str(root / "test")], "per_pair": rows,
                               "seeds": {"render": {"test": None}}}))  # fmt: skip
    mod = _script()
    (row,) = mod.error_parts([str(res)], n_boot=200)
    assert row["depth_alone_fails"].value == pytest.approx(0.25)
    assert row["depth_alone_fails"].groups == 2  # two groups, not one scene
    assert row["depth_alone_fails"].high > row["depth_alone_fails"].low


def test_by_depth_splits_every_row_by_the_true_depth_and_drops_pairs_outside(tmp_path, capsys):
    root = make_tiny_bop(tmp_path / "tiny", n_train=0, n_test=1, n_views=4)
    metas = read_scene_meta(root / "test" / "000000", OBJ_ID)
    d = float(
        json.loads((root / "models" / "models_info.json").read_text())[str(OBJ_ID)]["diameter"]
    )
    depths = (0.4, 0.5, 0.9, 2.0)  # two near, one far, one outside the bins
    rows = [
        {"method": "m", "obj_id": OBJ_ID, "obj_name": "tinybox", "split": "test",
         "scene_id": 0, "im_id": m.im_id, "found": True, "depth_m": depths[i],
         "add": (0.0 if i < 2 else 1.0) * d / 1000.0, "T_ref_obj": m.T_cam_obj.tolist()}
        for i, m in enumerate(metas)
    ]  # fmt: skip
    res = tmp_path / "results.json"
    res.write_text(json.dumps({"data": [str(root / "test")], "per_pair": rows}))
    mod = _script()
    parts = mod.error_parts([str(res)], n_boot=50, depth_edges=[0.3, 0.7, 1.3])
    assert [(r["split"], r["found"]) for r in parts] == [
        ("test 0.30-0.70 m", 2),
        ("test 0.70-1.30 m", 1),
    ]
    near = mod.near_misses([str(res)], n_boot=50, depth_edges=[0.3, 0.7, 1.3])
    assert [(r["split"], r["success"]) for r in near] == [
        ("test 0.30-0.70 m", 1.0),
        ("test 0.70-1.30 m", 0.0),
    ]
    mod.main([str(res), "--n-boot", "50", "--by-depth", "0.3", "0.7", "1.3"])
    assert "| tinybox | test 0.70-1.30 m | m | 1 |" in capsys.readouterr().out
    with pytest.raises(SystemExit):  # edges must increase
        mod.main([str(res), "--by-depth", "0.7", "0.3"])
    del rows[0]["depth_m"]  # a file written before depths were recorded: a clear error
    res.write_text(json.dumps({"data": [str(root / "test")], "per_pair": rows}))
    with pytest.raises(SystemExit):
        mod.main([str(res), "--by-depth", "0.3", "0.7"])


def test_depth_bin_labels_and_rejects_bad_edges_and_missing_depths():
    from estimator.evaluation.results import depth_bin

    assert depth_bin("test", 0.69, [0.3, 0.7, 1.0]) == "test 0.30-0.70 m"
    assert depth_bin("test", 0.7, [0.3, 0.7, 1.0]) == "test 0.70-1.00 m"  # [lo, hi)
    assert depth_bin("test", 1.0, [0.3, 0.7, 1.0]) is None
    with pytest.raises(ValueError, match="edges"):
        depth_bin("test", 0.5, [0.3])
    with pytest.raises(ValueError, match="depth_m"):
        depth_bin("test", float("nan"), [0.3, 0.7])
