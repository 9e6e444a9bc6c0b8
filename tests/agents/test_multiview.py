"""agents.multiview: pattern prefixes, the confidence-stop rule, rollouts, the script."""

import json

import numpy as np
import pytest

from agents.multiview import (
    PatternEpisode,
    choose_threshold,
    pattern_moves,
    prefix_scores,
    rollout_pattern,
    stop_scores,
    views_table,
)
from tests.scripts import load_script


def _ep(seed, success, conf, reward, travel=(0.1, 0.1, 0.1)):
    n = len(success)
    return PatternEpisode(
        seed, np.array(success, bool), np.zeros(n), np.array(conf, float),
        np.array(reward, float), np.array(travel[:n], float), np.arange(1, n + 1),
    )  # fmt: skip


EPISODES = [
    _ep(0, [True, True, True], [0.9, 0.9, 0.9], [1.5, 0.0, -0.01]),  # solved at once
    _ep(1, [False, True, True], [0.2, 0.8, 0.9], [0.3, 1.1, -0.01]),  # needs a second view
    _ep(2, [False, False, True], [0.1, 0.3, 0.7], [0.2, 0.1, 1.0]),  # needs all three
]


def test_prefixes_sum_the_rewards_of_the_first_k_moves():
    two = prefix_scores(EPISODES, 2)
    np.testing.assert_allclose(two["return"], [1.5, 1.4, 0.3])
    np.testing.assert_allclose(two["success"], [1, 1, 0])
    np.testing.assert_allclose(two["travel_m"], [0.2] * 3)
    np.testing.assert_allclose(two["views"], [2, 2, 2])
    with pytest.raises(ValueError, match="k"):
        prefix_scores(EPISODES, 4)


def test_stop_rule_stops_at_the_first_confident_estimate():
    r = stop_scores(EPISODES, 0.75)
    np.testing.assert_allclose(r["moves"], [1, 2, 3])
    np.testing.assert_allclose(r["return"], [1.5, 1.4, 1.3])
    np.testing.assert_allclose(r["success"], [1, 1, 1])
    never = stop_scores(EPISODES, 1.0)  # nothing above 1: every move
    np.testing.assert_allclose(never["return"], prefix_scores(EPISODES, 3)["return"])
    c, best = choose_threshold(EPISODES)
    # every c in [0.3, 0.7) stops each episode at its first success; ties go to the lowest
    assert best == pytest.approx(np.mean([1.5, 1.4, 1.3])) and c == pytest.approx(0.3)


def test_table_pairs_every_row_with_the_reference():
    rows = {"one": prefix_scores(EPISODES, 1), "rule": stop_scores(EPISODES, 0.75)}
    text = views_table(rows, "one", [0, 1, 2], n_boot=50)
    assert "| rule |" in text and "return - one" in text
    with pytest.raises(ValueError, match="reference"):
        views_table(rows, "missing", [0, 1, 2])


def test_pattern_moves_and_a_rollout_on_the_sequential_env():
    import gymnasium as gym

    import envs  # noqa: F401
    from agents.protocol import fixed_moves
    from envs.scene import SceneConfig

    moves = fixed_moves(0.3)
    d = pattern_moves(["left-10cm", "right-10cm"], moves)
    np.testing.assert_allclose(d, [[-0.1, 0, 0], [0.1, 0, 0]])
    with pytest.raises(ValueError, match="unknown"):
        pattern_moves(["sideways-3cm"], moves)
    env = gym.make("StereoPose/TabletopSequential-v0", estimator="analytic",
                   scene_config=SceneConfig(width=96, height=72))  # fmt: skip
    try:
        a = rollout_pattern(env, 30_000_001, d)
        b = rollout_pattern(env, 30_000_001, d)
        np.testing.assert_array_equal(a.reward, b.reward)  # deterministic given the seed
        assert a.travel_m[0] == pytest.approx(0.1, abs=1e-6)
        assert a.travel_m[1] == pytest.approx(0.2, abs=1e-6)  # from the previous camera
        with pytest.raises(ValueError, match="max_steps"):
            rollout_pattern(env, 1, np.zeros((5, 3)))
    finally:
        env.close()


def test_script_runs_resumes_and_writes_its_table(tmp_path):
    evaluate_multiview = load_script("evaluate_multiview")

    out = tmp_path / "mv"
    argv = ["--estimator", "analytic", "--pattern", "left-10cm,right-10cm",
            "--val-episodes", "2", "--test-episodes", "3", "--out", str(out)]  # fmt: skip
    assert evaluate_multiview.main(argv) == 0
    res = json.loads((out / "multiview.json").read_text())
    assert set(res["test"]) >= {"left-10cm", "left-10cm+right-10cm"}
    cached = json.loads((out / "rollouts-test-0.json").read_text())
    assert len(cached["episodes"]) == 3
    assert evaluate_multiview.main(argv) == 0  # resumed from the cache: same table
    assert json.loads((out / "multiview.json").read_text())["table"] == res["table"]
    with pytest.raises(SystemExit):
        evaluate_multiview.main([*argv[:3], "right-10cm", *argv[4:]])  # another pattern
