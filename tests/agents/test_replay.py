"""The replayed discrete env: the live env's rewards, its spaces, and training on it."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

import envs  # noqa: F401  (registers the ids)
from agents.config import config_from_dict
from agents.episode_scoring import EpisodeScores, load_scored, run_scoring
from agents.policies import DiscreteMovePolicy
from agents.protocol import table
from agents.replay import ReplayDiscreteEnv, candidate_names, split_records
from agents.train import train
from envs.variants import discrete_displacements

KW = {"estimator": "analytic"}
CANDIDATES = discrete_displacements(0.3)  # (32, 3), the live env's at max_baseline 0.3 m
MOVES = {f"c{k}": d for k, d in enumerate(CANDIDATES[::-1])}  # scored in another order


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """Three training episodes with all 32 candidates scored, cached with observations."""
    cache = tmp_path_factory.mktemp("replay") / "scored.json"
    records = run_scoring([11, 12, 13], KW, MOVES, cache=cache, keep_observation=True,
                          progress=False)  # fmt: skip
    return cache, records


def test_replayed_rewards_are_the_live_envs(scored):
    _, records = scored
    env = ReplayDiscreteEnv(records, MOVES, CANDIDATES, sequential=True)
    live = gym.make("StereoPose/TabletopDiscrete-v0", **KW)
    try:
        np.testing.assert_allclose(live.unwrapped.candidate_displacements, CANDIDATES)
        for i, k in enumerate((0, 9, 31)):  # episode i of the replay, candidate k
            obs, info = env.reset(seed=0) if i == 0 else env.reset()
            live_obs, _ = live.reset(seed=info["seed"])
            for key in ("ref", "query", "state"):
                np.testing.assert_array_equal(obs[key], live_obs[key])
            _, r, term, trunc, info = env.step(k)
            _, live_r, *_, live_info = live.step(k)
            assert (term, trunc) == (True, False)
            assert r == pytest.approx(live_r, abs=1e-9)
            assert info["add_or_add_s"] == pytest.approx(live_info["add_or_add_s"], abs=1e-9)
            assert info["is_success"] == live_info["is_success"]
    finally:
        live.close()


def test_replay_env_checks_its_input_and_passes_gymnasiums_checker(scored):
    _, records = scored
    env = ReplayDiscreteEnv(records, MOVES, CANDIDATES)
    check_env(env, skip_render_check=True)
    rewards = env.reward_table()
    assert rewards.shape == (3, 32)
    names = candidate_names(MOVES, CANDIDATES)
    assert names[:2] == ["c31", "c30"]
    np.testing.assert_array_equal(rewards, table(records, "reward", names))
    seeds = [env.reset(seed=5)[1]["seed"]] + [env.reset()[1]["seed"] for _ in range(30)]
    assert set(seeds) == {11, 12, 13}  # random episodes, all of them drawn
    with pytest.raises(ValueError, match="action"):
        env.step(32)
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(1.5)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
        env.step(0)
    with pytest.raises(ValueError, match="no scored move at candidate"):
        ReplayDiscreteEnv(records, MOVES, discrete_displacements(0.25))
    with pytest.raises(ValueError, match="observation"):
        ReplayDiscreteEnv([EpisodeScores(1, records[0].moves)], MOVES, CANDIDATES)
    with pytest.raises(ValueError, match="held_out"):
        split_records(records, 1.0)
    train_recs, held = split_records(records, 0.34)
    assert len(held) == 1 and {r.seed for r in train_recs + held} == {11, 12, 13}


def test_load_scored_refuses_episodes_of_other_settings(scored, tmp_path):
    cache, records = scored
    back, moves = load_scored(cache, KW)
    assert [r.seed for r in back] == [11, 12, 13]
    assert list(moves) == list(MOVES)
    np.testing.assert_allclose(moves["c3"], MOVES["c3"])
    np.testing.assert_array_equal(back[1].observation["ref"], records[1].observation["ref"])
    with pytest.raises(ValueError, match="other env_kwargs"):
        load_scored(cache, {**KW, "max_baseline": 0.25})
    with pytest.raises(ValueError, match="no file"):
        load_scored(tmp_path / "missing.json")


def test_ppo_trains_on_replayed_episodes_and_acts_in_the_live_env(scored, tmp_path):
    cache, _ = scored
    doc = {"StereoPose/TabletopDiscrete-v0": {
        "algo": "PPO", "env_kwargs": KW, "replay_data": str(cache), "replay_held_out": 0.34,
        "n_envs": 2, "n_timesteps": 32, "n_steps": 8, "batch_size": 8, "n_epochs": 1,
        "eval_freq": 16, "n_eval_episodes": 1, "checkpoint_freq": 16,
        "policy_kwargs": {"net_arch": [16]}}}  # fmt: skip
    cfg = config_from_dict(doc)
    result = train(cfg, tmp_path / "run", vec_cls=DummyVecEnv, progress_bar=False)
    assert result.num_timesteps == 32
    assert (tmp_path / "run" / "eval" / "evaluations.npz").exists()
    longer = dataclasses.replace(cfg, n_timesteps=48)  # resumes: same record, replay data included
    resumed = train(longer, tmp_path / "run", resume=True, vec_cls=DummyVecEnv, progress_bar=False)
    assert (resumed.num_timesteps, resumed.new_timesteps) == (48, 16)
    policy = DiscreteMovePolicy.load(str(result.model_path), max_baseline=0.3, algo="PPO")
    live = gym.make("StereoPose/Tabletop-v0", **KW)
    try:
        obs, _ = live.reset(seed=4)
        action, _ = policy.predict(obs)
        i = int(PPO.load(result.model_path, device="cpu").predict(obs, deterministic=True)[0])
        np.testing.assert_allclose(action * 0.3, CANDIDATES[i], atol=1e-7)
    finally:
        live.close()
    with pytest.raises(ValueError, match="replay_data"):
        config_from_dict({"StereoPose/Tabletop-v0": {"replay_data": str(cache)}})
    # replayed episodes keep their recorded training seeds: a long budget draws no new ones
    long_run = {"replay_data": str(cache), "n_timesteps": 2_000_000}
    assert config_from_dict({"StereoPose/TabletopDiscrete-v0": long_run}).n_timesteps == 2_000_000
    with pytest.raises(ValueError, match="seed"):
        config_from_dict({"StereoPose/TabletopDiscrete-v0": {"n_timesteps": 2_000_000}})
    with pytest.raises(ValueError, match="n_eval_episodes"):
        bad = {**doc["StereoPose/TabletopDiscrete-v0"], "n_eval_episodes": 5}
        train(config_from_dict({"StereoPose/TabletopDiscrete-v0": bad}), tmp_path / "bad",
              vec_cls=DummyVecEnv, progress_bar=False)  # fmt: skip


def test_centre_features_read_the_centre_and_optionally_the_crop(scored):
    import torch

    from agents.features import CentreFeatures

    _, records = scored
    env = ReplayDiscreteEnv(records, MOVES, CANDIDATES)
    space = env.observation_space
    obs = {k: torch.as_tensor(np.stack([r.observation[k] for r in records])).float()
           for k in ("ref", "query", "state")}  # fmt: skip
    obs["ref"] = obs["ref"] / 255.0
    centre_only = CentreFeatures(space)
    assert centre_only(obs).shape == (3, 32)
    moved = {**obs, "ref": torch.rand_like(obs["ref"])}
    torch.testing.assert_close(centre_only(moved), centre_only(obs))  # the crop is not read
    with_crop = CentreFeatures(space, image_features=8)
    assert with_crop(obs).shape == (3, 40)
    assert not torch.allclose(with_crop(moved), with_crop(obs))
    channel_first = {**obs, "ref": obs["ref"].permute(0, 3, 1, 2)}
    torch.testing.assert_close(with_crop(channel_first), with_crop(obs))
    with pytest.raises(ValueError, match="image_features"):
        CentreFeatures(space, image_features=-1)
    # the inputs are (z, u, v) of the centre, normalised by centre_mean / centre_scale
    c = obs["state"][:, -3:]
    zuv = torch.stack([c[:, 2], c[:, 0] / c[:, 2], c[:, 1] / c[:, 2]], 1)
    torch.testing.assert_close(centre_only(obs), centre_only.centre(zuv))
    scaled = CentreFeatures(space, centre_mean=(0.8, 0.0, 0.0), centre_scale=(0.5, 0.45, 0.35))
    scaled.centre.load_state_dict(centre_only.centre.state_dict())
    expected = centre_only.centre(
        (zuv - torch.tensor([0.8, 0, 0])) / torch.tensor([0.5, 0.45, 0.35])
    )
    torch.testing.assert_close(scaled(obs), expected)
    assert "centre_mean" not in scaled.state_dict()  # models saved without them still load
    with pytest.raises(ValueError, match="centre_scale"):
        CentreFeatures(space, centre_scale=(1.0, 0.0, 1.0))
    cfg = {"StereoPose/TabletopDiscrete-v0": {"algo": "PPO", "policy_kwargs": {
        "features_extractor_class": "agents.features.CentreFeatures"}}}  # fmt: skip
    assert config_from_dict(cfg).algo_kwargs()["policy_kwargs"]["features_extractor_class"] is (
        CentreFeatures
    )
    cfg["StereoPose/TabletopDiscrete-v0"]["policy_kwargs"]["features_extractor_class"] = "no.Such"
    with pytest.raises(ValueError, match="features_extractor_class"):
        config_from_dict(cfg)
