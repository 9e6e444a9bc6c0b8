"""Train the candidate scorer (the agent protocol's non-RL baseline) on training episodes.

    python scripts/train_scorer.py --env-config configs/agent_occluded.yaml \
        --estimator checkpoints/estimator-mug.pt --episodes 1500 --workers 2 \
        --data results/scorer-data/mug-occluded.json --out checkpoints/scorer-mug.pt

1. Every fixed move (``agents.protocol.fixed_moves``) scored on ``--episodes`` training
   episodes (seeds ``--seed-offset + i``, below ``agents.config.TRAIN_SEED_LIMIT``: training seeds),
   with each reset observation: cached in ``--data`` (+ ``.obs.npz``), resumable.
2. ``agents.scorer.fit_scorer`` on them (the epoch kept by the reward of its choices on
   held-out training episodes); prints that record and writes the scorer to ``--out``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agents.config import TRAIN_SEED_LIMIT
from agents.episode_scoring import file_ids, run_scoring
from agents.make_env import load_env_kwargs
from agents.protocol import env_fixed_moves, table
from agents.scorer import fit_scorer, save_scorer


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env-config", default=None, help="YAML of env settings")
    p.add_argument("--estimator", default=None, help="'analytic' or a checkpoint (wins)")
    p.add_argument("--object", default=None)
    p.add_argument("--episodes", type=int, default=1500)
    p.add_argument("--seed-offset", type=int, default=500_000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--data", required=True, help="episode cache (JSON; observations beside it)")
    p.add_argument("--out", required=True, help="the scorer file")
    args = p.parse_args(argv)
    if args.episodes < 2:
        p.error(f"--episodes: expected >= 2, got {args.episodes}")
    if args.epochs < 1:
        p.error(f"--epochs: expected >= 1, got {args.epochs}")
    if args.seed_offset < 0 or args.seed_offset + args.episodes > TRAIN_SEED_LIMIT:
        p.error(
            f"--seed-offset: the training seeds (offset + episodes) must stay below "
            f"{TRAIN_SEED_LIMIT} (the evaluation and protocol seeds start there)"
        )
    env_kwargs = load_env_kwargs(args.env_config, estimator=args.estimator, object=args.object)
    moves = env_fixed_moves(env_kwargs)  # builds the env once: bad settings fail here
    names = list(moves)
    start = time.perf_counter()
    seeds = [args.seed_offset + i for i in range(args.episodes)]
    records = run_scoring(seeds, env_kwargs, moves, workers=args.workers, cache=args.data,
                          keep_observation=True)  # fmt: skip
    collected = time.perf_counter() - start
    ref = np.stack([r.observation["ref"] for r in records])
    state = np.stack([r.observation["state"] for r in records])
    rewards = table(records, "reward", names)
    fit = fit_scorer(ref, state, rewards, epochs=args.epochs, lr=args.lr, seed=args.seed)
    h = fit.held_out
    print(
        f"held-out training episodes ({h['episodes']}, which also chose the epoch, so "
        f"optimistic): mean reward of the scorer's choices "
        f"{h['scorer']:.3f}, best single move {h['best_single_move']:.3f}, oracle "
        f"{h['oracle']:.3f} (epoch {fit.best_epoch + 1} of {args.epochs})"
    )
    meta = {
        "env_kwargs": {k: str(v) for k, v in env_kwargs.items()},
        "files": file_ids(env_kwargs, {}),
        "episodes": args.episodes,
        "seeds": [seeds[0], seeds[-1]],
        "best_epoch": fit.best_epoch,
        "held_out": h,
        "collect_s": collected,
        "total_s": time.perf_counter() - start,
    }
    path = save_scorer(args.out, fit.model, np.stack([moves[n] for n in names]), names, meta)
    print(f"{args.episodes} episodes x {len(names)} moves, {meta['total_s']:.0f} s -> {path}")


if __name__ == "__main__":
    main()
