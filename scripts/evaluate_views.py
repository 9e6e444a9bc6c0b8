"""Accuracy against the number of fused query views (issue 18), with intervals over scenes.

Usage:
    python scripts/evaluate_views.py --model nview=runs/estimator-nview-mug/estimator.pt \
        --model two-view=checkpoints/estimator-mug.pt \
        --data data/mug-wild/test data/mug-wild/test_occluded --ks 1 2 3 \
        --compare nview_k3:nview_k2 nview_k2:nview_k1 nview_k1:two-view_k1 --out results/views-mug

Each reference is paired with the next max(ks) images of its scene; every K uses the same
references and the first K of those queries (``estimator.evaluation.views``). Writes
``results.json`` (``per_pair`` records, readable by ``scripts/calibrate_confidence.py``),
``tables.md`` and ``accuracy_vs_views.png`` to --out, and prints the table.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from estimator.run_options import add_run_options, run_options


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--model", action="append", required=True, help="name=estimator.pt")
    p.add_argument("--data", nargs="+", required=True, help="BOP split folders")
    p.add_argument("--ks", type=int, nargs="+", default=[1, 2, 3], help="query views fused")
    p.add_argument("--compare", nargs="*", default=[], help="a:b method pairs (paired a - b)")
    p.add_argument("--max-sets", type=int, default=0, help="view sets per split (0: all)")
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--threads", type=int, default=1)
    add_run_options(p)
    p.add_argument("--no-progress-bar", action="store_true")
    a = p.parse_args(argv)
    import torch

    from estimator.evaluation.figures import save_figure
    from estimator.evaluation.intervals import bootstrap_mean
    from estimator.evaluation.results import jsonable
    from estimator.evaluation.splits import models_dir_for
    from estimator.evaluation.views import accuracy_by_views, evaluate_view_sets
    from estimator.io import atomic_write_json, atomic_write_text, ensure_writable_dir
    from estimator.loading import load_estimator

    torch.set_num_threads(a.threads)
    out = ensure_writable_dir(Path(a.out), "--out")
    for d in a.data:
        if not Path(d).is_dir():
            p.error(f"--data: no folder {d}")
    models = {}
    for spec in a.model:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            p.error(f"--model: expected name=path, got {spec!r}")
        if not Path(path).is_file():
            p.error(f"--model: no file {path}")
        models[name] = load_estimator(
            path, models_dir=models_dir_for(a.data[0]), **run_options(p, a)
        )
    comparisons = []
    for c in a.compare:
        x, sep, y = c.partition(":")
        if not sep:
            p.error(f"--compare: expected a:b, got {c!r}")
        comparisons.append((x, y))
    records = []
    for d in a.data:
        records += evaluate_view_sets(models, d, a.ks, a.max_sets, not a.no_progress_bar)
    known = {r["method"] for r in records}
    for x, y in comparisons:
        for m in (x, y):
            if m not in known:
                p.error(f"--compare: no method {m!r}; evaluated {sorted(known)}")
    table = accuracy_by_views(records, comparisons)
    command = "python scripts/evaluate_views.py " + " ".join(shlex.quote(x) for x in sys.argv[1:])
    atomic_write_text(out / "tables.md", f"`{command}`\n\n{table}\n")
    specs = dict(m.split("=", 1) for m in a.model)
    summary = {"command": command, "models": specs, "data": a.data, "ks": a.ks, "table": table}
    atomic_write_json(out / "results.json", jsonable({**summary, "per_pair": records}))
    _plot(records, out / "accuracy_vs_views.png", bootstrap_mean, save_figure)
    print(table)
    return 0


def _plot(records, path, bootstrap_mean, save_figure) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    splits = sorted({r["split"] for r in records})
    names = sorted({r["method"].rsplit("_k", 1)[0] for r in records})
    fig, axes = plt.subplots(1, len(splits), figsize=(4.5 * len(splits), 3.6), squeeze=False)
    for ax, split in zip(axes[0], splits, strict=True):
        for name in names:
            ks, vals, lo, hi = [], [], [], []
            for k in sorted({r["k"] for r in records}):
                rs = [r for r in records if r["split"] == split and r["method"] == f"{name}_k{k}"]
                if not rs:
                    continue
                iv = bootstrap_mean([r["success"] for r in rs], [r["group"] for r in rs])
                ks.append(k)
                vals.append(100 * iv.value)
                lo.append(100 * (iv.value - iv.low))
                hi.append(100 * (iv.high - iv.value))
            ax.errorbar(ks, vals, yerr=[lo, hi], marker="o", capsize=3, label=name)
        ax.set_title(split)
        ax.set_xlabel("query views fused (K)")
        ax.set_ylabel("ADD(-S) < 0.1 d, %")
        ax.set_xticks(sorted({r["k"] for r in records}))
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    sys.exit(main())
