"""Evaluate PPO and the reference policies on the same fixed episodes; write JSON and PNGs.

Usage:
    python scripts/evaluate_agent.py --model runs/ppo/final_model.zip --run-dir runs/ppo \
        --n-episodes 100 --out-dir runs/ppo/eval-100
    python scripts/evaluate_agent.py --policies fixed,random,heuristic,oracle  # no PPO

Writes ``<out-dir>/evaluation.json`` (a summary per policy + every episode), prints the
table, and draws ``learning_curve.png`` (from ``--run-dir``), ``displacements.png`` and,
with the oracle, ``add_vs_displacement.png`` (the oracle's sweep over the K candidates of
``StereoPose/TabletopDiscrete-v0``: is the best baseline scene dependent?).
"""

from __future__ import annotations

import argparse
import multiprocessing
import time
from pathlib import Path

import numpy as np

from agents.evaluate import (
    EVAL_SEED_OFFSET,
    Evaluation,
    evaluate,
    format_table,
    summarize,
    to_json_dict,
    write_json,
)
from agents.heuristic import HeuristicPolicy
from agents.make_env import make_env
from agents.plots import plot_add_vs_displacement, plot_displacements, plot_learning_curve
from agents.policies import (
    OraclePolicy,
    RandomPolicy,
    discrete_candidates,
    fixed_policies,
    with_depth_offsets,
)

ALL = ("ppo", "fixed", "random", "heuristic", "oracle")


def _oracle_candidates(args: argparse.Namespace, env_kwargs: dict) -> np.ndarray:
    candidates = discrete_candidates(env_kwargs)
    if args.oracle_back:
        candidates = with_depth_offsets(candidates, [float(v) for v in args.oracle_back.split(",")])
    return candidates


def _policy_names(wanted: list[str], max_baseline: float) -> list[str]:
    names = []
    for w in ALL:
        if w in wanted:
            names += list(fixed_policies(max_baseline)) if w == "fixed" else [w]
    return names


def _split(names: list[str], workers: int, n_oracle: int) -> list[list[str]]:
    """Policies into ``workers`` groups of about equal cost (the oracle costs K moves)."""
    groups: list[list[str]] = [[] for _ in range(max(1, workers))]
    load = [0.0] * len(groups)
    for n in sorted(names, key=lambda n: -(n_oracle if n == "oracle" else 1)):
        i = int(np.argmin(load))
        groups[i].append(n)
        load[i] += n_oracle / 2 if n == "oracle" else 1  # a candidate skips the reset
    return [g for g in groups if g]


class _OracleHistory:
    def __init__(self, history: list, candidates_m: np.ndarray) -> None:
        self.history, self.candidates_m = history, candidates_m


def _run_group(names: list[str], a: dict, env_kwargs: dict) -> tuple[dict, list]:
    """Evaluate the named policies in this process; (records by name, oracle history)."""
    import torch

    torch.set_num_threads(1)
    args = argparse.Namespace(**a)
    env = make_env("StereoPose/Tabletop-v0", seed=args.seed_offset, **env_kwargs)()
    max_baseline = float(env.unwrapped.max_baseline)
    fixed = fixed_policies(max_baseline)
    policies: dict = {}
    oracle = None
    for n in names:
        if n == "ppo":
            from stable_baselines3 import PPO

            policies[n] = PPO.load(args.model, device="cpu")
        elif n in fixed:
            policies[n] = fixed[n]
        elif n == "random":
            policies[n] = RandomPolicy(seed=0)
        elif n == "heuristic":
            policies[n] = HeuristicPolicy.from_object(
                env.unwrapped.object_model, max_baseline=max_baseline
            )
        elif n == "oracle":
            oracle = OraclePolicy(
                _oracle_candidates(args, env_kwargs), env_kwargs, criterion=args.oracle_criterion
            )
            policies[n] = oracle
    try:
        ev = evaluate(policies, n_episodes=args.n_episodes, seed_offset=args.seed_offset, env=env)
    finally:
        env.close()
        if oracle is not None:
            oracle.close()
    return ev.records, (oracle.history if oracle is not None else [])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--model", default=None, help="a PPO zip (policy 'ppo')")
    p.add_argument("--run-dir", default=None, help="the PPO run folder, for the learning curve")
    p.add_argument("--policies", default=",".join(ALL), help=f"comma list of {ALL}")
    p.add_argument("--n-episodes", type=int, default=100)
    p.add_argument("--seed-offset", type=int, default=EVAL_SEED_OFFSET)
    p.add_argument("--object", default="mug")
    p.add_argument("--estimator", default="analytic", help="'analytic' or a checkpoint path")
    p.add_argument("--oracle-criterion", choices=("add", "reward"), default="add")
    p.add_argument(
        "--oracle-back",
        default="",
        help="extra z offsets (m) for the oracle's candidates, e.g. '-0.15,-0.3' (moving back)",
    )
    p.add_argument("--out-dir", default="runs/agent-eval")
    p.add_argument(
        "--workers", type=int, default=1, help="processes sharing the policies (same episodes)"
    )
    args = p.parse_args(argv)
    if args.workers < 1:
        p.error(f"--workers: expected >= 1, got {args.workers}")
    wanted = [w.strip() for w in args.policies.split(",") if w.strip()]
    unknown = sorted(set(wanted) - set(ALL))
    if unknown:
        p.error(f"--policies: unknown {unknown}; expected a subset of {list(ALL)}")
    env_kwargs = {"object": args.object, "estimator": args.estimator}
    probe = make_env("StereoPose/Tabletop-v0", seed=args.seed_offset, **env_kwargs)()
    max_baseline = float(probe.unwrapped.max_baseline)
    diameter = float(probe.unwrapped.object_model.diameter)
    probe.close()
    names = _policy_names(wanted, max_baseline)
    if "ppo" in wanted and args.model is None:
        p.error("--model: needed for the 'ppo' policy (or leave 'ppo' out of --policies)")

    start = time.perf_counter()
    groups = _split(names, args.workers, n_oracle=len(_oracle_candidates(args, env_kwargs)))
    jobs = [(g, vars(args), env_kwargs) for g in groups]
    if len(jobs) == 1:
        results = [_run_group(*jobs[0])]
    else:  # forkserver: a forked child would inherit the parent's EGL context
        ctx = multiprocessing.get_context("forkserver")
        with ctx.Pool(len(jobs)) as pool:
            results = pool.starmap(_run_group, jobs)
    records = {k: v for res, _ in results for k, v in res.items()}
    history = next((h for _, h in results if h), [])
    ev = Evaluation([summarize(n, records[n]) for n in names], {n: records[n] for n in names})
    elapsed = time.perf_counter() - start
    oracle = _OracleHistory(history, _oracle_candidates(args, env_kwargs)) if history else None
    out = Path(args.out_dir)
    meta = {
        "env_id": "StereoPose/Tabletop-v0",
        "env_kwargs": env_kwargs,
        "estimator_kind": "analytic-surrogate" if args.estimator == "analytic" else "two-view",
        "n_episodes": args.n_episodes,
        "seeds": [args.seed_offset, args.seed_offset + args.n_episodes - 1],
        "model": args.model,
        "oracle_criterion": args.oracle_criterion,
        "oracle_back_m": args.oracle_back,
        "elapsed_s": elapsed,
    }
    fixed = [s for s in ev.summaries if s.policy in fixed_policies(max_baseline)]
    if fixed:
        best = max(fixed, key=lambda s: s.mean_reward)
        meta["best_fixed"] = best.policy
        orc = next((s for s in ev.summaries if s.policy == "oracle"), None)
        ppo = next((s for s in ev.summaries if s.policy == "ppo"), None)
        if orc is not None and ppo is not None and orc.mean_reward > best.mean_reward:
            gap = orc.mean_reward - best.mean_reward
            meta["ppo_gap_fraction"] = (ppo.mean_reward - best.mean_reward) / gap
    if oracle is not None and oracle.history:
        meta["oracle_sweep"] = {
            "candidates_m": oracle.candidates_m.tolist(),
            "add": np.stack([h[1] for h in oracle.history]).tolist(),
            "reward": np.stack([h[2] for h in oracle.history]).tolist(),
        }
    json_path = write_json(out / "evaluation.json", to_json_dict(ev, meta))
    print(format_table(ev.summaries))
    for key in ("best_fixed", "ppo_gap_fraction"):
        if key in meta:
            print(f"{key}: {meta[key]}")
    print(f"{args.n_episodes} episodes x {len(names)} policies in {elapsed:.1f} s -> {json_path}")

    shown = {k: v for k, v in ev.records.items() if k in ("ppo", "random", "heuristic", "oracle")}
    if shown:
        plot_displacements(shown, out / "displacements.png", max_baseline=max_baseline)
    if oracle is not None and oracle.history and not args.oracle_back:
        add = np.stack([h[1] for h in oracle.history])  # (E, K)
        c = oracle.candidates_m
        mags = np.round(np.linalg.norm(c, axis=1), 6)
        mag_values = np.unique(mags)
        n_dir = len(c) // len(mag_values)
        angles = np.degrees(np.arctan2(c[:: len(mag_values), 1], c[:: len(mag_values), 0]))
        names = [f"{a:+.0f} deg" for a in angles]  # 0: right (+x), 90: down (+y), -90: up
        plot_add_vs_displacement(
            mag_values,
            names,
            add.reshape(len(add), n_dir, len(mag_values)),
            out / "add_vs_displacement.png",
            diameter=diameter,
        )
    if args.run_dir is not None:
        refs = {s.policy: s.mean_reward for s in ev.summaries if s.policy in ("oracle",)}
        if "best_fixed" in meta:
            refs[meta["best_fixed"]] = next(
                s.mean_reward for s in ev.summaries if s.policy == meta["best_fixed"]
            )
        plot_learning_curve(args.run_dir, out / "learning_curve.png", reference_lines=refs)
    print(f"figures in {out}")


if __name__ == "__main__":
    main()
