"""agents.sequential_replay: subsets scored once replay the live sequential env exactly."""

import json

import numpy as np
import pytest
import torch

from agents.sequential_replay import (
    SequentialReplayEnv,
    SubsetRecord,
    play,
    score_subsets,
    subset_key,
)
from envs.objects import resolve_object
from envs.scene import SceneConfig
from envs.variants import TabletopSequentialEnv
from estimator.model import EstimatorConfig, TwoViewEstimator
from tests.scripts import load_script

CANDIDATES = np.array([[0.1, 0.0, 0.0], [0.0, -0.1, 0.0], [-0.2, 0.0, 0.0]])


@pytest.fixture(scope="module")
def model():
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = EstimatorConfig.preset("tiny", query_fusion="mean_var", min_mask_pixels=0)
    return TwoViewEstimator(cfg, resolve_object("mug")).eval()


@pytest.fixture(scope="module")
def live(model):
    env = TabletopSequentialEnv(
        estimator=model, max_steps=2, scene_config=SceneConfig(width=96, height=72)
    )
    yield env
    env.close()


def _live_rollout(env, seed, actions):
    env.reset(seed=seed)
    out = []
    for a in actions:
        act = np.append(CANDIDATES[a] / env.max_baseline, -1.0).astype(np.float32)
        obs, r, term, trunc, info = env.step(act)
        out.append((obs["state"], r, info))
    return out


def test_replay_equals_the_live_env_in_any_order(live):
    rec = score_subsets(live, 77, CANDIDATES, max_views=2)
    assert set(rec.scores) == {"0", "1", "2", "0,1", "0,2", "1,2"}
    replay = SequentialReplayEnv([rec], max_moves=2, move_cost=live.move_cost, sequential=True)
    for actions in ([2, 0], [0, 2], [1, 1]):
        want = _live_rollout(live, 77, actions)
        obs, _ = replay.reset(seed=0)
        for a, (state, r, info) in zip(actions, want, strict=True):
            obs, r2, term, trunc, info2 = replay.step(a)
            assert r2 == pytest.approx(r, abs=1e-5)
            assert info2["add_or_add_s"] == pytest.approx(info["add_or_add_s"], abs=1e-6)
            assert info2["travel_m"] == pytest.approx(info["travel_m"], abs=1e-6)
            np.testing.assert_allclose(obs, state, atol=1e-5)
        assert trunc and not term
    # the fused estimate depends on the set of views, not their order
    a, b = _live_rollout(live, 77, [2, 0]), _live_rollout(live, 77, [0, 2])
    assert a[-1][2]["add_or_add_s"] == pytest.approx(b[-1][2]["add_or_add_s"], abs=1e-6)


def test_stop_and_json_round_trip_and_play(live):
    rec = score_subsets(live, 78, CANDIDATES, max_views=2)
    again = SubsetRecord.from_json(rec.to_json())
    assert again.scores.keys() == rec.scores.keys()
    np.testing.assert_allclose(again.eyes_world, rec.eyes_world)
    env = SequentialReplayEnv([again, rec], max_moves=2, sequential=True)
    obs, _ = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(3)  # stop before any view: no estimate, return 0
    assert term and r == 0.0 and info["num_views_fused"] == 0
    env.reset(seed=0)
    _, r1, *_ = env.step(0)
    _, r_stop, term, *_ = env.step(3)
    assert term and r_stop == 0.0
    res = play(env, lambda obs, t: 0 if t == 0 else 3, 2)
    np.testing.assert_allclose(res["moves"], [1, 1])
    assert res["return"][0] == pytest.approx(r1)
    from gymnasium.utils.env_checker import check_env

    check_env(SequentialReplayEnv([again, rec], max_moves=2), skip_render_check=True)
    with pytest.raises(ValueError, match="action"):
        env.step(9)
    with pytest.raises(ValueError, match="max_moves"):
        SequentialReplayEnv([rec], max_moves=3)
    assert subset_key([2, 0, 2]) == "0,2"


def test_a_two_view_estimator_is_refused():
    env = TabletopSequentialEnv(estimator="analytic", scene_config=SceneConfig(width=96, height=72))
    try:
        with pytest.raises(ValueError, match="N-view"):
            score_subsets(env, 1, CANDIDATES)
    finally:
        env.close()


def test_score_subsets_script_and_ppo_on_the_replayed_sequential_env(model, tmp_path):
    """scripts/score_subsets.py writes a file agents.train replays for TabletopSequential-v0
    (settings and estimator checked); PPO trains and resumes on it."""
    import dataclasses

    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.config import config_from_dict
    from agents.sequential_replay import load_subsets
    from agents.train import train

    score_subsets = load_script("score_subsets")

    est = tmp_path / "nview.pt"
    model.save(est)
    data = tmp_path / "subsets.json"
    argv = ["--estimator", str(est), "--candidates", "left-10cm", "right-10cm", "up-10cm",
            "--max-views", "2", "--split", "train", "--episodes", "3",
            "--out", str(data)]  # fmt: skip
    assert score_subsets.main(argv) == 0
    records, meta = load_subsets(str(data), {"estimator": str(est)})
    assert len(records) == 3 and records[0].seed == 600_000 and meta["max_views"] == 2
    with pytest.raises(ValueError, match="env settings"):
        load_subsets(str(data), {"estimator": str(est), "move_cost": 0.5})
    # a shard (episodes 2..3) and the merge: seed order, the episode in both files kept once
    shard = tmp_path / "shard.json"
    assert score_subsets.main([*argv[:-4], "--episodes", "2", "--start", "2",
                               "--out", str(shard)]) == 0  # fmt: skip
    with pytest.raises(SystemExit):  # resuming the shard's file as the split's start
        score_subsets.main([*argv[:-2], "--out", str(shard)])
    merged = tmp_path / "merged.json"
    assert score_subsets.main(["--merge", str(shard), str(data), "--out", str(merged)]) == 0
    both, _ = load_subsets(str(merged), {"estimator": str(est)})
    assert [r.seed for r in both] == [600_000, 600_001, 600_002, 600_003]
    doc = {"StereoPose/TabletopSequential-v0": {
        "algo": "PPO", "env_kwargs": {"estimator": str(est)}, "replay_data": str(data),
        "replay_held_out": 0.34, "policy": "MlpPolicy", "n_envs": 2, "n_timesteps": 32,
        "n_steps": 8, "batch_size": 8, "n_epochs": 1, "eval_freq": 16, "n_eval_episodes": 1,
        "checkpoint_freq": 16, "policy_kwargs": {"net_arch": [16]}}}  # fmt: skip
    cfg = config_from_dict(doc)
    result = train(cfg, tmp_path / "run", vec_cls=DummyVecEnv, progress_bar=False)
    assert result.num_timesteps == 32
    longer = dataclasses.replace(cfg, n_timesteps=48)
    resumed = train(longer, tmp_path / "run", resume=True, vec_cls=DummyVecEnv, progress_bar=False)
    assert resumed.num_timesteps == 48
    # the protocol on validation and test episodes, the trained policy among its rows
    sequential_protocol = load_script("sequential_protocol")
    files = {}
    for split in ("val", "test"):
        files[split] = tmp_path / f"{split}.json"
        split_argv = [*argv[:8], "--split", split, "--episodes", "2", "--out", str(files[split])]
        assert score_subsets.main(split_argv) == 0
    out = tmp_path / "proto"
    assert sequential_protocol.main(["--val", str(files["val"]), "--test", str(files["test"]),
                                     "--ppo", str(result.model_path), "--max-moves", "2",
                                     "--live", "1", "--out", str(out)]) == 0  # fmt: skip
    text = (out / "protocol.md").read_text()
    # every policy, played on the live env for the first test seed, returns what the replay did
    live = json.loads((out / "protocol.json").read_text())["live"]
    assert len(live) >= 4 and max(v["max_abs_diff"] for v in live.values()) < 1e-4
    base = ["--val", str(files["val"]), "--test", str(files["test"]), "--out", str(out)]
    for bad in (["--max-moves", "3"], ["--live", "-1"], ["--ppo", "nope.zip"],
                ["--move-cost", "nan"]):  # fmt: skip
        with pytest.raises(SystemExit):
            sequential_protocol.main([*base, *bad])
    assert "best fixed pattern" in text and "PPO" in text and "oracle" in text
    assert (out / "success_vs_travel.png").stat().st_size > 0
    table = [line for line in text.splitlines() if line.startswith("|")]
    assert "return - best fixed pattern" in table[0] and "return - confidence >" in table[0]
    assert len({line.count("|") for line in table}) == 1  # every row has every column


def test_candidate_moves_run_a_replay_policy_on_the_live_env(live):
    """agents.candidate_moves.CandidateMoves: the live env with the replay's actions and
    observations gives the replay's rewards, observations and ends, stops included."""
    from gymnasium.utils.env_checker import check_env

    from agents.candidate_moves import CandidateMoves

    rec = score_subsets(live, 79, CANDIDATES, max_views=2)
    replay = SequentialReplayEnv([rec], max_moves=2, move_cost=live.move_cost, sequential=True)
    wrapped = CandidateMoves(live, CANDIDATES)
    assert wrapped.action_space == replay.action_space
    assert wrapped.observation_space.shape == replay.observation_space.shape
    for actions in ([2, 3], [3], [0, 1], [1, 1]):
        obs_l, _ = wrapped.reset(seed=79)
        obs_r, _ = replay.reset(seed=0)
        np.testing.assert_allclose(obs_l, obs_r, atol=1e-5)
        for a in actions:
            obs_l, r_l, term_l, trunc_l, info_l = wrapped.step(a)
            obs_r, r_r, term_r, trunc_r, info_r = replay.step(a)
            assert r_l == pytest.approx(r_r, abs=1e-5)
            assert (term_l, trunc_l) == (term_r, trunc_r)
            assert info_l["is_success"] == info_r["is_success"]
            np.testing.assert_allclose(obs_l, obs_r, atol=1e-5)
        assert term_l or trunc_l
    wrapped.reset(seed=79)
    assert wrapped.step(3)[2]  # a stop before any view ends the episode the live env goes on
    with pytest.raises(RuntimeError, match="ended"):
        wrapped.step(0)
    wrapped.reset(seed=79)
    with pytest.raises(ValueError, match="action"):
        wrapped.step(7)
    with pytest.raises(ValueError, match="candidates_m"):
        CandidateMoves(live, [[0.0, 0.0, 5.0]])
    with pytest.raises(ValueError, match="TabletopSequential"):
        CandidateMoves(replay, CANDIDATES)
    check_env(CandidateMoves(live, CANDIDATES), skip_render_check=True)


def test_a_pose_taken_again_is_fused_once(model):
    """Going back to a view already taken adds nothing to the volume (the env would otherwise
    weigh that image twice): live and replay agree on sequences that repeat a move."""
    env = TabletopSequentialEnv(
        estimator=model, max_steps=3, scene_config=SceneConfig(width=96, height=72)
    )
    try:
        rec = score_subsets(env, 80, CANDIDATES, max_views=3)
        replay = SequentialReplayEnv([rec], max_moves=3, move_cost=env.move_cost, sequential=True)
        for actions in ([0, 1, 1], [2, 0, 2]):
            want = _live_rollout(env, 80, actions)
            replay.reset(seed=0)
            for a, (state, r, info) in zip(actions, want, strict=True):
                obs, r2, *_, info2 = replay.step(a)
                assert r2 == pytest.approx(r, abs=1e-5)
                assert info2["num_views_fused"] == info["num_views_fused"]
                np.testing.assert_allclose(obs, state, atol=1e-5)
            assert want[-1][2]["num_views_fused"] == 2
    finally:
        env.close()
