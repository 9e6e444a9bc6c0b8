"""Table I with 95 % bootstrap intervals over scenes, from evaluations' ``results.json``.

Prints ADD(-S) < k d accuracy (%) of every method on every ``dataset/split`` and object as
``value [low, high]`` (2000 resamples of whole scenes, seed 0). With several objects (one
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

from estimator.evaluation.compare import load_per_pair, pair_key
from estimator.evaluation.intervals import bootstrap_mean, mean_over_strata
from estimator.evaluation.methods import METHODS


def _cell(sel: list[dict], n_boot: int, strata: bool) -> str:
    v = [float(r["success"]) for r in sel]
    g = [(r.get("dataset", ""), r["split"], r["scene_id"]) for r in sel]
    if strata:
        return mean_over_strata(v, g, [r["obj_name"] for r in sel], n_boot).format()
    return bootstrap_mean(v, g, n_boot).format()


def _diff(sel_a: list[dict], sel_b: list[dict], n_boot: int, strata: bool) -> str:
    b = {pair_key(r): r for r in sel_b}
    pairs = [(r, b[pair_key(r)]) for r in sel_a if pair_key(r) in b]
    if not pairs:
        return "-"
    d = [float(ra["success"]) - float(rb["success"]) for ra, rb in pairs]
    g = [(ra.get("dataset", ""), ra["split"], ra["scene_id"]) for ra, _ in pairs]
    if strata:
        iv = mean_over_strata(d, g, [ra["obj_name"] for ra, _ in pairs], n_boot)
    else:
        iv = bootstrap_mean(d, g, n_boot)
    return f"{100 * iv.value:+.1f} [{100 * iv.low:+.1f}, {100 * iv.high:+.1f}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", nargs="+", help="results.json of scripts/evaluate_estimator.py")
    p.add_argument("--n-boot", type=int, default=2000)
    p.add_argument("--by-depth", type=float, nargs="+", default=None, help="depth bin edges, m")
    p.add_argument("--diff", nargs=2, metavar=("A", "B"), default=None,
                   help="also print the paired difference of methods A - B")  # fmt: skip
    args = p.parse_args()
    rows = [r for path in args.results for r in load_per_pair(path)]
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
    if args.diff and not set(args.diff) <= set(present):
        raise SystemExit(f"--diff: expected two of the evaluated methods {present}")
    splits = sorted({(r.get("dataset", ""), r["split"], r["obj_name"]) for r in rows})
    diff_head = f" | {args.diff[0]} - {args.diff[1]} (points)" if args.diff else ""
    print("| split | object | pairs | " + " | ".join(present) + diff_head + " |")
    print("|---|---|---|" + "---|" * (len(present) + bool(args.diff)))

    def line(label: str, name: str, sel_of, strata: bool) -> None:
        cells = [_cell(sel_of(m), args.n_boot, strata) for m in present]
        if args.diff:
            cells.append(_diff(sel_of(args.diff[0]), sel_of(args.diff[1]), args.n_boot, strata))
        print(f"| {label} | {name} | {len(sel_of(present[0]))} | " + " | ".join(cells) + " |")

    for dataset, split, name in splits:
        line(f"{dataset}/{split}", name, lambda m, d=dataset, s=split, o=name: [
            r for r in rows
            if r["method"] == m and r.get("dataset", "") == d and r["split"] == s
            and r["obj_name"] == o
        ], strata=False)  # fmt: skip
    objects = sorted({r["obj_name"] for r in rows})
    if len(objects) > 1:
        for split in sorted({r["split"] for r in rows}):
            sel = [r for r in rows if r["split"] == split]
            names = sorted({r["obj_name"] for r in sel})
            line(split, f"mean over {len(names)} objects",
                 lambda m, sel=sel: [r for r in sel if r["method"] == m], strata=True)  # fmt: skip
    print(f"\nADD(-S) < 0.1 d (%), 95 % bootstrap intervals over scenes ({args.n_boot} resamples"
          "; a mean over objects resamples scenes within each object).")  # fmt: skip


if __name__ == "__main__":
    main()
