import math

import numpy as np
import pytest

from envs.camera import intrinsics_from_fovy, look_at, sample_view_on_cap
from estimator.geometry import check_rigid, invert_transform, project, transform_points


def test_intrinsics_closed_form():
    K = intrinsics_from_fovy(60.0, 320, 240)
    f = 120.0 / math.tan(math.radians(30.0))
    np.testing.assert_allclose(K, [[f, 0, 159.5], [0, f, 119.5], [0, 0, 1]])


@pytest.mark.parametrize(
    "args, name",
    [
        ((0.0, 10, 10), "fovy_deg"),
        ((180.0, 10, 10), "fovy_deg"),
        ((float("nan"), 10, 10), "fovy_deg"),
        ((45.0, 0, 10), "width"),
        ((45.0, 10, -3), "height"),
        ((45.0, 10.5, 10), "width"),
    ],
)
def test_intrinsics_bad_input(args, name):
    with pytest.raises(ValueError, match=name):
        intrinsics_from_fovy(*args)


def _rotation_is_proper(T):
    check_rigid("T", T, atol=1e-9)


@pytest.mark.parametrize(
    "eye, target",
    [
        ([1.0, 2.0, 3.0], [0.0, 0.0, 0.0]),
        ([0.3, -0.2, 0.1], [0.1, 0.1, 0.0]),
        ([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]),  # straight down: parallel to up
        ([0.0, 0.0, -1.0], [0.0, 0.0, 0.0]),  # straight up
    ],
)
def test_look_at_target_projects_to_image_centre(eye, target):
    T_world_cam = look_at(eye, target)
    _rotation_is_proper(T_world_cam)
    np.testing.assert_allclose(T_world_cam[:3, 3], eye)
    K = intrinsics_from_fovy(45.0, 64, 48)
    p_cam = transform_points(invert_transform(T_world_cam), np.array([target]))
    uv, z = project(p_cam, K)
    np.testing.assert_allclose(uv[0], [31.5, 23.5], atol=1e-9)
    assert z[0] == pytest.approx(np.linalg.norm(np.subtract(target, eye)))


def test_look_at_axes_closed_form():
    # Looking along world +x with z up: image right is world -y, image down is world -z.
    T = look_at([0.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    np.testing.assert_allclose(T[:3, :3], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)


def test_look_at_up_appears_up():
    T = look_at([1.0, -1.0, 0.8], [0.0, 0.0, 0.0])
    # A point above the target projects higher in the image (smaller v).
    K = intrinsics_from_fovy(45.0, 64, 48)
    uv, _ = project(transform_points(invert_transform(T), np.array([[0, 0, 0], [0, 0, 0.1]])), K)
    assert uv[1, 1] < uv[0, 1]
    assert uv[1, 0] == pytest.approx(uv[0, 0])


def test_look_at_bad_input():
    with pytest.raises(ValueError, match="eye"):
        look_at([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="target"):
        look_at([1.0, 1.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="up"):
        look_at([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], up=(0.0, 0.0, 0.0))


def test_sample_view_on_cap_ranges_and_determinism():
    target = np.array([0.1, -0.05, 0.04])
    rng = np.random.default_rng(0)
    for _ in range(50):
        T = sample_view_on_cap(rng, target, distance=(0.5, 0.6), elevation_deg=(30, 40))
        _rotation_is_proper(T)
        offset = T[:3, 3] - target
        dist = np.linalg.norm(offset)
        assert 0.5 - 1e-9 <= dist <= 0.6 + 1e-9
        elev = math.degrees(math.asin(offset[2] / dist))
        assert 30 - 1e-6 <= elev <= 40 + 1e-6
        np.testing.assert_allclose(T[:3, 2], -offset / dist, atol=1e-12)  # looks at target
    a = sample_view_on_cap(np.random.default_rng(7), target, jitter_m=0.02)
    b = sample_view_on_cap(np.random.default_rng(7), target, jitter_m=0.02)
    np.testing.assert_array_equal(a, b)


def test_sample_view_on_cap_fixed_values():
    T = sample_view_on_cap(
        np.random.default_rng(0), np.zeros(3), distance=1.0, elevation_deg=90.0, azimuth_deg=0.0
    )
    np.testing.assert_allclose(T[:3, 3], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(distance=(0.0, 0.5)), "distance"),
        (dict(distance=(0.7, 0.5)), "distance"),
        (dict(elevation_deg=(10, 95)), "elevation_deg"),
        (dict(azimuth_deg=(1, 2, 3)), "azimuth_deg"),
        (dict(jitter_m=-0.1), "jitter_m"),
    ],
)
def test_sample_view_on_cap_bad_input(kwargs, name):
    with pytest.raises(ValueError, match=name):
        sample_view_on_cap(np.random.default_rng(0), np.zeros(3), **kwargs)
