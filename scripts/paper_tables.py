"""The paper's Tables I-III and Fig. 4 over several objects, every cell with its 95 % interval.

Reads the ``results.json`` of one ``scripts/evaluate_estimator.py`` run per object and writes
``tables.md`` (Table I with the paired difference ``--diff A B``, Table II, Table III) and
``fig4_accuracy_vs_occlusion.png`` (mean over the objects per bin, 95 % bands) to ``--out``,
printing the tables. Intervals: 2000 bootstrap resamples of scenes, seed 0; a mean over
objects counts each object once and resamples scenes within each object.

Usage:
    python scripts/paper_tables.py results/estimator-mug-wild/results.json \
        results/estimator-ape-wild/results.json --out results/paper-tables \
        --diff ours late_fusion_soft_ransac
"""

from __future__ import annotations

import argparse
from pathlib import Path

from estimator.evaluation.compare import load_per_pair
from estimator.evaluation.config import EvalConfig
from estimator.evaluation.object_tables import (
    accuracy_table,
    coarse_fine_table,
    keypoint_table,
    occlusion_curves,
    plot_occlusion_curves,
)
from estimator.io import atomic_write_text


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("results", nargs="+", help="results.json of scripts/evaluate_estimator.py")
    p.add_argument("--out", required=True, help="folder for tables.md and the figure")
    p.add_argument("--diff", nargs=2, metavar=("A", "B"),
                   default=("ours", "late_fusion_soft_ransac"),
                   help="Table I: the paired difference A - B")  # fmt: skip
    p.add_argument("--fig-methods", nargs="+", default=None, help="methods drawn in Fig. 4")
    a = p.parse_args(argv)
    try:
        records = [r for path in a.results for r in load_per_pair(path)]
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None
    names = sorted({r["obj_name"] for r in records})
    try:
        tables = [
            accuracy_table(records, tuple(a.diff)),
            keypoint_table(records),
            coarse_fine_table(records),
        ]
    except ValueError as e:
        raise SystemExit(f"results: {e}") from None
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    md = "\n\n".join(t.to_markdown() for t in tables) + "\n"
    atomic_write_text(out / "tables.md", md)
    curves = occlusion_curves(records, methods=a.fig_methods)
    fig = plot_occlusion_curves(
        curves,
        EvalConfig.occlusion_edges,
        out / "fig4_accuracy_vs_occlusion.png",
        f"Accuracy vs occlusion, mean over {len(names)} objects ({', '.join(names)})",
    )
    print(md)
    print(f"wrote {out / 'tables.md'} and {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
