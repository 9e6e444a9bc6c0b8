"""N-view fusion (issue 18): the fused volume, the N-view model, its data and its warm start."""

import numpy as np
import pytest
import torch

from estimator import geometry, volume
from estimator.model import EstimatorConfig, ExtraQueries, TwoViewEstimator, inference
from estimator.training import TrainConfig, train
from estimator.training.checkpoints import init_from
from estimator.types import View
from tests.estimator.test_model import EXTENTS, intrinsics, make_pairs, render_box, to_batch
from tests.estimator.tiny_bop import OBJ_ID, make_tiny_bop


def _views(B=2, C=3, n=3, seed=0):
    """n views of random maps, the reference first; queries turned about the y axis."""
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]]).expand(B, 3, 3)
    views = []
    for i in range(n):
        maps = [torch.randn(B, C, 24, 32, generator=g), torch.randn(B, 1, 6, 8, generator=g)]
        c = torch.tensor([0.0, 0.0, 0.6])
        R = torch.as_tensor(_rot_y(0.15 * i), dtype=torch.float32)
        T = torch.eye(4)
        T[:3, :3] = R
        T[:3, 3] = c - R @ c  # turn about the grid centre
        views.append((maps, K, T.expand(B, 4, 4)))
    cells = volume.make_grid(torch.tensor([[0.0, 0.0, 0.6]] * B), (4, 5, 16), 0.05)
    return views, cells


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_fused_volume_with_one_query_is_the_two_view_volume_with_zero_variance():
    views, cells = _views(n=2)
    two = volume.build_volume(views, (32, 24), cells, fill_value=0.5)
    fused = volume.build_fused_volume(views, (32, 24), cells, fill_value=0.5)
    C = two.shape[1] // 2
    assert fused.shape[1] == 3 * C
    torch.testing.assert_close(fused[:, : 2 * C], two, rtol=0, atol=0)
    assert torch.all(fused[:, 2 * C :] == 0)


def test_fused_volume_is_order_invariant_and_masks_views_that_do_not_see_a_cell():
    views, cells = _views(n=4)
    a = volume.build_fused_volume(views, (32, 24), cells)
    b = volume.build_fused_volume([views[0], views[3], views[1], views[2]], (32, 24), cells)
    torch.testing.assert_close(a, b)
    # the mean and variance by hand, over the views that see each cell
    C = a.shape[1] // 3
    xs = [volume.sample_view(m, K, (32, 24), T, cells) for m, K, T in views[1:]]
    ws = [volume.view_coverage(K, (32, 24), T, cells).float() for _, K, T in views[1:]]
    n = sum(ws)
    mean = sum(w * x for w, x in zip(ws, xs, strict=True)) / n.clamp_min(1)
    var = sum(w * (x - mean) ** 2 for w, x in zip(ws, xs, strict=True)) / n.clamp_min(1)
    seen = (n > 0).expand_as(mean)
    torch.testing.assert_close(a[:, C : 2 * C][seen], mean[seen], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(a[:, 2 * C :][seen], var[seen], atol=1e-5, rtol=1e-5)
    assert bool((n == 0).any()) and bool(((n > 0) & (n < 3)).any())  # partial sight covered


def test_fused_volume_weight_zero_drops_a_view():
    views, cells = _views(n=3)
    weights = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    dropped = volume.build_fused_volume(views, (32, 24), cells, query_weights=weights)
    two = volume.build_fused_volume(views[:2], (32, 24), cells)
    torch.testing.assert_close(dropped, two)
    with pytest.raises(ValueError, match="query_weights"):
        volume.build_fused_volume(views, (32, 24), cells, query_weights=weights[:, :1])
    with pytest.raises(ValueError, match="views"):
        volume.build_fused_volume(views[:1], (32, 24), cells)


def _mean_var_from(concat_model, box, tmp_path):
    path = tmp_path / "two_view.pt"
    concat_model.save(path)
    cfg = EstimatorConfig.preset("tiny", query_fusion="mean_var")
    model = TwoViewEstimator(cfg, box).eval()
    widened, differ = init_from(model, path)
    assert differ == ["query_fusion"]
    return model, widened


def test_warm_start_from_a_two_view_model_reproduces_it_at_one_query(box, tmp_path):
    torch.manual_seed(0)
    concat = TwoViewEstimator(EstimatorConfig.preset("tiny"), box).eval()
    model, widened = _mean_var_from(concat, box, tmp_path)
    assert widened and all("head" in n for n in widened)
    pairs, K = make_pairs(concat.config, 2)
    inp, _ = to_batch(concat, pairs, K)
    with torch.no_grad():
        a, b = concat(inp), model(inp)
    torch.testing.assert_close(a.T_ref_obj, b.T_ref_obj)
    torch.testing.assert_close(a.fine.log_probs, b.fine.log_probs)


def test_mixed_k_batch_equals_each_item_alone(box):
    torch.manual_seed(1)
    cfg = EstimatorConfig.preset("tiny", query_fusion="mean_var")
    model = TwoViewEstimator(cfg, box).eval()
    pairs, K = make_pairs(cfg, 2)
    inp, _ = to_batch(model, pairs, K)
    # item 0 gets a second query view (the other item's query, its pose), item 1 none
    extra = ExtraQueries(
        inp.query_rgb.flip(0)[:, None].clone(),
        inp.K[:, None].clone(),
        inp.T_query_ref.flip(0)[:, None].clone(),
        torch.tensor([[True], [False]]),
    )
    with torch.no_grad():
        both = model(inp._replace(extra=extra))
        alone1 = model(inp._replace(**{k: getattr(inp, k)[1:] for k in ("ref_rgb", "query_rgb",
                       "K", "T_query_ref", "center_ref")}))  # fmt: skip
        e0 = ExtraQueries(*(x[:1] for x in extra))
        alone0 = model(
            inp._replace(
                **{
                    k: getattr(inp, k)[:1]
                    for k in ("ref_rgb", "query_rgb", "K", "T_query_ref", "center_ref")
                },
                extra=e0,
            )  # fmt: skip
        )
        no_extra = model(inp)
    torch.testing.assert_close(both.fine.log_probs[1:], alone1.fine.log_probs, atol=1e-4, rtol=0)
    torch.testing.assert_close(both.fine.log_probs[:1], alone0.fine.log_probs, atol=1e-4, rtol=0)
    assert not torch.allclose(both.coarse.log_probs[:1], no_extra.coarse.log_probs[:1])


def _scene_views(cfg, angles, seed=0):
    """The box seen from a reference camera and from cameras turned about it by ``angles``."""
    rng = np.random.default_rng(seed)
    K = intrinsics(cfg)
    size = (cfg.image_width, cfg.image_height)
    c = np.array([0.01, -0.01, 0.6])
    T_ref_obj = geometry.make_transform(_rot_y(0.7) @ _rot_x(0.4), c)
    ref, _ = render_box(EXTENTS, T_ref_obj, K, size, rng)
    queries, poses = [], []
    for a in angles:
        R = _rot_y(a)
        T_query_ref = geometry.invert_transform(geometry.make_transform(R, c - R @ c))
        img, _ = render_box(EXTENTS, T_query_ref @ T_ref_obj, K, size, rng)
        queries.append(View(img, K, np.eye(4)))
        poses.append(T_query_ref)
    return View(ref, K, np.eye(4)), queries, poses, T_ref_obj


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_estimate_views(box):
    torch.manual_seed(2)
    cfg = EstimatorConfig.preset("tiny", query_fusion="mean_var")
    model = TwoViewEstimator(cfg, box).eval()
    ref_view, queries, poses, T_ref_obj = _scene_views(cfg, [0.3, -0.3, 0.5])
    ref = inference.encode_reference(model, ref_view, T_ref_obj[:3, 3])
    one = model.estimate_views(ref, queries[:1], poses[:1])
    same = model.estimate(ref, queries[0], poses[0])
    np.testing.assert_allclose(one.T_ref_obj, same.T_ref_obj)
    three = model.estimate_views(ref, queries, poses)
    pre = [(model.encode_query(ref, q, T), T) for q, T in zip(queries, poses, strict=True)]
    np.testing.assert_allclose(
        inference.estimate_encoded(model, ref, pre).T_ref_obj, three.T_ref_obj, atol=1e-12
    )
    flipped = model.estimate_views(ref, queries[::-1], poses[::-1])
    assert three.found and np.isfinite(three.T_ref_obj).all()
    # the same volume up to float32 summation order (an untrained head amplifies it)
    np.testing.assert_allclose(three.T_ref_obj, flipped.T_ref_obj, atol=1e-3)
    assert not np.allclose(three.keypoints_ref, one.keypoints_ref)
    with pytest.raises(ValueError, match="queries, T_query_refs"):
        model.estimate_views(ref, queries, poses[:2])
    with pytest.raises(ValueError, match=r"T_query_refs\[1\]"):
        model.estimate_views(ref, queries[:2], [poses[0], np.eye(4)])
    concat = TwoViewEstimator(EstimatorConfig.preset("tiny"), box).eval()
    ref_c = inference.encode_reference(concat, ref_view, ref.center_ref)
    with pytest.raises(ValueError, match="at most 1 query view"):
        concat.estimate_views(ref_c, queries[:2], poses[:2])


def test_init_from_refuses_an_incompatible_file(box, tmp_path):
    other = TwoViewEstimator(EstimatorConfig.preset("tiny", head_hidden=4), box)
    other.save(tmp_path / "other.pt")
    model = TwoViewEstimator(EstimatorConfig.preset("tiny", query_fusion="mean_var"), box)
    with pytest.raises(ValueError, match="only input channels may grow"):
        init_from(model, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="no file"):
        init_from(model, tmp_path / "missing.pt")
    torch.save({"x": torch.zeros(1)}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not an estimator file"):
        init_from(model, tmp_path / "foreign.pt")


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory):
    return make_tiny_bop(tmp_path_factory.mktemp("tinybop_mv"), n_train=3, n_test=1, n_views=4)


def test_dataset_draws_extra_views_of_the_same_scene(tiny_root, box):
    from estimator.data import PairDataset

    cfg = EstimatorConfig.preset("tiny")
    ds = PairDataset(tiny_root / "train", OBJ_ID, (cfg.image_width, cfg.image_height),
                     roi=cfg.roi_spec(0.1), extra_queries=2)  # fmt: skip
    torch.manual_seed(0)
    counts = set()
    for i in range(len(ds)):
        s = ds[i]
        assert s.extra_rgb.shape == (2, 3, cfg.image_height, cfg.image_width)
        k = int(s.extra_valid.sum())
        counts.add(k)
        assert list(s.extra_valid) == [True] * k + [False] * (2 - k)  # filled from slot 0
        for e in range(k):
            T = s.extra_T_query_ref[e].double().numpy()
            geometry.check_rigid("T", T)
            assert s.extra_rgb[e].abs().sum() > 0
        assert torch.all(s.extra_rgb[k:] == 0)
    assert counts == {0, 1, 2}  # 4 views a scene: up to 2 others
    two = PairDataset(tiny_root / "train", OBJ_ID, (64, 48), roi=cfg.roi_spec(0.1))
    assert two[0].extra_rgb.shape[0] == 0
    with pytest.raises(ValueError, match="extra_queries"):
        PairDataset(tiny_root / "train", OBJ_ID, (64, 48), extra_queries=1)


def test_n_view_training_runs_from_a_warm_start(tiny_root, tmp_path):
    base = dict(
        data=(str(tiny_root / "train"),), obj_id=OBJ_ID, preset="tiny", steps=2, batch_size=2,
        val_every=2, ckpt_every=1, val_scenes=1, val_max_pairs=1, warmup_steps=1, progress=False,
        threads=1,
    )  # fmt: skip
    train(TrainConfig(**base, out_dir=str(tmp_path / "two")))
    cfg = TrainConfig(
        **base, out_dir=str(tmp_path / "n"), estimator={"query_fusion": "mean_var"},
        extra_queries=2, init_from=str(tmp_path / "two" / "estimator.pt"),
    )  # fmt: skip
    res = train(cfg)
    assert res.final_step == 2
    model = TwoViewEstimator.load(tmp_path / "n" / "estimator.pt")
    assert model.config.query_fusion == "mean_var" and model.max_query_views is None
    with pytest.raises(ValueError, match="query_fusion: mean_var"):
        TrainConfig(**base, out_dir=str(tmp_path / "x"), extra_queries=1)
