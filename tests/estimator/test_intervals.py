import numpy as np
import pytest

from estimator.evaluation.intervals import bootstrap_mean, paired_difference


def test_bootstrap_resamples_whole_groups():
    # two scenes: one all successes, one all failures -> resampled means are 0, 0.5 or 1
    iv = bootstrap_mean([1, 1, 1, 0, 0, 0], groups=[0, 0, 0, 1, 1, 1], n_boot=500, seed=1)
    assert iv.value == 0.5 and iv.groups == 2 and iv.n == 6
    assert iv.low == 0.0 and iv.high == 1.0
    # the same values as independent pairs give a narrower interval
    ind = bootstrap_mean([1, 1, 1, 0, 0, 0], n_boot=500, seed=1)
    assert ind.high - ind.low < 1.0


def test_interval_covers_the_true_mean_about_95_percent():
    rng = np.random.default_rng(0)
    hits = 0
    for s in range(200):
        x = rng.random(60) < 0.3
        iv = bootstrap_mean(x.astype(float), n_boot=400, seed=s)
        hits += iv.low <= 0.3 <= iv.high
    assert 0.88 <= hits / 200 <= 0.99


def test_paired_difference():
    a = np.array([1, 1, 0, 1, 1, 0, 1, 1.0])
    b = np.array([0, 1, 0, 0, 1, 0, 0, 1.0])
    iv = paired_difference(a, b, groups=[0, 0, 1, 1, 2, 2, 3, 3], n_boot=500)
    assert iv.value == pytest.approx(0.375)
    assert iv.low >= 0.0  # A is never worse in any scene
    assert iv.format() == f"37.5 [{100 * iv.low:.1f}, {100 * iv.high:.1f}]"
    with pytest.raises(ValueError, match="b: expected the shape"):
        paired_difference(a, b[:3])
    with pytest.raises(ValueError, match="groups"):
        bootstrap_mean(a, groups=[0, 1])


def test_compare_matches_pairs_across_evaluations():
    from estimator.evaluation.compare import compare

    def rec(method, scene, im, success, split="test"):
        return dict(dataset="d", split=split, obj_id=1, scene_id=scene, im_id=im,
                    im_id_query=im + 1, method=method, success=success)  # fmt: skip

    a = [rec("ours", s, i, True) for s in range(3) for i in range(2)]
    b = [rec("ours", s, i, s == 0) for s in range(3) for i in range(2)] + [rec("ours", 9, 0, True)]
    rows = compare(a, b, n_boot=300)
    assert [r.split for r in rows] == ["d/test", "all"]
    assert rows[-1].pairs == 6  # scene 9 is only in B
    assert rows[-1].a.value == 1.0 and rows[-1].b.value == pytest.approx(1 / 3)
    assert rows[-1].diff.value == pytest.approx(2 / 3) and rows[-1].diff.groups == 3
    with pytest.raises(ValueError, match="no pairs shared"):
        compare(a, b, method_b="other")


def test_load_per_pair_reads_a_file_or_its_folder_and_names_bad_paths(tmp_path):
    import json

    from estimator.evaluation.compare import load_per_pair

    records = [{"method": "ours", "split": "test", "success": True}]
    (tmp_path / "results.json").write_text(json.dumps({"per_pair": records, "tables": {}}))
    assert load_per_pair(tmp_path / "results.json") == records
    assert load_per_pair(tmp_path) == records  # the evaluation's --out folder
    with pytest.raises(FileNotFoundError, match="path: expected a results.json"):
        load_per_pair(tmp_path / "missing")
    (tmp_path / "other.json").write_text(json.dumps({"tables": {}}))
    with pytest.raises(ValueError, match="no 'per_pair' list"):
        load_per_pair(tmp_path / "other.json")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="is not JSON"):
        load_per_pair(tmp_path / "broken.json")


def test_mean_over_strata_weighs_each_object_once():
    from estimator.evaluation.intervals import mean_over_strata

    rng = np.random.default_rng(0)
    # object x: 10 scenes x 9 pairs at 90 %; object y: 40 scenes x 9 pairs at 30 %
    vx = (rng.random(90) < 0.9).astype(float)
    vy = (rng.random(360) < 0.3).astype(float)
    values = np.concatenate([vx, vy])
    groups = [f"x{i // 9}" for i in range(90)] + [f"y{i // 9}" for i in range(360)]
    strata = ["x"] * 90 + ["y"] * 360
    iv = mean_over_strata(values, groups, strata)
    assert iv.value == pytest.approx(0.5 * (vx.mean() + vy.mean()))
    assert iv.value > values.mean() + 0.1  # not the pooled mean, which y dominates
    assert iv.low < iv.value < iv.high and iv.groups == 50
    one = mean_over_strata(vx, groups[:90], strata[:90])  # one stratum: the grouped bootstrap
    base = bootstrap_mean(vx, groups[:90])
    assert one.value == base.value
    assert one.high - one.low == pytest.approx(base.high - base.low, abs=0.03)
    with pytest.raises(ValueError, match="strata"):
        mean_over_strata(values, groups, strata[:-1])


def test_strata_sharing_their_groups_are_resampled_together():
    """Objects scored on the same frames: one draw of the shared groups for all of them, so
    two objects with identical results give the interval of one (independent draws would
    average two draws and narrow it)."""
    from estimator.evaluation.intervals import bootstrap_mean, mean_over_strata

    rng = np.random.default_rng(0)
    v = rng.integers(0, 2, 40).astype(float)
    g = [i // 4 for i in range(40)]
    one = bootstrap_mean(v, g, n_boot=500, seed=3)
    both = mean_over_strata(np.r_[v, v], g + g, ["x"] * 40 + ["y"] * 40, n_boot=500, seed=3)
    assert both.value == one.value and both.groups == 10
    assert abs(both.low - one.low) < 1e-12 and abs(both.high - one.high) < 1e-12
    apart = mean_over_strata(
        np.r_[v, v], g + [x + 100 for x in g], ["x"] * 40 + ["y"] * 40, n_boot=500, seed=3
    )
    assert apart.high - apart.low < one.high - one.low  # own scenes: independent draws


def test_image_components_join_pairs_that_share_an_image():
    from estimator.evaluation.splits import image_components

    comp = image_components([{"ref": 3, "query": 36}, {"ref": 36, "query": 8},
                             {"ref": 50, "query": 51}])  # fmt: skip
    assert comp[3] == comp[36] == comp[8] == 3 and comp[50] == comp[51] == 50
