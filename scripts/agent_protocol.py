"""The agent protocol: the best fixed move chosen on validation seeds, every policy on test seeds.

    python scripts/agent_protocol.py --env-config configs/agent_occluded.yaml \
        --estimator checkpoints/estimator-mug.pt --ppo runs/ppo-occluded/final_model.zip \
        --scorer runs/scorer-mug.pt --val-episodes 200 --test-episodes 300 \
        --workers 2 --out results/agent-protocol

1. Every fixed move (``agents.protocol.fixed_moves``: 10 directions x 4 lengths) and every
   policy on the validation episodes (seeds 20,000,000 + i): the best fixed move by mean
   reward is chosen there (and a policy's checkpoint or settings are to be chosen there).
2. The fixed moves and every policy (random, heuristic, and PPO / DQN / the candidate scorer when
   given) on the disjoint test episodes (seeds 30,000,000 + i), one reset per episode.
3. The table with 95 % bootstrap intervals over episodes, each policy paired against the
   validation-chosen fixed move, and the share of the fixed-to-oracle gap it closes.

Each group of episodes is cached in ``--out`` (``{val,test}-moves.json``,
``{val,test}-<policy>.json``, rewritten atomically every few episodes): a killed run resumes, and a
policy added later costs only its own episodes. Writes ``protocol.json``, ``protocol.md`` and
the success-vs-travel trade-off of every policy over the fixed moves (``--figure``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from agents.episode_scoring import EpisodeScores, PolicySpec, check_training_env, run_scoring
from agents.make_env import load_env_kwargs
from agents.plots import plot_success_vs_travel
from agents.protocol import (
    env_fixed_moves,
    format_markdown,
    move_headroom,
    split_seeds,
    summarise,
    table,
)
from estimator.io import atomic_write_json, atomic_write_text


def _merge(groups: list[list[EpisodeScores]]) -> list[EpisodeScores]:
    """One record per episode with the moves of every group (same seeds, same order)."""
    out = []
    for parts in zip(*groups, strict=True):
        seeds = {p.seed for p in parts}
        if len(seeds) != 1:
            raise RuntimeError(f"groups scored different episodes: {sorted(seeds)}")
        moves = {}
        for p in parts:
            moves.update(p.moves)
        out.append(EpisodeScores(parts[0].seed, moves))
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env-config", default=None, help="YAML of env settings (default episodes)")
    p.add_argument("--estimator", default=None, help="'analytic' or a checkpoint (wins)")
    p.add_argument("--object", default=None, help="object name (wins over the config)")
    p.add_argument("--ppo", default=None, help="a PPO zip for Tabletop-v0")
    p.add_argument(
        "--ppo-discrete",
        default=None,
        help="a PPO zip for TabletopDiscrete-v0 (e.g. trained on replayed episodes)",
    )
    p.add_argument("--dqn", default=None, help="a DQN zip for TabletopDiscrete-v0")
    p.add_argument("--scorer", default=None, help="a candidate scorer (scripts/train_scorer.py)")
    p.add_argument("--val-episodes", type=int, default=200)
    p.add_argument("--test-episodes", type=int, default=300)
    p.add_argument(
        "--test-start",
        type=int,
        default=0,
        help="index of the first test episode (seeds 30,000,000 + start + i): a start past "
        "an earlier run's episodes gives a fresh test split",
    )
    p.add_argument(
        "--compare",
        nargs="*",
        default=[],
        metavar="A:B",
        help="paired differences A - B over the test episodes (policies or fixed moves, "
        "e.g. ppo_discrete:scorer)",
    )
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--n-boot", type=int, default=2000)
    p.add_argument("--out", default="results/agent-protocol")
    p.add_argument(
        "--figure",
        default=None,
        help="the success-vs-travel PNG (default: <out>/success_vs_travel.png)",
    )
    p.add_argument("--headroom-only", action="store_true",
                   help="score the fixed moves on the validation episodes only and print how "
                        "much the choice of move matters there (no policy, no test)")  # fmt: skip
    args = p.parse_args(argv)
    between = []
    for c in args.compare:
        a, sep, b = c.partition(":")
        if not (sep and a and b):
            p.error(f"--compare: expected A:B, got {c!r}")
        between.append((a, b))
    env_kwargs = load_env_kwargs(args.env_config, estimator=args.estimator, object=args.object)
    moves = env_fixed_moves(env_kwargs)  # builds the env once: bad settings fail here
    specs = {"random": PolicySpec("random"), "heuristic": PolicySpec("heuristic")}
    learned = (("ppo", args.ppo), ("ppo_discrete", args.ppo_discrete), ("dqn", args.dqn),
               ("scorer", args.scorer))  # fmt: skip
    for name, path in learned:
        if path is not None:
            if not Path(path).exists():
                p.error(f"--{name.replace('_', '-')}: no file {path}")
            specs[name] = PolicySpec(name, path)
    for a, b in between:  # before an hour of fixed moves, not after
        for n in (a, b):
            if n not in specs and n not in moves:
                p.error(f"--compare: {n!r} is none of the policies {list(specs)} or fixed moves")
    for spec in specs.values():  # before an hour of fixed moves, not after
        try:
            check_training_env(spec, env_kwargs)
        except ValueError as err:
            p.error(str(err))
    out = Path(args.out)
    start = time.perf_counter()
    val_seeds = split_seeds("val", args.val_episodes)
    common = {"env_kwargs": env_kwargs, "workers": args.workers}
    if args.headroom_only:
        recs = run_scoring(val_seeds, moves=moves, cache=out / "val-moves.json", **common)
        print(move_headroom(recs, list(moves)))
        return
    try:
        test_seeds = split_seeds("test", args.test_episodes, start=args.test_start)
    except ValueError as err:
        p.error(f"--test-episodes/--test-start: {err}")
    scored = {}
    for split, seeds in (("val", val_seeds), ("test", test_seeds)):
        print(f"{split}: {len(moves)} fixed moves and {list(specs)} x {len(seeds)} episodes")
        groups = [run_scoring(seeds, moves=moves, cache=out / f"{split}-moves.json", **common)]
        for name, spec in specs.items():
            cache = out / f"{split}-{name}.json"
            groups.append(run_scoring(seeds, moves={}, specs={name: spec}, cache=cache, **common))
        scored[split] = _merge(groups)
    val, test = scored["val"], scored["test"]
    try:
        result = summarise(val, test, list(moves), list(specs), n_boot=args.n_boot,
                           between=between)  # fmt: skip
    except ValueError as err:
        p.error(f"--compare: {err}")
    text = format_markdown(result)
    elapsed = time.perf_counter() - start
    print(text)
    atomic_write_text(out / "protocol.md", text + "\n")
    atomic_write_json(
        out / "protocol.json",
        {
            "env_kwargs": env_kwargs,
            "policies": {n: list(s) for n, s in specs.items()},
            "best_fixed": result.best_fixed,
            "rows": [
                {
                    "name": r.name,
                    "reward": r.reward._asdict(),
                    "success": r.success._asdict(),
                    "add_m": r.add_m._asdict(),
                    "travel_m": r.travel_m._asdict(),
                }
                for r in result.rows
            ],  # fmt: skip
            "comparisons": [
                {
                    "name": c.name,
                    "reward": c.reward._asdict(),
                    "success": c.success._asdict(),
                    "gap_fraction": c.gap_fraction._asdict(),
                }
                for c in result.comparisons
            ],  # fmt: skip
            "between": [
                {"a": a, "b": b, "reward": r._asdict(), "success": s._asdict()}
                for a, b, r, s in result.between
            ],
            "val_seeds": [val_seeds[0], val_seeds[-1]],
            "test_seeds": [test_seeds[0], test_seeds[-1]],
            "elapsed_s": elapsed,
        },
    )
    travel, success = table(test, "travel_m", list(moves)), table(test, "success", list(moves))
    fixed = {
        n: (float(travel[:, j].mean()), float(success[:, j].mean())) for j, n in enumerate(moves)
    }
    png = plot_success_vs_travel(result.rows, fixed, args.figure or out / "success_vs_travel.png",
                                 title=f"success vs travel, {len(test)} test episodes")  # fmt: skip
    print(f"{elapsed:.0f} s -> {out / 'protocol.md'}, {png}")


if __name__ == "__main__":
    main()
