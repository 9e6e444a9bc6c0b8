"""The StereoPose Gymnasium envs as a contract: checkers, determinism, vectorisation, geometry."""

from __future__ import annotations

import multiprocessing

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import envs  # noqa: F401  (registers the ids)
from envs.scene import SceneConfig
from envs.tabletop import TabletopEnv
from envs.variants import TabletopDiscreteEnv, TabletopSequentialEnv
from estimator import metrics
from estimator.geometry import (
    invert_transform,
    mujoco_to_opencv_camera,
    project,
    transform_points,
)

IDS = [
    "StereoPose/Tabletop-v0",
    "StereoPose/TabletopSequential-v0",
    "StereoPose/TabletopDiscrete-v0",
]
SMALL = SceneConfig(width=128, height=96)
KW = dict(estimator="analytic", scene_config=SMALL)


def _make(env_id: str = IDS[0], **kw):
    return gym.make(env_id, **{**KW, **kw})


@pytest.fixture(scope="module")
def env():
    e = _make()
    yield e
    e.close()


@pytest.fixture(scope="module")
def seq_env():
    e = _make(IDS[1])
    yield e
    e.close()


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return bool(a == b)


def _rollout(env_id: str, seed: int, actions):
    e = _make(env_id)
    try:
        out = [e.reset(seed=seed)]
        for a in actions:
            obs, r, term, trunc, info = e.step(a)
            out.append((obs, r, term, trunc, info))
            if term or trunc:
                break
        return out
    finally:
        e.close()


# ----------------------------------------------------------------------------- checkers


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_sb3_checkers(env_id):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    e = _make(env_id)
    try:
        gym_check(e.unwrapped, skip_render_check=False)
        sb3_check(e, warn=True)
    finally:
        e.close()


def test_spaces(env):
    u = env.unwrapped
    assert u.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)
    assert u.observation_space["ref"].shape == (64, 64, 3)
    assert u.observation_space["state"].shape == (8 + 9,)
    seq = TabletopSequentialEnv(**KW)
    disc = TabletopDiscreteEnv(**KW)
    try:
        assert seq.action_space.shape == (4,)
        assert disc.action_space == gym.spaces.Discrete(32)
    finally:
        seq.close()
        disc.close()


# ----------------------------------------------------------------------------- determinism


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_rollout_different_seed_differs(env_id):
    space = _make(env_id).action_space
    space.seed(3)
    actions = [space.sample() for _ in range(4)]
    a = _rollout(env_id, 11, actions)
    b = _rollout(env_id, 11, actions)
    c = _rollout(env_id, 12, actions)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert _same(x, y)
    assert not np.array_equal(a[0][0]["ref"], c[0][0]["ref"])
    assert a[1][4]["add"] != c[1][4]["add"]


# ----------------------------------------------------------------------------- vector envs
# Workers start from a forkserver with the env modules preloaded (a plain fork would inherit
# the parent's EGL context and can hang; spawn re-imports torch in every worker: slow).
multiprocessing.set_forkserver_preload(
    ["envs.tabletop", "envs.variants", "tests.envs.test_tabletop"]
)


def test_sync_and_async_vector_envs():
    kw = {**KW, "scene_config": SceneConfig(width=96, height=72)}
    for cls in (gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv):
        fns = [lambda: gym.make(IDS[0], **kw) for _ in range(2)]
        venv = cls(fns) if cls is gym.vector.SyncVectorEnv else cls(fns, context="forkserver")
        try:
            obs, _ = venv.reset(seed=[1, 2])
            assert obs["ref"].shape == (2, 64, 64, 3)
            terms = []
            for _ in range(4):  # next-step autoreset: terminal, reset, terminal, reset
                obs, r, term, trunc, info = venv.step(venv.action_space.sample())
                assert r.shape == (2,) and np.all(np.isfinite(r))
                terms.append(term.tolist())
                assert ("add" in info) == bool(term.all())
            assert terms == [[True, True], [False, False]] * 2
        finally:
            venv.close()


def _sb3_env_fn():
    return gym.make(IDS[2], estimator="analytic", scene_config=SceneConfig(width=96, height=72))


def test_sb3_subproc_vec_env():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([_sb3_env_fn, _sb3_env_fn], start_method="forkserver")
    try:
        obs = venv.reset()
        assert obs["state"].shape == (2, 17)
        for _ in range(3):
            obs, r, done, infos = venv.step(np.array([0, 5]))
            assert done.all() and np.all(np.isfinite(r)) and "add" in infos[0]
    finally:
        venv.close()


# ----------------------------------------------------------------------------- geometry


def test_camera_pose_in_info_matches_mujoco(env):
    u = env.unwrapped
    _, info0 = env.reset(seed=5)
    _, _, _, _, info = env.step(np.array([0.6, -0.3, 0.1], np.float32))
    scene = u.scene
    cam = scene._cam_id  # the scene's single render camera, left at the last (query) render
    T_mj = mujoco_to_opencv_camera(scene.data.cam_xpos[cam], scene.data.cam_xmat[cam])
    np.testing.assert_allclose(info["T_world_cam_query"], T_mj, atol=1e-9)
    # The query camera sits at the reference centre + displacement and fixates the estimated
    # centre (its optical axis passes through it).
    eye = transform_points(info["T_world_cam_ref"], info["displacement_ref"][None])[0]
    np.testing.assert_allclose(info["T_world_cam_query"][:3, 3], eye, atol=1e-6)
    center_w = transform_points(info["T_world_cam_ref"], info0["center_init_ref"][None])
    uv, z = project(transform_points(invert_transform(info["T_world_cam_query"]), center_w), u.K)
    np.testing.assert_allclose(uv[0], u.K[:2, 2], atol=1e-5)
    assert z[0] > 0
    # The relative pose and the ground truth are consistent with the world poses.
    T_q_ref = invert_transform(info["T_world_cam_query"]) @ info["T_world_cam_ref"]
    np.testing.assert_allclose(info["T_query_ref"], T_q_ref, atol=1e-9)
    T_ref_obj = invert_transform(info["T_world_cam_ref"]) @ scene.T_world_obj
    np.testing.assert_allclose(info["T_ref_obj_gt"], T_ref_obj, atol=1e-9)
    assert info["baseline_m"] == pytest.approx(np.linalg.norm(info["displacement_ref"]))


def test_ground_truth_pose_projects_onto_the_visible_mask(env):
    u = env.unwrapped
    for seed in range(3):
        env.reset(seed=seed)
        ref = u._ref
        uv, z = project(transform_points(ref.T_cam_obj, u.object_model.points), u.K)
        px = np.rint(uv).astype(int)
        h, w = ref.mask.shape
        inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h) & (z > 0)
        # the model points land on the (amodal) mask ...
        hit = ref.mask[px[inside, 1], px[inside, 0]]
        assert hit.mean() > 0.9
        # ... and the visible mask lies within the projected model's bounding box
        vs, us = np.nonzero(ref.mask_visib)
        assert us.size > 0
        lo, hi = px[inside].min(0) - 1, px[inside].max(0) + 1
        within = (us >= lo[0]) & (us <= hi[0]) & (vs >= lo[1]) & (vs <= hi[1])
        assert within.mean() > 0.99


# ----------------------------------------------------------------------------- reward, obs, info


@pytest.mark.parametrize("env_id", IDS)
def test_reward_terms_sum_to_reward(env_id):
    e = _make(env_id)
    try:
        e.reset(seed=0)
        u = e.unwrapped
        for _ in range(6):
            _, r, term, trunc, info = e.step(e.action_space.sample())
            terms = info["reward_success"] + info["reward_dense"] + info["reward_move"]
            assert r == pytest.approx(terms, abs=1e-12)
            assert info["reward_move"] == pytest.approx(-u.move_cost * info["travel_m"])
            assert info["estimator_kind"] == "analytic-surrogate"
            err = metrics.add_or_add_s(info["T_ref_obj_est"], info["T_ref_obj_gt"], u.object_model)
            assert info["add_or_add_s"] == pytest.approx(err, rel=1e-9)
            assert info["add_s"] == pytest.approx(
                metrics.add_s(
                    info["T_ref_obj_est"], info["T_ref_obj_gt"], metrics.eval_points(u.object_model)
                )
            )
            assert info["is_success"] == (err < 0.1 * u.object_model.diameter)
            if term or trunc:
                e.reset()
    finally:
        e.close()


def test_one_shot_reward_formula(env):
    u = env.unwrapped
    env.reset(seed=2)
    _, r, term, trunc, info = env.step(np.array([0.5, 0.0, 0.0], np.float32))
    d = u.object_model.diameter
    expected = float(info["is_success"]) - min(info["add"] / d, 1.0) - 0.1 * info["travel_m"]
    assert r == pytest.approx(expected)
    assert term  # (the registered TimeLimit(1) also reports truncated=True)
    assert info["travel_m"] == pytest.approx(info["baseline_m"])


def test_state_vector_composition(env):
    """state = [displacement (3), moves, confidence, spread (N), estimated centre (3)]: no GT."""
    u = env.unwrapped
    obs0, info0 = env.reset(seed=4)
    s0 = obs0["state"]
    np.testing.assert_array_equal(s0[:5], 0.0)
    np.testing.assert_array_equal(s0[5:14], 0.0)
    np.testing.assert_allclose(s0[14:], info0["center_init_ref"], atol=1e-6)
    np.testing.assert_array_equal(obs0["query"], obs0["ref"])  # before the first move
    obs, _, _, _, info = env.step(np.array([-0.4, 0.2, 0.0], np.float32))
    s = obs["state"]
    np.testing.assert_allclose(s[:3], info["displacement_ref"], atol=1e-6)
    assert s[3] == 1 and s[4] == pytest.approx(info["confidence"], abs=1e-6)
    est = u._result.estimate
    np.testing.assert_allclose(s[5:14], np.minimum(est.keypoint_spread, 1.0), atol=1e-6)
    c = transform_points(info["T_ref_obj_est"], u.object_model.center[None])[0]
    np.testing.assert_allclose(s[14:], c, atol=1e-6)
    assert not np.array_equal(obs["query"], obs["ref"])
    np.testing.assert_array_equal(obs["ref"], obs0["ref"])
    # The initial centre comes from the mask, not from the ground-truth pose.
    gt_center = transform_points(info["T_ref_obj_gt"], u.object_model.center[None])[0]
    assert np.linalg.norm(info0["center_init_ref"] - gt_center) > 1e-4


def test_render_shows_both_views(env):
    u = env.unwrapped
    env.reset(seed=1)
    h, w = u.scene.config.height, u.scene.config.width
    img0 = env.render()
    assert img0.shape == (h, 3 * w + 4, 3) and img0.dtype == np.uint8
    env.step(np.array([0.5, 0.0, 0.0], np.float32))
    img1 = env.render()
    assert img1.shape == img0.shape
    np.testing.assert_array_equal(img1[:, :w], img0[:, :w])  # the reference stays
    assert not np.array_equal(img1[:, w + 2 : 2 * w + 2], img0[:, w + 2 : 2 * w + 2])


# ----------------------------------------------------------------------------- sequential


def test_sequential_stop_truncation_and_telescoping_return(seq_env):
    u = seq_env.unwrapped
    seq_env.reset(seed=3)
    # a stop before the first move is ignored: the camera moves
    _, r1, term, trunc, info1 = seq_env.step(np.array([0.5, 0.0, 0.0, 1.0], np.float32))
    assert not term and not trunc and info1["step_index"] == 1 and info1["travel_m"] > 0
    _, r2, term, trunc, info2 = seq_env.step(np.array([0.5, -0.5, 0.0, -1.0], np.float32))
    assert not term and info2["step_index"] == 2
    _, r3, term, trunc, info3 = seq_env.step(np.array([0.0, 0.0, 0.0, 1.0], np.float32))
    assert term and not trunc and r3 == 0.0
    assert info3["add"] == info2["add"]
    d = u.object_model.diameter
    score = float(info2["is_success"]) - min(info2["add"] / d, 1.0)
    cost = 0.1 * (info1["travel_m"] + info2["travel_m"])
    assert r1 + r2 + r3 == pytest.approx(score + 1.0 - cost)
    # truncation through the registered TimeLimit after 4 moves
    seq_env.reset(seed=3)
    flags = [seq_env.step(np.array([0.3, 0.0, 0.0, -1.0], np.float32))[2:4] for _ in range(4)]
    assert flags[:3] == [(False, False)] * 3 and flags[3] == (False, True)
    assert seq_env.spec.max_episode_steps == 4


# ----------------------------------------------------------------------------- discrete


def test_discrete_candidates():
    e = _make(IDS[2])
    try:
        u = e.unwrapped
        cand = u.candidate_displacements
        assert cand.shape == (32, 3)
        np.testing.assert_allclose(
            np.unique(np.round(np.linalg.norm(cand, axis=1), 9)), [0.05, 0.1, 0.2, 0.3]
        )
        np.testing.assert_array_equal(cand[:, 2], 0.0)
        e.reset(seed=0)
        _, _, _, _, info = e.step(3)  # direction 0 (+x, horizontal), 0.3 m
        np.testing.assert_allclose(info["displacement_ref"], [0.3, 0.0, 0.0], atol=1e-9)
        e.reset(seed=0)
        for bad in (32, -1, 1.5, np.array([1, 2])):
            with pytest.raises(ValueError, match="action"):
                u.step(bad)
    finally:
        e.close()


# ----------------------------------------------------------------------------- bad input


def test_bad_actions_and_order():
    raw = TabletopEnv(**KW)
    try:
        with pytest.raises(RuntimeError, match="reset"):
            raw.step(np.zeros(3, np.float32))
        raw.reset(seed=0)
        for bad in (
            np.array([np.nan, 0, 0]),
            np.array([0, np.inf, 0]),
            np.zeros(4),
            np.zeros((1, 3)),
        ):
            with pytest.raises(ValueError, match="action"):
                raw.step(bad)
        raw.step(np.zeros(3, np.float32) + 0.5)
        with pytest.raises(RuntimeError, match="reset"):
            raw.step(np.zeros(3, np.float32))  # the episode has ended
    finally:
        raw.close()
    wrapped = _make()
    try:
        with pytest.raises(ResetNeeded):
            wrapped.step(np.zeros(3, np.float32))
    finally:
        wrapped.close()


def test_out_of_range_actions_are_clipped(env):
    env.reset(seed=8)
    _, r_big, _, _, info_big = env.step(np.array([5.0, -7.0, 0.0], np.float32))
    env.reset(seed=8)
    _, r_one, _, _, info_one = env.step(np.array([1.0, -1.0, 0.0], np.float32))
    assert _same(info_big, info_one) and r_big == r_one


def test_camera_stays_above_the_table_and_off_the_target(env):
    u = env.unwrapped
    for seed in range(4):
        env.reset(seed=seed)
        for a in ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]):  # image-down (lower), straight ahead
            env.reset(seed=seed)
            _, _, _, _, info = env.step(np.array(a, np.float32))
            eye = info["T_world_cam_query"][:3, 3]
            assert eye[2] >= u.min_camera_height - 1e-9
            assert np.linalg.norm(eye - u._center_world) >= u.min_camera_distance - 1e-9


def test_bad_settings():
    with pytest.raises(ValueError, match="obs_size"):
        TabletopEnv(obs_size=32, **KW)
    with pytest.raises(ValueError, match="max_baseline"):
        TabletopEnv(max_baseline=0.0, **KW)
    with pytest.raises(ValueError, match="object"):
        TabletopEnv(object="no-such-object", **KW)
    with pytest.raises(ValueError, match="estimator"):
        TabletopEnv(estimator=42, scene_config=SMALL)
    with pytest.raises(ValueError, match="render_mode"):
        TabletopEnv(render_mode="human", **KW)
    with pytest.raises(ValueError, match="aim_fraction"):
        TabletopEnv(aim_fraction=1.5, **KW)
    with pytest.raises(ValueError, match="elevation_deg"):
        TabletopEnv(elevation_deg=(30.0, 20.0), **KW)
    with pytest.raises(ValueError, match="localisation"):
        TabletopEnv(localisation="both", **KW)
    with pytest.raises(ValueError, match="localisation_scale"):
        TabletopEnv(localisation_scale=0.0, **KW)


def test_a_localisation_scale_reaches_the_shipped_estimator():
    from tests.conftest import REPO

    ckpt = REPO / "checkpoints" / "estimator-mug.pt"
    env = TabletopEnv(estimator=str(ckpt), localisation_scale=2)
    try:
        W, H = env.estimator.image_size
        assert env.estimator.localisation_scale == 2.0
        assert env.estimator.localisation_size == (2 * W, 2 * H)
        env.reset(seed=3_200_001)
        _, reward, _, _, info = env.step(np.array([0.15, 0.0, 0.0], np.float32))
        assert np.isfinite(reward) and np.isfinite(info["add"])
    finally:
        env.close()


@pytest.mark.parametrize("localisation", ["two-view", "components", "two-view-components"])
def test_a_localisation_reaches_the_shipped_estimator(localisation, monkeypatch):
    from estimator.model import starts as starts_module
    from tests.conftest import REPO

    ckpt = REPO / "checkpoints" / "estimator-mug.pt"
    env = TabletopEnv(estimator=str(ckpt), localisation=localisation)
    helper = {
        "two-view": "recentre_with_query",
        "components": "component_references",
        "two-view-components": "stereo_component_references",
    }[localisation]
    calls, real = [], getattr(starts_module, helper)
    monkeypatch.setattr(starts_module, helper, lambda *a, **k: calls.append(1) or real(*a, **k))
    try:
        assert env.estimator.localisation == localisation
        env.reset(seed=3_200_000)
        _, reward, _, _, info = env.step(np.array([0.15, 0.0, 0.0], np.float32))
        assert np.isfinite(reward) and np.isfinite(info["add"])
        assert calls  # the env's estimate ran the localisation (it gives the ref's own centre)
    finally:
        env.close()
    assert TabletopEnv(estimator=str(ckpt)).estimator.localisation == "reference"


def test_reference_camera_aim_fraction_and_roll():
    """aim_fraction / roll_deg: the reference camera comes from ``envs.viewpoints``."""
    e = TabletopEnv(aim_fraction=0.8, roll_deg=20.0, jitter_m=0.0, min_visib_ref=0.0, **KW)
    try:
        W, H = SMALL.width, SMALL.height
        offsets = []
        for seed in range(20):
            _, info = e.reset(seed=seed)
            c = e.scene.target_center_world
            p = transform_points(invert_transform(info["T_world_cam_ref"]), c[None])
            uv, _ = project(p, info["K"])
            offsets.append(uv[0] - [(W - 1) / 2, (H - 1) / 2])
        offsets = np.abs(np.array(offsets))
        assert offsets[:, 0].max() <= 0.4 * W + 1e-6 and offsets[:, 1].max() <= 0.4 * H + 1e-6
        assert offsets[:, 0].max() > 0.2 * W  # no longer at the image centre
    finally:
        e.close()


# ----------------------------------------------------------------------------- two-view estimator


def test_two_view_estimator_plugs_in_and_wrong_object_is_rejected(tmp_path):
    from envs.objects import builtin_object
    from estimator.model import EstimatorConfig, TwoViewEstimator

    cfg = EstimatorConfig.preset("tiny")
    est = TwoViewEstimator(cfg, builtin_object("mug"))
    e = TabletopEnv(estimator=est)
    try:
        assert (e.scene.config.width, e.scene.config.height) == (64, 48)
        e.reset(seed=0)
        obs, r, _, _, info = e.step(np.array([0.5, 0.0, 0.0], np.float32))
        assert info["estimator_kind"] == "two-view" and np.isfinite(r)
        assert obs["ref"].shape == (64, 64, 3)
    finally:
        e.close()
    path = tmp_path / "can.pt"
    TwoViewEstimator(cfg, builtin_object("can")).save(path)
    with pytest.raises(ValueError, match="object"):
        TabletopEnv(object="mug", estimator=str(path))
    with pytest.raises(ValueError, match="object"):
        TabletopEnv(object="mug", estimator=TwoViewEstimator(cfg, builtin_object("can")))


# ----------------------------------------------------------------------------- memory


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("VmRSS not found in /proc/self/status")


@pytest.mark.slow
def test_memory_is_stable_over_10000_analytic_steps():
    e = _make(IDS[0])
    try:
        e.reset(seed=0)
        for _ in range(200):  # warm-up: caches, allocator pools
            e.step(e.action_space.sample())
            e.reset()
        before = _rss_mb()
        for _ in range(10_000):
            e.step(e.action_space.sample())
            e.reset()
        growth = _rss_mb() - before
    finally:
        e.close()
    assert growth < 50.0, f"RSS grew by {growth:.1f} MB over 10,000 steps"


def test_zero_baseline_gives_no_estimate(env):
    u = env.unwrapped
    _, info0 = env.reset(seed=6)
    _, r, _, _, info = env.step(np.zeros(3, np.float32))
    assert info["baseline_m"] < 1e-9 and not info["found"] and info["confidence"] == 0.0
    # the placeholder pose: identity rotation with the object centre at the initial centre
    c = transform_points(info["T_ref_obj_est"], u.object_model.center[None])[0]
    np.testing.assert_allclose(c, info0["center_init_ref"], atol=1e-12)
    assert r == pytest.approx(info["reward_success"] + info["reward_dense"])


def test_try_displacements_scores_like_step_and_leaves_the_episode_unchanged():
    import gymnasium as gym

    kwargs = dict(estimator="analytic", scene_config=SceneConfig(width=96, height=72))
    env = gym.make("StereoPose/Tabletop-v0", **kwargs)
    cands = np.array([[0.1, 0.0, 0.0], [-0.2, 0.05, 0.0]])
    obs, _ = env.reset(seed=3)
    infos = env.unwrapped.try_displacements(cands)
    assert len(infos) == 2
    for info in infos:
        terms = info["reward_success"] + info["reward_dense"] + info["reward_move"]
        assert info["reward"] == pytest.approx(terms)
    # the same move taken afterwards gives the candidate's result (pose, noise draws, score)
    _, reward, terminated, _, info = env.step(cands[1] / env.unwrapped.max_baseline)
    np.testing.assert_allclose(info["T_world_cam_query"], infos[1]["T_world_cam_query"], atol=1e-9)
    np.testing.assert_allclose(info["travel_m"], infos[1]["travel_m"], atol=1e-12)
    assert info["add_or_add_s"] == pytest.approx(infos[1]["add_or_add_s"], rel=1e-9)
    assert reward == pytest.approx(infos[1]["reward"], rel=1e-9)
    assert terminated
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.try_displacements(cands)
    env.reset(seed=3)
    with pytest.raises(ValueError, match="max_baseline"):
        env.unwrapped.try_displacements(np.array([[1.0, 0.0, 0.0]]))
    env.close()


# ----------------------------------------------------------------------------- N views


def test_sequential_env_fuses_every_view_taken_so_far():
    """With an N-view estimator ("mean_var") each estimate fuses all query views so far: the
    same estimate as ``estimate_views`` over them; "last" and a two-view model use one view."""
    import torch

    from envs.objects import resolve_object
    from estimator.model import EstimatorConfig, TwoViewEstimator

    torch.manual_seed(0)
    obj = resolve_object("mug")
    cfg = EstimatorConfig.preset("tiny", query_fusion="mean_var", min_mask_pixels=0)
    model = TwoViewEstimator(cfg, obj).eval()
    env = TabletopSequentialEnv(estimator=model, scene_config=SceneConfig(width=96, height=72))
    try:
        assert env.fuse_views
        env.reset(seed=5)
        moves = [[0.5, 0.0, 0.0, -1], [0.0, 0.5, 0.0, -1], [-0.5, 0.2, 0.0, -1]]
        infos = [env.step(np.array(a, np.float32))[4] for a in moves]
        assert [i["num_views_fused"] for i in infos] == [1, 2, 3]
        views = env._views
        assert len(views) == 3
        again = model.estimate_views(
            env._ref_enc, [v for v, _ in views], [T for _, T in views], center=env._center_ref
        )
        np.testing.assert_allclose(infos[-1]["T_ref_obj_est"], again.T_ref_obj, atol=1e-6)
        alone = model.estimate(env._ref_enc, views[-1][0], views[-1][1], center=env._center_ref)
        assert not np.allclose(alone.T_ref_obj, again.T_ref_obj)
    finally:
        env.close()
    last = TabletopSequentialEnv(
        estimator=model, fuse_views="last", scene_config=SceneConfig(width=96, height=72)
    )
    try:
        last.reset(seed=5)
        infos = [last.step(np.array(a, np.float32))[4] for a in moves]
        assert [i["num_views_fused"] for i in infos] == [1, 1, 1]
    finally:
        last.close()
    with pytest.raises(ValueError, match="fuse_views"):
        TabletopSequentialEnv(fuse_views="all", **KW)
    with pytest.raises(ValueError, match="fuse_views"):
        TabletopSequentialEnv(fuse_views="every", **KW)
