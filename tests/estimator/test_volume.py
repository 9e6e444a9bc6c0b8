"""Tests of the geometric volume: grid layout, projection + bilinear sampling, masking."""

import pytest
import torch

from estimator.geometry import make_transform, project, scale_intrinsics, transform_points
from estimator.volume import build_volume, make_grid, sample_view

F64 = torch.float64
IMAGE = (121, 101)  # (W, H)
K = torch.tensor([[400.0, 0.0, 60.0], [0.0, 400.0, 50.0], [0.0, 0.0, 1.0]], dtype=F64)[None]
EYE = torch.eye(4, dtype=F64)[None]
# Query camera at (1, 0, 1) in the reference frame, looking along -x_ref (y down in both):
# x_query = +z_ref, y_query = +y_ref, z_query = -x_ref.
R_REF_QUERY = torch.tensor([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], dtype=F64)
T_REF_QUERY = make_transform(R_REF_QUERY, torch.tensor([1.0, 0.0, 1.0], dtype=F64))
T_QUERY_REF = torch.linalg.inv(T_REF_QUERY)[None]


def _grid():
    # 3 x 3 x 3 cells, 10 cm apart, centred 1 m in front of the reference camera
    return make_grid(torch.tensor([[0.0, 0.0, 1.0]], dtype=F64), (3, 3, 3), 0.1)


def test_make_grid_layout():
    c = torch.tensor([[0.1, -0.2, 0.7], [0.0, 0.0, 1.0]])
    cells = make_grid(c, (2, 3, 4), 0.01)
    assert cells.shape == (2, 2, 3, 4, 3)
    torch.testing.assert_close(cells.mean((1, 2, 3)), c)  # symmetric about the centre
    torch.testing.assert_close(cells[0, 0, 0, 1] - cells[0, 0, 0, 0], torch.tensor([0.01, 0, 0]))
    torch.testing.assert_close(cells[0, 0, 1, 0] - cells[0, 0, 0, 0], torch.tensor([0, 0.01, 0]))
    torch.testing.assert_close(cells[0, 1, 0, 0] - cells[0, 0, 0, 0], torch.tensor([0, 0, 0.01]))
    torch.testing.assert_close(cells[0, 0, 0, 0], torch.tensor([0.085, -0.21, 0.695]))
    with pytest.raises(ValueError, match="center_ref"):
        make_grid(torch.zeros(3), (2, 2, 2), 0.01)
    with pytest.raises(ValueError, match="spacing"):
        make_grid(torch.zeros(1, 3), (2, 2, 2), 0.0)


def test_bright_pixel_lights_exactly_the_cells_on_its_ray():
    W, H = IMAGE
    ref_map = torch.zeros(1, 1, H, W, dtype=F64)
    ref_map[0, 0, 50, 60] = 1.0  # the principal point: the ray x = y = 0 (the z column)
    query_map = torch.zeros(1, 1, H, W, dtype=F64)
    query_map[0, 0, 50, 60] = 1.0  # the query's optical axis: y = 0, z = 1 (the x row)
    vol = build_volume(
        [([ref_map], K, EYE), ([query_map], K, T_QUERY_REF)], IMAGE, _grid(), fill_value=0.0
    )
    assert vol.shape == (1, 2, 3, 3, 3)
    expected_ref = torch.zeros(3, 3, 3, dtype=F64)
    expected_ref[:, 1, 1] = 1.0  # all d, h = 1, w = 1
    expected_query = torch.zeros(3, 3, 3, dtype=F64)
    expected_query[1, 1, :] = 1.0  # d = 1, h = 1, all w
    torch.testing.assert_close(vol[0, 0], expected_ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(vol[0, 1], expected_query, atol=1e-12, rtol=0)

    # an off-axis pixel in the query view: u - cx = 400 (z - 1) / (1 - x) = 40 only for
    # the cell x = 0, z = 1.1, i.e. (d, h, w) = (2, 1, 1)
    query_map.zero_()
    query_map[0, 0, 50, 100] = 1.0
    vol = sample_view([query_map], K, IMAGE, T_QUERY_REF, _grid())
    lit = (vol[0, 0] > 1e-9).nonzero().tolist()
    assert lit == [[2, 1, 1]]
    assert vol[0, 0, 2, 1, 1].item() == pytest.approx(1.0, abs=1e-12)


def _ramp(h: int, w: int, a: float, b: float, c: float) -> torch.Tensor:
    v, u = torch.meshgrid(torch.arange(h, dtype=F64), torch.arange(w, dtype=F64), indexing="ij")
    return (a * u + b * v + c)[None, None]  # (1, 1, h, w)


def test_known_point_samples_its_projection_in_both_views_and_scales():
    W, H = IMAGE
    point_ref = torch.tensor([[0.037, -0.021, 1.013]], dtype=F64)  # an arbitrary cell centre
    cells = make_grid(point_ref, (1, 1, 1), 0.01)
    for T in (EYE, T_QUERY_REF):
        uv, _ = project(transform_points(T, point_ref[None]), K)
        u, v = uv[0, 0].tolist()
        # full resolution: a linear ramp is reproduced exactly by bilinear interpolation
        out = sample_view([_ramp(H, W, 1.0, 1000.0, 3.0)], K, IMAGE, T, cells)
        assert out.item() == pytest.approx(u + 1000.0 * v + 3.0, abs=1e-9)
        # a quarter-resolution map: the pixel-centre rule u_4 = (u + 0.5) / 4 - 0.5, written
        # out here by hand rather than through scale_intrinsics
        Wq, Hq = W // 4, H // 4
        out_q = sample_view([_ramp(Hq, Wq, 1.0, 1000.0, 0.0)], K, IMAGE, T, cells)
        u4 = (u + 0.5) * Wq / W - 0.5
        v4 = (v + 0.5) * Hq / H - 0.5
        assert out_q.item() == pytest.approx(u4 + 1000.0 * v4, abs=1e-9)
        # both maps at once: channels concatenated in order
        both = sample_view(
            [_ramp(H, W, 1.0, 0.0, 0.0), _ramp(Hq, Wq, 0.0, 1.0, 0.0)], K, IMAGE, T, cells
        )
        torch.testing.assert_close(both[0, :, 0, 0, 0], torch.tensor([u, v4], dtype=F64))


def test_pixel_centre_convention_exact_at_a_pixel_centre():
    # a cell projecting exactly onto pixel (u, v) = (7, 3) of a 4x-downsampled map reads
    # exactly that pixel: K_4 = scale_intrinsics(K, 1/4) maps it there
    W, H = IMAGE
    Wq, Hq = W // 4, H // 4
    K4 = scale_intrinsics(K, Wq / W, Hq / H)[0]
    z = 1.2
    x = (7 - K4[0, 2].item()) / K4[0, 0].item() * z
    y = (3 - K4[1, 2].item()) / K4[1, 1].item() * z
    cells = make_grid(torch.tensor([[x, y, z]], dtype=F64), (1, 1, 1), 0.01)
    fmap = torch.rand(1, 2, Hq, Wq, dtype=F64, generator=torch.Generator().manual_seed(0))
    out = sample_view([fmap], K, IMAGE, EYE, cells)
    torch.testing.assert_close(out[0, :, 0, 0, 0], fmap[0, :, 3, 7], atol=1e-12, rtol=0)


def test_outside_and_behind_cells_get_fill_value():
    W, H = IMAGE
    fmap = torch.ones(1, 3, H, W, dtype=F64)
    behind = make_grid(torch.tensor([[0.0, 0.0, -1.0]], dtype=F64), (2, 2, 2), 0.05)
    out = sample_view([fmap], K, IMAGE, EYE, behind, fill_value=-7.0)
    assert torch.all(out == -7.0)
    # a wide row along x at 1 m: pixel u = 60 + 400 x; inside iff -0.5 <= u <= 120.5
    row = make_grid(torch.tensor([[0.0, 0.0, 1.0]], dtype=F64), (1, 1, 41), 0.01)
    out = sample_view([fmap], K, IMAGE, EYE, row, fill_value=-7.0)[0, 0, 0, 0]  # (41,)
    u = 60 + 400 * row[0, 0, 0, :, 0]
    inside = (u >= -0.5) & (u <= W - 0.5)
    assert 0 < inside.sum() < 41
    torch.testing.assert_close(out, torch.where(inside, 1.0, -7.0).to(F64))
    # the query camera at x = 1 sees nothing of a grid placed behind it (x > 1)
    beyond = make_grid(torch.tensor([[1.5, 0.0, 1.0]], dtype=F64), (2, 2, 2), 0.1)
    out = sample_view([fmap], K, IMAGE, T_QUERY_REF, beyond, fill_value=-7.0)
    assert torch.all(out == -7.0)


def test_sample_view_gradcheck_float64():
    g = torch.Generator().manual_seed(1)
    Wi, Hi = 9, 7
    image = (18, 14)
    K_small = torch.tensor([[20.0, 0.0, 8.5], [0.0, 20.0, 6.5], [0.0, 0.0, 1.0]], dtype=F64)[None]
    cells = make_grid(torch.tensor([[0.02, -0.01, 1.0]], dtype=F64), (2, 2, 3), 0.07)
    cells = cells + 0.003 * torch.randn(cells.shape, generator=g, dtype=F64)  # off pixel centres
    fmap = torch.randn(1, 2, Hi, Wi, generator=g, dtype=F64, requires_grad=True)
    T = make_transform(torch.eye(3, dtype=F64), torch.tensor([0.01, 0.02, 0.05], dtype=F64))[None]
    T = T.clone().requires_grad_()
    cells = cells.clone().requires_grad_()

    def f(fm, c, t):
        return sample_view([fm], K_small, image, t, c, fill_value=0.5)

    out = f(fmap, cells, T)
    assert (out == 0.5).sum() < out.numel() // 4  # mostly inside: the check is meaningful
    assert torch.autograd.gradcheck(f, (fmap, cells, T))


def test_sample_view_rejects_bad_input():
    fmap = torch.zeros(1, 1, 10, 10)
    cells = make_grid(torch.zeros(1, 3), (2, 2, 2), 0.01)
    with pytest.raises(ValueError, match="K"):
        sample_view([fmap], torch.eye(3), (10, 10), torch.eye(4)[None], cells)
    with pytest.raises(ValueError, match="T_cam_ref"):
        sample_view([fmap], torch.eye(3)[None], (10, 10), torch.eye(4), cells)
    with pytest.raises(ValueError, match="feature_maps"):
        sample_view(
            [torch.zeros(2, 1, 10, 10)], torch.eye(3)[None], (10, 10), torch.eye(4)[None], cells
        )
    with pytest.raises(ValueError, match="cells_ref"):
        sample_view([fmap], torch.eye(3)[None], (10, 10), torch.eye(4)[None], cells[..., :2])
    with pytest.raises(ValueError, match="views"):
        build_volume([], (10, 10), cells)


def test_quarter_feature_at_a_known_input_pixel_is_sampled_back_there():
    """The stem's quarter grid: a feature seen at input pixel (4i, 4j) is sampled back there
    through ``FeatureNet.registration``; the resize convention misses it by 1.5 px (issue 19)."""
    from estimator.features import FeatureNet
    from estimator.geometry import unproject

    net = FeatureNet(
        2, width=4, blocks=(1, 1, 1, 1), quarter_channels=4, full_channels=4,
        registered_upsampling=True,
    ).eval()  # fmt: skip
    with torch.no_grad():  # the stem conv passes its input's centre tap through (a delta)
        net.stem[0].weight.zero_()
        net.stem[0].weight[0, 0, 3, 3] = 1.0
    W, H = 64, 48
    K_img = torch.tensor([[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]], dtype=F64)[None]
    reg = [net.registration["quarter"]]
    for u, v in [(16, 12), (28, 20), (40, 8), (4, 36)]:
        img = torch.zeros(1, 3, H, W)
        img[0, 0, v, u] = 1.0
        with torch.no_grad():
            q = net.pool(net.stem(img))[:, :1].double()  # (1, 1, 12, 16): the quarter grid
        peak = float(q.max())
        assert peak > 0.99 and float(q[0, 0, v // 4, u // 4]) == peak
        X = unproject(torch.tensor([[[u, v]]], dtype=F64), torch.tensor([[0.5]], dtype=F64), K_img)
        cells = X.view(1, 1, 1, 1, 3)
        strided = float(sample_view([q], K_img, (W, H), EYE, cells, registration=reg).squeeze())
        resized = float(sample_view([q], K_img, (W, H), EYE, cells).squeeze())
        assert strided == pytest.approx(peak, abs=1e-6)
        assert resized == pytest.approx(peak * (1 - 1.5 / 4) ** 2, abs=1e-6)  # 1.5 px off per axis
    full = net(torch.zeros(1, 3, H, W))
    assert tuple(full.quarter.shape[-2:]) == tuple(q.shape[-2:])  # the quarter map is that grid


def test_map_intrinsics_resized_matches_scale_intrinsics_and_rejects_bad_stride():
    from estimator.volume import map_intrinsics

    K_img = K[0]
    assert torch.allclose(
        map_intrinsics(K_img, IMAGE, (31, 26), None), scale_intrinsics(K_img, 31 / 121, 26 / 101)
    )
    K4 = map_intrinsics(K_img, IMAGE, (31, 26), (4.0, 0.0))
    uv, _ = project(torch.tensor([[[0.1, -0.05, 1.0]]], dtype=F64), K_img[None])
    uv4, _ = project(torch.tensor([[[0.1, -0.05, 1.0]]], dtype=F64), K4[None])
    assert torch.allclose(uv4 * 4.0, uv)  # map pixel j over image pixel 4 j
    with pytest.raises(ValueError, match="registration"):
        map_intrinsics(K_img, IMAGE, (31, 26), (0.0, 0.0))
    with pytest.raises(ValueError, match="registration"):
        sample_view([torch.zeros(1, 1, 4, 4, dtype=F64)], K, IMAGE, EYE, _grid(), registration=[])


def _mirror_symmetric_net(registered: bool):
    """A FeatureNet whose kernels are all mirror-symmetric (constant), BatchNorm the identity."""
    from torch import nn

    from estimator.features import FeatureNet

    net = FeatureNet(
        2, width=4, blocks=(1, 1, 1, 1), quarter_channels=4, full_channels=4,
        registered_upsampling=registered,
    ).eval()  # fmt: skip
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.Conv2d):
                m.weight.fill_(1.0 / m.weight[0].numel())
                if m.bias is not None:
                    m.bias.zero_()
    return net


def test_the_whole_network_keeps_a_feature_at_its_input_pixel():
    """Full forward pass, an impulse at the centre of a 65 x 65 image (input pixel 32, quarter
    pixel 8): with mirror-symmetric kernels the registered decoder's quarter and full maps are
    mirror-symmetric about that pixel, so the feature lies exactly over it, and the volume
    samples it back there through ``registration``. (At these odd sizes the legacy decoder
    is exact at the centre too; its offset shows at even sizes, the next test.)"""
    from estimator.geometry import unproject

    img = torch.zeros(1, 3, 65, 65)
    img[0, :, 32, 32] = 1.0
    for registered in (True, False):  # both are symmetric here; only one is registered
        net = _mirror_symmetric_net(registered)
        with torch.no_grad():
            f = net(img)
        q, full = f.quarter[:, :1].double(), f.full[:, :1].double()
        assert q.shape[-2:] == (17, 17)
        for m in (q, full):
            asym = max(float((m - m.flip(-1)).abs().max()), float((m - m.flip(-2)).abs().max()))
            assert asym < 1e-6 * float(m.abs().max())
    assert net.registration["quarter"] is None  # the legacy decoder has no single grid
    net = _mirror_symmetric_net(True)
    with torch.no_grad():
        q = net(img).quarter[:, :1].double()
    K_img = torch.tensor([[50.0, 0.0, 32.0], [0.0, 50.0, 32.0], [0.0, 0.0, 1.0]], dtype=F64)[None]
    X = unproject(
        torch.tensor([[[32.0, 32.0]]], dtype=F64), torch.tensor([[0.4]], dtype=F64), K_img
    )
    cells = X.view(1, 1, 1, 1, 3)
    reg = [net.registration["quarter"]]
    back = float(sample_view([q], K_img, (65, 65), EYE, cells, registration=reg).squeeze())
    assert back == pytest.approx(float(q[0, 0, 8, 8]), rel=1e-9)


def test_registered_upsampling_puts_pixel_k_at_2k_and_the_legacy_one_a_quarter_off():
    from estimator.features import _upsample_registered, _upsample_to

    x = torch.arange(20, dtype=F64).view(1, 1, 1, 20).expand(1, 1, 15, 20)  # value = column k
    ref = torch.zeros(1, 1, 30, 40, dtype=F64)
    reg, old = _upsample_registered(x, ref), _upsample_to(x, ref)
    j = torch.arange(40, dtype=F64)
    assert reg.shape == old.shape == (1, 1, 30, 40)
    assert torch.allclose(reg[0, 0, 0, :39], j[:39] / 2)  # output j samples x at j / 2
    assert float(reg[0, 0, 0, 39]) == 19.0  # the last column repeats the edge
    assert torch.allclose(old[0, 0, 0, 1:39], j[1:39] / 2 - 0.25)  # legacy: a quarter off
    assert _upsample_registered(x, x) is x
