import math

import numpy as np
import pytest

from envs.camera import intrinsics_from_fovy, look_at, look_at_pixel, sample_view_on_cap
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


def test_look_at_pixel_puts_the_target_at_the_pixel():
    rng = np.random.default_rng(3)
    K = intrinsics_from_fovy(45.0, 320, 240)
    for _ in range(200):
        target = rng.uniform(-0.2, 0.2, size=3)
        eye = target + rng.normal(size=3) * 0.5
        uv = rng.uniform([0.0, 0.0], [319.0, 239.0])
        T = look_at_pixel(eye, target, K, uv, roll_deg=rng.uniform(-180, 180))
        _rotation_is_proper(T)
        np.testing.assert_allclose(T[:3, 3], eye)
        p, z = project(transform_points(invert_transform(T), target[None]), K)
        np.testing.assert_allclose(p[0], uv, atol=1e-6)
        assert z[0] > 0


def test_look_at_pixel_at_the_principal_point_is_look_at():
    K = intrinsics_from_fovy(45.0, 64, 48)
    eye, target = [0.3, -0.4, 0.5], [0.0, 0.1, 0.02]
    np.testing.assert_array_equal(look_at_pixel(eye, target, K, K[:2, 2]), look_at(eye, target))


def test_look_at_pixel_roll_turns_the_image_about_the_target_ray():
    K = intrinsics_from_fovy(45.0, 64, 48)
    eye, target = [0.5, 0.0, 0.4], [0.0, 0.0, 0.0]
    T0, T30 = look_at(eye, target), look_at_pixel(eye, target, K, K[:2, 2], roll_deg=30.0)
    np.testing.assert_allclose(T30[:3, 2], T0[:3, 2], atol=1e-12)  # same optical axis
    assert math.degrees(math.acos(T30[:3, 0] @ T0[:3, 0])) == pytest.approx(30.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(eye=[1.0, 0.0, 0.0]), "eye"),  # at the target
        (dict(K=np.eye(2)), "K"),
        (dict(K=np.diag([-1.0, 1.0, 1.0])), "K"),
        (dict(uv=[1.0, 2.0, 3.0]), "uv"),
        (dict(uv=[np.nan, 2.0]), "uv"),
        (dict(roll_deg=np.inf), "roll_deg"),
    ],
)
def test_look_at_pixel_bad_input(kwargs, name):
    args = dict(eye=[0.0, 0.0, 1.0], target=[1.0, 0.0, 0.0], K=np.eye(3), uv=[0.0, 0.0])
    with pytest.raises(ValueError, match=name):
        look_at_pixel(**{**args, **kwargs})
