"""Compare two evaluations (``results.json`` of ``evaluate_estimator.py``) on their shared pairs.

Prints, per split and over all, each side's ADD(-S) < 0.1 d accuracy (%) with its 95 %
bootstrap interval over scenes, and the interval of the paired difference A - B.

Usage:
    python scripts/compare_evaluations.py results/a/results.json results/b/results.json \
        [--method-a ours] [--method-b ours] [--label-a A] [--label-b B]
"""

from __future__ import annotations

import argparse

from estimator.evaluation.compare import compare, load_per_pair


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", help="results.json of evaluation A (or its folder)")
    p.add_argument("b", help="results.json of evaluation B (or its folder)")
    p.add_argument("--method-a", default="ours")
    p.add_argument("--method-b", default="ours")
    p.add_argument("--label-a", default="A")
    p.add_argument("--label-b", default="B")
    p.add_argument("--n-boot", type=int, default=2000)
    args = p.parse_args()
    try:
        a, b = load_per_pair(args.a), load_per_pair(args.b)
        rows = compare(a, b, args.method_a, args.method_b, args.n_boot)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None
    print(
        f"| split | pairs | {args.label_a} (%) | {args.label_b} (%) | "
        f"{args.label_a} - {args.label_b} (points) |"
    )
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.split} | {r.pairs} | {r.a.format()} | {r.b.format()} | {r.diff.format()} |")
    print(f"\n95 % bootstrap intervals, resampling scenes ({args.n_boot} resamples, seed 0).")


if __name__ == "__main__":
    main()
