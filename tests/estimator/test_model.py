import dataclasses
import math

import cv2
import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from estimator import geometry
from estimator.features import normalize_rgb
from estimator.imaging import crop_with_K
from estimator.model import (
    CHECKPOINT_FORMAT,
    EstimatorConfig,
    EstimatorInput,
    EstimatorTargets,
    StoredObject,
    TwoViewEstimator,
    inference,
)
from estimator.objects import ObjectModel
from estimator.types import Estimate, View
from tests.estimator.conftest import BOX_EXTENTS as EXTENTS

# ----------------------------------------------------------------------------- synthetic data
# A box with six coloured faces, drawn with cv2.fillPoly in two pinhole cameras (no MuJoCo).

_FACES = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
_COLORS = [
    (230, 40, 40),
    (40, 230, 40),
    (40, 40, 230),
    (230, 230, 40),
    (230, 40, 230),
    (40, 230, 230),
]


def _corners(extents):
    signs = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    return signs * np.asarray(extents)  # (8, 3), corner i = 4 x_bit + 2 y_bit + z_bit


def render_box(extents, T_cam_obj, K, size, rng):
    """(H, W, 3) uint8 image and (H, W) bool mask of the box over a noise background."""
    W, H = size
    img = rng.integers(60, 120, (H // 4 + 1, W // 4 + 1, 3)).astype(np.uint8)
    img = cv2.resize(img, (W, H), interpolation=cv2.INTER_LINEAR)
    mask = np.zeros((H, W), np.uint8)
    corners = _corners(extents)
    P = geometry.transform_points(T_cam_obj, corners)  # (8, 3) camera frame
    uv, _ = geometry.project(P, K)
    for face, color in zip(_FACES, _COLORS, strict=True):
        idx = list(face)
        normal_cam = T_cam_obj[:3, :3] @ corners[idx].mean(0)  # outward for a centred box
        if np.dot(normal_cam, P[idx].mean(0)) >= 0:  # back face
            continue
        pts = np.round(uv[idx] * 16).astype(np.int32)
        cv2.fillPoly(img, [pts], color, lineType=cv2.LINE_AA, shift=4)
        cv2.fillPoly(mask, [pts], 1, shift=4)
    return img, mask.astype(bool)


def intrinsics(cfg):
    W, H = cfg.image_width, cfg.image_height
    f = 0.9 * W
    return np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1.0]])


def make_pairs(cfg, n, seed=0):
    """n synthetic pairs: query camera rotated 0.2-0.4 rad about the object's vertical axis."""
    rng = np.random.default_rng(seed)
    K = intrinsics(cfg)
    size = (cfg.image_width, cfg.image_height)
    out = {k: [] for k in ("ref", "query", "T_query_ref", "T_ref_obj", "mask_ref", "mask_query")}
    for i in range(n):
        c = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03), rng.uniform(0.55, 0.65)])
        T_ref_obj = geometry.make_transform(Rotation.random(random_state=seed + i).as_matrix(), c)
        angle = rng.uniform(0.2, 0.4) * rng.choice([-1, 1])
        R = Rotation.from_rotvec([0, angle, 0]).as_matrix()
        T_query_ref = geometry.invert_transform(geometry.make_transform(R, c - R @ c))
        ref, m_ref = render_box(EXTENTS, T_ref_obj, K, size, rng)
        query, m_query = render_box(EXTENTS, T_query_ref @ T_ref_obj, K, size, rng)
        for k, v in zip(out, (ref, query, T_query_ref, T_ref_obj, m_ref, m_query), strict=True):
            out[k].append(v)
    return {k: np.stack(v) for k, v in out.items()}, K


def to_batch(model, pairs, K, center_offset=(0.03, -0.02, 0.04)):
    f32 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    B = len(pairs["ref"])
    T_ref_obj = f32(pairs["T_ref_obj"])
    center_obj = model.keypoints_obj[-1].expand(B, 1, 3)
    center = geometry.transform_points(T_ref_obj, center_obj)[:, 0] + f32(center_offset)
    inp = EstimatorInput(
        normalize_rgb(pairs["ref"]),
        normalize_rgb(pairs["query"]),
        f32([K] * B),
        f32(pairs["T_query_ref"]),
        center,
    )
    tgt = EstimatorTargets(
        T_ref_obj, torch.as_tensor(pairs["mask_ref"]), torch.as_tensor(pairs["mask_query"])
    )
    return inp, tgt


@pytest.fixture(scope="module")
def other_box():
    return ObjectModel.from_mesh(trimesh.creation.box(extents=(0.1, 0.05, 0.05)), name="other")


@pytest.fixture
def tiny(box):
    torch.manual_seed(0)
    return TwoViewEstimator(EstimatorConfig.preset("tiny"), box).eval()


def _set_mask_bias(model, value):
    with torch.no_grad():
        model.feature_net.seg_head.weight.zero_()
        model.feature_net.seg_head.bias.fill_(value)


# ----------------------------------------------------------------------------- config


def test_presets():
    paper = EstimatorConfig.preset("paper")
    assert (paper.image_width, paper.image_height) == (640, 480)
    assert paper.coarse_shape == (60, 60, 60) and paper.coarse_spacing == 0.01
    assert math.isclose(paper.coarse_shape[0] * paper.coarse_spacing, 0.6)
    shape, spacing = paper.fine_grid(0.2)
    assert spacing == 0.005 and shape == (60, 60, 60)  # 1.5 * 0.2 m / 0.5 cm
    fast = EstimatorConfig.preset("fast")
    assert fast.coarse_shape == (16, 16, 16)
    assert math.isclose(fast.coarse_shape[0] * fast.coarse_spacing, 0.48)  # 3 cm cells
    shape, spacing = fast.fine_grid(0.1)
    assert shape == (16, 16, 16) and math.isclose(spacing, 1.5 * 0.1 / 16)
    assert EstimatorConfig.preset("fast", use_fine=False).use_fine is False
    with pytest.raises(ValueError, match="name"):
        EstimatorConfig.preset("huge")
    with pytest.raises(ValueError, match="solver"):
        EstimatorConfig(solver="icp")
    with pytest.raises(ValueError, match="fine_shape"):
        EstimatorConfig(fine_spacing=0.01)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.image_width = 1  # type: ignore[misc]
    assert EstimatorConfig.from_dict(paper.to_dict()) == paper


def test_every_config_field_has_a_docstring():
    import ast
    import inspect

    import estimator.model as m

    tree = ast.parse(inspect.getsource(m.EstimatorConfig))
    body = tree.body[0].body
    documented = {
        a.target.id
        for a, nxt in zip(body, body[1:], strict=False)
        if isinstance(a, ast.AnnAssign)
        and isinstance(nxt, ast.Expr)
        and isinstance(nxt.value, ast.Constant)
    }
    fields = {f.name for f in dataclasses.fields(EstimatorConfig)}
    assert fields <= documented


# ----------------------------------------------------------------------------- forward / loss


def test_forward_and_loss_are_finite(box):
    cfg = EstimatorConfig.preset("tiny")
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, box).train()
    pairs, K = make_pairs(cfg, 2)
    inp, tgt = to_batch(model, pairs, K)
    out = model(inp)
    N, B = cfg.num_keypoints, 2
    assert out.coarse.log_probs.shape == (B, N, *cfg.coarse_shape)
    assert out.fine.log_probs.shape == (B, N, *model.fine_shape)
    assert out.T_ref_obj.shape == (B, 4, 4)
    assert out.ref.full.shape == (B, cfg.full_channels, cfg.image_height, cfg.image_width)
    # The coarse grid is centred on the given centre, the fine one on the coarse object centre.
    assert torch.allclose(out.coarse.cells.mean((1, 2, 3)), inp.center_ref, atol=1e-6)
    c_obj = model.keypoints_obj[-1].expand(B, 1, 3)
    fine_center = geometry.transform_points(out.coarse.solver.T_ref_obj, c_obj)[:, 0]
    assert torch.allclose(out.fine.cells.mean((1, 2, 3)), fine_center, atol=1e-5)
    terms = model.loss(out, tgt)
    for name, v in terms._asdict().items():
        assert v.ndim == 0 and torch.isfinite(v), name
    terms.total.backward()
    assert all(p.grad is not None for p in model.parameters() if p.requires_grad)


@pytest.mark.parametrize("grad", [False, True])
def test_fine_center_gradient_path(box, grad):
    """``fine_center_grad``: the fine losses reach the coarse head through the fine grid's
    centre (the coarse pose) only when asked to; detached, they do not."""
    cfg = EstimatorConfig.preset("tiny", fine_center_grad=grad)
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, box).train()
    pairs, K = make_pairs(cfg, 2)
    inp, tgt = to_batch(model, pairs, K)
    terms = model.loss(model(inp), tgt)
    (terms.pose_fine + terms.keypoint_fine).backward()
    g = sum(float(p.grad.abs().sum()) for p in model.coarse_head.parameters() if p.grad is not None)
    assert (g > 0) == grad


def test_feature_registration_changes_only_the_quarter_sampling(box):
    """The "strided" registration moves the quarter samples onto the stem's grid."""
    torch.manual_seed(0)
    a = TwoViewEstimator(EstimatorConfig.preset("tiny"), box).eval()
    b = TwoViewEstimator(EstimatorConfig.preset("tiny", feature_registration="strided"), box)
    b.load_state_dict(a.state_dict())
    b.eval()
    assert a.sampled_registration() is None
    assert b.sampled_registration() == [(1.0, 0.0), (4.0, 0.0), (1.0, 0.0)]
    pairs, K = make_pairs(a.config, 1)
    inp, _ = to_batch(a, pairs, K)
    with torch.no_grad():
        la, lb = a(inp).coarse.log_probs, b(inp).coarse.log_probs
    assert not torch.allclose(la, lb)
    with pytest.raises(ValueError, match="feature_registration"):
        EstimatorConfig(feature_registration="bilinear")


def test_config_from_an_old_file_keeps_its_training_choices(monkeypatch):
    from estimator.model import config as config_module

    new = ("kl_direction", "kl_keypoint_reduction", "feature_registration", "fine_center_grad")
    d = EstimatorConfig.preset("fast").to_dict()
    for k in (*new, "objective"):
        d.pop(k)
    old = EstimatorConfig.from_dict(d)
    assert (old.kl_direction, old.kl_keypoint_reduction) == ("target_first", "mean")
    assert old.feature_registration == "resized" and old.fine_center_grad is False
    assert old.objective == "joint"
    # the missing fields come from LEGACY_DEFAULTS, not from the current defaults
    monkeypatch.setitem(config_module.LEGACY_DEFAULTS, "feature_registration", "strided")
    assert EstimatorConfig.from_dict(d).feature_registration == "strided"
    assert EstimatorConfig().feature_registration == "resized"


@pytest.mark.parametrize("override", [{"use_fine": False}, {"solver": "svd"}])
def test_variants(box, override):
    cfg = EstimatorConfig.preset("tiny", **override)
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, box)
    pairs, K = make_pairs(cfg, 2)
    inp, tgt = to_batch(model, pairs, K)
    out = model(inp)
    if not cfg.use_fine:
        assert out.fine is None and out.T_ref_obj is out.coarse.solver.T_ref_obj
    terms = model.loss(out, tgt)
    assert all(torch.isfinite(v) for v in terms)
    if not cfg.use_fine:
        assert terms.kl_fine == 0 and terms.pose_fine == 0


def test_initial_center_is_the_mask_centroid_at_the_prior_depth(tiny):
    cfg = tiny.config
    K = torch.as_tensor(intrinsics(cfg), dtype=torch.float32)[None]
    logits = torch.full((1, 1, cfg.image_height, cfg.image_width), -10.0)
    logits[0, 0, 10:15, 20:29] = 10.0  # centroid (u, v) = (24, 12)
    c = tiny.initial_center(logits, K)[0]
    fx, cx, cy = K[0, 0, 0], K[0, 0, 2], K[0, 1, 2]
    z = cfg.prior_depth
    assert torch.allclose(c, torch.tensor([(24 - cx) / fx * z, (12 - cy) / fx * z, z]), atol=1e-5)
    empty = tiny.initial_center(torch.full_like(logits, -10.0), K)[0]  # -> principal ray
    assert torch.allclose(empty, torch.tensor([0.0, 0.0, z]), atol=1e-6)


def test_tiny_model_overfits_synthetic_pairs(box):
    cfg = EstimatorConfig.preset("tiny")
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, box).train()
    pairs, K = make_pairs(cfg, 2)
    inp, tgt = to_batch(model, pairs, K)
    opt = torch.optim.Adam(model.parameters(), lr=5e-3)
    first = last = None
    for _ in range(60):  # ~25 steps of ~0.06 s on an idle 2-core CPU
        terms = model.loss(model(inp), tgt)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        last = float(terms.total.detach())
        first = last if first is None else first
        if last < first / 12:
            break
    assert last < first / 10, (first, last)


# ----------------------------------------------------------------------------- predict


def _pair_np(cfg):
    pairs, K = make_pairs(cfg, 1, seed=5)
    return pairs["ref"][0], pairs["query"][0], K, pairs["T_query_ref"][0]


def test_predict_returns_a_valid_estimate(tiny):
    _set_mask_bias(tiny, 10.0)
    ref, query, K, T = _pair_np(tiny.config)
    est = tiny.predict(ref, query, K, T)
    assert isinstance(est, Estimate) and est.found
    assert est.T_ref_obj.shape == (4, 4) and est.T_ref_obj.dtype == np.float64
    geometry.check_rigid("T_ref_obj", est.T_ref_obj, atol=1e-6)
    assert est.keypoints_ref.shape == (9, 3) and est.keypoint_spread.shape == (9,)
    assert 0.0 <= est.confidence <= 1.0
    # The protocol's two calls (reference encoded once) give the same estimate.
    eye = np.eye(4)
    encoded = tiny.encode_reference(View(ref, K, eye))
    again = tiny.estimate(encoded, View(query, K, eye), T)
    np.testing.assert_allclose(again.T_ref_obj, est.T_ref_obj, atol=1e-5)
    assert not tiny.training  # predict restores the mode


def test_reference_crop_does_not_depend_on_the_image_resolution(tiny):
    """The crop around a centre has the same intrinsics and pixels at 1x and at 2x."""
    _set_mask_bias(tiny, 10.0)
    ref, _, K, _ = _pair_np(tiny.config)
    ref = cv2.GaussianBlur(ref, (0, 0), 3.0)  # smooth: bilinear sampling at both sizes agrees
    big = cv2.resize(ref, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
    K_big = geometry.scale_intrinsics(K, 2.0)
    center = np.array([0.01, -0.02, 0.6])
    small_ref = inference.encode_reference(tiny, View(ref, K, np.eye(4)), center)
    big_ref = inference.encode_reference(tiny, View(big, K_big, np.eye(4)), center)
    np.testing.assert_allclose(small_ref.features.K, big_ref.features.K, atol=1e-9)
    box_small, box_big = np.array(small_ref.features.box), np.array(big_ref.features.box)
    np.testing.assert_allclose(box_big, 2 * box_small + 0.5, atol=1e-9)  # pixel centres
    crop_small, _ = crop_with_K(ref, K, small_ref.features.box, tiny.image_size)
    crop_big, _ = crop_with_K(big, K_big, big_ref.features.box, tiny.image_size)
    assert np.abs(crop_small.astype(int) - crop_big.astype(int)).mean() < 2.0


def test_empty_mask_is_not_found(tiny):
    _set_mask_bias(tiny, -10.0)
    ref, query, K, T = _pair_np(tiny.config)
    black = np.zeros_like(ref)
    est = tiny.predict(black, black, K, T)
    assert est.found is False and est.confidence == 0.0
    assert np.all(np.isfinite(est.T_ref_obj)) and np.all(np.isfinite(est.keypoints_ref))
    np.testing.assert_allclose(est.keypoints_ref[-1], [0, 0, tiny.config.prior_depth], atol=1e-6)


def test_predict_rejects_bad_inputs(tiny):
    ref, query, K, T = _pair_np(tiny.config)
    singular = K.copy()
    singular[0, 0] = 1e-20  # positive but singular
    non_rigid = T.copy()
    non_rigid[:3, :3] *= 1.1
    cases = {
        "ref_rgb": dict(ref_rgb=ref[..., 0]),
        "query_rgb": dict(query_rgb=query.astype(np.float32)),
        "query_rgb ": dict(query_rgb=query[:-2]),
        "K": dict(K=np.where(np.eye(3, dtype=bool), np.nan, K)),
        "K ": dict(K=singular),
        "K  ": dict(K=K[:2]),
        "T_query_ref": dict(T_query_ref=non_rigid),
        "T_query_ref ": dict(T_query_ref=np.eye(4)),  # zero baseline
        "center": dict(center=np.array([0.0, np.inf, 0.5])),
    }
    base = dict(ref_rgb=ref, query_rgb=query, K=K, T_query_ref=T)
    for name, change in cases.items():
        with pytest.raises(ValueError, match=name.strip()):
            tiny.predict(**{**base, **change})


# ----------------------------------------------------------------------------- save / load


def test_save_load_round_trip(tiny, box, other_box, tmp_path):
    _set_mask_bias(tiny, 10.0)
    path = tmp_path / "ckpt" / "est.pt"
    tiny.save(path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["est.pt"]  # no temp file left
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == CHECKPOINT_FORMAT and raw["object"]["name"] == "box"
    ref, query, K, T = _pair_np(tiny.config)
    before = tiny.predict(ref, query, K, T)
    for obj in (None, box):
        loaded = TwoViewEstimator.load(path, object_model=obj)
        assert loaded.config == tiny.config
        after = loaded.predict(ref, query, K, T)
        np.testing.assert_array_equal(after.T_ref_obj, before.T_ref_obj)
        assert after.confidence == before.confidence
    stand_in = TwoViewEstimator.load(path).object_model
    assert isinstance(stand_in, StoredObject) and stand_in.obj_id == 3
    np.testing.assert_allclose(stand_in.keypoints, box.keypoints)
    assert stand_in.diameter == box.diameter and stand_in.is_symmetric == box.is_symmetric
    with pytest.raises(ValueError, match="checkpoint is for object 'box'"):
        TwoViewEstimator.load(path, object_model=other_box)


def test_load_rejects_truncated_and_foreign_files(tiny, tmp_path):
    path = tmp_path / "est.pt"
    tiny.save(path)
    data = path.read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated"):
        TwoViewEstimator.load(truncated)
    foreign = tmp_path / "foreign.pt"
    torch.save({"format": "something/else", "state_dict": {}}, foreign)
    with pytest.raises(ValueError, match="something/else"):
        TwoViewEstimator.load(foreign)
    with pytest.raises(ValueError, match="no checkpoint"):
        TwoViewEstimator.load(tmp_path / "missing.pt")


def test_vertex_loss_equals_the_masked_mean_over_the_full_field(tiny):
    from estimator.features import vertex_field_target
    from estimator.model.losses import view_losses

    cfg = tiny.config
    pairs, K = make_pairs(cfg, 2)
    inp, tgt = to_batch(tiny, pairs, K)
    with torch.no_grad():
        feats = tiny.feature_net(inp.ref_rgb)
        kp = geometry.transform_points(tgt.T_ref_obj, tiny.keypoints_obj.expand(2, -1, -1))
        _, vertex = view_losses(feats, tgt.mask_ref, kp, inp.K)
        uv, _ = geometry.project(kp, inp.K)
        target = vertex_field_target(uv, cfg.image_height, cfg.image_width)
        diff = torch.nn.functional.smooth_l1_loss(feats.vertex_field, target, reduction="none")
        m = tgt.mask_ref[:, None].float()
        expected = (diff * m).sum() / (m.sum() * diff.shape[1])
    assert torch.allclose(vertex, expected, rtol=1e-5)


FLIP = np.diag([-1.0, -1.0, 1.0, 1.0])
"""180 degrees about the box's z axis: the symmetric test box's one non-trivial symmetry."""


def _symmetric_box_batch(cfg):
    """A seeded model of the box with symmetries (identity, FLIP), a batch of two pairs, and
    its targets with the reference pose replaced by the flipped twin: (model, inp, tgt, flipped)."""
    sym_box = ObjectModel.from_mesh(
        trimesh.creation.box(extents=EXTENTS), name="sym", symmetries=np.stack([np.eye(4), FLIP])
    )
    torch.manual_seed(0)
    model = TwoViewEstimator(cfg, sym_box).eval()
    pairs, K = make_pairs(cfg, 2)
    inp, tgt = to_batch(model, pairs, K)
    flipped = tgt._replace(T_ref_obj=tgt.T_ref_obj @ torch.tensor(FLIP, dtype=torch.float32))
    return model, inp, tgt, flipped


def test_symmetric_object_loss_is_the_same_for_every_equivalent_truth():
    cfg = EstimatorConfig.preset("tiny")
    model, inp, tgt, flipped = _symmetric_box_batch(cfg)
    with torch.no_grad():
        out = model(inp)
        a = model.loss(out, tgt)
        b = model.loss(out, flipped)
    for name in ("pose_coarse", "keypoint_coarse", "kl_coarse", "pose_fine", "keypoint_fine"):
        assert torch.allclose(getattr(a, name), getattr(b, name), rtol=1e-4, atol=1e-6), name
    # Without the symmetry the flipped truth is a different target.
    plain = TwoViewEstimator(
        cfg, ObjectModel.from_mesh(trimesh.creation.box(extents=EXTENTS), name="plain")
    ).eval()
    with torch.no_grad():
        out_p = plain(inp)
        assert not torch.allclose(
            plain.loss(out_p, tgt).kl_coarse, plain.loss(out_p, flipped).kl_coarse
        )


def test_load_refuses_a_file_that_does_not_match_its_manifest(tmp_path):
    import trimesh

    from estimator import manifest
    from estimator.model import EstimatorConfig, TwoViewEstimator
    from estimator.objects import ObjectModel

    obj = ObjectModel.from_mesh(trimesh.creation.box((0.1, 0.06, 0.04)), name="box")
    path = tmp_path / "est.pt"
    TwoViewEstimator(EstimatorConfig.preset("tiny"), obj).save(path)
    manifest.record(path, command="test")
    TwoViewEstimator.load(path)  # matches: loads
    with open(path, "ab") as f:
        f.write(b"\0")
    with pytest.raises(ValueError, match="does not match"):
        TwoViewEstimator.load(path)


def test_predict_refuses_intrinsics_for_another_resolution():
    import trimesh

    from estimator.model import EstimatorConfig, TwoViewEstimator
    from estimator.objects import ObjectModel

    obj = ObjectModel.from_mesh(trimesh.creation.box((0.1, 0.06, 0.04)), name="box")
    est = TwoViewEstimator(EstimatorConfig.preset("tiny"), obj)
    rgb = np.zeros((48, 64, 3), np.uint8)
    K_big = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])  # for 640x480
    T = np.eye(4)
    T[0, 3] = 0.1
    with pytest.raises(ValueError, match="K: principal point"):
        est.predict(rgb, rgb, K_big, T)


def test_canonical_pose_is_one_member_of_each_symmetry_class():
    from estimator.model.losses import canonical_pose

    flip = torch.tensor(FLIP)
    syms = torch.stack([torch.eye(4, dtype=torch.float64), flip])
    T = torch.eye(4, dtype=torch.float64).repeat(64, 1, 1)
    T[:, :3, :3] = torch.as_tensor(Rotation.random(64, random_state=0).as_matrix())
    T[:, :3, 3] = torch.randn(64, 3, dtype=torch.float64)
    a, b = canonical_pose(T, syms), canonical_pose(T @ flip, syms)
    assert torch.allclose(a, b)  # the same member from either twin
    assert ((a == T).all((1, 2)) | (a == T @ flip).all((1, 2))).all()  # and one of them
    trace = lambda M: M[:, :3, :3].diagonal(dim1=-2, dim2=-1).sum(-1)  # noqa: E731
    assert (trace(a) >= torch.maximum(trace(T), trace(T @ flip)) - 1e-12).all()
    assert torch.equal(canonical_pose(T, syms[:1]), T)  # no symmetries: unchanged


@pytest.mark.parametrize("setting", ["as_rendered", "canonical"])
def test_canonical_view_targets_do_not_depend_on_the_rendered_twin(setting):
    cfg = dataclasses.replace(EstimatorConfig.preset("tiny"), view_keypoint_symmetry=setting)
    model, inp, tgt, flipped = _symmetric_box_batch(cfg)
    with torch.no_grad():
        out = model(inp)
        a = model.loss(out, tgt)
        b = model.loss(out, flipped)
    same = torch.allclose(a.vertex, b.vertex, rtol=1e-5, atol=1e-7)
    assert same == (setting == "canonical"), (a.vertex, b.vertex)
    assert torch.isfinite(a.vertex) and a.vertex > 0


def test_view_keypoint_symmetry_rejects_unknown_values():
    with pytest.raises(ValueError, match="view_keypoint_symmetry"):
        dataclasses.replace(EstimatorConfig.preset("tiny"), view_keypoint_symmetry="nearest")
