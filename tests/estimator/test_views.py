"""Accuracy against the number of fused views: the view sets, the records, the script."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator.evaluation.views import accuracy_by_views, evaluate_view_sets, view_sets
from estimator.model import EstimatorConfig, TwoViewEstimator
from tests.estimator.tiny_bop import OBJ_ID, make_tiny_bop, tiny_object
from tests.scripts import load_script

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return make_tiny_bop(tmp_path_factory.mktemp("views"), n_train=0, n_test=2, n_views=5)


@pytest.fixture(scope="module")
def models(root, tmp_path_factory):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    obj = tiny_object()
    out = tmp_path_factory.mktemp("views_models")
    paths = {}
    for name, fusion in (("nview", "mean_var"), ("two", "concat")):
        cfg = EstimatorConfig.preset("tiny", query_fusion=fusion, min_mask_pixels=0)
        TwoViewEstimator(cfg, obj).save(out / f"{name}.pt")
        paths[name] = out / f"{name}.pt"
    return paths


def test_view_sets_share_the_reference_and_the_first_queries(root):
    sets = view_sets(root / "test", OBJ_ID, max_queries=3)
    assert len(sets) == 2 * (5 - 3)  # per scene: references at positions 0 and 1
    for vs in sets:
        assert len(vs.queries) == 3
        ids = [q.im_id for q in vs.queries]
        assert ids == sorted(ids) and vs.ref.im_id < ids[0]
        assert all(q.scene_dir == vs.ref.scene_dir for q in vs.queries)
        for T in vs.T_query_refs:
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    with pytest.raises(ValueError, match="max_queries"):
        view_sets(root / "test", OBJ_ID, 0)


def test_records_per_k_and_a_two_view_model_at_k1_only(root, models):
    from estimator.loading import load_estimator

    m = {n: load_estimator(p, models_dir=root / "models") for n, p in models.items()}
    recs = evaluate_view_sets(m, root / "test", ks=(1, 2, 3))
    methods = sorted({r["method"] for r in recs})
    assert methods == ["nview_k1", "nview_k2", "nview_k3", "two_k1"]
    n_sets = len(view_sets(root / "test", OBJ_ID, 3))
    assert all(sum(r["method"] == x for r in recs) == n_sets for x in methods)
    for r in recs:
        assert r["success"] == (r["found"] and r["add"] < 0.1 * tiny_object().diameter)
        assert 0.0 <= r["confidence"] <= 1.0 and r["group"] == str(r["scene_id"])
    table = accuracy_by_views(recs, [("nview_k3", "nview_k2")], n_boot=50)
    assert "nview_k3 - nview_k2" in table and "two_k1" in table


def test_script_writes_results_a_table_and_a_figure(root, models, tmp_path):
    evaluate_views = load_script("evaluate_views")

    out = tmp_path / "out"
    argv = [
        "--model", f"nview={models['nview']}", "--model", f"two={models['two']}",
        "--data", str(root / "test"), "--ks", "1", "2", "--compare", "nview_k2:nview_k1",
        "--out", str(out), "--no-progress-bar",
    ]  # fmt: skip
    assert evaluate_views.main(argv) == 0
    res = json.loads((out / "results.json").read_text())
    assert {r["method"] for r in res["per_pair"]} == {"nview_k1", "nview_k2", "two_k1"}
    assert (out / "accuracy_vs_views.png").stat().st_size > 0
    assert "nview_k2 - nview_k1" in (out / "tables.md").read_text()
    with pytest.raises(SystemExit):
        evaluate_views.main([*argv[:-3], "--compare", "nview_k9:nview_k1", "--out", str(out)])
