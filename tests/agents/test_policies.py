from __future__ import annotations

import numpy as np
import pytest

from agents.heuristic import HeuristicPolicy
from agents.policies import (
    FixedPolicy,
    OraclePolicy,
    RandomPolicy,
    fixed_policies,
)

OBS = {
    "ref": np.zeros((64, 64, 3), np.uint8),
    "query": np.zeros((64, 64, 3), np.uint8),
    "state": np.zeros(17, np.float32),
}


def test_fixed_grid_directions_and_scaling():
    pols = fixed_policies(max_baseline=0.3)
    assert len(pols) == 16
    np.testing.assert_allclose(pols["left-10cm"].predict(OBS)[0], [-1 / 3, 0, 0], atol=1e-7)
    np.testing.assert_allclose(pols["right-30cm"].predict(OBS)[0], [1, 0, 0], atol=1e-7)
    np.testing.assert_allclose(pols["up-20cm"].predict(OBS)[0], [0, -2 / 3, 0], atol=1e-7)  # y down
    np.testing.assert_allclose(pols["forward-5cm"].predict(OBS)[0], [0, 0, 1 / 6], atol=1e-7)
    np.testing.assert_allclose(pols["up-20cm"].displacement_m, [0, -0.2, 0])


def test_fixed_batched_and_checks():
    p = FixedPolicy([0.1, 0.0, 0.0], max_baseline=0.2)
    batch = {k: np.stack([v] * 5) for k, v in OBS.items()}
    a, state = p.predict(batch)
    assert a.shape == (5, 3) and state is None
    np.testing.assert_allclose(a[:, 0], 0.5)
    with pytest.raises(ValueError, match="displacement_m"):
        FixedPolicy([0.4, 0.0, 0.0], max_baseline=0.3)
    with pytest.raises(ValueError, match="displacement_m"):
        FixedPolicy([0.1, 0.0], max_baseline=0.3)
    with pytest.raises(ValueError, match="max_baseline"):
        FixedPolicy([0.1, 0.0, 0.0], max_baseline=0.0)


def test_random_is_reproducible_per_episode_and_in_range():
    p = RandomPolicy(seed=3)
    p.reset(42)
    a1 = p.predict(OBS)[0]
    p.reset(43)
    a2 = p.predict(OBS)[0]
    p.reset(42)
    np.testing.assert_array_equal(p.predict(OBS)[0], a1)
    assert not np.array_equal(a1, a2)
    p.reset(0)
    many = np.stack([p.predict(OBS)[0] for _ in range(200)])
    assert many.shape == (200, 3) and np.all(np.abs(many) <= 1)
    assert many.std(0).min() > 0.4  # uniform on [-1, 1]: std 0.577


def _scene(occluder_side: str | None) -> np.ndarray:
    """A red disc (the target) on a two-tone checker table, maybe with a blue block beside it."""
    yy, xx = np.mgrid[:64, :64]
    img = np.where(((xx // 8 + yy // 8) % 2)[..., None] == 0, [120, 160, 120], [100, 140, 100])
    img = img.astype(np.uint8)
    img[(xx - 32) ** 2 + (yy - 32) ** 2 < 14**2] = (200, 38, 30)
    if occluder_side == "left":
        img[20:44, 8:19] = (30, 40, 200)  # touching the disc's left edge (x = 18)
    if occluder_side == "below":
        img[45:58, 22:42] = (30, 40, 200)
    return img


def test_heuristic_moves_away_from_the_occluder():
    h = HeuristicPolicy((0.8, 0.15, 0.12), magnitude_m=0.2, default_displacement_m=(0, 0, 0.1))
    obs = dict(OBS, ref=_scene("left"))
    a, _ = h.predict(obs)
    np.testing.assert_allclose(h.last_direction, [-1, 0], atol=0.05)  # occluder on the left
    np.testing.assert_allclose(a, [0.2 / 0.3, 0, 0], atol=0.05)  # -> move right
    a, _ = h.predict(dict(OBS, ref=_scene("below")))
    np.testing.assert_allclose(a, [0, -0.2 / 0.3, 0], atol=0.05)  # below -> move up (-y)
    a, _ = h.predict(dict(OBS, ref=_scene(None)))
    assert h.last_direction is None
    np.testing.assert_allclose(a, [0, 0, 0.1 / 0.3], atol=1e-6)  # default move
    a, _ = h.predict({k: np.stack([v, v]) for k, v in obs.items()})
    assert a.shape == (2, 3)


def test_heuristic_ignores_the_objects_own_other_colours():
    img = _scene(None)
    img[26:38, 44:50] = (235, 235, 230)  # a white "handle" next to the red body
    h = HeuristicPolicy((0.8, 0.15, 0.12))
    h.predict(dict(OBS, ref=img))
    assert h.last_direction is not None  # without knowing the handle colour: an "occluder"
    h = HeuristicPolicy((0.8, 0.15, 0.12), other_rgbs=[(0.92, 0.92, 0.90)])
    h.predict(dict(OBS, ref=img))
    assert h.last_direction is None


def test_oracle_picks_the_best_candidate(monitor_env):
    cands = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [-0.2, 0.0, 0.0], [0.0, -0.3, 0.0]])
    oracle = OraclePolicy(cands, env_kwargs={"estimator": "analytic"}, criterion="add")
    try:
        with pytest.raises(RuntimeError, match="reset"):
            oracle.predict(OBS)
        seed = 10_000_003
        oracle.reset(seed)
        assert oracle.last_adds.shape == (4,)
        best = int(np.argmin(oracle.last_adds))
        obs, _ = monitor_env.reset(seed=seed)
        a, _ = oracle.predict(obs)
        np.testing.assert_allclose(a, cands[best] / 0.3, atol=1e-6)
        _, _, _, _, info = monitor_env.step(a)  # the evaluated env gives the same outcome
        # float32 actions: the camera differs from the oracle's float64 candidate by ~1e-9 m
        assert info["add_or_add_s"] == pytest.approx(oracle.last_adds[best], rel=1e-6)
        obs_other, _ = monitor_env.reset(seed=seed + 1)
        with pytest.raises(RuntimeError, match="seed"):
            oracle.predict(obs_other)
    finally:
        oracle.close()
    with pytest.raises(ValueError, match="candidates_m"):
        OraclePolicy(np.zeros((3, 2)))
