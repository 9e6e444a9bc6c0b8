"""estimator.evaluation.vector_field and scripts/check_vector_field.py."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from estimator.evaluation.vector_field import check_view, summarise
from estimator.features import vertex_field_target

H, W = 48, 64
KP = np.array([[20.0, 12.0], [44.0, 14.0], [30.0, 36.0], [50.0, 30.0]])  # (N, 2) u, v


def _mask() -> torch.Tensor:
    m = torch.zeros(H, W, dtype=torch.bool)
    m[8:40, 14:54] = True
    return m


def _logits(mask: torch.Tensor) -> torch.Tensor:
    return torch.where(mask, 5.0, -5.0)[None].float()  # (1, H, W)


def test_a_perfect_field_votes_the_true_keypoints():
    mask = _mask()
    field = vertex_field_target(torch.as_tensor(KP)[None].float(), H, W)[0]
    c = check_view(_logits(mask), field, mask, KP)
    assert c.found and c.mask_iou == pytest.approx(1.0)
    assert c.keypoint_error_px < 0.5
    np.testing.assert_allclose(c.spread_voted, c.spread_true, atol=0.5)
    np.testing.assert_allclose(c.corr, [1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(c.shrink, [1.0, 1.0], atol=1e-6)


def test_a_field_shrunk_in_x_collapses_the_voted_keypoints_onto_a_column():
    """The failure this module exists to show: the mask is right, the u spread is not."""
    mask = _mask()
    field = vertex_field_target(torch.as_tensor(KP)[None].float(), H, W)[0].clone()
    field[0::2] *= 0.05  # every keypoint's x component shrunk toward zero
    g = torch.Generator().manual_seed(0)
    field += 0.05 * torch.randn(field.shape, generator=g)  # and a little noise
    c = check_view(_logits(mask), field, mask, KP)
    assert c.found and c.mask_iou == pytest.approx(1.0)
    assert c.spread_voted[0] < 0.5 * c.spread_true[0]
    assert c.keypoint_error_px > 3.0
    assert c.shrink[0] < 0.2 and c.shrink[1] > 0.8


def test_no_predicted_mask_is_not_found_and_bad_shapes_are_named():
    mask = _mask()
    field = vertex_field_target(torch.as_tensor(KP)[None].float(), H, W)[0]
    c = check_view(torch.full((1, H, W), -5.0), field, mask, KP)
    assert not c.found and c.mask_iou == 0.0 and np.isnan(c.keypoint_error_px)
    hidden = check_view(_logits(mask), field, torch.zeros(H, W, dtype=torch.bool), KP)
    assert np.isnan(hidden.shrink).all() and np.isnan(hidden.corr).all()
    with pytest.raises(ValueError, match=r"mask: expected \(48, 64\)"):
        check_view(_logits(mask), field, mask[:-1], KP)
    with pytest.raises(ValueError, match=r"keypoints_uv: expected \(4, 2\)"):
        check_view(_logits(mask), field, mask, KP[:3])
    with pytest.raises(ValueError, match=r"vertex_field: expected \(2N, H, W\)"):
        check_view(_logits(mask), field[:3], mask, KP)
    with pytest.raises(ValueError, match=r"seg_logits: expected \(1, 48, 64\)"):
        check_view(_logits(mask)[0], field, mask, KP)


def test_summarise_takes_medians_and_the_found_fraction():
    mask = _mask()
    field = vertex_field_target(torch.as_tensor(KP)[None].float(), H, W)[0]
    good = check_view(_logits(mask), field, mask, KP)
    lost = check_view(torch.full((1, H, W), -5.0), field, mask, KP)
    s = summarise([good, good, lost])
    assert s["views"] == 3 and s["found"] == pytest.approx(2 / 3)
    assert s["mask_iou"] == pytest.approx(1.0) and s["keypoint_error_px"] < 0.5
    assert s["corr_x"] == pytest.approx(1.0) and s["spread_true_u"] == pytest.approx(KP[:, 0].std())
    with pytest.raises(ValueError, match="checks: expected at least one view"):
        summarise([])


def test_the_script_prints_a_row_per_model(tmp_path, capsys):
    from estimator.model import EstimatorConfig, TwoViewEstimator
    from scripts.check_vector_field import main
    from tests.estimator.tiny_bop import make_tiny_bop, tiny_object

    root = make_tiny_bop(tmp_path / "bop", n_train=1, n_test=1, n_views=3)
    path = tmp_path / "pvnet.pt"
    TwoViewEstimator(EstimatorConfig.preset("tiny", objective="pvnet"), tiny_object()).save(path)
    main(["--pvnet", str(path), "--data", str(root / "test"), "--max-views", "2"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| model | views | found (%)") and len(lines) == 3
    assert lines[2].startswith(f"| {path} | 2 |")
    with pytest.raises(SystemExit):
        main(["--pvnet", str(tmp_path / "none.pt"), "--data", str(root / "test")])
    with pytest.raises(SystemExit, match="--data"):
        main(["--pvnet", str(path), "--data", str(tmp_path / "nowhere")])
