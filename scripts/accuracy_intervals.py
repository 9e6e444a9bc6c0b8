"""Table I with 95 % bootstrap intervals over scenes, from evaluations' ``results.json``.

Prints ADD(-S) < k d accuracy (%) of every method on every ``dataset/split`` and object as
``value [low, high]`` (2000 resamples of whole scenes, seed 0;
``estimator.evaluation.object_tables``). With several objects (one
``results.json`` each, or one evaluation of several checkpoints) a "mean over objects" row
per split name follows: each object counts once, scenes resampled within each object.
``--diff A B`` adds the paired difference A - B (points) on the same pairs.

Usage:
    python scripts/accuracy_intervals.py results/estimator/results.json
    python scripts/accuracy_intervals.py results/estimator/results.json --by-depth 0.3 0.6 0.9 1.3
    python scripts/accuracy_intervals.py results/mug/results.json results/ape/results.json \
        --diff ours late_fusion_soft_ransac

``--by-depth`` splits each row by the object's true depth in the reference view (metres).
"""

from __future__ import annotations

import argparse

from estimator.evaluation.compare import load_per_pair
from estimator.evaluation.object_tables import accuracy_table
from estimator.evaluation.results import depth_bin


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "results", nargs="+", help="results.json of scripts/evaluate_estimator.py (or its folder)"
    )
    p.add_argument("--by-depth", type=float, nargs="+", default=None, help="depth bin edges, m")
    p.add_argument("--diff", nargs=2, metavar=("A", "B"), default=None,
                   help="also print the paired difference of methods A - B")  # fmt: skip
    args = p.parse_args()
    try:
        rows = [r for path in args.results for r in load_per_pair(path)]
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None
    if args.by_depth:
        edges = args.by_depth
        if any("depth_m" not in r for r in rows):
            raise SystemExit("--by-depth: results.json has no depth_m (re-run the evaluation)")
        try:
            labels = [depth_bin(r["split"], float(r["depth_m"]), edges) for r in rows]
        except ValueError as e:
            raise SystemExit(f"--by-depth: {e}") from None
        rows = [{**r, "split": s} for r, s in zip(rows, labels, strict=True) if s is not None]
    try:
        table = accuracy_table(rows, tuple(args.diff) if args.diff else None)
    except ValueError as e:
        raise SystemExit(f"--diff: {e}") from None
    print(table.to_markdown())
    print(
        "\n2000 bootstrap resamples of scenes (for pairs listed in a pairs.json: of the groups "
        "of pairs that share images), seed 0; a mean over objects resamples them within each "
        "object (together where the objects share them)."
    )


if __name__ == "__main__":
    main()
