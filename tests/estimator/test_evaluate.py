import json
import warnings

import numpy as np
import pytest

from estimator import bop
from estimator.evaluation import (
    METHODS,
    EvalConfig,
    PairResult,
    accuracy_table,
    coarse_fine_table,
    evaluate_split,
    keypoint_table,
    run_evaluation,
)
from estimator.model import EstimatorConfig, TwoViewEstimator
from tests.estimator.tiny_bop import OBJ_ID, make_tiny_bop, tiny_object


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = make_tiny_bop(tmp_path_factory.mktemp("evalbop"), n_train=0, n_test=1, n_views=3)
    est = TwoViewEstimator(EstimatorConfig.preset("tiny"), tiny_object()).eval()
    ckpt = root / "est.pt"
    est.save(ckpt)
    return root, ckpt


def test_untrained_model_produces_every_table_and_file(setup, tmp_path):
    root, ckpt = setup
    cfg = EvalConfig(max_pairs=1, num_hypotheses=16, num_hard_cases=2, progress=False)
    rep = run_evaluation(
        [ckpt], [root / "test", root / "occluded"], tmp_path, cfg, log=lambda s: None
    )
    assert len(rep.results) == 2 * 1 * len(METHODS)
    t1 = rep.tables["table1_occluded"]
    assert t1.columns == ["object", *METHODS]
    assert t1.rows[-1][0] == "average" and len(t1.rows) == 2
    assert rep.tables["table2_test"].columns[0] == "object"
    assert [r[0] for r in rep.tables["table3_test"].rows] == ["ours_coarse", "ours", "ours_svd"]
    for name in (
        "tables.md",
        "results.json",
        "fig4_accuracy_vs_occlusion.png",
        "accuracy_vs_baseline.png",
        "fig5_hard_cases.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    import json

    summary = json.loads((tmp_path / "results.json").read_text())
    assert len(summary["checkpoints"][0]["sha256"]) == 64
    assert len(summary["per_pair"]) == len(rep.results)
    assert set(summary["seeds"]["render"]) == {str(root / "test"), str(root / "occluded")}
    dataset = bop.bop_dataset_name(root)
    for method in METHODS:
        name = bop.results_filename(method.replace("_", ""), dataset, "test")
        rows = bop.read_results_csv(tmp_path / "bop" / name)
        found = [r for r in rep.results if r.method == method and r.split == "test" and r.found]
        assert len(rows) == len(found)
        for row, r in zip(rows, found, strict=True):
            assert (row.scene_id, row.im_id, row.obj_id) == (r.scene_id, r.im_id, OBJ_ID)
            np.testing.assert_allclose(row.t, np.asarray(r.T_ref_obj)[:3, 3], atol=1e-6)
    assert all(np.isfinite(np.asarray(r.T_ref_obj)).all() for r in rep.results)


def _result(method, obj_id, success, add=0.01, kerr=0.02):
    return PairResult(
        "d",
        "s",
        method,
        obj_id,
        f"o{obj_id}",
        0,
        0,
        1,
        add,
        success,
        kerr,
        0.5,
        0.1,
        0.01,
        True,
        0.5,
        np.eye(4).tolist(),
    )


def test_tables_hand_computed():
    rs = [
        _result("ours", 1, True),
        _result("ours", 1, False),
        _result("monocular", 1, False),
        _result("monocular", 1, False),
        _result("ours", 2, True),
        _result("monocular", 2, True),
    ]
    t = accuracy_table(rs)
    assert t.columns == ["object", "monocular", "ours"]
    assert t.rows[0][1:] == [0.0, 50.0] and t.rows[1][1:] == [100.0, 100.0]
    assert t.rows[2][1:] == [50.0, 75.0]  # average over objects
    t2 = keypoint_table(rs)
    assert t2.rows[0][1:] == [pytest.approx(2.0), 2]
    rs3 = [
        _result("ours_coarse", 1, False, add=0.04),
        _result("ours_coarse", 1, True, add=0.02),
        _result("ours", 1, True, add=0.01),
    ]
    t3 = coarse_fine_table(rs3)
    assert t3.rows[0][:4] == ["ours_coarse", pytest.approx(3.0), pytest.approx(3.0), 50.0]


def test_checkpoint_for_another_object_is_a_clear_error(setup, tmp_path):
    root, _ = setup
    obj = tiny_object()
    other = type(
        "Obj",
        (),
        dict(
            name="other",
            obj_id=OBJ_ID + 1,
            keypoints=obj.keypoints,
            points=obj.points,
            diameter=obj.diameter,
            symmetries=obj.symmetries,
            is_symmetric=False,
        ),
    )()
    est = TwoViewEstimator(EstimatorConfig.preset("tiny"), other)
    with pytest.raises(ValueError, match=rf"obj_id {OBJ_ID + 1}.*annotates obj_ids \[{OBJ_ID}\]"):
        evaluate_split(est, root / "test", EvalConfig(progress=False))
    est.save(tmp_path / "other.pt")
    with pytest.raises(ValueError, match="no checkpoint for the objects"):
        run_evaluation(
            [tmp_path / "other.pt"], [root / "test"], tmp_path, EvalConfig(progress=False)
        )


def test_corrupt_image_names_the_file_or_is_skipped_and_counted(setup, tmp_path):
    root, _ = setup
    import shutil

    split = tmp_path / "bad"
    shutil.copytree(root / "test", split / "test")
    shutil.copytree(root / "models", split / "models")
    bad = split / "test" / "000000" / "rgb" / "000000.png"
    bad.write_bytes(b"not a png")
    est = TwoViewEstimator(EstimatorConfig.preset("tiny"), tiny_object()).eval()
    cfg = EvalConfig(methods=("ours",), progress=False)
    with pytest.raises(ValueError, match="000000.png"):
        evaluate_split(est, split / "test", cfg)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res, ds, _ = evaluate_split(
            est, split / "test", EvalConfig(methods=("ours",), skip_bad=True, progress=False)
        )
    assert ds.num_skipped >= 1
    assert any("skipped" in str(x.message) for x in w)
    assert len(res) == 1  # pair (0, 1) is skipped, pair (1, 2) evaluated once


def test_baselines_run_on_a_separate_pvnet(setup, tmp_path):
    """``pvnet_checkpoints``: the baselines use that network (and say so), ours its own."""
    import json

    root, ckpt = setup
    pv = TwoViewEstimator(EstimatorConfig.preset("tiny", objective="pvnet"), tiny_object())
    pv_path = tmp_path / "pvnet.pt"
    pv.save(pv_path)
    cfg = EvalConfig(
        methods=("monocular", "late_fusion_soft_ransac", "ours"), max_pairs=1,
        num_hypotheses=16, num_hard_cases=0, progress=False,
    )  # fmt: skip
    rep = run_evaluation(
        [ckpt], [root / "test"], tmp_path / "out", cfg, log=lambda s: None,
        pvnet_checkpoints=[pv_path],
    )  # fmt: skip
    assert sorted({r.method for r in rep.results}) == sorted(cfg.methods)
    from estimator.evaluation.methods import make_methods

    est = TwoViewEstimator.load(ckpt)
    methods = make_methods(est, cfg, pv)
    assert methods["monocular"].estimator is pv
    assert methods["late_fusion_soft_ransac"].estimator is pv
    assert make_methods(est, cfg)["monocular"].estimator is est
    with pytest.raises(ValueError, match="pvnet"):
        make_methods(est, cfg, est)
    summary = json.loads((tmp_path / "out" / "results.json").read_text())
    assert summary["pvnet_checkpoints"][0]["estimator_config"]["objective"] == "pvnet"
    with pytest.raises(ValueError, match="not a PVNet"):
        run_evaluation([ckpt], [root / "test"], tmp_path / "o2", cfg, log=lambda s: None,
                       pvnet_checkpoints=[ckpt])  # fmt: skip


def test_listed_pairs_of_real_frames_are_scored_where_the_object_moved_with_the_camera(
    setup, tmp_path
):
    """A split whose scene has ``pairs.json`` (real frames) is evaluated on those pairs, not
    adjacent views; a pair whose object moved against the listed camera motion is left out;
    intervals resample the components of the images the pairs share."""
    import shutil

    from estimator import bop
    from estimator.evaluation.splits import index_split
    from estimator.geometry import relative_pose

    root, ckpt = setup
    split = tmp_path / "lmo" / "real_dev"
    shutil.copytree(root / "test", split)
    shutil.copytree(root / "models", tmp_path / "lmo" / "models")
    scene = bop.list_scene_dirs(split)[0]
    metas = bop.read_scene_meta(scene)
    ids = [m.im_id for m in metas]
    good = [(ids[0], ids[1]), (ids[1], ids[2])]
    pairs = [
        {"ref": r, "query": q,
         "T_query_ref": relative_pose(metas[ids.index(q)].T_cam_obj,
                                      metas[ids.index(r)].T_cam_obj).tolist()}
        for r, q in good
    ]  # fmt: skip
    moved = relative_pose(metas[2].T_cam_obj, metas[0].T_cam_obj)
    moved[:3, 3] += 0.05  # the listed motion is 5 cm off the object's own
    pairs.append({"ref": ids[0], "query": ids[2], "T_query_ref": moved.tolist()})
    (scene / "pairs.json").write_text(json.dumps(pairs))
    idx = index_split(split, OBJ_ID)
    assert idx.listed and len(idx) == 2 and idx.num_disagreeing == 1
    assert [(p.ref.im_id, p.query.im_id) for p in idx.index] == good
    cfg = EvalConfig(methods=("ours", "monocular"), progress=False)
    rep = run_evaluation([ckpt], [split], tmp_path / "out", cfg, log=lambda s: None)
    ours = [r for r in rep.results if r.method == "ours"]
    assert [(r.im_id, r.im_id_query) for r in ours] == good
    # the three listed pairs share images: one connected component, one resampling unit
    assert {r.group for r in ours} == {f"{metas[0].scene_id}/{ids[0]}"}


def test_true_centre_gives_ours_the_ground_truth_centre(setup):
    root, _ = setup
    est = TwoViewEstimator(EstimatorConfig.preset("tiny"), tiny_object()).eval()
    seen: list = []

    class Spy:  # ours, recording the centre the evaluation hands it
        def encode_reference(self, view):
            return est.encode_reference(view)

        def estimate(self, ref, query, T_query_ref, *, center=None, rng=None):
            seen.append(None if center is None else np.array(center))
            return est.estimate(ref, query, T_query_ref, center=center)

    for given in (False, True):
        seen.clear()
        cfg = EvalConfig(methods=("ours",), true_centre=given, max_pairs=2, progress=False)
        run = evaluate_split(est, root / "test", cfg, methods={"ours": Spy()})
        assert len(seen) == len(run.indices) == 2
        for i, center, r in zip(run.indices, seen, run.results, strict=True):
            T = np.asarray(run.pairs.pair(i).T_ref_obj)
            truth = T[:3, :3] @ np.asarray(tiny_object().center) + T[:3, 3]
            assert r.depth_m == pytest.approx(truth[2], abs=1e-9)
            if given:
                np.testing.assert_allclose(center, truth, atol=1e-9)
            else:
                assert center is None


def test_true_centre_is_refused_for_the_baselines_and_titles_its_tables(setup, tmp_path):
    with pytest.raises(ValueError, match="true_centre.*monocular"):
        EvalConfig(methods=("ours", "monocular"), true_centre=True)
    root, ckpt = setup
    cfg = EvalConfig(methods=("ours",), true_centre=True, max_pairs=1, progress=False,
                     num_hard_cases=0)  # fmt: skip
    rep = run_evaluation([ckpt], [root / "test"], tmp_path, cfg, log=lambda s: None)
    assert "the true centre given" in rep.tables["table1_test"].title
    summary = json.loads((tmp_path / "results.json").read_text())
    assert summary["eval_config"]["true_centre"] is True


def test_the_script_runs_ours_alone_with_the_true_centre(setup, tmp_path, capsys):
    from estimator.evaluation.config import TRUE_CENTRE_METHODS
    from tests.scripts import load_script

    root, ckpt = setup
    evaluate = load_script("evaluate_estimator")
    with pytest.raises(SystemExit):  # argparse's error, naming methods, before any loading
        evaluate.main(["--checkpoint", str(ckpt), "--data", str(root / "test"), "--out",
                       str(tmp_path), "--true-centre", "--methods", "monocular"])  # fmt: skip
    assert "true_centre" in capsys.readouterr().err
    evaluate.main(["--checkpoint", str(ckpt), "--data", str(root / "test"), "--out",
                   str(tmp_path), "--true-centre", "--max-pairs", "1", "--hard-cases", "0",
                   "--no-progress-bar"])  # fmt: skip
    summary = json.loads((tmp_path / "results.json").read_text())
    assert summary["eval_config"]["true_centre"] is True
    assert tuple(summary["eval_config"]["methods"]) == TRUE_CENTRE_METHODS


def test_real_pairs_score_the_centroid_of_the_start_the_estimate_kept(setup, tmp_path, monkeypatch):
    """``evaluate_real_pairs`` estimates once a pair (``estimate_with_start``) and scores the
    centroid of the start that estimate kept (the component chosen), not the first one."""
    import shutil

    from estimator.evaluation import real_dev
    from estimator.geometry import relative_pose
    from estimator.model import inference

    root, _ = setup
    split = tmp_path / "real_dev"
    shutil.copytree(root / "test", split)
    scene = bop.list_scene_dirs(split)[0]
    metas = bop.read_scene_meta(scene)
    pairs = [{"ref": metas[0].im_id, "query": metas[1].im_id,
              "T_query_ref": relative_pose(metas[1].T_cam_obj, metas[0].T_cam_obj).tolist(),
              "baseline_m": 0.1}]  # fmt: skip
    (scene / "pairs.json").write_text(json.dumps(pairs))
    est = TwoViewEstimator(EstimatorConfig.preset("tiny"), tiny_object()).eval()
    obj = tiny_object()
    T = np.asarray(metas[0].T_cam_obj)
    truth = T[:3, :3] @ np.asarray(obj.center) + T[:3, 3]
    calls = []

    def kept_at_truth(model, ref, queries, T_query_refs, center=None):
        calls.append(center)
        start = inference.encode_reference(model, ref.view, truth * 1.05)  # along its ray
        return model.estimate(start, queries[0], T_query_refs[0], center=start.center_ref), start

    monkeypatch.setattr(real_dev, "estimate_with_start", kept_at_truth)
    (res,) = real_dev.evaluate_real_pairs(est, scene, obj)
    assert calls == [None]  # one estimate, in the estimator's own localisation
    assert res.center_px == pytest.approx(0.0, abs=1e-6)  # on the true centre's ray
    assert res.center_depth_err_m == pytest.approx(0.05 * truth[2], abs=1e-9)


def test_a_folder_of_two_objects_gives_one_table_with_both(setup, tmp_path):
    """Two objects annotated in one split folder (LM-O's real frames): one Table I for the
    folder with a row per object, not the first object's table and the others' apart."""
    import shutil

    from estimator.objects import ObjectModel

    root, ckpt = setup
    data = tmp_path / "two"
    shutil.copytree(root / "test", data / "test")
    shutil.copytree(root / "models", data / "models")
    other = OBJ_ID + 1
    shutil.copy(data / "models" / f"obj_{OBJ_ID:06d}.ply", data / "models" / f"obj_{other:06d}.ply")
    info = json.loads((data / "models" / "models_info.json").read_text())
    info[str(other)] = dict(info[str(OBJ_ID)], name="tinybox2")
    (data / "models" / "models_info.json").write_text(json.dumps(info))
    scene = bop.list_scene_dirs(data / "test")[0]
    for name in ("scene_gt.json", "scene_gt_info.json"):  # the same box again, as obj 4
        d = json.loads((scene / name).read_text())
        for im, entries in d.items():
            twin = dict(entries[0], obj_id=other) if name == "scene_gt.json" else entries[0]
            d[im] = [*entries, twin]
        (scene / name).write_text(json.dumps(d))
    for sub in ("mask", "mask_visib"):
        for f in sorted((scene / sub).glob("*_000000.png")):
            shutil.copy(f, f.with_name(f.name.replace("_000000", "_000001")))
    box = tiny_object()
    twin = ObjectModel.from_mesh(box.mesh, name="tinybox2", obj_id=other)
    ckpt2 = tmp_path / "est2.pt"
    TwoViewEstimator(EstimatorConfig.preset("tiny"), twin).eval().save(ckpt2)
    cfg = EvalConfig(methods=("ours",), max_pairs=1, num_hard_cases=0, progress=False)
    rep = run_evaluation([ckpt, ckpt2], [data / "test"], tmp_path / "out", cfg, log=lambda s: None)
    assert [k for k in rep.tables if k.startswith("table1_")] == ["table1_test"]
    objects = [r[0] for r in rep.tables["table1_test"].rows]
    assert len(objects) == 3 and objects[-1] == "average"
    assert {r.obj_id for r in rep.results} == {OBJ_ID, other}
