"""Several views per episode (issue 18): fixed move patterns and the confidence-stop rule.

    python scripts/evaluate_multiview.py --env-config configs/agent_occluded.yaml \
        --estimator runs/estimator-nview-mug/estimator-calibrated.pt \
        --pattern up-left-30cm,up-right-30cm,down-30cm --pattern left-20cm,right-20cm,up-20cm \
        --val-episodes 200 --test-episodes 600 --out results/multiview-mug

On ``StereoPose/TabletopSequential-v0`` (``max_steps`` = the longest pattern; ``--fuse-views``
as the env's: ``auto`` fuses every view so far when the estimator can) each pattern is
rolled out once per episode, every prefix scored (``agents.multiview``): the fixed patterns
with 1, 2, ... moves and the confidence-stop rule for every threshold come from the same
rollouts. On the validation seeds (``agents.protocol``: 20,000,000 + i) the best pattern
prefix by mean return and the best (pattern, threshold) of the stop rule are chosen; the
test seeds (30,000,000 + i) are tabled with 95 % bootstrap intervals, every row paired
against the chosen fixed prefix. Rollouts are cached in ``--out`` (``rollouts-<split>-<i>.json``,
rewritten atomically every 10 episodes, resumed). Writes ``multiview.json`` and ``multiview.md``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env-config", default=None, help="YAML of env settings")
    p.add_argument("--estimator", required=True, help="'analytic' or a checkpoint")
    p.add_argument(
        "--pattern", action="append", required=True,
        help="comma-separated fixed-move names (agents.protocol.fixed_moves)",
    )  # fmt: skip
    p.add_argument("--fuse-views", default="auto", choices=("auto", "all", "last"))
    p.add_argument("--val-episodes", type=int, default=200)
    p.add_argument("--test-episodes", type=int, default=600)
    p.add_argument("--out", required=True)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    import gymnasium as gym
    import torch

    import envs  # noqa: F401  (registers the ids)
    from agents.make_env import load_env_kwargs
    from agents.multiview import (
        PatternEpisode,
        choose_threshold,
        pattern_moves,
        prefix_scores,
        rollout_pattern,
        stop_scores,
        views_table,
    )
    from agents.protocol import fixed_moves, split_seeds
    from estimator.evaluation.results import jsonable
    from estimator.io import atomic_write_json, atomic_write_text, ensure_writable_dir

    torch.set_num_threads(a.threads)
    out = ensure_writable_dir(Path(a.out), "--out")
    patterns = [tuple(x.strip() for x in s.split(",") if x.strip()) for s in a.pattern]
    kwargs = load_env_kwargs(a.env_config, estimator=a.estimator)
    max_steps = max(len(pt) for pt in patterns)
    env = gym.make(
        "StereoPose/TabletopSequential-v0", max_steps=max_steps, max_episode_steps=max_steps,
        fuse_views=a.fuse_views, **kwargs,
    )  # fmt: skip
    moves = fixed_moves(float(env.unwrapped.max_baseline))
    try:
        displacements = [pattern_moves(pt, moves) for pt in patterns]
    except ValueError as e:
        p.error(f"--pattern: {e}")
    meta = {"estimator": a.estimator, "env_config": a.env_config, "fuse_views": a.fuse_views}

    def rollouts(split: str, n: int, i: int) -> list[PatternEpisode]:
        path = out / f"rollouts-{split}-{i}.json"
        done: list[PatternEpisode] = []
        if path.is_file():
            d = json.loads(path.read_text())
            if d["meta"] != {**meta, "pattern": list(patterns[i])}:
                p.error(f"--out: {path} holds other rollouts ({d['meta']}); use a new --out")
            done = [PatternEpisode(*(np.asarray(v) if j else v for j, v in enumerate(e)))
                    for e in d["episodes"]]  # fmt: skip
        seeds = split_seeds(split, n)
        for s in seeds[len(done) :]:
            done.append(rollout_pattern(env, s, displacements[i]))
            if len(done) % 10 == 0 or len(done) == n:
                atomic_write_json(path, jsonable({
                    "meta": {**meta, "pattern": list(patterns[i])},
                    "episodes": [[e.seed, *(x.tolist() for x in e[1:])] for e in done],
                }))  # fmt: skip
                print(f"{split} pattern {i}: {len(done)}/{n}", flush=True)
        return done[:n]

    val = [rollouts("val", a.val_episodes, i) for i in range(len(patterns))]
    test = [rollouts("test", a.test_episodes, i) for i in range(len(patterns))]
    env.close()
    # choices on validation: the best fixed prefix, the best (pattern, threshold) of the rule
    prefixes = [(i, k) for i, pt in enumerate(patterns) for k in range(1, len(pt) + 1)]
    val_ret = {ik: prefix_scores(val[ik[0]], ik[1])["return"].mean() for ik in prefixes}
    best_i, best_k = max(prefixes, key=lambda ik: val_ret[ik])
    stops = {i: choose_threshold(val[i]) for i in range(len(patterns))}
    stop_i = max(stops, key=lambda i: stops[i][1])
    c = stops[stop_i][0]
    rows: dict[str, dict] = {}
    for i, pt in enumerate(patterns):
        for k in range(1, len(pt) + 1):
            rows[f"{'+'.join(pt[:k])}"] = prefix_scores(test[i], k)
    best = "+".join(patterns[best_i][:best_k])
    rule = f"stop at confidence > {c:.2f} on {'+'.join(patterns[stop_i])}"
    rows[rule] = stop_scores(test[stop_i], c)
    seeds = [e.seed for e in test[0]]
    table = views_table(rows, best, seeds)
    command = shlex.join(["python", "scripts/evaluate_multiview.py", *argv])
    text = (
        f"`{command}`\n\n{len(test[0])} test episodes (seeds {seeds[0]}..{seeds[-1]}); chosen on "
        f"{len(val[0])} validation episodes: the fixed prefix {best} (val return "
        f"{val_ret[(best_i, best_k)]:.3f}) and the stop rule's threshold {c:.2f} on pattern "
        f"{'+'.join(patterns[stop_i])} (val return {stops[stop_i][1]:.3f}).\n\n{table}\n"
    )
    atomic_write_text(out / "multiview.md", text)
    atomic_write_json(out / "multiview.json", jsonable({
        "command": command, **meta, "patterns": [list(pt) for pt in patterns],
        "best_fixed": best, "stop_threshold": c, "stop_pattern": list(patterns[stop_i]),
        "val_returns": {"+".join(patterns[i][:k]): v for (i, k), v in val_ret.items()},
        "test": {n: {k: float(np.mean(v)) for k, v in r.items()} for n, r in rows.items()},
        "table": table,
    }))  # fmt: skip
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
