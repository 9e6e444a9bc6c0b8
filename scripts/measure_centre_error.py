"""The test-time initial centre's error in the units of the training jitter (issue 19).

    python scripts/measure_centre_error.py --estimator checkpoints/estimator-mug.pt \
        --data data/mug-wild/val --obj-id 8

Prints the quantiles of the localised centroid's shift (in units of the true mask's extent)
and of its depth ratio relative to the centre training draws from the true mask, the
distance of both to the true centre, and the ``RoiJitter`` that covers 90 % of the measured
errors (``roi_shift`` / ``roi_depth_scale`` of a training config). ``--json`` also writes
the per-view errors (``samples``: du, dv, depth ratio), which a training config draws its
jitter from with ``roi_jitter_samples``. Measure on a held-out split (val), never on the
test split that scores the model.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from estimator.evaluation.centres import centre_errors, suggest_jitter
from estimator.evaluation.run import models_dir_for
from estimator.io import atomic_write_json
from estimator.loading import load_estimator


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--estimator", required=True, help="exported estimator or checkpoint")
    p.add_argument("--data", nargs="+", required=True, help="BOP split folders (held out)")
    p.add_argument("--obj-id", type=int, required=True, help="the target's BOP id")
    p.add_argument("--max-views", type=int, default=400)
    p.add_argument("--coverage", type=float, default=0.9)
    p.add_argument("--json", default=None, help="also write the figures here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    model = load_estimator(args.estimator, models_dir=models_dir_for(Path(args.data[0])))
    e = centre_errors(model, args.data, args.obj_id, args.max_views)
    q = [0.05, 0.25, 0.5, 0.75, 0.95]
    n = len(e.depth_ratio)
    print(f"{e.views} reference views with a visible mask; not found on {e.not_found}")
    print(f"quantiles {q}")
    print(f"  shift u / extent   {np.round(np.quantile(e.shift[:, 0], q), 3).tolist()}")
    print(f"  shift v / extent   {np.round(np.quantile(e.shift[:, 1], q), 3).tolist()}")
    print(f"  depth ratio        {np.round(np.quantile(e.depth_ratio, q), 3).tolist()}")
    print(f"  |test - true| m    {np.round(np.quantile(e.error_test_m, q), 4).tolist()}")
    print(f"  |train - true| m   {np.round(np.quantile(e.error_train_m, q), 4).tolist()}")
    j = suggest_jitter(e, args.coverage)
    print(
        f"jitter covering {100 * args.coverage:.0f} % of {n} views: roi_shift {j.shift}, "
        f"roi_depth_scale {list(j.depth_scale)}"
    )
    if args.json:
        atomic_write_json(args.json, {
            "estimator": args.estimator, "data": args.data, "views": e.views,
            "not_found": e.not_found, "quantiles": q,
            "shift_u": np.quantile(e.shift[:, 0], q).tolist(),
            "shift_v": np.quantile(e.shift[:, 1], q).tolist(),
            "depth_ratio": np.quantile(e.depth_ratio, q).tolist(),
            "error_test_m": np.quantile(e.error_test_m, q).tolist(),
            "error_train_m": np.quantile(e.error_train_m, q).tolist(),
            "suggested": {"roi_shift": j.shift, "roi_depth_scale": list(j.depth_scale)},
            "samples": np.column_stack([e.shift, e.depth_ratio]).round(5).tolist(),
        })  # fmt: skip


if __name__ == "__main__":
    main()
