from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.make_env import INFO_KEYWORDS, make_env, make_vec_env


def test_make_env_passes_sb3_check_env(monitor_env):
    assert isinstance(monitor_env, Monitor)
    check_env(monitor_env, warn=False)
    check_env(monitor_env.unwrapped, warn=False)


def test_monitor_records_success_and_reward_terms(monitor_env):
    monitor_env.reset(seed=123)
    _, reward, terminated, _, info = monitor_env.step(np.array([0.5, 0.0, 0.0], np.float32))
    assert terminated
    ep = info["episode"]
    assert ep["l"] == 1
    assert ep["r"] == pytest.approx(reward, abs=1e-5)  # Monitor rounds to 6 digits
    for key in INFO_KEYWORDS:
        assert key in info
    terms = info["reward_success"] + info["reward_dense"] + info["reward_move"]
    assert terms == pytest.approx(reward, abs=1e-9)


def test_monitor_csv_has_the_keywords(tmp_path):
    env = make_env(seed=0, rank=3, monitor_dir=tmp_path, estimator="analytic")()
    try:
        env.reset(seed=5)
        env.step(np.zeros(3, np.float32))
    finally:
        env.close()
    lines = (tmp_path / "3.monitor.csv").read_text().splitlines()
    assert lines[0].startswith("#")
    assert lines[1].split(",") == ["r", "l", "t", *INFO_KEYWORDS]
    assert len(lines) == 3


def test_vec_env_is_seeded_per_rank():
    venv = make_vec_env(2, seed=7, vec_cls=DummyVecEnv, estimator="analytic")
    try:
        assert venv.seed(7) == [7, 8]
        a = venv.reset()
        venv.seed(7)
        b = venv.reset()
    finally:
        venv.close()
    np.testing.assert_array_equal(a["ref"], b["ref"])  # same seeds -> same reference views
    assert not np.array_equal(a["ref"][0], a["ref"][1])  # ranks differ


def test_make_vec_env_rejects_bad_arguments():
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env(0, vec_cls=DummyVecEnv)
    with pytest.raises(ValueError, match="vec_cls"):
        make_vec_env(1, vec_cls=object)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rank"):
        make_env(rank=-1)
