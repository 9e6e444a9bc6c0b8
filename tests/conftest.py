"""Shared pytest fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
torch.set_num_threads(1)  # small tensors; more threads only spin on a shared CPU

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def lmo_dir() -> Path:
    """The real LM-O sample (`../shared/data/lmo`, or $STEREOPOSE_LMO_DIR); skips when absent."""
    path = Path(os.environ.get("STEREOPOSE_LMO_DIR", REPO.parent / "shared" / "data" / "lmo"))
    if not (path / "models" / "models_info.json").is_file():
        pytest.skip(f"LM-O data not found at {path} (set STEREOPOSE_LMO_DIR)")
    return path


def patch_localise(monkeypatch: pytest.MonkeyPatch, fake) -> None:
    """Replace ``localise`` where the estimator looks it up: the reference's localisation
    (``estimator.model.encoding``) and the starts' other scales and query
    (``estimator.model.starts``)."""
    from estimator.model import encoding, starts

    for module in (encoding, starts):
        monkeypatch.setattr(module, "localise", fake)
