"""Long runs: memory, file-descriptor and GL-context leaks, and slowdown (``agents.soak``).

The ``slow`` tests are the issue's soak: 10,000 env steps of ``StereoPose/Tabletop-v0`` with the
``fast`` estimator in 2 ``SubprocVecEnv`` workers, and 20 scene build/close cycles. The fast
tests check the measuring itself: the /proc reader against descriptors opened on purpose, a
leaked scene is seen by the GL proxy, and a short in-process run fills every report field.

The throughput check compares the last 10 % of steps with the first 10 % of the same run on the
same machine (a ratio: a regression check for per-step cost that grows with time, such as a
list that is appended to every step), not a timing target.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from agents.soak import (
    DEFAULT_FAST_CHECKPOINT,
    ChurnReport,
    ProcStats,
    Sample,
    SoakConfig,
    SoakReport,
    proc_stats,
    scene_churn,
    soak,
)

REPO = Path(__file__).resolve().parents[2]
LINUX = Path("/proc/self/status").is_file()
pytestmark = pytest.mark.skipif(not LINUX, reason="reads /proc (Linux only)")

RSS_GROWTH_LIMIT_MB = 100.0
FD_SLACK = 4  # a pipe or a cached file opened lazily, not one per step
MAPS_SLACK = 40  # ~2 leaked scenes (16-20 mappings each on Mesa; measured)
MAX_SLOWDOWN = 0.30  # the last 10 % of steps at most 30 % slower than the first 10 %


def test_proc_stats_counts_descriptors_opened_here(tmp_path):
    before = proc_stats(os.getpid())
    files = [open(tmp_path / f"{i}.txt", "w") for i in range(5)]
    try:
        during = proc_stats(os.getpid())
    finally:
        for f in files:
            f.close()
    after = proc_stats(os.getpid())
    assert during.fds - before.fds == 5
    assert after.fds == before.fds
    assert before.rss_mb > 10 and before.threads >= 1 and before.maps > 10
    assert before.gl_fds >= 0


def test_proc_stats_of_a_gone_process_reads_minus_one():
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    s = proc_stats(p.pid)  # reaped: /proc/<pid> no longer exists
    assert s == ProcStats(p.pid, -1.0, -1, -1, -1, -1)


def test_a_leaked_scene_is_seen_and_a_closed_one_is_not():
    import envs  # noqa: F401
    from envs.scene import SceneConfig, TabletopScene

    churn = scene_churn(cycles=2, warmup=1)
    assert isinstance(churn, ChurnReport) and churn.cycles == 2
    assert churn.fds_end == churn.fds_start
    assert churn.gl_fds_end == churn.gl_fds_start
    assert churn.maps_end - churn.maps_start < 10
    # The proxy can fail: a scene left open (its GL context alive) shows up.
    before = proc_stats(os.getpid())
    leaked = TabletopScene("mug", SceneConfig(width=160, height=120))
    try:
        during = proc_stats(os.getpid())
    finally:
        leaked.close()
    # (RSS is not checked here: after the churn the allocator reuses the freed memory.)
    assert during.maps - before.maps >= 10 or during.gl_fds - before.gl_fds >= 1


def test_short_in_process_soak_fills_every_field():
    r = soak(SoakConfig(steps=100, n_envs=2, estimator="analytic", subprocess=False))
    assert isinstance(r, SoakReport)
    for name in SoakReport._fields:
        assert getattr(r, name) is not None, name
    assert (r.steps, r.warmup_steps, r.n_envs, r.episodes) == (100, 20, 2, 100)
    assert r.vec_env == "DummyVecEnv" and r.estimator == "analytic"
    assert r.pids == (os.getpid(),)
    assert 0.0 <= r.found_fraction <= 1.0
    assert r.rss_start_mb > 10 and r.rss_end_mb > 10
    assert r.rss_growth_mb == pytest.approx(r.rss_end_mb - r.rss_start_mb)
    assert r.rss_peak_mb >= max(r.rss_start_mb, r.rss_end_mb) - 1e-9
    assert r.fds_start > 0 and r.maps_start > 0 and r.threads_start > 0
    for rate in (r.steps_per_s_first, r.steps_per_s_last):
        assert math.isfinite(rate) and rate > 0
    assert r.slowdown == pytest.approx(1 - r.steps_per_s_last / r.steps_per_s_first)
    assert len(r.start) == len(r.end) == 1 and r.start[0].pid == os.getpid()
    assert all(isinstance(s, Sample) for s in r.samples)
    steps = [s.step for s in r.samples]
    assert steps[0] == 20 and steps[-1] == 100 and steps == sorted(steps)
    assert r.fds_end - r.fds_start <= FD_SLACK
    assert r.wall_s > 0


@pytest.mark.parametrize(
    "config, match",
    [
        (SoakConfig(steps=10, n_envs=1), "steps"),
        (SoakConfig(steps=100, n_envs=0), "n_envs"),
        (SoakConfig(steps=100, warmup_steps=-2), "warmup_steps"),
        (SoakConfig(steps=100, sample_every=0), "sample_every"),
        (SoakConfig(steps=100, estimator="no/such/file.pt"), "estimator"),
    ],
)
def test_soak_rejects_bad_settings(config, match):
    with pytest.raises(ValueError, match=match):
        soak(config)


def test_scene_churn_rejects_bad_settings():
    with pytest.raises(ValueError, match="cycles"):
        scene_churn(cycles=0)
    with pytest.raises(ValueError, match="warmup"):
        scene_churn(cycles=1, warmup=-1)


@pytest.mark.slow
def test_10k_steps_fast_estimator_two_workers_no_leak_no_slowdown():
    import torch

    torch.set_num_threads(1)
    r = soak(
        SoakConfig(
            steps=10_000,
            n_envs=2,
            estimator="fast",
            subprocess=True,
            warmup_steps=300,
            fast_checkpoint=str(REPO / DEFAULT_FAST_CHECKPOINT),
        )
    )
    print(r._replace(samples=len(r.samples), start=None, end=None))
    assert r.steps == 10_000 and r.episodes == 10_000
    assert r.estimator != "analytic" and r.found_fraction > 0.5
    assert len(r.pids) == 3  # parent + 2 workers
    assert all(s.rss_mb > 0 and s.fds > 0 for s in r.end), "a worker died"
    assert r.rss_growth_mb < RSS_GROWTH_LIMIT_MB
    assert r.fds_end - r.fds_start <= FD_SLACK
    assert r.gl_fds_end <= r.gl_fds_start
    assert r.maps_end - r.maps_start <= MAPS_SLACK
    assert r.threads_end - r.threads_start <= 2
    assert r.slowdown <= MAX_SLOWDOWN, (r.steps_per_s_first, r.steps_per_s_last)


@pytest.mark.slow
def test_20_scene_build_close_cycles_do_not_leak_gl_contexts():
    r = scene_churn(cycles=20, warmup=2)
    print(r)
    assert r.fds_end - r.fds_start <= 0
    assert r.gl_fds_end <= r.gl_fds_start
    assert r.maps_end - r.maps_start <= MAPS_SLACK  # a leak: ~20 per cycle, 400 here
    assert r.threads_end <= r.threads_start
    assert r.rss_growth_mb < 50  # a leak: ~25 MiB per cycle, 500 MiB here
