"""Evaluate trained estimators and the paper's baselines on BOP splits (estimator/evaluation/).

Usage:
    python scripts/evaluate_estimator.py --checkpoint runs/mug/estimator.pt \
        --data data/mug/test data/mug/test_occluded --out results/mug [--skip-bad]

Writes tables.md, results.json, fig4_accuracy_vs_occlusion.png, accuracy_vs_baseline.png,
fig5_hard_cases.png and bop_<method>_<split>.csv to --out, and prints the tables.
"""

from __future__ import annotations

import argparse
import sys

from estimator.evaluation import METHODS, EvalConfig, run_evaluation
from estimator.precision import PRECISIONS
from estimator.stereo_localisation import LOCALISATIONS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--checkpoint", nargs="+", required=True, help="estimator .pt file(s), one per object"
    )
    p.add_argument("--data", nargs="+", required=True, help="BOP split folders")
    p.add_argument(
        "--pvnet",
        nargs="*",
        default=[],
        help="separately trained PVNets (objective pvnet), one per object, for the baselines",
    )
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--max-pairs", type=int, default=0, help="pairs per split (0: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the baselines' voting")
    p.add_argument("--hard-cases", type=int, default=4, help="pairs in Fig. 5")
    p.add_argument("--skip-bad", action="store_true", help="skip corrupt images with a warning")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 per process)")
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument(
        "--precision",
        default="auto",
        choices=PRECISIONS,
        help="the network's convolutions (auto: bf16 where the CPU/GPU has bf16 units)",
    )
    p.add_argument(
        "--localisation",
        default="reference",
        choices=LOCALISATIONS,
        help="which views pick the object's mask component (two-view: the one the query agrees "
        "with; ours and late fusion)",
    )
    p.add_argument(
        "--depth-hypotheses",
        type=float,
        nargs="+",
        default=[1.0],
        metavar="FACTOR",
        help="ours estimates at each factor of the initial centre's depth and keeps the most "
        "confident (e.g. 0.8 1.0 1.25; estimator.depth_hypotheses)",
    )
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    try:
        cfg = EvalConfig(
            methods=tuple(a.methods),
            max_pairs=a.max_pairs,
            seed=a.seed,
            num_hard_cases=a.hard_cases,
            skip_bad=a.skip_bad,
            progress=not a.no_progress_bar,
            precision=a.precision,
            localisation=a.localisation,
            depth_hypotheses=tuple(a.depth_hypotheses),
        )
    except ValueError as e:  # e.g. a depth factor out of range
        p.error(str(e))
    run_evaluation(a.checkpoint, a.data, a.out, cfg, pvnet_checkpoints=a.pvnet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
