"""estimator.depth_hypotheses: several initial depths, the most confident estimate kept."""

import numpy as np
import pytest

from estimator import roi
from estimator.depth_hypotheses import check_depth_hypotheses
from estimator.evaluation import EvalConfig
from estimator.evaluation.methods import make_methods
from estimator.loading import load_estimator
from estimator.model import EstimatorConfig, TwoViewEstimator, inference
from estimator.model.records import Localisation
from estimator.types import Estimate, View
from tests.conftest import patch_localise


@pytest.fixture()
def tiny(box):
    return TwoViewEstimator(EstimatorConfig.preset("tiny"), box).eval()


def test_the_factors_are_checked_and_named():
    assert check_depth_hypotheses([0.8, 1, 1.25]) == (0.8, 1.0, 1.25)
    for bad in ([], [0.0], [5.0], [float("nan")], [1.0, 1.0], "0.8"):
        with pytest.raises(ValueError, match="depth_hypotheses"):
            check_depth_hypotheses(bad)
    with pytest.raises(ValueError, match="depth_hypotheses"):
        EvalConfig(depth_hypotheses=(0.8, -1.0))
    assert EvalConfig(depth_hypotheses=[0.8, 1.0]).depth_hypotheses == (0.8, 1.0)


def _scene(tiny, monkeypatch):
    """A reference and a query the tiny model localises: a blob at the image centre."""
    W, H = tiny.image_size
    K = np.array([[W * 0.9, 0, (W - 1) / 2], [0, W * 0.9, (H - 1) / 2], [0, 0, 1.0]])
    v, u = np.mgrid[0:H, 0:W]
    prob = (((u - W / 2) ** 2 + (v - H / 2) ** 2) <= 36).astype(np.float32) * 0.9

    def fake_localise(model, rgb, K_, scale=None):
        region = roi.mask_region(prob)
        return Localisation(prob, region, roi.center_from_region(region, K_, model.roi_spec), K_)

    patch_localise(monkeypatch, fake_localise)
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    ref = inference.encode_reference(tiny, View(rgb, K, np.eye(4)))
    assert ref.features is not None
    T = np.eye(4)
    T[0, 3] = -0.1
    return ref, View(rgb.copy(), K, np.eye(4)), T


def _fake_estimates(monkeypatch, confidences):
    """The raw estimate returns the next of ``confidences`` (None: not found), recording centres."""
    centres, queue = [], list(confidences)

    def fake(model, ref, encoded):
        centres.append(np.asarray(ref.center_ref, float))
        conf = queue.pop(0)
        T = np.eye(4)
        T[:3, 3] = ref.center_ref
        if conf is None:
            return Estimate(T, np.zeros((9, 3)), np.zeros(9), 0.0, False)
        return Estimate(T, np.zeros((9, 3)), np.zeros(9), conf, True)

    monkeypatch.setattr(inference, "_estimate_raw", fake)
    return centres


def test_one_estimate_per_factor_along_the_ray_and_the_most_confident_is_returned(
    tiny, monkeypatch
):
    ref, query, T = _scene(tiny, monkeypatch)
    c = np.asarray(ref.center_ref, float)
    centres = _fake_estimates(monkeypatch, [0.3])
    tiny.estimate(ref, query, T)  # the default (1.0,): the plain estimate, once
    assert len(centres) == 1 and np.allclose(centres[0], c)

    tiny.set_depth_hypotheses((0.8, 1.0, 1.25))
    centres = _fake_estimates(monkeypatch, [0.2, 0.1, 0.6])
    est = tiny.estimate(ref, query, T)
    assert [round(x[2] / c[2], 6) for x in centres] == [0.8, 1.0, 1.25]
    for x in centres:  # the same pixel: every centre on the reference ray
        assert np.allclose(x / np.linalg.norm(x), c / np.linalg.norm(c))
    assert est.confidence == 0.6 and np.allclose(est.T_ref_obj[:3, 3], 1.25 * c)

    _fake_estimates(monkeypatch, [None, 0.05, 0.05])  # found beats not found; first on a tie
    est = tiny.estimate(ref, query, T, center=ref.center_ref)  # its own centre: swept too
    assert est.found and np.allclose(est.T_ref_obj[:3, 3], c)

    centres = _fake_estimates(monkeypatch, [0.4])  # another centre is used as it is
    tiny.estimate(ref, query, T, center=c * 1.1)
    assert len(centres) == 1 and np.allclose(centres[0], c * 1.1)

    with pytest.raises(ValueError, match="factors"):
        tiny.set_depth_hypotheses(())


def test_the_raw_confidence_picks_the_hypothesis_and_the_calibrated_one_is_reported(
    tiny, monkeypatch
):
    from estimator.calibration import Calibration

    ref, query, T = _scene(tiny, monkeypatch)
    c = np.asarray(ref.center_ref, float)
    flat = Calibration("isotonic", x=(0.0, 1.0), y=(0.5, 0.5), n=10)  # every raw value -> 0.5
    tiny.set_confidence_calibration(flat).set_depth_hypotheses((0.8, 1.0, 1.25))
    _fake_estimates(monkeypatch, [0.2, 0.7, 0.4])
    est = tiny.estimate(ref, query, T)
    assert np.allclose(est.T_ref_obj[:3, 3], c)  # the raw 0.7, not the first of three 0.5s
    assert est.confidence == pytest.approx(0.5)


def test_the_setting_reaches_the_estimator_from_the_loader_and_the_evaluation(tiny):
    est = load_estimator(tiny, depth_hypotheses=[0.8, 1.0, 1.25])
    assert est.depth_hypotheses == (0.8, 1.0, 1.25)
    with pytest.raises(ValueError, match="depth_hypotheses"):
        load_estimator(tiny, depth_hypotheses=[0.0])
    methods = make_methods(tiny, EvalConfig(methods=("ours_coarse", "ours")))
    assert methods["ours_coarse"].depth_hypotheses == (0.8, 1.0, 1.25)  # the ablation's copy


def test_a_bad_factor_is_a_clear_error_in_the_scripts_and_the_env():
    from tests.scripts import load_script

    evaluate = load_script("evaluate_estimator")
    with pytest.raises(SystemExit):  # argparse's error, before any checkpoint is read
        evaluate.main(["--checkpoint", "x.pt", "--data", "d", "--out", "o",
                       "--depth-hypotheses", "0"])  # fmt: skip
    import gymnasium as gym

    import envs  # noqa: F401  (registers StereoPose/*)

    with pytest.raises(ValueError, match="depth_hypotheses"):
        gym.make("StereoPose/Tabletop-v0", estimator="analytic", depth_hypotheses=[0.0])
