"""An exported estimator keeps its run-time settings; every entry point runs with them unless
told otherwise (checkpoint.save / load, load_estimator, EvalConfig, scripts/ship.py)."""

from __future__ import annotations

import json

import pytest
import torch

from estimator.evaluation import EvalConfig, run_evaluation
from estimator.loading import load_estimator
from estimator.model import EstimatorConfig, TwoViewEstimator
from tests.estimator.tiny_bop import make_tiny_bop, tiny_object
from tests.scripts import load_script

REAL_FRAMES = {
    "localisation": "two-view-components",
    "localisation_scale": (1.0, 2.0, 3.0),
    "depth_hypotheses": (0.7, 1.0, 1.4),
}


def _settings(model) -> dict:
    return {k: v for k, v in model.run_settings().items() if k != "precision"}


@pytest.fixture
def stored(tmp_path):
    """A tiny model saved with the real-frame settings, and one saved with the defaults."""
    model = TwoViewEstimator(EstimatorConfig.preset("tiny"), tiny_object()).eval()
    plain = tmp_path / "plain.pt"
    model.save(plain)
    model.set_run_settings(**REAL_FRAMES)
    path = tmp_path / "real.pt"
    model.save(path)
    return path, plain


def test_the_file_keeps_the_settings_and_the_loaded_model_runs_with_them(stored):
    path, plain = stored
    assert _settings(TwoViewEstimator.load(path)) == REAL_FRAMES
    assert _settings(TwoViewEstimator.load(plain)) == {
        "localisation": "reference",
        "localisation_scale": 1.0,
        "depth_hypotheses": (1.0,),
    }
    # load_estimator: a setting given replaces the file's, the others stay
    est = load_estimator(path, depth_hypotheses=(1.0,))
    assert _settings(est) == {**REAL_FRAMES, "depth_hypotheses": (1.0,)}
    with pytest.raises(ValueError, match="several scales"):
        load_estimator(path, localisation="reference")  # the file's scales need components


def test_a_file_without_settings_or_with_bad_ones(stored, tmp_path):
    path, _ = stored
    payload = torch.load(path, weights_only=True)
    old = dict(payload)
    del old["run_settings"]  # written before the settings were stored
    torch.save(old, tmp_path / "old.pt")
    assert TwoViewEstimator.load(tmp_path / "old.pt").localisation == "reference"
    for bad, match in (
        ({"localisation": "nowhere"}, "run_settings .* localisation: expected one of"),
        ({"colour": 1}, "bad run_settings .* expected a mapping of"),
        ({"localisation_scale": [1.0, 2.0], "localisation": "two-view"}, "several scales"),
    ):
        torch.save({**payload, "run_settings": bad}, tmp_path / "bad.pt")
        with pytest.raises(ValueError, match=match):
            TwoViewEstimator.load(tmp_path / "bad.pt")


def test_the_evaluation_runs_each_model_with_its_own_and_records_them(stored, tmp_path):
    path, _ = stored
    root = make_tiny_bop(tmp_path / "bop", n_train=0, n_test=1, n_views=2)
    cfg = EvalConfig(methods=("ours",), max_pairs=1, num_hard_cases=0, progress=False)
    run_evaluation([path], [root / "test"], tmp_path / "own", cfg, log=lambda s: None)
    summary = json.loads((tmp_path / "own" / "results.json").read_text())
    ran = summary["checkpoints"][0]["run_settings"]
    assert ran == {k: list(v) if isinstance(v, tuple) else v for k, v in REAL_FRAMES.items()}
    assert summary["eval_config"]["localisation"] is None  # nothing replaced
    cfg = EvalConfig(methods=("ours",), max_pairs=1, num_hard_cases=0, progress=False,
                     localisation="components", localisation_scale=2)  # fmt: skip
    run_evaluation([path], [root / "test"], tmp_path / "given", cfg, log=lambda s: None)
    summary = json.loads((tmp_path / "given" / "results.json").read_text())
    ran = summary["checkpoints"][0]["run_settings"]
    assert (ran["localisation"], ran["localisation_scale"]) == ("components", 2.0)
    assert ran["depth_hypotheses"] == [0.7, 1.0, 1.4]  # not given: the file's


def test_ship_stores_the_settings_given_and_copies_the_bytes_otherwise(stored, tmp_path):
    _, plain = stored
    ship = load_script("ship")
    dest = tmp_path / "shipped" / "copy.pt"
    ship.main([str(plain), str(dest), "--command", "train"])
    assert dest.read_bytes() == plain.read_bytes()
    entry = json.loads((dest.parent / "manifest.json").read_text())["copy.pt"]
    assert "run_settings" not in entry
    real = tmp_path / "shipped" / "real.pt"
    ship.main([str(plain), str(real), "--command", "train", "--localisation",
               "two-view-components", "--localisation-scale", "1", "2", "3",
               "--depth-hypotheses", "0.7", "1.0", "1.4"])  # fmt: skip
    model = TwoViewEstimator.load(real)  # checked against the manifest's hash
    assert _settings(model) == REAL_FRAMES
    a, b = model.state_dict(), TwoViewEstimator.load(plain).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)  # the weights unchanged
    entry = json.loads((real.parent / "manifest.json").read_text())["real.pt"]
    assert entry["run_settings"]["localisation_scale"] == [1.0, 2.0, 3.0]
    with pytest.raises(SystemExit):
        ship.main([str(plain), str(tmp_path / "x.pt"), "--command", "c",
                   "--localisation", "reference", "--localisation-scale", "1", "2"])  # fmt: skip
