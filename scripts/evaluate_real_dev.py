"""A two-view estimator on the real LM-O development pairs (``../shared/data/lmo/real_dev``).

    python scripts/evaluate_real_dev.py --estimator checkpoints/estimator-lmo-ape.pt --object lmo:1

Prints, over the pairs whose ground-truth motion of the object agrees with the pair's camera
motion (within 1 cm): ADD(-S) < 0.1 d, found, the localised mask's IoU with the object's full
silhouette and its centroid error (pixels at 160 x 120), with 95 % bootstrap intervals over
reference frames. A development set (its README): report it as such, not as a test result.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from envs.objects import resolve_object
from estimator.evaluation.intervals import bootstrap_mean
from estimator.evaluation.real_dev import evaluate_real_pairs
from estimator.io import atomic_write_json
from estimator.loading import load_estimator

REAL_DEV = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lmo" / "real_dev"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--estimator", required=True, help="exported estimator or checkpoint")
    p.add_argument("--object", default="lmo:1", help="lmo:<obj_id>")
    p.add_argument("--scene", default=str(REAL_DEV / "000002"), help="BOP scene with pairs.json")
    p.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"))
    p.add_argument("--json", default=None, help="also write the per-pair results here")
    a = p.parse_args(argv)
    if not Path(a.scene, "pairs.json").is_file():
        raise SystemExit(f"--scene: no pairs.json in {a.scene} (the LM-O development frames)")
    obj = resolve_object(a.object)
    est = load_estimator(a.estimator, obj, precision=a.precision)
    res = evaluate_real_pairs(est, a.scene, obj)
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
    med = float(np.median(center[found_c])) if found_c.any() else float("nan")
    print(f"  centroid error  : median {med:.1f} px at 160x120 ({found_c.sum()} localised)")
    dz = np.array([r.center_depth_err_m for r in res])
    dz = dz[np.isfinite(dz)]
    depth = np.array([r.depth_m for r in res])
    print(
        f"  initial depth   : median |error| {100 * np.median(np.abs(dz)):.1f} cm "
        f"(true depths {depth.min():.2f}-{depth.max():.2f} m)"
    )
    if a.json:
        atomic_write_json(a.json, {"pairs": [r._asdict() for r in res]})


if __name__ == "__main__":
    main()
