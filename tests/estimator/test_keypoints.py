"""Tests of the keypoint head, Gaussian targets, KL loss, marginal soft-argmax, smooth L1."""

import math

import pytest
import torch
from torch import nn

from estimator.keypoints import (
    KL_DIRECTIONS,
    KeypointHead,
    gaussian_heatmap,
    gaussian_log_heatmap,
    keypoint_loss,
    kl_loss,
    soft_argmax,
)
from estimator.volume import make_grid

F64 = torch.float64


def test_head_shapes_layers_and_normalisation():
    torch.manual_seed(0)
    for layers in (3, 2):
        head = KeypointHead(in_channels=5, num_keypoints=4, hidden=8, num_layers=layers)
        convs = [m for m in head.modules() if isinstance(m, nn.Conv3d)]
        bns = [m for m in head.modules() if isinstance(m, nn.BatchNorm3d)]
        assert len(convs) == layers + 1 and len(bns) == layers
        assert convs[-1].out_channels == 4
        out = head(torch.randn(2, 5, 6, 5, 4))
        assert out.shape == (2, 4, 6, 5, 4)
        torch.testing.assert_close(out.exp().sum((2, 3, 4)), torch.ones(2, 4))
    with pytest.raises(ValueError, match="volume"):
        head(torch.randn(2, 6, 6, 5, 4))


def test_soft_argmax_of_delta_is_the_cell_centre():
    cells = make_grid(torch.tensor([[0.1, -0.05, 0.6]], dtype=F64), (4, 5, 6), 0.01)
    log_probs = torch.full((1, 2, 4, 5, 6), -math.inf, dtype=F64)
    log_probs[0, 0, 1, 2, 3] = 0.0
    log_probs[0, 1, 3, 0, 5] = 0.0
    out = soft_argmax(log_probs, cells)
    torch.testing.assert_close(out.keypoints[0, 0], cells[0, 1, 2, 3], atol=1e-12, rtol=0)
    torch.testing.assert_close(out.keypoints[0, 1], cells[0, 3, 0, 5], atol=1e-12, rtol=0)
    assert out.spread.max().item() < 1e-9


def test_soft_argmax_of_gaussian_is_its_mean_and_spread():
    h = 0.01
    cells = make_grid(torch.tensor([[0.0, 0.0, 0.5]], dtype=F64), (20, 21, 22), h)
    mean = torch.tensor([[[0.0123, -0.0071, 0.5034]]], dtype=F64)  # off the cell centres
    sigma = 1.5 * h
    probs = gaussian_heatmap(cells, mean, sigma)
    torch.testing.assert_close(probs.sum((2, 3, 4)), torch.ones(1, 1, dtype=F64))
    out = soft_argmax(probs.log(), cells)
    assert (out.keypoints - mean).abs().max().item() < 1e-3 * h
    assert out.spread.item() == pytest.approx(math.sqrt(3) * sigma, rel=1e-3)


def test_gaussian_heatmap_outside_grid_is_finite_and_normalised():
    cells = make_grid(torch.zeros(1, 3), (4, 4, 4), 0.01)
    far = torch.tensor([[[5.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    probs = gaussian_heatmap(cells, far, 0.005)
    assert torch.isfinite(probs).all()
    torch.testing.assert_close(probs.sum((2, 3, 4)), torch.ones(1, 2))
    # the mass of the far keypoint sits on the cells with the largest x (nearest to it)
    assert probs[0, 0, :, :, -1].sum().item() > 0.99


def test_kl_zero_for_identical_positive_otherwise_and_hand_value():
    cells = make_grid(torch.zeros(2, 3), (5, 5, 5), 0.01)
    kp = torch.tensor([[[0.0, 0.0, 0.0]], [[0.01, 0.0, -0.01]]])
    q = gaussian_log_heatmap(cells, kp, 0.01)
    p = gaussian_log_heatmap(cells, kp + 0.01, 0.01)
    for direction in KL_DIRECTIONS:
        assert kl_loss(q, q, direction).item() == pytest.approx(0.0, abs=1e-6)
        assert kl_loss(p, q, direction).item() > 1e-2
    # hand values on two cells: target Q^k = (1/2, 1/2), prediction Q^v = (1/4, 3/4)
    target = torch.tensor([0.5, 0.5], dtype=F64).log().view(1, 1, 1, 1, 2)
    pred = torch.tensor([0.25, 0.75], dtype=F64).log().view(1, 1, 1, 1, 2)
    target_first = 0.5 * math.log(0.5 / 0.25) + 0.5 * math.log(0.5 / 0.75)  # D(Q^k || Q^v)
    paper = 0.25 * math.log(0.25 / 0.5) + 0.75 * math.log(0.75 / 0.5)  # D(Q^v || Q^k)
    assert kl_loss(pred, target).item() == pytest.approx(target_first, abs=1e-12)
    assert kl_loss(pred, target, "paper").item() == pytest.approx(paper, abs=1e-12)
    # the paper sums over keypoints: two keypoints (the same pair twice) give twice the mean
    two_p, two_t = pred.expand(1, 2, 1, 1, 2), target.expand(1, 2, 1, 1, 2)
    assert kl_loss(two_p, two_t, "paper", "sum").item() == pytest.approx(2 * paper, abs=1e-12)
    assert kl_loss(two_p, two_t, "paper", "mean").item() == pytest.approx(paper, abs=1e-12)


def test_paper_kl_is_finite_where_the_target_underflows():
    """The paper's direction needs log Q^k everywhere: the log-softmax target has it."""
    cells = make_grid(torch.zeros(1, 3), (20, 20, 20), 0.01)
    kp = torch.tensor([[[0.09, 0.09, 0.09]]])  # at a corner: the far corner underflows
    log_t = gaussian_log_heatmap(cells, kp, 0.01)
    assert (log_t.exp() == 0).any() and torch.isfinite(log_t).all()
    lp = torch.randn(1, 1, 20, 20, 20).flatten(2).log_softmax(-1).view(1, 1, 20, 20, 20)
    lp.requires_grad_()
    loss = kl_loss(lp, log_t, "paper")
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(lp.grad).all()
    with pytest.raises(ValueError, match="direction"):
        kl_loss(lp, log_t, "reverse")
    with pytest.raises(ValueError, match="keypoint_reduction"):
        kl_loss(lp, log_t, "paper", "max")


def test_soft_argmax_gradcheck_float64():
    g = torch.Generator().manual_seed(2)
    cells = make_grid(torch.tensor([[0.0, 0.0, 0.5]], dtype=F64), (3, 4, 5), 0.02)
    logits = torch.randn(1, 2, 3, 4, 5, generator=g, dtype=F64)
    log_probs = logits.flatten(2).log_softmax(-1).view_as(logits).requires_grad_()

    def f(lp):
        out = soft_argmax(lp, cells)
        return out.keypoints, out.spread

    assert torch.autograd.gradcheck(f, (log_probs,))


def test_keypoint_loss_hand_values():
    gt = torch.zeros(1, 2, 3, dtype=F64)
    pred = gt.clone()
    pred[0, 0, 0] = 0.005  # quadratic part: 0.5 * 0.005^2 / 0.01
    pred[0, 1, 2] = -0.03  # linear part: 0.03 - 0.005
    expected = (0.5 * 0.005**2 / 0.01 + 0.025) / 2
    assert keypoint_loss(pred, gt).item() == pytest.approx(expected, abs=1e-15)
    assert keypoint_loss(gt, gt).item() == 0.0
    with pytest.raises(ValueError, match="pred"):
        keypoint_loss(pred, gt[:, :1])


def test_bad_shapes_raise():
    cells = make_grid(torch.zeros(1, 3), (2, 2, 2), 0.01)
    with pytest.raises(ValueError, match="keypoints_ref"):
        gaussian_heatmap(cells, torch.zeros(1, 3), 0.01)
    with pytest.raises(ValueError, match="sigma"):
        gaussian_heatmap(cells, torch.zeros(1, 1, 3), 0.0)
    with pytest.raises(ValueError, match="log_probs"):
        soft_argmax(torch.zeros(1, 1, 2, 2, 3), cells)
    with pytest.raises(ValueError, match="log_probs"):
        kl_loss(torch.zeros(1, 1, 2, 2, 2), torch.zeros(1, 1, 2, 2, 3))
