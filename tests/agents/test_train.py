from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.episode_scoring import PolicySpec, check_training_env
from agents.evaluate import evaluate
from agents.policies import DiscreteMovePolicy
from agents.train import (
    DQNConfig,
    PPOConfig,
    config_from_dict,
    last_checkpoint,
    load_config,
    save_model,
    train,
)
from envs.variants import discrete_displacements
from tests.scripts import load_script


def test_shipped_config_loads():
    cfg = load_config("configs/ppo.yaml")
    assert cfg.env_id == "StereoPose/Tabletop-v0"
    assert cfg.policy == "MultiInputPolicy"
    assert cfg.n_envs == 2
    assert cfg.env_kwargs["estimator"] == "analytic"


def test_overrides_are_checked_like_the_file_and_the_script_takes_them(capsys):
    cfg = load_config("configs/ppo_sequential.yaml", overrides={"ent_coef": 0.01, "seed": 3})
    assert (cfg.ent_coef, cfg.seed) == (0.01, 3)
    assert cfg.n_steps == load_config("configs/ppo_sequential.yaml").n_steps  # the rest kept
    with pytest.raises(ValueError, match="ent_coeff"):
        load_config("configs/ppo_sequential.yaml", overrides={"ent_coeff": 0.01})
    with pytest.raises(ValueError, match="n_steps"):
        load_config("configs/ppo_sequential.yaml", overrides={"n_steps": 0})
    train_agent = load_script("train_agent")

    for bad in (["--set", "ent_coef"], ["--set", "n_stepz=3"]):
        with pytest.raises(SystemExit):
            train_agent.main(["--config", "configs/ppo_sequential.yaml", *bad])
    assert "n_stepz" in capsys.readouterr().err


def test_unknown_keys_are_listed():
    with pytest.raises(ValueError, match=r"unknown keys \['bogus', 'n_stepz'\]"):
        config_from_dict({"StereoPose/Tabletop-v0": {"n_stepz": 64, "bogus": 1, "seed": 1}})
    with pytest.raises(ValueError, match="env_id"):
        config_from_dict({"A-v0": {}, "B-v0": {}})
    with pytest.raises(ValueError, match="env_id"):
        config_from_dict({"A-v0": {}}, env_id="B-v0")
    with pytest.raises(ValueError, match="n_steps"):
        config_from_dict({"A-v0": {"n_steps": 0}})


def test_learning_rate_number_or_the_zoos_linear_schedule():
    assert PPOConfig(learning_rate=1e-3).ppo_kwargs()["learning_rate"] == 1e-3
    sched = PPOConfig(learning_rate="lin_3e-4").ppo_kwargs()["learning_rate"]
    assert sched(1.0) == pytest.approx(3e-4) and sched(0.5) == pytest.approx(1.5e-4)
    assert sched(0.0) == pytest.approx(0.0)
    for bad in ("exp_1e-3", "lin_x", -1.0, 0, True):
        with pytest.raises(ValueError, match="learning_rate"):
            PPOConfig(learning_rate=bad)


def test_env_config_is_shared_with_the_protocol_and_env_kwargs_win(tmp_path):
    dqn = load_config("configs/dqn_occluded.yaml")
    assert isinstance(dqn, DQNConfig) and dqn.env_id == "StereoPose/TabletopDiscrete-v0"
    assert dqn.env_settings() == load_config("configs/ppo_occluded.yaml").env_settings()
    cfg = load_config("configs/ppo_occluded.yaml")
    env = cfg.env_settings()
    assert env["estimator"] == "checkpoints/estimator-mug.pt"
    assert env["distance"] == [0.3, 1.3] and env["scene_config"]["min_distractors"] == 4
    (tmp_path / "e.yaml").write_text("object: mug\nmove_cost: 0.2\n")
    cfg = PPOConfig(env_config=str(tmp_path / "e.yaml"), env_kwargs={"move_cost": 0.3})
    assert cfg.env_settings() == {"object": "mug", "move_cost": 0.3}


def test_yaml_round_trip():
    cfg = PPOConfig(n_steps=32, env_kwargs={"estimator": "analytic"}, policy_kwargs={"a": [1]})
    assert config_from_dict(yaml.safe_load(cfg.to_yaml())) == cfg


def test_last_checkpoint_picks_most_steps(tmp_path):
    assert last_checkpoint(tmp_path / "missing") is None
    for n in (512, 2048, 1024):
        (tmp_path / f"ppo_{n}_steps.zip").write_bytes(b"")
    (tmp_path / "ppo_9999_steps.zip.tmp").write_bytes(b"")
    assert last_checkpoint(tmp_path).name == "ppo_2048_steps.zip"


def test_ppo_trains_saves_reloads_and_resumes(tmp_path, monitor_env):
    cfg = PPOConfig(
        env_kwargs={"estimator": "analytic"},
        n_envs=1,
        n_timesteps=64,
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        eval_freq=32,
        n_eval_episodes=2,
        checkpoint_freq=32,
        policy_kwargs={"net_arch": [16]},
    )
    run = tmp_path / "run"
    result = train(cfg, run, vec_cls=DummyVecEnv, progress_bar=False)
    assert result.num_timesteps == 64 and result.new_timesteps == 64
    assert last_checkpoint(run / "checkpoints").name == "ppo_64_steps.zip"
    assert (run / "best_model.zip").exists() and (run / "eval" / "evaluations.npz").exists()
    assert list((run / "tb").glob("PPO_1/events.out.tfevents.*"))
    assert not [p for p in run.rglob("*") if p.name.endswith(".tmp")]
    # the run's record of its episodes: the protocol accepts it for these, refuses others
    check_training_env(PolicySpec("ppo", str(result.model_path)), cfg.env_settings())
    with pytest.raises(ValueError, match="move_cost"):
        check_training_env(
            PolicySpec("ppo", str(result.model_path)), {"estimator": "analytic", "move_cost": 1.0}
        )

    model = PPO.load(result.model_path, device="cpu")
    rng = np.random.default_rng(0)
    obs = {
        "ref": rng.integers(0, 256, (4, 64, 64, 3), dtype=np.uint8),
        "query": rng.integers(0, 256, (4, 64, 64, 3), dtype=np.uint8),
        "state": rng.normal(size=(4, 17)).astype(np.float32),
    }
    a1, _ = model.predict(obs, deterministic=True)
    path = save_model(model, tmp_path / "again")
    a2, _ = PPO.load(path, device="cpu").predict(obs, deterministic=True)
    assert a1.shape == (4, 3)
    np.testing.assert_array_equal(a1, a2)
    ev = evaluate({"ppo": model}, n_episodes=2, env=monitor_env)  # PPO runs through evaluate too
    assert ev.summaries[0].n_episodes == 2 and np.isfinite(ev.summaries[0].mean_reward)

    resumed = train(
        dataclasses.replace(cfg, n_timesteps=96),
        run,
        resume=True,
        vec_cls=DummyVecEnv,
        progress_bar=False,
    )
    assert resumed.num_timesteps == 96 and resumed.new_timesteps == 32
    assert last_checkpoint(run / "checkpoints").name == "ppo_96_steps.zip"
    assert sorted(np.load(run / "eval" / "evaluations.npz")["timesteps"]) == [32, 64, 96]
    lines = (run / "monitor" / "0.monitor.csv").read_text().splitlines()
    assert len(lines) == 2 + 96  # header + column names + one row per one-step episode


def test_dqn_config_trains_on_discrete_moves_and_acts_in_the_continuous_env(tmp_path, monitor_env):
    doc = {"StereoPose/TabletopDiscrete-v0": {"algo": "DQN", "n_envs": 1, "n_timesteps": 48,
           "learning_starts": 16, "buffer_size": 64, "batch_size": 8, "train_freq": 4,
           "target_update_interval": 16, "eval_freq": 0, "checkpoint_freq": 24,
           "env_kwargs": {"estimator": "analytic"},
           "policy_kwargs": {"net_arch": [16]}}}  # fmt: skip
    cfg = config_from_dict(doc)
    assert isinstance(cfg, DQNConfig) and config_from_dict(yaml.safe_load(cfg.to_yaml())) == cfg
    with pytest.raises(ValueError, match="n_steps"):  # a PPO key in a DQN config
        config_from_dict({"A-v0": {"algo": "DQN", "n_steps": 4}})
    with pytest.raises(ValueError, match="algo"):
        config_from_dict({"A-v0": {"algo": "SAC"}})
    run = tmp_path / "dqn"
    result = train(cfg, run, vec_cls=DummyVecEnv, progress_bar=False)
    assert result.num_timesteps == 48
    assert last_checkpoint(run / "checkpoints", "dqn").name == "dqn_48_steps.zip"
    policy = DiscreteMovePolicy.load_dqn(str(result.model_path), max_baseline=0.3)
    obs, _ = monitor_env.reset(seed=4)
    action, _ = policy.predict(obs)
    i = int(DQN.load(result.model_path, device="cpu").predict(obs, deterministic=True)[0])
    np.testing.assert_allclose(action * 0.3, discrete_displacements(0.3)[i], atol=1e-7)


def test_config_takes_the_zoos_float_budgets_and_keeps_training_seeds_low():
    assert PPOConfig(n_timesteps=2e4).n_timesteps == 20000  # YAML's !!float 2e4
    with pytest.raises(ValueError, match="n_timesteps"):
        PPOConfig(n_timesteps=1.5)
    with pytest.raises(ValueError, match="seed: the training envs' seeds"):
        PPOConfig(seed=999_990, n_timesteps=100)
    with pytest.raises(ValueError, match="seed"):
        PPOConfig(seed=-1)
    with pytest.raises(ValueError, match="clip_range"):
        PPOConfig(clip_range="lin_0.2")
    with pytest.raises(ValueError, match=r"config\['A-v0'\]: expected a mapping"):
        config_from_dict({"A-v0": [1, 2]})


def test_discrete_move_policy_batches_and_refuses_a_model_with_other_actions(monkeypatch):
    class Model:
        def predict(self, obs, deterministic=True):
            n = np.asarray(obs["state"]).reshape(-1, 17).shape[0]
            return (np.arange(n) if np.ndim(obs["state"]) == 2 else np.int64(3)), None

    policy = DiscreteMovePolicy(Model(), max_baseline=0.3)
    batch, _ = policy.predict({"state": np.zeros((4, 17), np.float32)})
    np.testing.assert_allclose(batch * 0.3, discrete_displacements(0.3)[:4], atol=1e-7)
    one, _ = policy.predict({"state": np.zeros(17, np.float32)})
    np.testing.assert_allclose(one * 0.3, discrete_displacements(0.3)[3], atol=1e-7)

    class Other:
        action_space = type("S", (), {"n": 7})()

    monkeypatch.setattr("stable_baselines3.DQN.load", lambda *a, **k: Other())
    with pytest.raises(ValueError, match="has 7 actions"):
        DiscreteMovePolicy.load_dqn("x.zip", 0.3)
