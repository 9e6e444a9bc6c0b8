"""estimator.calibration and scripts/calibrate_confidence.py (issue 18)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from estimator.calibration import (
    Calibration,
    ece_interval,
    expected_calibration_error,
    fit_calibration,
    reliability_bins,
)
from tests.scripts import load_script


def _script():
    return load_script("calibrate_confidence")


def _bernoulli(n, seed, power=1.0):
    """Confidences ~ U(0, 1) and successes ~ Bernoulli(conf ** power)."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(0.0, 1.0, n)
    return c, rng.uniform(0.0, 1.0, n) < c**power


def test_ece_of_a_calibrated_set_is_near_zero():
    c, s = _bernoulli(20000, 0)
    assert expected_calibration_error(c, s) < 0.02


def test_ece_of_a_constant_over_confident_set_is_the_gap():
    c = np.full(100, 0.9)
    s = np.arange(100) < 60  # 60 % succeed at confidence 0.9
    assert expected_calibration_error(c, s) == pytest.approx(0.3)
    assert expected_calibration_error(c, s, num_bins=1) == pytest.approx(0.3)


def test_ece_by_hand_on_two_bins():
    c = [0.1, 0.3, 0.8, 0.9]
    s = [False, True, True, True]
    # bin [0, .5): conf 0.2, acc 0.5; bin [.5, 1]: conf 0.85, acc 1.0
    assert expected_calibration_error(c, s, 2) == pytest.approx(0.5 * 0.3 + 0.5 * 0.15)


def test_bins_hold_zero_one_and_the_edges():
    b = reliability_bins([0.0, 0.1, 0.5, 0.99, 1.0], [False, True, True, False, True], 10)
    assert b.edges.shape == (11,) and b.edges[0] == 0.0 and b.edges[-1] == 1.0
    assert b.count.tolist() == [1, 1, 0, 0, 0, 1, 0, 0, 0, 2]
    assert b.count.sum() == 5
    assert b.accuracy[9] == 0.5 and b.confidence[9] == pytest.approx(0.995)
    assert np.isnan(b.accuracy[2]) and np.isnan(b.confidence[2])  # empty bins
    # a value on an inner edge opens the bin to its right
    assert reliability_bins([b.edges[3]], [True], 10).count[3] == 1


@pytest.mark.parametrize(
    ("confidence", "success", "name"),
    [
        ([], [], "confidence"),
        ([[0.5]], [[True]], "confidence"),
        ([0.5, float("nan")], [True, False], "confidence"),
        ([0.5, 1.2], [True, False], "confidence"),
        ([-0.1, 0.5], [True, False], "confidence"),
        ([0.5, 0.6], [True], "success"),
        ([0.5, 0.6], [2, 0], "success"),
    ],
)
def test_bad_inputs_name_the_argument(confidence, success, name):
    for fn in (expected_calibration_error, reliability_bins, fit_calibration):
        with pytest.raises(ValueError, match=f"^{name}"):
            fn(confidence, success)


def test_bad_options_name_the_argument():
    with pytest.raises(ValueError, match="^num_bins"):
        expected_calibration_error([0.5], [True], num_bins=0)
    with pytest.raises(ValueError, match="^kind"):
        fit_calibration([0.5], [True], kind="beta")
    with pytest.raises(ValueError, match="^groups"):
        ece_interval([0.5, 0.6], [True, False], groups=["a"])
    cal = fit_calibration([0.2, 0.8], [False, True])
    with pytest.raises(ValueError, match="^confidence"):
        cal.apply(np.array([0.5, 1.5]))


@pytest.mark.parametrize("kind", ["isotonic", "platt"])
def test_fitted_map_is_monotone_and_reduces_ece_on_fresh_pairs(kind):
    c, s = _bernoulli(4000, 1, power=3.0)  # over-confident: P(success) = conf ** 3
    cal = fit_calibration(c, s, kind)
    grid = np.linspace(0.0, 1.0, 1001)
    out = cal.apply(grid)
    assert np.all(np.diff(out) >= 0) and out.min() >= 0.0 and out.max() <= 1.0
    c2, s2 = _bernoulli(4000, 2, power=3.0)
    raw, calibrated = (
        expected_calibration_error(c2, s2),
        expected_calibration_error(cal.apply(c2), s2),
    )
    assert raw > 0.15 and calibrated < 0.05, (raw, calibrated)
    assert abs(cal.apply(c2).mean() - s2.mean()) < 0.03


def test_isotonic_is_the_pav_fit_with_ties_pooled():
    c = [0.1, 0.2, 0.2, 0.3, 0.4, 0.9]
    s = [True, False, False, True, False, True]
    cal = fit_calibration(c, s)
    # 0.1: 1 > the 0.2s' 0 -> pooled to 1/3 over 0.1-0.2; 0.3, 0.4 -> 0.5; 0.9 -> 1
    assert cal.x == pytest.approx((0.1, 0.2, 0.3, 0.4, 0.9))
    assert cal.y == pytest.approx((1 / 3, 1 / 3, 0.5, 0.5, 1.0))
    assert cal.apply(np.array([0.0, 0.25, 1.0])) == pytest.approx([1 / 3, 5 / 12, 1.0])
    assert cal.n == 6


@pytest.mark.parametrize("kind", ["isotonic", "platt"])
@pytest.mark.parametrize(
    ("confidence", "success"),
    [
        (np.linspace(0, 1, 50), np.ones(50, bool)),
        (np.linspace(0, 1, 50), np.zeros(50, bool)),
        ([0.7], [True]),
        (np.full(10, 0.3), np.arange(10) < 4),
    ],
)
def test_degenerate_inputs_give_a_finite_constant_map(kind, confidence, success):
    cal = fit_calibration(confidence, success, kind)
    out = cal.apply(np.linspace(0.0, 1.0, 21))
    assert np.all(np.isfinite(out)) and np.ptp(out) < 1e-12
    assert 0.0 <= out[0] <= 1.0
    n = len(success)  # the success rate; Platt's targets move it by at most 1 / (n + 2)
    assert abs(out[0] - np.mean(success)) <= (1.0 / (n + 2) if kind == "platt" else 0.0) + 1e-12


def test_platt_on_anti_correlated_confidence_is_constant():
    c = np.linspace(0, 1, 100)
    cal = fit_calibration(c, c < 0.3, "platt")
    assert cal.slope == 0.0
    assert np.ptp(cal.apply(c)) == 0.0


@pytest.mark.parametrize("kind", ["isotonic", "platt"])
def test_to_dict_from_dict_round_trip(kind):
    c, s = _bernoulli(300, 3, power=2.0)
    cal = fit_calibration(c, s, kind)
    d = json.loads(json.dumps(cal.to_dict()))
    back = Calibration.from_dict(d)
    assert back == cal
    np.testing.assert_array_equal(back.apply(c), cal.apply(c))


@pytest.mark.parametrize(
    ("change", "name"),
    [
        ({"kind": "beta"}, "kind"),
        ({"x": [0.5, 0.2]}, "x"),
        ({"y": [0.9, 0.1]}, "y"),
        ({"y": [0.1, 1.5]}, "y"),
        ({"x": "0.2"}, "x"),
        ({"extra": 1}, "d"),
        ({"n": -1}, "n"),
    ],
)
def test_from_dict_validates(change, name):
    d = {**Calibration("isotonic", (0.2, 0.5), (0.1, 0.9), n=5).to_dict(), **change}
    with pytest.raises(ValueError, match=f"^{name}"):
        Calibration.from_dict(d)
    with pytest.raises(ValueError, match="^kind"):
        Calibration.from_dict({"x": [0.1]})
    with pytest.raises(ValueError, match="^slope"):
        Calibration.from_dict({"kind": "platt", "slope": -1.0})


def test_ece_interval_covers_the_value_and_resamples_groups():
    c, s = _bernoulli(2000, 4, power=2.0)
    groups = np.arange(2000) // 50  # 40 scenes
    iv = ece_interval(c, s, groups, n_boot=500)
    assert iv.value == pytest.approx(expected_calibration_error(c, s))
    assert iv.low <= iv.value <= iv.high and iv.high - iv.low < 0.1
    assert (iv.n, iv.groups) == (2000, 40)
    assert ece_interval(c, s, groups, n_boot=500) == iv  # seeded
    one = ece_interval(c, s, np.zeros(2000), n_boot=50)  # one group: every resample the same
    assert one.low == pytest.approx(one.value) and one.high == pytest.approx(one.value)


def _results(path, n_scenes, seed, power, methods=("ours", "ours_coarse")):
    rng = np.random.default_rng(seed)
    rows = []
    for scene in range(n_scenes):
        for im in range(20):
            c = float(rng.uniform())
            found = bool(rng.uniform() > 0.05)
            for m in methods:
                rows.append({
                    "dataset": "mug", "split": "test", "method": m, "obj_id": 8,
                    "scene_id": scene, "im_id": im, "im_id_query": im + 1,
                    "success": found and bool(rng.uniform() < c**power), "found": found,
                    "confidence": c if found else 0.0, "group": str(scene),
                    "visib_fract": 1.0,
                })  # fmt: skip
    path.write_text(json.dumps({"per_pair": rows}))
    return path


def test_script_end_to_end(tmp_path, capsys):
    mod = _script()
    val = _results(tmp_path / "val.json", 10, 0, 3.0)
    test = _results(tmp_path / "test.json", 10, 1, 3.0)
    out = tmp_path / "cal"
    argv = ["--val", str(val), "--test", str(test), "--method", "ours", "--out", str(out),
            "--n-boot", "100"]  # fmt: skip
    mod.main(argv)
    printed = capsys.readouterr().out
    assert "| test | 200 |" in printed and "ECE raw (%)" in printed
    rec = json.loads((out / "calibration.json").read_text())
    cal = Calibration.from_dict(rec["calibration"])
    assert cal.kind == "isotonic" and cal.n == 200
    assert rec["ece"]["test"]["pairs"] == 200 and rec["ece"]["test"]["raw"]["groups"] == 10
    assert rec["ece"]["test"]["calibrated"]["value"] < rec["ece"]["test"]["raw"]["value"]
    assert rec["val_files"] == [str(val)] and rec["test_files"] == [str(test)]
    assert rec["command"].startswith("python scripts/calibrate_confidence.py --val")
    assert len(rec["reliability_test"]["raw"]["count"]) == 10
    assert (out / "reliability.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "calibration.md").read_text() == printed
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left
    assert math.isfinite(rec["ece"]["val"]["calibrated"]["value"])


def test_script_platt_and_several_test_files(tmp_path):
    mod = _script()
    val = _results(tmp_path / "val.json", 5, 0, 2.0)
    t1 = _results(tmp_path / "t1.json", 5, 1, 2.0)
    t2 = _results(tmp_path / "t2.json", 5, 2, 2.0)
    out = tmp_path / "cal"
    mod.main(["--val", str(val), "--test", str(t1), str(t2), "--kind", "platt",
              "--out", str(out), "--n-boot", "50"])  # fmt: skip
    rec = json.loads((out / "calibration.json").read_text())
    assert rec["calibration"]["kind"] == "platt" and rec["ece"]["test"]["pairs"] == 200


def test_script_bad_arguments(tmp_path, capsys):
    mod = _script()
    val = _results(tmp_path / "val.json", 2, 0, 1.0, methods=("monocular", "ours_coarse"))
    with pytest.raises(SystemExit):
        mod.main(["--val", str(val), "--test", str(val), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert "--val" in err and "'ours'" in err and "['monocular', 'ours_coarse']" in err
    with pytest.raises(SystemExit):
        mod.main(["--val", str(val), "--test", str(tmp_path / "missing.json"),
                  "--method", "monocular", "--out", str(tmp_path / "o")])  # fmt: skip
    assert "--test: expected a results.json" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(SystemExit):
        mod.main(["--val", str(val), "--test", str(tmp_path / "bad.json"),
                  "--method", "monocular", "--out", str(tmp_path / "o")])  # fmt: skip
    assert "--test: " in (err := capsys.readouterr().err) and "is not JSON" in err


def test_script_reads_an_evaluation_folder_as_its_results_json(tmp_path):
    """--val/--test take an evaluate_estimator.py --out folder, as compare_evaluations does."""
    mod = _script()
    folder = tmp_path / "eval"
    folder.mkdir()
    _results(folder / "results.json", 2, 0, 1.0)
    from_folder = mod.load_scores([str(folder)], "ours", "--val")
    from_file = mod.load_scores([str(folder / "results.json")], "ours", "--val")
    assert len(from_folder.success) == len(from_file.success) == 40
    assert np.array_equal(from_folder.confidence, from_file.confidence)


def test_script_stores_the_map_in_an_estimator_which_reports_it(tmp_path):
    """--apply-to/--save-as: the saved model's Estimate.confidence is the map of the raw one;
    the map survives save/load; an already calibrated model is refused."""
    import torch
    import trimesh

    from estimator.model import EstimatorConfig, TwoViewEstimator
    from estimator.objects import ObjectModel

    mod = _script()
    val = _results(tmp_path / "val.json", 5, 0, 3.0, methods=("a", "b"))
    torch.manual_seed(0)
    box = ObjectModel.from_mesh(trimesh.creation.box(extents=(0.08, 0.06, 0.04)), name="box")
    raw = TwoViewEstimator(EstimatorConfig.preset("tiny", min_mask_pixels=0), box)
    raw.save(tmp_path / "raw.pt")
    argv = ["--val", str(val), "--test", str(val), "--method", "a", "b", "--out",
            str(tmp_path / "cal"), "--n-boot", "20", "--apply-to", str(tmp_path / "raw.pt"),
            "--save-as", str(tmp_path / "calibrated.pt")]  # fmt: skip
    mod.main(argv)
    rec = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert rec["ece"]["val"]["pairs"] == 2 * 100  # both methods' pairs pooled
    model = TwoViewEstimator.load(tmp_path / "calibrated.pt")
    cal = Calibration.from_dict(rec["calibration"])
    assert model.confidence_calibration == cal
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    K = np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])
    T = np.eye(4)
    T[0, 3] = 0.1
    center = np.array([0.0, 0.0, 0.6])
    e_raw = raw.eval().predict(img, img, K, T, center)
    e_cal = model.predict(img, img, K, T, center)
    np.testing.assert_allclose(e_cal.T_ref_obj, e_raw.T_ref_obj)
    assert e_cal.confidence == pytest.approx(float(cal.apply([e_raw.confidence])[0]))
    with pytest.raises(SystemExit):
        mod.main([*argv[:-4], "--apply-to", str(tmp_path / "calibrated.pt"), "--save-as",
                  str(tmp_path / "x.pt")])  # fmt: skip
    with pytest.raises(ValueError, match="calibration"):
        raw.set_confidence_calibration({"kind": "platt"})
