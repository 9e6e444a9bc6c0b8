"""Bad input to the envs, the scene, the dataset writer and the training CLI.

Each test name is cited by a row of docs/robustness.md.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import trimesh

import envs  # noqa: F401 - registers the env ids
from envs.camera import look_at
from envs.dataset import render_dataset
from envs.objects import builtin_object
from envs.scene import SceneConfig, TabletopScene
from envs.tabletop import TabletopEnv
from estimator.analytic import center_from_mask
from estimator.model import EstimatorConfig, TwoViewEstimator
from estimator.objects import ObjectModel
from estimator.training import TrainConfig, train
from tests.scripts import load_script

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def env():
    e = TabletopEnv(object="mug", estimator="analytic")
    yield e
    e.close()


@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([np.nan, 0.0, 0.0], np.float32), "action: expected finite values"),
        (np.array([0.0, np.inf, 0.0], np.float32), "action: expected finite values"),
        (np.array([0.0, 0.0, -np.inf], np.float32), "action: expected finite values"),
        (np.zeros(2, np.float32), r"action: expected shape \(3,\)"),
        (np.zeros((1, 3), np.float32), r"action: expected shape \(3,\)"),
        ("left", r"action: expected a \(3,\) float array"),
    ],
    ids=["nan", "inf", "-inf", "short", "batched", "string"],
)
def test_env_rejects_bad_action(env, action, match):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    obs, reward, terminated, _, info = env.step(np.array([0.5, 0.0, 0.0], np.float32))
    assert terminated and np.isfinite(reward)  # the episode is still usable after the error


def test_env_clips_out_of_range_action(env):
    env.reset(seed=1)
    _, r_big, _, _, info_big = env.step(np.array([50.0, 0.0, 0.0], np.float32))
    env.reset(seed=1)
    _, r_one, _, _, info_one = env.step(np.array([1.0, 0.0, 0.0], np.float32))
    np.testing.assert_allclose(info_big["displacement_ref"], info_one["displacement_ref"])
    assert np.isfinite(r_big) and info_big["baseline_m"] == pytest.approx(info_one["baseline_m"])


def test_env_zero_displacement_gives_placeholder_not_nan(env):
    env.reset(seed=2)
    obs, reward, _, _, info = env.step(np.zeros(3, np.float32))
    assert np.isfinite(reward) and all(np.all(np.isfinite(v)) for v in obs.values())
    if info["baseline_m"] < 1e-3:
        assert not info["found"] and info["confidence"] == 0.0


def test_env_step_before_reset():
    e = TabletopEnv.__new__(TabletopEnv)
    e._ref = None
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        TabletopEnv.step(e, np.zeros(3, np.float32))


def test_env_seeds_negative_and_huge(env):
    with pytest.raises(gym.error.Error, match="Seed must be greater or equal to zero"):
        env.reset(seed=-1)
    with pytest.raises(gym.error.Error, match="Seed must be a python integer"):
        env.reset(seed=1.5)
    obs_a, info_a = env.reset(seed=2**64)  # gymnasium accepts any non-negative int
    obs_b, info_b = env.reset(seed=2**64)
    np.testing.assert_array_equal(obs_a["ref"], obs_b["ref"])
    np.testing.assert_array_equal(info_a["T_world_cam_ref"], info_b["T_world_cam_ref"])


def test_scene_seeds_negative_and_huge(env):
    scene = env.scene
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed: expected a non-negative integer"):
            scene.reset(bad)
    scene.reset(2**64 + 7)
    a = scene.T_world_obj
    scene.reset(2**64 + 7)
    np.testing.assert_array_equal(a, scene.T_world_obj)


def test_scene_camera_looking_at_nothing(env):
    scene = env.scene
    scene.reset(0)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="camera looks at nothing"):
        for _ in range(20):  # 5 m look-at jitter: the centre leaves the image
            scene.sample_camera(rng, jitter_m=5.0)
    # rendering a camera that looks away: an empty mask, visib 0, no initial centre
    c = scene.target_center_world
    T_away = look_at(c + np.array([0.5, 0.0, 0.3]), c + np.array([1.5, 0.0, 0.3]))
    view = scene.render(T_away)
    assert not scene.sees_target(T_away)
    assert view.visib_fract == 0.0 and not view.mask_visib.any()
    assert center_from_mask(view.mask_visib, view.K, 0.6) is None


def test_scene_fully_occluded_target_through_the_analytic_estimator(env):
    # visible fraction 0 in both views: found=False, finite placeholder pose
    est = env.estimator
    out = est.predict_analytic(
        np.eye(4) + np.diag([0, 0, 0, 0]), np.eye(4), 0.0, 0.0, np.random.default_rng(0), K=env.K
    )
    assert not out.found and out.confidence == 0.0 and np.all(np.isfinite(out.T_ref_obj))
    with pytest.raises(ValueError, match="visib_ref: expected a visible fraction"):
        est.predict_analytic(np.eye(4), np.eye(4), np.nan, 1.0, np.random.default_rng(0), K=env.K)
    with pytest.raises(ValueError, match="T_query_ref: expected a finite rigid"):
        est.predict_analytic(
            np.eye(4), np.full((4, 4), np.nan), 1.0, 1.0, np.random.default_rng(0), K=env.K
        )


def test_env_estimator_checkpoint_for_another_object(tmp_path):
    other = ObjectModel.from_mesh(trimesh.creation.box(extents=(0.2, 0.1, 0.1)), "other")
    TwoViewEstimator(EstimatorConfig.preset("tiny"), other).save(tmp_path / "other.pt")
    with pytest.raises(ValueError, match=r"estimator: made for object 'other'.*'mug'"):
        TabletopEnv(object="mug", estimator=str(tmp_path / "other.pt"))
    with pytest.raises(ValueError, match="path: cannot read"):
        (tmp_path / "trunc.pt").write_bytes((tmp_path / "other.pt").read_bytes()[:100])
        TabletopEnv(object="mug", estimator=str(tmp_path / "trunc.pt"))


def test_env_unknown_object_and_settings():
    with pytest.raises(ValueError, match=r"object: expected a built-in name \["):
        TabletopEnv(object="teapot")
    with pytest.raises(ValueError, match="obs_size: expected an int >= 64"):
        TabletopEnv(obs_size=8)
    with pytest.raises(ValueError, match="fovy_deg"):
        SceneConfig(fovy_deg=0.0)
    with pytest.raises(
        ValueError, match=r"name: unknown built-in object 'nope'; expected one of \['bottle'"
    ):
        builtin_object("nope")


def _under_a_file(tmp_path) -> Path:
    blocker = tmp_path / "a_regular_file"
    blocker.write_text("x")
    return blocker / "sub"  # mkdir fails even for root (chmod would not stop root)


def test_render_dataset_unwritable_out_dir_fails_before_rendering(tmp_path, monkeypatch):
    out = _under_a_file(tmp_path)
    built = []
    monkeypatch.setattr(TabletopScene, "__init__", lambda *a, **k: built.append(1))
    with pytest.raises(OSError, match=rf"out_dir: cannot write to the folder {out}"):
        render_dataset(out, "mug", num_scenes=1, views_per_scene=2, progress=False)
    assert built == []  # nothing was built or rendered


def test_train_unwritable_out_dir_fails_before_training(tmp_path):
    out = _under_a_file(tmp_path)
    cfg = TrainConfig(data=(str(tmp_path / "missing"),), out_dir=str(out), progress=False)
    with pytest.raises(OSError, match=rf"out_dir: cannot write to the folder {out}"):
        train(cfg)


def test_train_cli_bad_override(tmp_path):
    train_estimator = load_script("train_estimator")
    (tmp_path / "c.yaml").write_text("steps: 2\n")
    with pytest.raises(SystemExit, match="override 'steps': expected key=value"):
        train_estimator.main(["--config", str(tmp_path / "c.yaml"), "steps"])
    with pytest.raises(SystemExit, match="override 'steps=\\[1': not a YAML value"):
        train_estimator.main(["--config", str(tmp_path / "c.yaml"), "steps=[1"])
    with pytest.raises(ValueError, match=r"unknown TrainConfig keys \['stepz'\]"):
        train_estimator.main(["--config", str(tmp_path / "c.yaml"), "stepz=3"])


def test_ppo_config_unknown_keys(tmp_path):
    from agents.train import load_config

    (tmp_path / "p.yaml").write_text("StereoPose/Tabletop-v0:\n  n_envs: 1\n  learnin_rate: 1\n")
    with pytest.raises(ValueError, match="learnin_rate"):
        load_config(tmp_path / "p.yaml")
