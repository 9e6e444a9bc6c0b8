"""Benchmark the StereoPose envs: env steps/s (resets included) and where a step's time goes.

Prints, for the ``analytic`` surrogate and for a ``TwoViewEstimator`` with the ``fast`` preset
(UNTRAINED weights unless ``--checkpoint`` is given: the timing does not depend on them):
steps/s of a single env and of 2 ``SubprocVecEnv`` workers (``torch.set_num_threads(1)`` in
each), and the share of a single env's time spent in the scene reset (physics settling),
rendering, the estimator and the rest. Not a test: numbers depend on the machine and its load.

Usage:
    .venv/bin/python scripts/bench_env.py [--steps 300] [--fast-steps 40] [--scene-reuse 1]
"""

from __future__ import annotations

import argparse
import functools
import time
from collections import defaultdict
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch

import envs  # noqa: F401  (registers the ids)

ENV_ID = "StereoPose/Tabletop-v0"


def _estimator(kind: str, checkpoint: Any):
    """``"analytic"``, or the given ``TwoViewEstimator`` / checkpoint path / untrained fast."""
    if kind == "analytic":
        return "analytic"
    from envs.objects import builtin_object
    from estimator.model import EstimatorConfig, TwoViewEstimator

    if isinstance(checkpoint, TwoViewEstimator):
        return checkpoint
    if checkpoint:
        return TwoViewEstimator.load(checkpoint)
    return TwoViewEstimator(EstimatorConfig.preset("fast"), builtin_object("mug")).eval()


def _make_env(kind: str, checkpoint: Any, scene_reuse: int):
    torch.set_num_threads(1)
    return gym.make(ENV_ID, estimator=_estimator(kind, checkpoint), scene_reuse=scene_reuse)


def _timed(fn, bucket: dict, key: str):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            bucket[key] += time.perf_counter() - t

    return wrapper


class SingleEnvBench(NamedTuple):
    """A single env's speed.

    Attributes:
        kind: ``"analytic"`` or ``"fast"``.
        steps: steps timed (each after a reset: one-step episodes).
        steps_per_s: env steps per second, resets included.
        ms_per_step: milliseconds per step, reset included.
        shares: ``{part: percent of the time}`` (scene reset, render, estimator, other).
    """

    kind: str
    steps: int
    steps_per_s: float
    ms_per_step: float
    shares: dict[str, float]


def bench_single(kind: str, steps: int, checkpoint: Any, scene_reuse: int) -> SingleEnvBench:
    """Time ``steps`` (reset + step) of one env; ``checkpoint``: a path, a model or None."""
    env = _make_env(kind, checkpoint, scene_reuse)
    u = env.unwrapped
    spent: dict[str, float] = defaultdict(float)
    u.scene.reset = _timed(u.scene.reset, spent, "scene reset (physics)")
    u.scene.render = _timed(u.scene.render, spent, "render")
    u.estimator.predict = _timed(u.estimator.predict, spent, "estimator")
    if hasattr(u.estimator, "encode_view") and kind != "analytic":
        u.estimator.encode_view = _timed(u.estimator.encode_view, spent, "estimator")
    env.action_space.seed(0)
    env.reset(seed=0)
    env.step(env.action_space.sample())  # warm-up
    spent.clear()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.reset()
        env.step(env.action_space.sample())
    total = time.perf_counter() - t0
    env.close()
    for name in ("predict", "encode_view"):  # un-wrap a caller's estimator instance
        vars(u.estimator).pop(name, None)
    shares = {k: 100 * v / total for k, v in spent.items()}
    shares["other"] = 100 * (total - sum(spent.values())) / total
    return SingleEnvBench(kind, steps, steps / total, 1e3 * total / steps, shares)


def format_single(r: SingleEnvBench) -> str:
    """One printed line for a ``SingleEnvBench``."""
    shares = ", ".join(f"{k} {v:.0f}%" for k, v in r.shares.items())
    return (
        f"{r.kind:>9} single env : {r.steps_per_s:7.1f} steps/s "
        f"({r.ms_per_step:.1f} ms/step; {shares})"
    )


def bench_subproc(kind: str, steps: int, checkpoint: str | None, scene_reuse: int) -> None:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    fn = functools.partial(_make_env, kind, checkpoint, scene_reuse)
    venv = SubprocVecEnv([fn, fn], start_method="forkserver")
    venv.reset()
    n = venv.num_envs
    rng = np.random.default_rng(0)
    venv.step(rng.uniform(-1, 1, (n, 3)).astype(np.float32))  # warm-up
    t0 = time.perf_counter()
    rounds = max(1, steps // n)
    for _ in range(rounds):  # every step ends an episode; SB3 resets the workers itself
        venv.step(rng.uniform(-1, 1, (n, 3)).astype(np.float32))
    total = time.perf_counter() - t0
    venv.close()
    print(f"{kind:>9} 2 subproc  : {rounds * n / total:7.1f} steps/s (all workers together)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="steps with the analytic surrogate")
    parser.add_argument("--fast-steps", type=int, default=40, help="steps with the fast estimator")
    parser.add_argument("--checkpoint", default=None, help="trained estimator (default: untrained)")
    parser.add_argument("--scene-reuse", type=int, default=1, help="episodes per scene")
    parser.add_argument("--skip-fast", action="store_true", help="only the analytic surrogate")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"{ENV_ID}, one step per episode (resets included), scene_reuse={args.scene_reuse}, "
        f"torch threads 1"
    )
    kinds = [("analytic", args.steps)] + ([] if args.skip_fast else [("fast", args.fast_steps)])
    for kind, steps in kinds:
        print(format_single(bench_single(kind, steps, args.checkpoint, args.scene_reuse)))
        bench_subproc(kind, steps, args.checkpoint, args.scene_reuse)
    if not args.skip_fast and args.checkpoint is None:
        print("(fast: untrained weights; the timing does not depend on them)")


if __name__ == "__main__":
    main()
