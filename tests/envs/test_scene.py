import cv2
import mujoco
import numpy as np
import pytest
import trimesh

from envs.camera import look_at
from envs.scene import SceneConfig, TabletopScene
from estimator.geometry import invert_transform, mujoco_to_opencv_camera, project, transform_points
from estimator.objects import ObjectModel

W, H = 128, 96
SMALL = SceneConfig(width=W, height=H)


@pytest.fixture(scope="module")
def scene():
    s = TabletopScene("mug", SMALL)
    yield s
    s.close()


@pytest.fixture(scope="module")
def empty_scene():
    s = TabletopScene("mug", SceneConfig(width=W, height=H, max_distractors=0))
    yield s
    s.close()


def _silhouette(scene, view):
    """Our own rasterisation of the projected target mesh (cv2: integer coords = pixel centres)."""
    uv, _ = project(transform_points(view.T_cam_obj, scene.target.mesh.vertices), view.K)
    tris = np.round(uv[scene.target.mesh.faces] * 256).astype(np.int32)
    sil = np.zeros((view.height, view.width), np.uint8)
    cv2.fillPoly(sil, list(tris), 1, shift=8)
    return sil.astype(bool)


def _centroid(mask):
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.08, -0.05, 0.0), (-0.06, 0.07, 0.02)])
def test_intrinsics_match_mujoco_rendering(empty_scene, offset):
    """K and T_cam_obj put the projected mesh where MuJoCo draws it (sub-pixel centroid)."""
    c = empty_scene.target_center_world
    view = empty_scene.render(look_at(c + [0.25, 0.2, 0.35], c + np.array(offset)))
    assert view.mask.sum() > 200
    sil = _silhouette(empty_scene, view)
    # a half-pixel error in (cx, cy) or a 1 % error in f (target ~30 px off-centre) fails this
    np.testing.assert_allclose(_centroid(view.mask), _centroid(sil), atol=0.15)
    assert (view.mask & sil).sum() >= 0.97 * view.mask.sum()


def test_target_centre_projects_to_image_centre(scene):
    view = scene.render(scene.sample_camera(np.random.default_rng(1)), with_depth=False)
    uv, z = project(transform_points(view.T_cam_obj, scene.target.center[None]), view.K)
    np.testing.assert_allclose(uv[0], [(W - 1) / 2, (H - 1) / 2], atol=1e-6)
    assert view.mask[H // 2, W // 2] or view.mask[(H - 1) // 2, (W - 1) // 2]


def _check_visible_points_in_mask(view, points_obj, T_world_obj):
    """Points whose depth matches the depth image (within 5 mm) lie in mask_visib.

    Points within 5 mm of the table top are left out: there the table's own depth matches.
    """
    points_obj = points_obj[transform_points(T_world_obj, points_obj)[:, 2] > 0.005]
    uv, z = project(transform_points(view.T_cam_obj, points_obj), view.K)
    px = np.round(uv).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < view.width) & (px[:, 1] >= 0) & (px[:, 1] < view.height)
    px, z = px[inside], z[inside]
    visible = np.abs(view.depth[px[:, 1], px[:, 0]] - z) < 0.005
    # a point on the silhouette may round to the pixel next to the mask: allow 1 pixel
    near_visib = cv2.dilate(view.mask_visib.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    near_full = cv2.dilate(view.mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    exact = view.mask_visib[px[:, 1], px[:, 0]][visible]
    assert exact.mean() >= 0.95
    return (
        int(visible.sum()),
        near_visib[px[:, 1], px[:, 0]][visible],
        near_full[px[:, 1], px[:, 0]],
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_visible_model_points_land_in_visible_mask(scene, seed):
    scene.reset(seed)
    rng = np.random.default_rng(seed)
    n_checked = 0
    for _ in range(3):
        view = scene.render(scene.sample_camera(rng))
        n_kp, kp_in, _ = _check_visible_points_in_mask(
            view, scene.target.keypoints, scene.T_world_obj
        )
        assert kp_in.all(), "a visible keypoint projects outside mask_visib"
        n_pts, pts_in, amodal = _check_visible_points_in_mask(
            view, scene.target.points, scene.T_world_obj
        )
        assert pts_in.all()
        assert amodal.all()  # every model point projects into the full mask
        n_checked += n_kp
    assert n_checked >= 3  # the test is not vacuous


def test_mask_contains_visible_mask_and_visib_fract(scene):
    rng = np.random.default_rng(5)
    fracts = []
    for seed in range(4):
        scene.reset(seed)
        view = scene.render(scene.sample_camera(rng, elevation_deg=(20, 35)))
        assert view.mask.dtype == bool and view.mask_visib.dtype == bool
        assert not (view.mask_visib & ~view.mask).any()
        assert view.visib_fract == pytest.approx(view.mask_visib.sum() / view.mask.sum())
        fracts.append(view.visib_fract)
    assert all(0.0 <= f <= 1.0 for f in fracts)


def test_unoccluded_target_is_fully_visible(empty_scene):
    c = empty_scene.target_center_world
    view = empty_scene.render(look_at(c + [0.0, 0.0, 0.5], c))
    assert view.visib_fract > 0.999


def test_view_types_and_shapes(scene):
    view = scene.render(scene.sample_camera(np.random.default_rng(0)))
    assert view.rgb.shape == (H, W, 3) and view.rgb.dtype == np.uint8
    assert view.depth.shape == (H, W) and view.depth.dtype == np.float32
    assert view.mask.shape == view.mask_visib.shape == (H, W)
    np.testing.assert_allclose(view.K, scene.K)
    np.testing.assert_allclose(view.T_cam_obj, view.T_cam_world @ scene.T_world_obj, atol=1e-12)
    rgb_only = scene.render(view.T_world_cam, with_depth=False, with_masks=False)
    assert rgb_only.depth is None and rgb_only.mask is None and rgb_only.visib_fract is None
    np.testing.assert_array_equal(rgb_only.rgb, view.rgb)
    np.testing.assert_array_equal(scene.render_rgb(view.T_world_cam), view.rgb)


def test_depth_of_table_plane(empty_scene):
    # straight down from 0.25 m over a clear part of the table: constant depth
    view = empty_scene.render(look_at([0.45, 0.3, 0.25], [0.45, 0.3, 0.0]))
    np.testing.assert_allclose(view.depth, 0.25, atol=1e-3)
    # oblique: ray-plane intersection per pixel
    view = empty_scene.render(look_at([0.45, 0.3, 0.3], [0.4, 0.25, 0.0]))
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    K = view.K
    rays_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((H, W))], -1)
    T_world_cam = view.T_world_cam
    rays_world = rays_cam @ T_world_cam[:3, :3].T
    depth = -T_world_cam[2, 3] / rays_world[..., 2]  # z of the ray (z_cam = 1) hitting z_world = 0
    np.testing.assert_allclose(view.depth, depth, atol=1e-3)


def test_camera_pose_matches_mujoco(scene):
    rng = np.random.default_rng(3)
    for _ in range(3):
        T_world_cam = scene.sample_camera(rng, jitter_m=0.02)
        view = scene.render(T_world_cam, with_depth=False, with_masks=False)
        cam = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_CAMERA, "cam")
        T_world_cam_mj = mujoco_to_opencv_camera(scene.data.cam_xpos[cam], scene.data.cam_xmat[cam])
        np.testing.assert_allclose(view.T_cam_world, invert_transform(T_world_cam_mj), atol=1e-12)
        np.testing.assert_allclose(view.T_world_cam, T_world_cam, atol=1e-9)
        assert scene.model.cam_fovy[cam] == pytest.approx(SMALL.fovy_deg)


def test_same_seed_same_scene_bit_for_bit(scene):
    T = look_at([0.35, -0.3, 0.4], [0.0, 0.0, 0.04])
    scene.reset(11)
    a, pose_a, active_a = scene.render(T), scene.T_world_obj, list(scene.active_distractors)
    scene.reset(12)
    b = scene.render(T)
    scene.reset(11)
    c, pose_c = scene.render(T), scene.T_world_obj
    assert active_a == scene.active_distractors
    np.testing.assert_array_equal(pose_a, pose_c)
    for field in ("rgb", "depth", "mask", "mask_visib"):
        np.testing.assert_array_equal(getattr(a, field), getattr(c, field))
    assert not np.array_equal(a.rgb, b.rgb)


def test_reset_reuses_the_compiled_model(scene):
    model, data, ngeom = scene.model, scene.data, scene.model.ngeom
    for seed in (20, 21):
        scene.reset(seed)
        assert scene.model is model and scene.data is data and scene.model.ngeom == ngeom


def test_reset_distractor_counts_and_settling():
    cfg = SceneConfig(width=W, height=H, min_distractors=2, max_distractors=3)
    with TabletopScene("drill", cfg) as s:
        assert "d_drill" not in s.pool_names and "d_mug" in s.pool_names
        for seed in range(3):
            s.reset(seed)
            assert 2 <= len(s.active_distractors) <= 3
            # target rests on the table top (z = 0) after settling
            verts = transform_points(s.T_world_obj, s.target.mesh.vertices)
            assert abs(verts[:, 2].min()) < 0.003
            T0 = s.T_world_obj
            mujoco.mj_step(s.model, s.data, 50)  # 0.1 s more: nothing moves
            mujoco.mj_forward(s.model, s.data)
            assert np.abs(s.T_world_obj[:3, 3] - T0[:3, 3]).max() < 2e-3
            qpos = s.data.joint("target_free").qpos[:3]
            np.testing.assert_allclose(qpos, s.T_world_obj[:3, 3])


def test_sample_camera_and_bad_input(scene):
    T = look_at([0.3, 0.3, 0.3], [1.0, 1.0, 0.3])  # looks away from the target
    assert not scene.sees_target(T)
    with pytest.raises(ValueError, match="looks at nothing"):
        scene.sample_camera(np.random.default_rng(0), jitter_m=50.0)
    with pytest.raises(ValueError, match="T_world_cam"):
        scene.render(np.ones((4, 4)))
    with pytest.raises(ValueError, match="seed"):
        scene.reset(-1)
    with pytest.raises(ValueError, match="width"):
        SceneConfig(width=0)
    with pytest.raises(ValueError, match="height"):
        SceneConfig(height=-5)
    with pytest.raises(ValueError, match="fovy_deg"):
        SceneConfig(fovy_deg=180.0)
    with pytest.raises(ValueError, match="min_distractors"):
        SceneConfig(min_distractors=3, max_distractors=1)
    with pytest.raises(ValueError, match="target"):
        TabletopScene(42, SMALL)
    with pytest.raises(ValueError, match="mug"):  # unknown name lists the valid ones
        TabletopScene("no-such-object", SMALL)


def test_custom_target_with_shadows_and_antialias():
    box = ObjectModel.from_mesh(
        trimesh.creation.box((0.08, 0.05, 0.04)), "testbox", rgba=(0.9, 0.2, 0.2, 1)
    )
    cfg = SceneConfig(width=W, height=H, shadows=True, antialias=True, max_distractors=2)
    with TabletopScene(box, cfg) as s:
        assert s.model.vis.quality.offsamples == 4 and s.model.light_castshadow.any()
        s.reset(4)
        view = s.render(s.sample_camera(np.random.default_rng(0)))
        assert view.mask.sum() > 100
        assert not (view.mask_visib & ~view.mask).any()
        _, pts_in, _ = _check_visible_points_in_mask(view, s.target.points, s.T_world_obj)
        assert pts_in.all()
    with pytest.raises(RuntimeError):
        s.render_rgb(view.T_world_cam)


def test_lmo_mesh_as_target(lmo_dir):
    obj = ObjectModel.from_bop(lmo_dir / "models", 1)
    with TabletopScene(obj, SceneConfig(width=W, height=H, max_distractors=2)) as s:
        s.reset(0)
        view = s.render(s.sample_camera(np.random.default_rng(0)))
        assert view.mask.sum() > 100
        n_kp, kp_in, _ = _check_visible_points_in_mask(view, obj.keypoints, s.T_world_obj)
        assert kp_in.all()
        # scanned colours: the target pixels are not all one colour
        assert view.rgb[view.mask_visib].std(axis=0).max() > 5
