"""The sequential protocol (issue 18): fixed patterns, the stop rule, learned policies.

On replayed episodes: chosen on validation seeds, compared on test seeds.

    python scripts/sequential_protocol.py --val results/subsets/mug-val.json \
        --test results/subsets/mug-test.json --ppo runs/ppo-sequential/best_model.zip \
        --max-moves 3 --out results/sequential-protocol

The files are ``scripts/score_subsets.py``'s (the same candidates and settings). On the
validation episodes: the best fixed pattern (every ordered sequence of distinct candidates,
1 to ``--max-moves`` long) overall and for each length, and the best (pattern, threshold) of
the confidence-stop rule (``agents.sequential_replay.pattern_policy``); on the test episodes
every row with 95 % bootstrap intervals over episodes, paired against the best fixed pattern
and against the stop rule; the oracle (each episode's best pattern, by the ground truth)
bounds them. Writes ``protocol.json``, ``protocol.md`` and ``success_vs_travel.png`` (every
row over the cloud of all fixed patterns on the test episodes). Of several ``--ppo`` runs
(seeds, settings) the one with the highest validation return is the decision; every run's
test row is shown.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--val", required=True)
    p.add_argument("--test", required=True)
    p.add_argument("--ppo", nargs="*", default=[], help="SB3 PPO zips trained on the replay")
    p.add_argument("--max-moves", type=int, default=3)
    p.add_argument(
        "--move-cost",
        type=float,
        default=None,
        help="reward cost per metre (default: the scored episodes' env setting)",
    )
    p.add_argument("--out", required=True)
    p.add_argument(
        "--live",
        type=int,
        default=0,
        metavar="N",
        help="also play every policy on the live env for the first N test seeds",
    )
    p.add_argument("--figure", default=None, help="the plot (default: OUT/success_vs_travel.png)")
    a = p.parse_args(argv)
    from agents.multiview import views_table
    from agents.sequential_replay import (
        SequentialReplayEnv,
        all_patterns,
        load_subsets,
        oracle_returns,
        pattern_policy,
        play,
    )
    from estimator.evaluation.intervals import bootstrap_mean
    from estimator.io import atomic_write_json, atomic_write_text, ensure_writable_dir

    out = ensure_writable_dir(Path(a.out), "--out")
    try:
        val_recs, val_meta = load_subsets(a.val)
        test_recs, test_meta = load_subsets(a.test)
    except ValueError as e:
        p.error(str(e))
    same = ("env_kwargs", "files", "candidates", "max_views")
    if any(val_meta[k] != test_meta[k] for k in same):
        p.error("--val, --test: scored with other settings, estimator or candidates")
    if not 1 <= a.max_moves <= int(test_meta["max_views"]):
        p.error(f"--max-moves: expected 1..{test_meta['max_views']} (the files' largest subset), "
                f"got {a.max_moves}")  # fmt: skip
    if a.live < 0:
        p.error(f"--live: expected N >= 0 test seeds, got {a.live}")
    missing = [f for f in a.ppo if not Path(f).is_file()]
    if missing:
        p.error(f"--ppo: no file {missing[0]}")
    move_cost = a.move_cost
    if move_cost is not None and not (np.isfinite(move_cost) and move_cost >= 0):
        p.error(f"--move-cost: expected a finite cost >= 0 per metre, got {move_cost}")
    if move_cost is None:  # the scored episodes' setting (the env's default 0.1 if not given)
        move_cost = float(test_meta["env_kwargs"].get("move_cost", 0.1))
    names = val_meta["candidates"]
    C = len(names)

    def env(recs):
        return SequentialReplayEnv(recs, a.max_moves, move_cost, sequential=True)

    val_env, test_env = env(val_recs), env(test_recs)
    nv, nt = len(val_recs), len(test_recs)
    patterns = all_patterns(C, a.max_moves)
    val_ret = {pt: play(val_env, pattern_policy(pt, C), nv)["return"].mean() for pt in patterns}
    best = max(patterns, key=val_ret.get)
    by_len = {k: max((pt for pt in patterns if len(pt) == k), key=val_ret.get)
              for k in range(1, a.max_moves + 1)}  # fmt: skip
    grid = np.linspace(0.0, 1.0, 21)
    rule_val = {
        (pt, float(c)): play(val_env, pattern_policy(pt, C, float(c)), nv)["return"].mean()
        for pt in patterns if len(pt) == a.max_moves for c in grid
    }  # fmt: skip
    rule_pt, rule_c = max(rule_val, key=rule_val.get)

    def label(pt):
        return "+".join(names[i] for i in pt)

    policies = {}
    ref = f"best fixed pattern ({len(best)} views): {label(best)}"
    for k, pt in by_len.items():  # the overall best is one of them, named as the reference
        policies[ref if pt == best else f"best {k}-view pattern: {label(pt)}"] = pattern_policy(
            pt, C
        )
    rule = f"confidence > {rule_c:.2f} stops {label(rule_pt)}"
    policies[rule] = pattern_policy(rule_pt, C, rule_c)
    val_returns = {ref: float(val_ret[best]), rule: float(rule_val[(rule_pt, rule_c)])}
    if a.ppo:  # several runs (seeds, settings): the one best on validation is the decision
        from stable_baselines3 import PPO

        learned = {}
        for path in a.ppo:
            model = PPO.load(path, device="cpu")
            learned[path] = lambda s, t, m=model: int(m.predict(s, deterministic=True)[0])
        ppo_val = {
            path: float(play(val_env, pol, nv)["return"].mean()) for path, pol in learned.items()
        }
        chosen = max(ppo_val, key=ppo_val.get)
        for path, pol in learned.items():
            name = f"PPO, chosen on validation: {path}" if path == chosen else f"PPO {path}"
            policies[name] = pol
            val_returns[name] = ppo_val[path]
    rows = {name: play(test_env, pol, nt) for name, pol in policies.items()}
    oracle = oracle_returns(test_env, nt)
    seeds = [r.seed for r in test_recs[:nt]]
    groups = [str(s) for s in seeds]
    lines = views_table(rows, [ref, rule], seeds).split("\n")
    orc = bootstrap_mean(oracle, groups)
    empty = " |" * (lines[1].count("---") - 2)
    lines.append(f"| oracle (ground truth, each episode's best pattern) | {orc.value:.3f} "
                 f"[{orc.low:.3f}, {orc.high:.3f}] |{empty}")  # fmt: skip
    table = "\n".join(lines)
    command = shlex.join(["python", "scripts/sequential_protocol.py", *argv])
    text = (
        f"`{command}`\n\n{nt} test episodes, {nv} validation episodes (choices), {C} candidates "
        f"({', '.join(names)}), up to {a.max_moves} views, move cost {move_cost}/m.\n\n"
        + table
        + "\n"
    )
    text += (
        "\nValidation return (what chose each row): "
        + "; ".join(f"{n} {v:.3f}" for n, v in val_returns.items())
        + "\n"
    )
    live = {}
    if a.live:  # the same policies on freshly rendered test episodes: the replay's check
        import gymnasium as gym

        import envs  # noqa: F401
        from agents.candidate_moves import CandidateMoves

        n = min(a.live, nt)
        live_env = CandidateMoves(
            gym.make("StereoPose/TabletopSequential-v0", max_steps=a.max_moves,
                     max_episode_steps=a.max_moves, fuse_views="all",
                     **{**test_meta["env_kwargs"], "move_cost": move_cost}),
            np.asarray(test_meta["candidates_m"]),
        )  # fmt: skip
        notes = ["", f"Live env, the first {n} test seeds (each policy's mean return):", ""]
        for name, pol in policies.items():
            got = play(live_env, pol, n, seeds[:n])
            diff = np.abs(got["return"] - rows[name]["return"][:n]).max()
            live[name] = {"return": float(got["return"].mean()), "max_abs_diff": float(diff)}
            replayed = rows[name]["return"][:n].mean()
            notes.append(f"- {name}: live {got['return'].mean():.3f}, replay {replayed:.3f}, "
                         f"largest |difference| {diff:.2e}")  # fmt: skip
        live_env.close()
        text += "\n".join(notes) + "\n"
    atomic_write_text(out / "protocol.md", text)
    from types import SimpleNamespace

    from agents.plots import plot_success_vs_travel

    fixed = {label(pt): (r["travel_m"].mean(), r["success"].mean())
             for pt in patterns for r in [play(test_env, pattern_policy(pt, C), nt)]}  # fmt: skip
    plotted = [
        SimpleNamespace(name=name, success=bootstrap_mean(r["success"], groups),
                        travel_m=bootstrap_mean(r["travel_m"], groups))
        for name, r in rows.items()
    ]  # fmt: skip
    plot_success_vs_travel(plotted, fixed, a.figure or out / "success_vs_travel.png",
                           title=f"up to {a.max_moves} views fused (test episodes)",
                           fixed_label="fixed patterns")  # fmt: skip
    atomic_write_json(out / "protocol.json", {
        "command": command, "best_fixed": label(best), "stop_rule": [label(rule_pt), rule_c],
        "best_by_views": {k: label(pt) for k, pt in by_len.items()},
        "test": {n: {k: float(np.mean(v)) for k, v in r.items()} for n, r in rows.items()},
        "oracle_return": float(oracle.mean()), "table": table, "live": live,
        "val_return": val_returns,
    })  # fmt: skip
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
