"""bf16 on the CPU's matrix units: the setting, agreement with fp32, finite gradients, learning."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from estimator import precision
from estimator.model import EstimatorConfig, TwoViewEstimator
from tests.estimator.test_model import make_pairs, to_batch

needs_bf16 = pytest.mark.skipif(
    not precision.bf16_supported("cpu"), reason="this CPU has no AMX-BF16 / AVX512-BF16 units"
)


def test_resolve_precision(monkeypatch):
    assert precision.resolve_precision("fp32") == "fp32"
    with pytest.raises(ValueError, match="precision: expected one of"):
        precision.resolve_precision("fp16")
    monkeypatch.setattr(precision, "bf16_supported", lambda device_type="cpu": False)
    assert precision.resolve_precision("auto") == "fp32"  # quietly: auto means "if supported"
    with pytest.warns(RuntimeWarning, match="no bf16 matrix units"):
        assert precision.resolve_precision("bf16") == "fp32"
    monkeypatch.setattr(precision, "bf16_supported", lambda device_type="cpu": True)
    assert precision.resolve_precision("auto") == "bf16"


def test_model_setting_is_validated_and_not_saved(box, tmp_path):
    model = TwoViewEstimator(EstimatorConfig.preset("tiny"), box)
    assert model.precision_request == "auto"
    with pytest.raises(ValueError, match="precision"):
        model.set_precision("half")
    model.set_precision("fp32").save(tmp_path / "m.pt")
    assert "precision" not in torch.load(tmp_path / "m.pt", weights_only=True)["config"]
    assert TwoViewEstimator.load(tmp_path / "m.pt").precision_request == "auto"


@needs_bf16
def test_bf16_keypoints_agree_with_fp32_on_the_shipped_checkpoint():
    # Rendered pairs of the mug scene; tolerance 10 % of a fine cell (1.2 mm for the mug):
    # well below the keypoint error itself (~1 cm) and the success threshold (1.24 cm).
    # Measured here: at most 0.4 mm on held-out test pairs.
    import envs  # noqa: F401  (MUJOCO_GL)
    from envs.scene import SceneConfig, TabletopScene
    from estimator.loading import load_estimator
    from estimator.types import Pair

    est = load_estimator(Path(__file__).resolve().parents[2] / "checkpoints" / "estimator-mug.pt")
    scene = TabletopScene("mug", SceneConfig(width=160, height=120, max_distractors=2))
    try:
        worst = []
        for seed in (3, 4, 5):
            scene.reset(seed)
            rng = np.random.default_rng(seed)
            views = [scene.render(scene.sample_camera(rng)) for _ in range(2)]
            pair = Pair.from_views(*views)
            out = {}
            for p in ("fp32", "bf16"):
                est.set_precision(p)
                out[p] = est.predict(pair.ref.rgb, pair.query.rgb, pair.ref.K, pair.T_query_ref)
            assert out["fp32"].found == out["bf16"].found
            if out["fp32"].found:
                d = np.linalg.norm(out["fp32"].keypoints_ref - out["bf16"].keypoints_ref, axis=1)
                worst.append(float(d.max()))
    finally:
        scene.close()
    assert worst, "the estimator found the object in none of the pairs"
    assert max(worst) < 0.1 * est.fine_spacing, (worst, est.fine_spacing)


@needs_bf16
def test_bf16_gradients_are_finite_and_params_stay_float32(box):
    cfg = EstimatorConfig.preset("tiny")
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, box).train().set_precision("bf16")
    inp, tgt = to_batch(model, *make_pairs(cfg, 2))
    terms = model.loss(model(inp), tgt)
    assert all(v.dtype == torch.float32 for v in terms)  # the losses run in float32
    terms.total.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert len(grads) == len(list(model.parameters()))
    assert all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0
    bn = model.coarse_head.body[1]
    assert bn.running_mean.dtype == torch.float32 and bn.weight.dtype == torch.float32


def _train(box, prec, steps):
    cfg = EstimatorConfig.preset("tiny")
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, box).train().set_precision(prec)
    inp, tgt = to_batch(model, *make_pairs(cfg, 2))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(steps):
        terms = model.loss(model(inp), tgt)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        losses.append(float(terms.total.detach()))
    assert all(s["exp_avg"].dtype == torch.float32 for s in opt.state.values())
    return np.array(losses)


@needs_bf16
def test_bf16_training_lowers_the_loss_like_fp32(box):
    fp32, bf16 = _train(box, "fp32", 200), _train(box, "bf16", 200)
    tail = slice(-20, None)  # mean of the last 20 steps, against noise
    assert bf16[tail].mean() < bf16[:5].mean() / 5
    assert fp32[tail].mean() < fp32[:5].mean() / 5
    ratio = bf16[tail].mean() / fp32[tail].mean()
    assert 0.5 < ratio < 2.0, (fp32[tail].mean(), bf16[tail].mean())


def test_folded_batch_norms_compute_the_same_function(box):
    from estimator.model.fused import fold_batch_norms

    cfg = EstimatorConfig.preset("tiny")
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, box)
    with torch.no_grad():  # non-trivial BN statistics and affine parameters
        for m in model.modules():
            if isinstance(m, (torch.nn.BatchNorm2d, torch.nn.BatchNorm3d)):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.2, 0.2)
    model.eval()
    img = torch.randn(2, 3, cfg.image_height, cfg.image_width)
    vol = torch.randn(1, model.coarse_head.in_channels, 8, 8, 8)
    with torch.no_grad():
        for name, x in (("feature_net", img), ("coarse_head", vol), ("fine_head", vol)):
            net = getattr(model, name)
            folded = fold_batch_norms(net)
            assert not any(
                isinstance(m, torch.nn.modules.batchnorm._BatchNorm) for m in folded.modules()
            )
            for a, b in zip(net(x), folded(x), strict=True):
                torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-4)


@needs_bf16
def test_fused_inference_copies_follow_the_weights(box):
    cfg = EstimatorConfig.preset("tiny")
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, box).eval().set_precision("bf16")
    img = torch.randn(1, 3, cfg.image_height, cfg.image_width)
    with torch.no_grad():
        before = model.features(img).seg_logits
        model.feature_net.seg_head.bias.add_(1.0)  # an in-place update, as an optimizer step
        after = model.features(img).seg_logits
    torch.testing.assert_close(after, before + 1.0, rtol=0.02, atol=0.05)


def test_precision_settings_are_checked_at_every_entry_point(box):
    from estimator.evaluation import EvalConfig
    from estimator.loading import load_estimator
    from estimator.training import TrainConfig

    for make in (lambda: TrainConfig(precision="half"), lambda: EvalConfig(precision="half")):
        with pytest.raises(ValueError, match="precision: expected one of"):
            make()
    with pytest.raises(ValueError, match="precision: expected one of"):
        load_estimator("analytic", box, precision="half")  # even where it is unused
    net = TwoViewEstimator(EstimatorConfig.preset("tiny"), box)
    assert load_estimator(net, precision="fp32").precision == "fp32"
    assert load_estimator(net).precision == "fp32"  # None keeps the estimator's own setting


def test_evaluation_methods_keep_the_requested_precision(box):
    from estimator.evaluation import EvalConfig
    from estimator.evaluation.methods import make_methods

    net = TwoViewEstimator(EstimatorConfig.preset("tiny"), box).set_precision("fp32")
    methods = make_methods(net, EvalConfig(num_hypotheses=8))
    for name in ("ours", "ours_coarse", "ours_svd"):
        assert methods[name].precision == "fp32", name
