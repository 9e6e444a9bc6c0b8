"""How well PVNet vector fields point at the true keypoints, on rendered views with known poses.

    python scripts/check_vector_field.py --pvnet runs/pvnet-lite-realism-lmo-duck/estimator.pt \
        checkpoints/pvnet-lmo-duck.pt --data data/lmo-duck-wild-realism/val

For each model (any estimator file with a segmentation and vector-field head: a PVNet, or
ours) and the reference crops of the pairs of ``--data`` (cropped around the true mask, as
the training's validation does), prints the medians of ``estimator.evaluation.vector_field``:
the predicted mask's IoU, the voted keypoints' error and their spread in u and v against the
true projections', and the predicted field's x and y components against PVNet's target
(correlation; shrinkage, mean |pred| / mean |target|). A spread in u far below the truth's
with a right mask is a field whose horizontal components are shrunk: voting then puts every
keypoint on about one column and EPnP's depth fails.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from estimator import bop, geometry
from estimator.data import PairDataset
from estimator.evaluation.vector_field import check_view, summarise
from estimator.model import TwoViewEstimator
from estimator.training.inputs import batch_to_model

HEADER = (
    "found (%)",
    "mask IoU",
    "keypoint error (px)",
    "true spread u / v (px)",
    "voted spread u / v (px)",
    "field corr. x / y",
    "field scale x / y",
)


def _cells(s: dict[str, float]) -> list[str]:
    """One table row's cells (as ``HEADER``) from a ``vector_field.summarise`` mapping."""

    def both(a: str, b: str) -> str:
        return f"{s[a]:.2f} / {s[b]:.2f}"

    return [
        f"{100 * s['found']:.0f}",
        f"{s['mask_iou']:.2f}",
        f"{s['keypoint_error_px']:.2f}",
        both("spread_true_u", "spread_true_v"),
        both("spread_voted_u", "spread_voted_v"),
        both("corr_x", "corr_y"),
        both("shrink_x", "shrink_y"),
    ]


def check_model(path: str, scenes: list[Path], max_views: int) -> dict[str, float]:
    """The summary of one model over up to ``max_views`` reference crops spread over the data."""
    model = TwoViewEstimator.load(path)
    model.eval()
    size = (model.config.image_width, model.config.image_height)
    ds = PairDataset(scenes, model.object_model.obj_id, size, False, roi=model.roi_spec)
    if len(ds) == 0:
        raise SystemExit(f"--data: no pairs of obj_id {model.object_model.obj_id} there")
    picks = np.unique(np.linspace(0, len(ds) - 1, min(max_views, len(ds))).round().astype(int))
    kp_obj = model.keypoints_obj.double()
    checks = []
    with torch.no_grad():
        for i in picks:
            batch = torch.utils.data.default_collate([ds[int(i)]])
            inp, tgt = batch_to_model(batch, model, torch.device("cpu"), None)
            out = model(inp)
            field = out.ref.vertex_field[0]
            K_field = model.field_intrinsics(
                out.K[0].double().numpy(), (field.shape[-1], field.shape[-2])
            )
            kp_cam = geometry.transform_points(tgt.T_ref_obj[0].double(), kp_obj)
            uv, _ = geometry.project(kp_cam, torch.as_tensor(K_field))
            checks.append(check_view(out.ref.seg_logits[0], field, tgt.mask_ref[0], uv))
    return summarise(checks)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--pvnet", nargs="+", required=True, help="estimator files to check")
    p.add_argument("--data", nargs="+", required=True, help="rendered BOP split folders")
    p.add_argument("--max-views", type=int, default=60, help="reference crops per model")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    if a.max_views < 1:
        p.error(f"--max-views: expected >= 1, got {a.max_views}")
    for f in a.pvnet:
        if not Path(f).is_file():
            p.error(f"--pvnet: no file at {f}")
    torch.set_num_threads(a.threads)
    try:
        scenes = [s for d in a.data for s in bop.list_scene_dirs(d)]
    except FileNotFoundError as e:
        raise SystemExit(f"--data: {e}") from None
    print("| model | views | " + " | ".join(HEADER) + " |")
    print("|---|---|" + "---|" * len(HEADER))
    for f in a.pvnet:
        s = check_model(f, scenes, a.max_views)
        print(f"| {f} | {int(s['views'])} | " + " | ".join(_cells(s)) + " |", flush=True)


if __name__ == "__main__":
    main()
