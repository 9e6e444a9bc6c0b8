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


class _CentreSpy:
    """Passes through to an estimator, recording each ``center=`` against the true centre."""

    def __init__(self, inner, obj):
        self.inner, self.obj, self.errors, self.view = inner, obj, [], None

    def encode_reference(self, view):
        self.view = view
        return self.inner.encode_reference(view)

    def estimate(self, ref, query, T_query_ref, *, center=None, rng=None):
        if center is not None:
            T = self.view.T_cam_obj
            truth = T[:3, :3] @ self.obj.center + T[:3, 3]
            self.errors.append(float(np.linalg.norm(np.asarray(center) - truth)))
        return self.inner.estimate(ref, query, T_query_ref, center=center, rng=rng)


def test_the_depth_probe_can_give_the_true_centre(mug):
    est, obj = mug
    spy = _CentreSpy(est, obj)
    depth_probe(spy, SEEDS[:2], depths=(0.35, 1.2), object_model=obj)
    assert spy.errors == []  # its own localisation
    given = depth_probe(spy, SEEDS[:2], depths=(0.35, 1.2), object_model=obj, true_center=True)
    assert len(spy.errors) == 4 and max(spy.errors) < 1e-6
    assert all(r["found"].all() for r in given.values())
    for r in given.values():  # the reference's own initial centre, recorded either way
        assert np.isfinite(r["center_depth_error"]).all() and (r["center_depth_error"] < 0.5).all()


def test_the_probe_script_refuses_bad_depths_and_counts():
    from tests.scripts import load_script

    probe = load_script("probe_estimator")
    base = ["--estimator", "x.pt", "--object", "mug"]
    for bad in (["--depths", "5"], ["--probes", "d", "--depth-scenes", "0"]):
        with pytest.raises(SystemExit):  # argparse's error, before any checkpoint is read
            probe.main([*base, *bad])
