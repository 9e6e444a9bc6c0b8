"""Policies of an agent evaluation with 95 % bootstrap intervals over episodes, and paired gaps.

Reads ``evaluation.json`` of ``scripts/evaluate_agent.py`` (every policy on the same seeded
episodes) and prints mean reward and success of each policy named with their intervals, then
the paired difference of the first policy against each other one.

Usage:
    python scripts/agent_intervals.py results/agent/evaluation.json ppo right-5cm oracle
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from estimator.evaluation.intervals import bootstrap_mean, paired_difference


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("evaluation", help="evaluation.json of scripts/evaluate_agent.py")
    p.add_argument("policies", nargs="+", help="policy names; the first is compared to the rest")
    p.add_argument("--n-boot", type=int, default=2000)
    args = p.parse_args()
    episodes = json.loads(Path(args.evaluation).read_text())["episodes"]
    missing = [n for n in args.policies if n not in episodes]
    if missing:
        raise SystemExit(f"policies: {missing} not in {sorted(episodes)}")

    def series(name: str, key: str) -> tuple[np.ndarray, list[int]]:
        eps = sorted(episodes[name], key=lambda e: e["seed"])
        return np.array([float(e[key]) for e in eps]), [e["seed"] for e in eps]

    print("| policy | episodes | mean reward | success (%) |")
    print("|---|---|---|---|")
    for name in args.policies:
        r, seeds = series(name, "reward")
        s, _ = series(name, "is_success")
        rb, sb = bootstrap_mean(r, seeds, args.n_boot), bootstrap_mean(s, seeds, args.n_boot)
        print(f"| {name} | {len(r)} | {rb.format(1.0, 3)} | {sb.format()} |")
    first = args.policies[0]
    for other in args.policies[1:]:
        ra, sa = series(first, "reward")
        rb, seeds_b = series(other, "reward")
        if series(first, "reward")[1] != seeds_b:
            raise SystemExit(f"{first} and {other} were not run on the same episodes")
        d = paired_difference(ra, rb, seeds_b, args.n_boot)
        ds = paired_difference(series(first, "is_success")[0], series(other, "is_success")[0],
                               seeds_b, args.n_boot)  # fmt: skip
        print(f"\n{first} - {other}: reward {d.format(1.0, 3)}, success {ds.format()} points")
    print(f"\n95 % bootstrap intervals over episodes ({args.n_boot} resamples, seed 0).")


if __name__ == "__main__":
    main()
