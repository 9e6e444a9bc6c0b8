"""Evaluate trained estimators and the paper's baselines on BOP splits (estimator/evaluation/).

Usage:
    python scripts/evaluate_estimator.py --checkpoint runs/mug/estimator.pt \
        --data data/mug/test data/mug/test_occluded --out results/mug [--skip-bad]

``--true-centre`` (a diagnostic) gives ours the object's true centre as its initial centre:
what is left of a failure is the pose estimate itself, not finding the object.

Writes tables.md, results.json, fig4_accuracy_vs_occlusion.png, accuracy_vs_baseline.png,
fig5_hard_cases.png and bop_<method>_<split>.csv to --out, and prints the tables.
"""

from __future__ import annotations

import argparse
import sys

from estimator.evaluation import METHODS, EvalConfig, run_evaluation
from estimator.evaluation.config import TRUE_CENTRE_METHODS
from estimator.run_options import add_run_options, run_options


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
    p.add_argument(
        "--methods",
        nargs="+",
        choices=METHODS,
        help=f"methods to run (default: all; with --true-centre: {' '.join(TRUE_CENTRE_METHODS)})",
    )
    p.add_argument(
        "--true-centre",
        action="store_true",
        help="diagnostic: ours starts from the object's true centre (ground truth) instead of "
        "its own localisation; ours and its ablations only",
    )
    p.add_argument("--max-pairs", type=int, default=0, help="pairs per split (0: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the baselines' voting")
    p.add_argument("--hard-cases", type=int, default=4, help="pairs in Fig. 5")
    p.add_argument("--skip-bad", action="store_true", help="skip corrupt images with a warning")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 per process)")
    p.add_argument("--no-progress-bar", action="store_true")
    add_run_options(
        p,
        localisation=True,
        depth_hypotheses=True,
        localisation_scope="ours and late fusion",
        hypotheses_scope="ours only",
    )
    a = p.parse_args(argv)
    opts = run_options(p, a)
    import torch

    torch.set_num_threads(a.threads)
    try:
        cfg = EvalConfig(
            methods=tuple(a.methods or (TRUE_CENTRE_METHODS if a.true_centre else METHODS)),
            true_centre=a.true_centre,
            max_pairs=a.max_pairs,
            seed=a.seed,
            num_hard_cases=a.hard_cases,
            skip_bad=a.skip_bad,
            progress=not a.no_progress_bar,
            **opts,
        )
    except ValueError as e:  # EvalConfig's own checks
        p.error(str(e))
    run_evaluation(a.checkpoint, a.data, a.out, cfg, pvnet_checkpoints=a.pvnet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
