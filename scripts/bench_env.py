"""Benchmark the StereoPose envs: env steps/s (resets included) and where a step's time goes.

Prints, for the ``analytic`` surrogate and for a ``TwoViewEstimator`` with the ``fast`` preset
(UNTRAINED weights unless ``--checkpoint`` is given: the timing does not depend on them):
steps/s of a single env and of 2 ``SubprocVecEnv`` workers (``torch.set_num_threads(1)`` in
each), and the share of a single env's time spent in the scene reset (physics settling),
rendering, the estimator and the rest. Not a test: numbers depend on the machine and its load.
The measurements are ``envs.benchmark``'s.

Usage:
    .venv/bin/python scripts/bench_env.py [--steps 300] [--fast-steps 40] [--scene-reuse 1]
"""

from __future__ import annotations

import argparse

import torch

from envs.benchmark import ENV_ID, bench_single_env, bench_subproc_env, format_single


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
        print(format_single(bench_single_env(kind, steps, args.checkpoint, args.scene_reuse)))
        sps = bench_subproc_env(kind, steps, args.checkpoint, args.scene_reuse)
        print(f"{kind:>9} 2 subproc  : {sps:7.1f} steps/s (all workers together)")
    if not args.skip_fast and args.checkpoint is None:
        print("(fast: untrained weights; the timing does not depend on them)")


if __name__ == "__main__":
    main()
