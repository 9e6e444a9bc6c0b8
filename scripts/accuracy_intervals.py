"""Table I with 95 % bootstrap intervals over scenes, from an evaluation's ``results.json``.

Prints ADD(-S) < k d accuracy (%) of every method on every ``dataset/split`` as
``value [low, high]`` (2000 resamples of whole scenes, seed 0).

Usage:
    python scripts/accuracy_intervals.py results/estimator/results.json
    python scripts/accuracy_intervals.py results/estimator/results.json --by-depth 0.3 0.6 0.9 1.3

``--by-depth`` splits each row by the object's true depth in the reference view (metres).
"""

from __future__ import annotations

import argparse

from estimator.evaluation.compare import load_per_pair
from estimator.evaluation.intervals import bootstrap_mean
from estimator.evaluation.methods import METHODS


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", help="results.json of scripts/evaluate_estimator.py")
    p.add_argument("--n-boot", type=int, default=2000)
    p.add_argument("--by-depth", type=float, nargs="+", default=None, help="depth bin edges, m")
    args = p.parse_args()
    rows = load_per_pair(args.results)
    if args.by_depth:
        edges = args.by_depth
        if any("depth_m" not in r for r in rows):
            raise SystemExit("--by-depth: results.json has no depth_m (re-run the evaluation)")
        binned = []
        for r in rows:
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                if lo <= r["depth_m"] < hi:
                    binned.append({**r, "split": f"{r['split']} {lo:.2f}-{hi:.2f} m"})
        rows = binned
    present = [m for m in METHODS if any(r["method"] == m for r in rows)]
    splits = sorted({(r.get("dataset", ""), r["split"], r["obj_name"]) for r in rows})
    print("| split | object | pairs | " + " | ".join(present) + " |")
    print("|---|---|---|" + "---|" * len(present))
    for dataset, split, name in splits:
        cells, n = [], 0
        for m in present:
            sel = [
                r
                for r in rows
                if r["method"] == m
                and r.get("dataset", "") == dataset
                and r["split"] == split
                and r["obj_name"] == name
            ]
            n = len(sel)
            iv = bootstrap_mean(
                [float(r["success"]) for r in sel], [r["scene_id"] for r in sel], args.n_boot
            )
            cells.append(iv.format())
        print(f"| {dataset}/{split} | {name} | {n} | " + " | ".join(cells) + " |")
    print(f"\nADD(-S) < 0.1 d (%), 95 % bootstrap intervals over scenes ({args.n_boot} resamples).")


if __name__ == "__main__":
    main()
