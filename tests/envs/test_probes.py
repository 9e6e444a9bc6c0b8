"""The shortcut probes (``envs.probes``) on the shipped mug estimator: the issue-14 bounds.

A few scenes each (the figures with intervals come from ``scripts/probe_estimator.py``):
the localised mask follows the object when the camera is aimed away from it, images without
the object are not "found", and the object is found near and far.
"""

from __future__ import annotations

import numpy as np
import pytest

from envs.objects import resolve_object
from envs.probes import absent_probe, aim_probe, depth_probe
from estimator.loading import load_estimator
from tests.conftest import REPO

SEEDS = range(3_100_000, 3_100_006)  # held out: no split or episode uses them


@pytest.fixture(scope="module")
def mug():
    obj = resolve_object("mug")
    return load_estimator(REPO / "checkpoints" / "estimator-mug.pt", obj), obj


def test_mask_follows_the_object_when_the_camera_aims_elsewhere(mug):
    est, obj = mug
    errors = aim_probe(est, SEEDS, offsets=(0.0, 0.25, 0.4), object_model=obj)
    for offset, err in errors.items():
        # a camera-aim shortcut puts the mask at the image centre: ~40 / 64 px off here
        assert np.median(err) <= 3.0, (offset, err)


def test_images_without_the_object_are_not_found(mug):
    est, obj = mug
    found = absent_probe(est, SEEDS[:4], object_model=obj)
    for kind in ("blank", "noise", "absent"):
        assert not found[kind].any(), (kind, found[kind])


def test_object_is_found_near_and_far(mug):
    est, obj = mug
    res = depth_probe(est, SEEDS[:4], depths=(0.35, 1.2), object_model=obj)
    for depth, r in res.items():
        assert r["found"].all(), (depth, r)
