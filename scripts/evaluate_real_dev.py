"""A two-view estimator on the real LM-O development pairs (``../shared/data/lmo/real_dev``).

    python scripts/evaluate_real_dev.py --estimator checkpoints/estimator-lmo-ape.pt \
        --object lmo:1 --figure docs/figures/real_dev_localisation_ape.png

Prints, over the pairs whose ground-truth motion of the object agrees with the pair's camera
motion (within 1 cm): ADD(-S) < 0.1 d, found, the localised mask's IoU with the object's full
silhouette and its centroid error (pixels at 160 x 120), with 95 % bootstrap intervals over
reference frames; ``--figure`` draws where the mask lands on the first reference frames. A
development set (its README): report it as such, not as a test result.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from envs.objects import resolve_object
from estimator.evaluation.figures import plot_localisations
from estimator.evaluation.intervals import bootstrap_mean
from estimator.evaluation.real_dev import evaluate_real_pairs
from estimator.io import atomic_write_json
from estimator.loading import load_estimator
from estimator.run_options import add_run_options, run_options

REAL_DEV = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lmo" / "real_dev"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--estimator", required=True, help="exported estimator or checkpoint")
    p.add_argument("--object", default="lmo:1", help="lmo:<obj_id>")
    p.add_argument("--scene", default=str(REAL_DEV / "000002"), help="BOP scene with pairs.json")
    add_run_options(p, localisation=True, depth_hypotheses=True)
    p.add_argument("--json", default=None, help="also write the per-pair results here")
    p.add_argument("--figure", default=None, help="also draw the localisations (PNG) here")
    p.add_argument("--figure-frames", type=int, default=8, help="reference frames drawn")
    a = p.parse_args(argv)
    if not Path(a.scene, "pairs.json").is_file():
        raise SystemExit(f"--scene: no pairs.json in {a.scene} (the LM-O development frames)")
    obj = resolve_object(a.object)
    try:
        est = load_estimator(
            a.estimator,
            obj,
            **run_options(p, a),
        )
    except ValueError as e:
        raise SystemExit(str(e)) from None
    if a.figure_frames < 1:
        raise SystemExit(f"--figure-frames: expected >= 1, got {a.figure_frames}")
    views: list = []
    res = evaluate_real_pairs(est, a.scene, obj, views=views if a.figure else None)
    if not res:
        raise SystemExit("no pair agrees with the object's ground-truth motion")
    groups = [r.ref for r in res]

    def iv(x, scale=100.0, unit=" %"):
        b = bootstrap_mean(np.asarray(x, np.float64), groups)
        return f"{scale * b.value:6.1f}{unit} [{scale * b.low:.1f}, {scale * b.high:.1f}]"

    center = np.array([r.center_px for r in res])
    found_c = np.isfinite(center)
    print(f"{a.scene}: {len(res)} pairs count for {obj.name} (of the listed pairs)")
    print(f"  ADD(-S) < 0.1 d : {iv([r.success for r in res])}")
    print(f"  found           : {iv([r.found for r in res])}")
    print(f"  mask IoU        : {iv([r.mask_iou for r in res], 1.0, '')}")
    print(f"  centre <= 10 px : {iv(center <= 10.0)} (the chosen component's centroid)")
    med = float(np.median(center[found_c])) if found_c.any() else float("nan")
    print(f"  centroid error  : median {med:.1f} px at 160x120 ({found_c.sum()} localised)")
    dz = np.array([r.center_depth_err_m for r in res])
    dz = dz[np.isfinite(dz)]
    depth = np.array([r.depth_m for r in res])
    print(
        f"  initial depth   : median |error| {100 * np.median(np.abs(dz)):.1f} cm "
        f"(true depths {depth.min():.2f}-{depth.max():.2f} m)"
    )
    if a.figure:
        first = list({v.ref: v for v in reversed(views)}.values())[::-1]  # one per reference
        scale = "x" + "+".join(f"{s:g}" for s in est.localisation_scales)
        title = f"{obj.name}: {a.estimator}, {a.localisation} localisation at {scale}"
        plot_localisations(first[: a.figure_frames], a.figure, title)
        print(f"  figure          : {a.figure}")
    if a.json:
        atomic_write_json(a.json, {"pairs": [r._asdict() for r in res]})


if __name__ == "__main__":
    main()
