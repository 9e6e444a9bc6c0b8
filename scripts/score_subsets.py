"""Score every subset of candidate moves per episode, for the sequential replay (issue 18).

    python scripts/score_subsets.py --env-config configs/agent_occluded.yaml \
        --estimator runs/estimator-nview-mug/estimator.pt \
        --candidates up-left-30cm up-right-30cm down-30cm left-10cm right-10cm up-10cm \
        --max-views 3 --split train --episodes 1500 --out results/subsets/mug-train.json

Each episode of ``StereoPose/TabletopSequential-v0`` (an N-view estimator fusing every view)
is reset with its seed, each candidate's view rendered and encoded once, and every subset of
at most ``--max-views`` of them estimated and scored (``agents.sequential_replay``). Seeds:
``train`` 600,000 + i (training envs' range, apart from issue 17's 500,000 + i), ``val`` and
``test`` those of ``agents.protocol``. The file (JSON, rewritten atomically every 10
episodes) resumes a killed run; ``SequentialReplayEnv`` replays it.

Two processes score one split faster (one thread each): ``--start`` gives a shard, episodes
``start .. start + episodes - 1`` of the split, into its own file, and ``--merge`` joins the
shards (same settings, checked) into one file, in seed order (an episode in two shards is
kept once, from the first file that has it):

    python scripts/score_subsets.py --merge a.json b.json --out results/subsets/mug-train.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

TRAIN_SEED_OFFSET = 600_000
"""Training episode ``i`` of the sequential replay is reset with seed ``600,000 + i``."""


def merge(paths: list[str], out: str, command: str) -> int:
    """Join score files of the same settings into ``out``, in seed order; the count written.

    Raises:
        ValueError: naming the file that is missing, unreadable or of other settings.
    """
    from estimator.io import atomic_write_json

    meta, by_seed = None, {}
    for path in paths:
        try:
            d = json.loads(Path(path).read_text())
            m, episodes = d["meta"], d["episodes"]
        except (OSError, ValueError, KeyError) as e:
            raise ValueError(f"--merge: {path} is not a score_subsets.py file ({e})") from None
        if meta is None:
            meta = m
        elif m != meta:
            raise ValueError(f"--merge: {path} was scored with other settings than {paths[0]}")
        for e in episodes:
            by_seed.setdefault(int(e["seed"]), e)
    if not by_seed:
        raise ValueError(f"--merge: no episodes in {paths}")
    episodes = [by_seed[k] for k in sorted(by_seed)]
    atomic_write_json(Path(out), {"meta": meta, "command": command, "episodes": episodes})
    return len(episodes)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env-config", default=None)
    p.add_argument("--estimator", help="an N-view estimator checkpoint")
    p.add_argument("--candidates", nargs="+", help="fixed-move names")
    p.add_argument("--max-views", type=int, default=3)
    p.add_argument("--split", choices=("train", "val", "test"))
    p.add_argument("--episodes", type=int)
    p.add_argument("--start", type=int, default=0, help="the shard's first episode of the split")
    p.add_argument("--merge", nargs="+", metavar="FILE", help="join these files into --out")
    p.add_argument("--out", required=True, help="the JSON file")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    command = shlex.join(["python", "scripts/score_subsets.py", *argv])
    if a.merge:
        try:
            n = merge(a.merge, a.out, command)
        except ValueError as e:
            p.error(str(e))
        print(f"{n} episodes in {a.out}")
        return 0
    for name in ("estimator", "candidates", "split", "episodes"):
        if getattr(a, name) is None:
            p.error(f"--{name}: required (unless --merge)")
    import gymnasium as gym
    import numpy as np
    import torch
    from tqdm import tqdm

    import envs  # noqa: F401
    from agents.episode_scoring import training_record
    from agents.make_env import load_env_kwargs
    from agents.multiview import pattern_moves
    from agents.protocol import fixed_moves, split_seeds
    from agents.sequential_replay import SubsetRecord, score_subsets
    from estimator.io import atomic_write_json

    torch.set_num_threads(a.threads)
    if not Path(a.estimator).is_file():
        p.error(f"--estimator: no file {a.estimator}")
    if not 1 <= a.episodes <= 100_000:
        p.error(f"--episodes: expected 1..100000, got {a.episodes}")
    if not 0 <= a.start <= 100_000 - a.episodes:
        p.error(f"--start: expected 0..{100_000 - a.episodes}, got {a.start}")
    kwargs = load_env_kwargs(a.env_config, estimator=a.estimator)
    env = gym.make(
        "StereoPose/TabletopSequential-v0", max_steps=a.max_views, max_episode_steps=a.max_views,
        fuse_views="all", **kwargs,
    )  # fmt: skip
    moves = fixed_moves(float(env.unwrapped.max_baseline))
    try:
        cands = pattern_moves(a.candidates, moves)
    except ValueError as e:
        p.error(f"--candidates: {e}")
    if not 1 <= a.max_views <= len(cands):
        p.error(f"--max-views: expected 1..{len(cands)}, got {a.max_views}")
    n = a.start + a.episodes
    if a.split == "train":
        seeds = [TRAIN_SEED_OFFSET + i for i in range(a.start, n)]
    else:
        seeds = split_seeds(a.split, n)[a.start :]
    meta = {
        **training_record(kwargs),  # the settings and the estimator file's SHA-256
        "candidates": list(a.candidates), "candidates_m": cands.tolist(),
        "max_views": a.max_views, "split": a.split,
    }  # fmt: skip
    out = Path(a.out)
    done: list[SubsetRecord] = []
    if out.is_file():
        d = json.loads(out.read_text())
        if d["meta"] != meta:
            p.error(f"--out: {out} holds other episodes ({d['meta']}); use another file")
        done = [SubsetRecord.from_json(e) for e in d["episodes"]]
        if [r.seed for r in done] != seeds[: len(done)]:
            p.error(f"--out: {out} holds other episodes of the split (another --start?)")
    out.parent.mkdir(parents=True, exist_ok=True)
    for s in tqdm(seeds[len(done) :], initial=len(done), total=len(seeds), desc="episodes"):
        done.append(score_subsets(env, s, cands, a.max_views))
        if len(done) % 10 == 0 or len(done) == len(seeds):
            atomic_write_json(
                out, {"meta": meta, "command": command, "episodes": [r.to_json() for r in done]}
            )
    env.close()
    keys = sorted(done[0].scores, key=lambda k: (k.count(","), k))
    rate = np.mean([[r.scores[k]["success"] for k in keys] for r in done], 0).round(3)
    by_subset = dict(zip(keys, rate.tolist(), strict=True))
    print(f"{len(done)} episodes in {out}; success per subset: {by_subset}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
