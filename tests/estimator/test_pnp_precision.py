"""scripts/pnp_precision.py: PnP success against keypoint noise, and the PVNet's own keypoints."""

from __future__ import annotations

import json

import pytest

from estimator.model import EstimatorConfig, TwoViewEstimator
from tests.estimator.tiny_bop import make_tiny_bop, tiny_object
from tests.scripts import load_script


def _script():
    return load_script("pnp_precision")


def test_exact_keypoints_always_succeed_and_noise_costs(tmp_path, capsys, one_thread):
    root = make_tiny_bop(tmp_path / "tiny", n_train=0, n_test=1, n_views=4)
    pv = TwoViewEstimator(EstimatorConfig.preset("tiny", objective="pvnet"), tiny_object())
    pv_path = tmp_path / "pvnet.pt"
    pv.save(pv_path)
    out = tmp_path / "out"
    mod = _script()
    mod.main(["--pvnet", str(pv_path), "--data", str(root / "test"), "--sigmas", "0", "50",
              "--n-boot", "50", "--out", str(out)])  # fmt: skip
    res = json.loads((out / "pnp_precision.json").read_text())
    assert res["curve"]["0.0"]["value"] == 1.0  # the true keypoints: PnP is exact
    assert res["curve"]["50.0"]["value"] < 1.0  # 50 crop px of noise: not every view survives
    assert res["curve"]["0.0"]["n"] == len(res["groups"]) == 3  # one per adjacent pair
    assert "| 0 | 0.00 | 100.0" in capsys.readouterr().out
    assert (out / "pnp_precision.md").is_file()
    TwoViewEstimator(EstimatorConfig.preset("tiny"), tiny_object()).save(tmp_path / "est.pt")
    with pytest.raises(SystemExit):  # an estimator of the two-view objective is refused
        mod.main(["--pvnet", str(tmp_path / "est.pt"), "--data", str(root / "test")])
    with pytest.raises(SystemExit):
        mod.main(["--pvnet", str(pv_path), "--data", str(root / "test"), "--sigmas", "-1"])
    with pytest.raises(SystemExit):
        mod.main(["--pvnet", str(pv_path), "--data", str(tmp_path / "missing")])
