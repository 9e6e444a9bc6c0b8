import numpy as np
import pytest
import torch

from estimator.features import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    FeatureNet,
    ViewFeatures,
    normalize_rgb,
    vertex_field_target,
)
from estimator.model import EstimatorConfig


def _net(cfg: EstimatorConfig) -> FeatureNet:
    return FeatureNet(
        num_keypoints=cfg.num_keypoints,
        width=cfg.feature_width,
        blocks=cfg.feature_blocks,
        output_stride=cfg.feature_output_stride,
        quarter_channels=cfg.quarter_channels,
        full_channels=cfg.full_channels,
    )


@pytest.mark.parametrize("preset", ["fast", "tiny"])
def test_shapes_at_config_size(preset):
    torch.manual_seed(0)
    cfg = EstimatorConfig.preset(preset)
    H, W = cfg.image_height, cfg.image_width
    net = _net(cfg).eval()
    with torch.no_grad():
        out = net(torch.randn(2, 3, H, W))
    assert isinstance(out, ViewFeatures)
    assert out.full.shape == (2, cfg.full_channels, H, W)
    assert out.quarter.shape == (2, cfg.quarter_channels, H // 4, W // 4)
    assert out.seg_logits.shape == (2, 1, H, W)
    assert out.vertex_field.shape == (2, 2 * cfg.num_keypoints, H, W)
    assert all(torch.isfinite(t).all() for t in out)


@pytest.mark.parametrize("stride", [8, 16])
def test_odd_sizes_and_output_stride(stride):
    net = FeatureNet(
        num_keypoints=3,
        width=8,
        blocks=(1, 1, 1, 1),
        output_stride=stride,
        quarter_channels=4,
        full_channels=6,
    ).eval()
    with torch.no_grad():
        out = net(torch.randn(1, 3, 37, 53))
    assert out.full.shape == (1, 6, 37, 53)
    assert out.quarter.shape == (1, 4, 10, 14)  # ceil(37/4), ceil(53/4) after stem + pool
    assert out.vertex_field.shape == (1, 6, 37, 53)


def test_every_parameter_gets_a_gradient():
    net = FeatureNet(
        num_keypoints=2, width=8, blocks=(1, 1, 1, 1), quarter_channels=4, full_channels=4
    )
    out = net(torch.randn(2, 3, 32, 48))
    (out.full.sum() + out.quarter.sum() + out.seg_logits.sum() + out.vertex_field.sum()).backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert missing == []


def test_bad_arguments():
    with pytest.raises(ValueError, match="output_stride"):
        FeatureNet(output_stride=4)
    with pytest.raises(ValueError, match="blocks"):
        FeatureNet(blocks=(1, 1, 1))
    with pytest.raises(ValueError, match="image"):
        FeatureNet(width=8)(torch.randn(1, 4, 32, 32))


def test_normalize_rgb():
    mean = np.round(np.array(IMAGENET_MEAN) * 255).astype(np.uint8)
    rgb = np.broadcast_to(mean, (4, 5, 3)).copy()
    x = normalize_rgb(rgb)
    assert x.shape == (1, 3, 4, 5) and x.dtype == torch.float32
    expected = (mean / 255.0 - np.array(IMAGENET_MEAN)) / np.array(IMAGENET_STD)
    assert torch.allclose(x[0, :, 2, 3], torch.tensor(expected, dtype=torch.float32), atol=1e-6)
    white = normalize_rgb(np.full((2, 4, 5, 3), 255, np.uint8))
    assert white.shape == (2, 3, 4, 5)
    assert torch.allclose(white[1, 0], torch.full((4, 5), (1 - 0.485) / 0.229))
    with pytest.raises(ValueError, match="rgb"):
        normalize_rgb(np.zeros((4, 5), np.uint8))


def test_vertex_field_target_hand_computed():
    kp = torch.tensor([[[3.0, 0.0], [0.0, 0.0]]])  # (1, 2, 2): keypoints at (3, 0) and (0, 0)
    t = vertex_field_target(kp, height=5, width=4)
    assert t.shape == (1, 4, 5, 4)
    assert torch.allclose(t[0, 0:2, 0, 0], torch.tensor([1.0, 0.0]))  # pixel (0,0) -> (3,0)
    assert torch.allclose(t[0, 2:4, 4, 3], torch.tensor([-0.6, -0.8]))  # pixel (3,4) -> (0,0)
    norms = t.view(1, 2, 2, 5, 4).norm(dim=2)
    norms[0, 0, 0, 3] = norms[0, 1, 0, 0] = 1.0  # at the keypoint itself the vector is zero
    assert torch.allclose(norms, torch.ones_like(norms), atol=1e-6)
    assert torch.isfinite(t).all()
