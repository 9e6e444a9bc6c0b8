"""Fixtures of the estimator tests: one torch thread, the test box."""

from __future__ import annotations

import pytest
import torch
import trimesh

from estimator.objects import ObjectModel

BOX_EXTENTS = (0.08, 0.06, 0.04)
"""The test box's extents, metres (``test_model.EXTENTS``)."""


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread in each test, the caller's restored after.

    The tiny models gain nothing from a second thread, and on a shared 2-core machine
    OpenMP's spin-waiting makes 2 threads 10-30x slower (measured: the overfit test 1.7 s with
    1 thread vs 58 s with 2 while other jobs ran).
    """
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def box() -> ObjectModel:
    """A 8 x 6 x 4 cm box (obj_id 3)."""
    return ObjectModel.from_mesh(trimesh.creation.box(extents=BOX_EXTENTS), name="box", obj_id=3)
