"""Shared fixtures: one analytic Tabletop env per test session (building a scene takes seconds)."""

from __future__ import annotations

import pytest

from agents.make_env import make_env


@pytest.fixture(scope="session")
def monitor_env():
    env = make_env("StereoPose/Tabletop-v0", seed=0, estimator="analytic")()
    yield env
    env.close()
