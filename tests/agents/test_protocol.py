"""The agent protocol: seeds, fixed moves, one-reset scoring, the validation choice, intervals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from agents.config import PPOConfig
from agents.episode_scoring import (
    TRAINING_RECORD,
    EpisodeScores,
    PolicySpec,
    check_training_env,
    run_scoring,
    score_episode,
    training_record,
)
from agents.make_env import load_env_kwargs
from agents.policies import FixedPolicy, RandomPolicy, discrete_candidates
from agents.protocol import (
    MAX_EPISODES_PER_SPLIT,
    TEST_SEED_OFFSET,
    VAL_SEED_OFFSET,
    best_fixed,
    fixed_moves,
    format_markdown,
    gap_fraction,
    move_headroom,
    split_seeds,
    summarise,
)
from agents.scorer import CandidateScorer, ScorerPolicy, fit_scorer, save_scorer
from tests.scripts import load_script


def _episode(seed, rewards: dict[str, float]) -> EpisodeScores:
    return EpisodeScores(
        seed,
        {
            n: {"reward": r, "add": 0.01 * (1 - r), "success": r > 0.5, "travel_m": 0.1,
                "displacement_ref": [0.1, 0.0, 0.0]}
            for n, r in rewards.items()
        },
    )  # fmt: skip


def test_split_seeds_are_disjoint_and_checked():
    val, test = split_seeds("val", 300), split_seeds("test", 300)
    assert not set(val) & set(test)
    assert min(val) == VAL_SEED_OFFSET and min(test) == TEST_SEED_OFFSET
    assert min(val) >= 1_000_000  # above every training seed
    with pytest.raises(ValueError, match="split"):
        split_seeds("train", 3)
    with pytest.raises(ValueError, match="n_episodes"):
        split_seeds("val", 0)
    fresh = split_seeds("test", 1600, start=600)  # a fresh test split after a 600-episode run
    assert fresh[0] == TEST_SEED_OFFSET + 600 and len(fresh) == 1600
    assert not set(fresh) & set(split_seeds("test", 600)) and not set(fresh) & set(val)
    with pytest.raises(ValueError, match="start"):
        split_seeds("test", 3, start=-1)
    with pytest.raises(ValueError, match="n_episodes"):  # would run into the next split's seeds
        split_seeds("val", 10, start=MAX_EPISODES_PER_SPLIT - 5)


def test_fixed_moves_lengths_names_and_the_discrete_envs_candidates():
    moves = fixed_moves(0.3)
    assert len(moves) == 40
    d = np.stack(list(moves.values()))
    assert np.abs(d).max() <= 0.3 + 1e-12
    np.testing.assert_allclose(np.sort(np.unique(np.round(np.linalg.norm(d, axis=1), 9))),
                               [0.05, 0.1, 0.2, 0.3])  # fmt: skip
    np.testing.assert_allclose(moves["up-10cm"], [0.0, -0.1, 0.0])
    np.testing.assert_allclose(moves["back-30cm"], [0.0, 0.0, -0.3])
    np.testing.assert_allclose(moves["down-right-5cm"], [0.05 / np.sqrt(2)] * 2 + [0.0])
    # the 32 image-plane moves are TabletopDiscrete-v0's candidates, in its action order
    np.testing.assert_allclose(d[:32], discrete_candidates({"estimator": "analytic"}), atol=1e-12)
    with pytest.raises(ValueError, match="fractions"):
        fixed_moves(0.3, fractions=(0.5, 1.5))
    with pytest.raises(ValueError, match="max_baseline"):
        fixed_moves(0.0)
    with pytest.raises(ValueError, match="round to"):
        fixed_moves(0.02, fractions=(1 / 3, 2 / 3))  # both 1 cm


def test_best_fixed_is_chosen_on_validation_and_the_table_says_so():
    # val: "a" is best; test: "b" is best, so the test table must keep "a" as the choice
    val = [_episode(VAL_SEED_OFFSET + i, {"a": 1.0, "b": 0.0}) for i in range(4)]
    test = [_episode(TEST_SEED_OFFSET + i, {"a": 0.2, "b": 0.6, "p": 0.4}) for i in range(5)]
    res = summarise(val, test, ["a", "b"], ["p"], n_boot=200)
    assert res.best_fixed == "a"
    assert best_fixed(test, ["a", "b"]) == "b"
    names = [r.name for r in res.rows]
    assert names[0] == "p" and "a (best fixed on val)" in names
    assert "b (best fixed on these test episodes)" in names
    p_row = res.rows[0]  # p: reward 0.4 every episode -> ADD 0.6 cm, travel 0.1 m
    assert p_row.add_m.value == pytest.approx(0.006) and p_row.add_m.low == pytest.approx(0.006)
    assert p_row.travel_m.value == pytest.approx(0.1) and p_row.travel_m.n == 5
    (cmp,) = res.comparisons
    assert cmp.reward.value == pytest.approx(0.2)
    # oracle = b every episode (0.6): p closes (0.4 - 0.2) / (0.6 - 0.2) = half the gap
    assert cmp.gap_fraction.value == pytest.approx(0.5)
    assert cmp.reward_vs_test_best.value == pytest.approx(-0.2)  # against b, best on test
    assert [r.name for r in res.val_rows] == ["a (best fixed)"]  # p was not scored on val
    text = format_markdown(res)
    assert "chosen on 4 validation episodes: a" in text and "| p |" in text
    assert "0.60 [0.60, 0.60] cm | 0.100 [0.100, 0.100] m" in text
    with pytest.raises(ValueError, match="disjoint"):
        summarise(val, val, ["a", "b"], [], n_boot=10)
    # paired differences between policies (or fixed moves): p - b = -0.2 on every episode
    res = summarise(val, test, ["a", "b"], ["p"], n_boot=50, between=[("p", "b")])
    ((a, b, r, _),) = res.between
    assert (a, b) == ("p", "b") and r.value == pytest.approx(-0.2) and r.n == 5
    assert "| p - b | -0.200 [-0.200, -0.200] |" in format_markdown(res)
    with pytest.raises(ValueError, match="between"):
        summarise(val, test, ["a", "b"], ["p"], n_boot=10, between=[("p", "q")])


def test_move_headroom_counts_what_the_choice_of_move_can_win():
    eps = [
        _episode(1, {"a": 1.0, "b": 0.0}),  # only a succeeds
        _episode(2, {"a": 0.9, "b": 0.8}),  # both do
        _episode(3, {"a": 0.1, "b": 0.2}),  # neither
    ]
    text = move_headroom(eps, ["a", "b"])
    assert "best fixed a reward 0.667, success 66.7 %, travel 0.100 m" in text
    assert "oracle reward 0.700, success 66.7 %, travel 0.100 m" in text
    assert "a uniform pick reward 0.500, success 50.0 %" in text
    assert "Some move succeeds in 2, every move in 1, none in 1." in text


def test_gap_fraction_interval_covers_and_reports_no_gap():
    rng = np.random.default_rng(0)
    f = rng.normal(0.0, 0.1, 400)
    o = f + 1.0
    p = f + 0.3 + rng.normal(0, 0.05, 400)
    g = gap_fraction(p, f, o, n_boot=500)
    assert g.low < 0.3 < g.high and g.high - g.low < 0.05
    nogap = gap_fraction(p, f, f, n_boot=50)
    assert np.isnan(nogap.value)
    # a gap in 5 episodes of 400: < 1 % of the resamples miss all five (left out)
    o_five = f.copy()
    o_five[:5] += 1.0
    rare = gap_fraction(f, f, o_five, n_boot=500)
    assert rare.value == 0.0 and rare.low == rare.high == 0.0
    o_one = f.copy()  # in 1 of 400: ~37 % of the resamples have no gap, the bounds say so
    o_one[0] += 1.0
    one = gap_fraction(f, f, o_one, n_boot=500)
    assert one.value == 0.0 and np.isnan(one.low) and np.isnan(one.high)
    with pytest.raises(ValueError, match="equal"):
        gap_fraction(p, f, o[:3])


def test_score_episode_matches_step_and_scores_shared_moves_once(monitor_env):
    moves = {"right-10cm": np.array([0.1, 0.0, 0.0]), "up-20cm": np.array([0.0, -0.2, 0.0])}
    clipped = FixedPolicy([0.3, 0.0, 0.0], 0.3)
    clipped.action = np.array([5.0, -3.0, 0.2], np.float32)  # out of range: clipped as step does
    low = FixedPolicy([0.0, 0.3, 0.0], 0.3)  # down 30 cm: pushed up to min_camera_height
    policies = {"same-as-right": FixedPolicy([0.1, 0.0, 0.0], 0.3), "random": RandomPolicy(3),
                "clipped": clipped, "low": low}  # fmt: skip
    calls = []
    base = monitor_env.unwrapped
    orig = base.try_displacements
    base.try_displacements = lambda c: calls.append(len(c)) or orig(c)
    try:
        ep = score_episode(monitor_env, 123, moves, policies)
    finally:
        del base.try_displacements
    assert calls == [5]  # the fixed policy's move is scored once with "right-10cm"
    assert ep.moves["same-as-right"] == ep.moves["right-10cm"]
    actions = {"up-20cm": [0.0, -2 / 3, 0.0], "right-10cm": [1 / 3, 0.0, 0.0],
               "clipped": clipped.action, "low": low.action}  # fmt: skip
    for name, action in actions.items():
        monitor_env.reset(seed=123)
        _, reward, _, _, info = monitor_env.step(np.array(action, np.float32))
        got = ep.moves[name]
        assert got["reward"] == pytest.approx(reward)
        assert got["add"] == pytest.approx(info["add_or_add_s"])
        assert got["success"] == info["is_success"]
        assert got["travel_m"] == pytest.approx(info["travel_m"])
        np.testing.assert_allclose(got["displacement_ref"], info["displacement_ref"], atol=1e-9)
    assert ep.moves["clipped"]["displacement_ref"][0] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="also fixed moves"):
        score_episode(monitor_env, 1, moves, {"up-20cm": RandomPolicy()})


def test_run_scoring_resumes_from_its_cache_and_refuses_other_settings(tmp_path):
    kw = {"estimator": "analytic"}
    moves = {"right-5cm": np.array([0.05, 0.0, 0.0])}
    cache = tmp_path / "c.json"
    first = run_scoring([5], kw, moves, {"random": PolicySpec("random")}, cache=cache,
                        progress=False, chunk=1)  # fmt: skip
    data = json.loads(cache.read_text())
    data["episodes"][0]["moves"]["right-5cm"]["reward"] = 123.0  # marks the cached episode
    cache.write_text(json.dumps(data))
    both = run_scoring([6, 5], kw, moves, {"random": PolicySpec("random")}, cache=cache,
                       progress=False)  # fmt: skip
    assert [r.seed for r in both] == [6, 5]
    assert both[1].moves["right-5cm"]["reward"] == 123.0  # read back, not recomputed
    assert both[1].moves["random"] == first[0].moves["random"]
    assert sorted(e["seed"] for e in json.loads(cache.read_text())["episodes"]) == [5, 6]
    with pytest.raises(ValueError, match="other settings"):
        run_scoring([5], kw, {"left-5cm": np.array([-0.05, 0.0, 0.0])}, cache=cache,
                    progress=False)  # fmt: skip
    obs = run_scoring([7], kw, moves, cache=tmp_path / "o.json", keep_observation=True,
                      progress=False)  # fmt: skip
    assert obs[0].observation["ref"].shape == (64, 64, 3)
    back = run_scoring([7], kw, moves, cache=tmp_path / "o.json", keep_observation=True,
                       progress=False)  # fmt: skip
    np.testing.assert_array_equal(back[0].observation["ref"], obs[0].observation["ref"])


def test_run_scoring_in_two_workers_matches_one_and_reports_a_broken_policy(tmp_path):
    kw = {"estimator": "analytic"}
    moves = {"up-10cm": np.array([0.0, -0.1, 0.0])}
    specs = {"random": PolicySpec("random")}
    one = run_scoring([1, 2, 3], kw, moves, specs, progress=False, chunk=1)
    two = run_scoring([1, 2, 3], kw, moves, specs, workers=2, progress=False, chunk=1)
    assert [r.moves for r in one] == [r.moves for r in two]
    bad = tmp_path / "not_a_model.zip"
    bad.write_bytes(b"junk")
    (tmp_path / TRAINING_RECORD).write_text(json.dumps(training_record(kw)))  # its record
    with pytest.raises(RuntimeError, match="building the env or a policy failed"):
        run_scoring([1, 2], kw, moves, {"ppo": PolicySpec("ppo", str(bad))}, workers=2,
                    progress=False, chunk=1)  # fmt: skip


def test_a_policy_trained_on_other_episodes_is_refused(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(PPOConfig(env_kwargs={"estimator": "analytic",
                                               "move_cost": 0.3}).to_yaml())  # fmt: skip
    (run / "final_model.zip").write_bytes(b"")
    spec = PolicySpec("ppo", str(run / "final_model.zip"))
    with pytest.raises(ValueError, match="move_cost: trained 0.3 vs now None"):
        check_training_env(spec, {"estimator": "analytic"})
    check_training_env(spec, {"estimator": "analytic", "move_cost": 0.3})  # the same: passes


def test_the_training_record_wins_and_holds_the_estimator_files_hash(tmp_path):
    est = tmp_path / "est.pt"
    est.write_bytes(b"weights v1")
    kw = {"estimator": str(est), "object": "mug"}
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    zip_ = run / "checkpoints" / "ppo_64_steps.zip"
    zip_.write_bytes(b"")
    spec = PolicySpec("ppo", str(zip_))
    with pytest.raises(ValueError, match="no record of the episodes"):
        check_training_env(spec, kw)  # a learned policy without a record is refused
    (run / TRAINING_RECORD).write_text(json.dumps(training_record(kw)))
    (run / "config.yaml").write_text(PPOConfig(env_kwargs={"move_cost": 0.3}).to_yaml())
    check_training_env(spec, kw)  # the record (one folder up) wins over config.yaml
    est.write_bytes(b"weights v2")  # retrained at the same path
    with pytest.raises(ValueError, match="SHA-256"):
        check_training_env(spec, kw)


def test_a_shipped_policy_is_checked_against_its_manifests_config(tmp_path):
    cfg = tmp_path / "ppo.yaml"
    cfg.write_text(PPOConfig(env_kwargs={"estimator": "analytic", "move_cost": 0.3}).to_yaml())
    ship = tmp_path / "checkpoints"
    ship.mkdir()
    (ship / "ppo-mug.zip").write_bytes(b"")
    (ship / "manifest.json").write_text(json.dumps({"ppo-mug.zip": {"config": str(cfg)}}))
    spec = PolicySpec("ppo", str(ship / "ppo-mug.zip"))
    check_training_env(spec, {"estimator": "analytic", "move_cost": 0.3})
    with pytest.raises(ValueError, match="manifest.json"):
        check_training_env(spec, {"estimator": "analytic"})


def test_load_env_kwargs_reads_yaml_and_overrides(tmp_path):
    p = tmp_path / "e.yaml"
    p.write_text("object: mug\ndistance: [0.3, 1.3]\nscene_config: {min_distractors: 4}\n")
    kw = load_env_kwargs(p, estimator="analytic", object=None)
    assert kw == {"object": "mug", "distance": [0.3, 1.3], "scene_config": {"min_distractors": 4},
                  "estimator": "analytic"}  # fmt: skip
    p.write_text("- 1\n")
    with pytest.raises(ValueError, match="mapping"):
        load_env_kwargs(p)


def test_scorer_learns_a_rule_visible_in_the_image(tmp_path):
    # reward: move 0 is best when the crop's left half is bright, move 1 otherwise
    rng = np.random.default_rng(0)
    E, S = 240, 16
    bright = rng.random(E) < 0.5
    ref = rng.integers(0, 60, (E, S, S, 3)).astype(np.uint8)
    ref[bright, :, : S // 2] = 230
    state = rng.normal(size=(E, 4)).astype(np.float32)
    rewards = np.stack([np.where(bright, 1.0, 0.0), np.where(bright, 0.0, 1.0),
                        np.full(E, 0.3)], 1)  # fmt: skip
    fit = fit_scorer(ref, state, rewards, epochs=15, batch_size=32)
    assert fit.held_out["scorer"] > 0.9 > fit.held_out["best_single_move"]
    moves = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0, -0.2, 0]])
    path = save_scorer(tmp_path / "s.pt", fit.model, moves, ["r", "l", "u"], {"note": "test"})
    policy = ScorerPolicy.load(path, max_baseline=0.3)
    a, _ = policy.predict({"ref": ref[0], "state": state[0]})
    np.testing.assert_allclose(a, moves[0 if bright[0] else 1] / 0.3, atol=1e-6)
    batch, _ = policy.predict({"ref": ref[:5], "state": state[:5]})
    assert batch.shape == (5, 3)
    with pytest.raises(ValueError, match="ref"):
        policy.predict({"ref": ref[0, :8], "state": state[0]})
    with pytest.raises(ValueError, match="max_baseline"):
        ScorerPolicy.load(path, max_baseline=0.05)
    torch.save({"format": "other"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not a candidate scorer"):
        ScorerPolicy.load(tmp_path / "x.pt", 0.3)


def test_fit_scorer_rejects_bad_input():
    ref = np.zeros((10, 16, 16, 3), np.uint8)
    with pytest.raises(ValueError, match="rewards"):
        fit_scorer(ref, np.zeros((10, 2)), np.full((10, 3), np.nan))
    with pytest.raises(ValueError, match="ref"):
        fit_scorer(ref.astype(np.float32), np.zeros((10, 2)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="obs_size"):
        CandidateScorer(3, 2, obs_size=20)
    with pytest.raises(ValueError, match="epochs"):
        fit_scorer(ref, np.zeros((10, 2)), np.zeros((10, 3)), epochs=0)


def test_protocol_script_writes_its_table_and_trade_off_figure(tmp_path):
    script = load_script("agent_protocol")
    out = tmp_path / "protocol"
    script.main(["--estimator", "analytic", "--val-episodes", "2", "--test-episodes", "2",
                 "--out", str(out), "--n-boot", "50"])  # fmt: skip
    text = (out / "protocol.md").read_text()
    assert "smoke run, not a result" in text and "| random |" in text and "| heuristic |" in text
    assert json.loads((out / "protocol.json").read_text())["test_seeds"] == [
        TEST_SEED_OFFSET,
        TEST_SEED_OFFSET + 1,
    ]
    assert (out / "success_vs_travel.png").stat().st_size > 10_000
