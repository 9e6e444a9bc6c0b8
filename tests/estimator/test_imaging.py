import numpy as np
import pytest

from estimator.geometry import project
from estimator.imaging import crop_with_K, resize_with_K


def _K():
    return np.array([[120.0, 0, 79.5], [0, 118.0, 59.5], [0, 0, 1]])


@pytest.mark.parametrize(
    "box", [(20.3, 10.7, 90.1, 80.9), (-30.0, -10.0, 60.0, 50.0), (5, 5, 15, 25)]
)
def test_crop_intrinsics_project_points_where_the_crop_map_puts_them(box):
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.3, -0.2, 0.4], [0.3, 0.2, 1.3], (50, 3))
    K = _K()
    size = (64, 48)
    _, Kc = crop_with_K(np.zeros((120, 160, 3), np.uint8), K, box, size)
    uv, _ = project(pts, K)
    uvc, _ = project(pts, Kc)
    sx, sy = size[0] / (box[2] - box[0]), size[1] / (box[3] - box[1])
    expected = np.stack([sx * (uv[:, 0] - box[0]) - 0.5, sy * (uv[:, 1] - box[1]) - 0.5], 1)
    np.testing.assert_allclose(uvc, expected, atol=1e-9)


def test_crop_pixels_are_where_the_intrinsics_say():
    img = np.zeros((120, 160), np.float32)
    img[40, 100] = 1.0  # a bright pixel at (u, v) = (100, 40)
    K = _K()
    box = (80.5, 30.5, 120.5, 60.5)  # 40 x 30 pixels -> 2x zoom into 80 x 60
    crop, Kc = crop_with_K(img, K, box, (80, 60))
    # the bright pixel's centre maps to u' = 2 (100 - 80.5) - 0.5 = 38.5,
    # v' = 2 (40 - 30.5) - 0.5 = 18.5; bilinear sampling spreads it symmetrically around there
    vv, uu = np.mgrid[: crop.shape[0], : crop.shape[1]]
    centroid = np.array([(crop * uu).sum(), (crop * vv).sum()]) / crop.sum()
    np.testing.assert_allclose(centroid, [38.5, 18.5], atol=1e-3)
    uv, _ = project(np.array([[(100 - 79.5) / 120.0, (40 - 59.5) / 118.0, 1.0]]), Kc)
    np.testing.assert_allclose(uv[0], centroid, atol=1e-3)  # and the crop's K agrees
    whole, K_whole = crop_with_K(img, K, (-0.5, -0.5, 159.5, 119.5), (160, 120))
    np.testing.assert_allclose(whole, img, atol=1e-6)  # the identity crop
    np.testing.assert_allclose(K_whole, K)


def test_crop_rejects_bad_boxes_and_matches_resize():
    K = _K()
    img = np.random.default_rng(1).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    for bad in ((10, 10, 5, 20), (0, 0, np.nan, 5)):
        with pytest.raises(ValueError, match="box"):
            crop_with_K(img, K, bad, (8, 8))
    with pytest.raises(ValueError, match="size"):
        crop_with_K(img, K, (0, 0, 10, 10), (0, 8))
    _, Kc = crop_with_K(img, K, (-0.5, -0.5, 159.5, 119.5), (80, 60))
    _, Kr = resize_with_K(img, K, (80, 60))
    np.testing.assert_allclose(Kc, Kr)  # a whole-image crop is a resize
