"""envs.viewpoints: where the sampled cameras are, where they aim, and the trajectory steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.camera import intrinsics_from_fovy, sample_view_on_cap
from envs.viewpoints import (
    ViewpointConfig,
    env_move,
    fixation_point,
    place_camera,
    sample_camera,
    sample_trajectory,
)
from estimator.geometry import check_rigid, invert_transform, project, transform_points

W, H = 320, 240
K = intrinsics_from_fovy(45.0, W, H)
TARGET = np.array([0.02, -0.01, 0.05])


def _pixel(T: np.ndarray, point: np.ndarray = TARGET) -> np.ndarray:
    uv, z = project(transform_points(invert_transform(T), point[None]), K)
    assert z[0] > 0
    return uv[0]


def test_sampled_cameras_put_the_target_anywhere_in_the_central_band():
    cfg = ViewpointConfig()
    rng = np.random.default_rng(0)
    poses = [sample_camera(rng, TARGET, K, (W, H), cfg) for _ in range(500)]
    uv = np.array([_pixel(T) for T in poses])
    off = uv - [(W - 1) / 2, (H - 1) / 2]
    half = 0.5 * cfg.image_fraction * np.array([W, H])
    assert np.all(np.abs(off) <= half + 1e-6)
    assert np.all(off.max(0) - off.min(0) > 0.7 * 2 * half)  # spread over the band
    d = np.linalg.norm([T[:3, 3] - TARGET for T in poses], axis=1)
    assert d.min() >= 0.30 - 1e-9 and d.max() <= 1.30 + 1e-9 and d.max() - d.min() > 0.8
    for T in poses[:20]:
        check_rigid("T", T, atol=1e-9)


def test_roll_spreads_and_up_stays_near_world_up():
    cfg = ViewpointConfig(image_fraction=0.0)
    rng = np.random.default_rng(1)
    rolls = []
    for _ in range(300):
        T = sample_camera(rng, TARGET, K, (W, H), cfg)
        ray = T[:3, 2]  # optical axis through the target (image_fraction 0)
        level = np.cross(ray, [0.0, 0.0, 1.0])
        level /= np.linalg.norm(level)  # image x of the unrolled look-at camera
        rolls.append(math.degrees(math.atan2(np.cross(level, T[:3, 0]) @ ray, level @ T[:3, 0])))
    rolls = np.array(rolls)
    assert np.abs(rolls).max() <= 15.0 + 1e-6 and rolls.min() < -12 and rolls.max() > 12


def test_no_aim_no_roll_is_the_cap_sampler():
    """image_fraction 0, roll 0: exactly ``sample_view_on_cap`` (the env's old reference)."""
    cfg = ViewpointConfig(
        distance_m=(0.45, 0.75), elevation_deg=(25, 65), image_fraction=0.0, roll_deg=0.0,
        look_jitter_m=0.02,
    )  # fmt: skip
    for seed in range(5):
        a = sample_camera(np.random.default_rng(seed), TARGET, K, (W, H), cfg)
        b = sample_view_on_cap(
            np.random.default_rng(seed), TARGET, (0.45, 0.75), (25, 65), jitter_m=0.02
        )
        np.testing.assert_array_equal(a, b)


def test_paper_steps_keep_the_baseline_statistics():
    cfg = ViewpointConfig(env_move_prob=0.0)
    poses = sample_trajectory(np.random.default_rng(0), TARGET, K, (W, H), 2000, cfg)
    c = np.array([T[:3, 3] for T in poses])
    steps = np.linalg.norm(np.diff(c, axis=0), axis=1)
    assert steps.mean() == pytest.approx(0.17, abs=0.01)
    assert 0.004 - 1e-9 <= steps.min() < 0.006
    r = np.linalg.norm(c - TARGET, axis=1)
    assert r.min() >= 0.30 - 1e-9 and r.max() <= 1.30 + 1e-9
    elev = np.degrees(np.arcsin((c - TARGET)[:, 2] / r))
    assert elev.min() >= 15 - 1e-6 and elev.max() <= 65 + 1e-6
    uv = np.array([_pixel(T) for T in poses[:200]])
    assert np.all(np.abs(uv - [(W - 1) / 2, (H - 1) / 2]) <= [0.4 * W + 1e-6, 0.4 * H + 1e-6])


def test_mixed_trajectory_is_deterministic_and_sees_the_target():
    cfg = ViewpointConfig()
    a = sample_trajectory(np.random.default_rng(5), TARGET, K, (W, H), 300, cfg)
    b = sample_trajectory(np.random.default_rng(5), TARGET, K, (W, H), 300, cfg)
    np.testing.assert_array_equal(np.array(a), np.array(b))
    c = np.array([T[:3, 3] for T in a])
    assert c[:, 2].min() >= cfg.min_camera_height - 1e-9
    z = np.array([transform_points(invert_transform(T), TARGET[None])[0, 2] for T in a])
    assert z.min() > 0  # the target is always in front of the camera


def test_env_moves_fixate_off_the_target_mostly_in_depth():
    cfg = ViewpointConfig()
    rng = np.random.default_rng(2)
    T_prev = sample_camera(rng, TARGET, K, (W, H), cfg)
    ray = TARGET - T_prev[:3, 3]
    ray /= np.linalg.norm(ray)
    off = np.array([fixation_point(rng, T_prev, TARGET, cfg) - TARGET for _ in range(2000)])
    along = off @ ray
    across = np.linalg.norm(off - along[:, None] * ray, axis=1)
    assert np.std(along) == pytest.approx(0.10, rel=0.1)
    assert np.mean(np.abs(along) >= 0.10) > 0.25  # a good share is off by 10 cm or more
    assert np.sqrt(np.mean(across**2) / 2) == pytest.approx(0.03, rel=0.1)


def test_env_moves_are_the_envs_displacements():
    cfg = ViewpointConfig()
    rng = np.random.default_rng(3)
    T_prev = sample_camera(rng, TARGET, K, (W, H), cfg)
    n_axis = 0
    for _ in range(400):
        T = env_move(rng, T_prev, TARGET, K, cfg)
        d = transform_points(invert_transform(T_prev), T[:3, 3][None])[0]
        assert np.all(np.abs(d) <= cfg.max_move_m + 0.2)  # + place_camera's push
        assert T[2, 3] >= cfg.min_camera_height - 1e-9
        n_axis += int(np.sum(np.abs(d) > 1e-9) == 1)
    assert 0.25 < n_axis / 400 < 0.6  # about half are sweeps along one camera axis


def test_place_camera_keeps_height_and_distance():
    T_ref = sample_camera(np.random.default_rng(0), TARGET, K, (W, H), ViewpointConfig())
    rng = np.random.default_rng(4)
    for _ in range(200):
        eye = TARGET + rng.normal(size=3) * 0.15
        out = place_camera(eye, TARGET, T_ref, 0.05, 0.15)
        assert out[2] >= 0.05 - 1e-12
        assert np.linalg.norm(out - TARGET) >= 0.15 - 1e-9
    far = np.array([0.5, 0.2, 0.4])
    np.testing.assert_array_equal(place_camera(far, TARGET, T_ref, 0.05, 0.15), far)
    on = place_camera(TARGET, TARGET, T_ref, 0.0, 0.15)  # on the fixation point: back off
    np.testing.assert_allclose(on, TARGET - 0.15 * T_ref[:3, 2])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(distance_m=(0.0, 1.0)), "distance_m"),
        (dict(distance_m=(1.0, 0.5)), "distance_m"),
        (dict(elevation_deg=(10.0, 95.0)), "elevation_deg"),
        (dict(azimuth_deg=(1.0, 2.0, 3.0)), "azimuth_deg"),
        (dict(image_fraction=1.5), "image_fraction"),
        (dict(roll_deg=-1.0), "roll_deg"),
        (dict(look_jitter_m=float("nan")), "look_jitter_m"),
        (dict(min_baseline_m=0.0), "min_baseline_m"),
        (dict(mean_baseline_m=0.001), "mean_baseline_m"),
        (dict(env_move_prob=2.0), "env_move_prob"),
        (dict(max_move_m=0.0), "max_move_m"),
        (dict(fixation_offset_m=-0.1), "fixation_offset_m"),
        (dict(min_camera_distance=-1.0), "min_camera_distance"),
        (dict(min_visib_fract=1.0), "min_visib_fract"),
        (dict(max_tries=0), "max_tries"),
    ],
)
def test_bad_config_values(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ViewpointConfig(**kwargs)


def test_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="image_size"):
        sample_camera(rng, TARGET, K, (W, 0), ViewpointConfig())
    with pytest.raises(ValueError, match="num_views"):
        sample_trajectory(rng, TARGET, K, (W, H), 0, ViewpointConfig())
