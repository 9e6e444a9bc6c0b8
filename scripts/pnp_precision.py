"""Issue 15: how precise must PVNet's 2D keypoints be for its monocular PnP to succeed?

    python scripts/pnp_precision.py --pvnet checkpoints/pvnet-mug.pt --data data/mug-wild/test \
        --sigmas 0 0.25 0.5 1 2 4 --out results/pnp-precision-mug

On every pair's reference view of the splits (the reference alone: a monocular method):

1. the ground-truth keypoints projected with the true pose, plus isotropic Gaussian noise of
   ``sigma`` pixels *of the RoI crop* (the network's 160x120 input; ``roi_scale x d`` high at
   the true depth), through the same EPnP + iterative PnP as the PVNet baseline
   (``estimator.baselines.pnp.monocular_pnp``): the share of ADD(-S) < 0.1 d against sigma says
   how precise keypoints must be for a PnP from one view to reach a given accuracy here;
2. the PVNet's own voted keypoints (``MonocularBaseline``'s voting) on the same views: their
   error against the projected truth in crop pixels (median, and the median over keypoints of
   each view), and the PnP success of those keypoints.

Together they place the trained PVNet on the curve: if its keypoint error is where the curve
is low, the baseline fails for keypoint precision alone, not for its voting or its PnP. The
noise is the same draw (``--seed``) for every sigma, scaled. Intervals: 95 % bootstrap over
scenes. Writes ``<out>/pnp_precision.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def _pnp_succeeds(kp2d: np.ndarray, kp_obj: np.ndarray, K: np.ndarray, T_gt, scorer) -> bool:
    """The PVNet baseline's PnP of (N, 2) keypoints; True when its ADD(-S) < 0.1 d."""
    from estimator.baselines.pnp import monocular_pnp

    pnp = monocular_pnp(kp2d, kp_obj, K)
    return pnp.found and bool(scorer.success(scorer.error(pnp.T_cam_obj, T_gt)))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--pvnet", required=True, help="a PVNet checkpoint (objective 'pvnet')")
    p.add_argument("--data", nargs="+", required=True, help="BOP split folders")
    p.add_argument("--sigmas", nargs="+", type=float, default=[0, 0.25, 0.5, 1, 2, 4],
                   help="keypoint noise, pixels of the 160x120 crop")  # fmt: skip
    p.add_argument("--max-pairs", type=int, default=0, help="per split; 0: all")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-boot", type=int, default=2000)
    p.add_argument("--out", default="results/pnp-precision")
    a = p.parse_args(argv)
    if any(not (np.isfinite(s) and s >= 0) for s in a.sigmas):
        p.error(f"--sigmas: expected finite values >= 0, got {a.sigmas}")
    if a.max_pairs < 0:
        p.error(f"--max-pairs: expected >= 0, got {a.max_pairs}")
    for d in a.data:
        if not Path(d).is_dir():
            p.error(f"--data: no folder {d}")

    import torch

    from estimator import metrics
    from estimator.baselines import MonocularBaseline
    from estimator.evaluation.intervals import bootstrap_mean
    from estimator.evaluation.splits import check_split_object, index_split, load_pair
    from estimator.geometry import project, transform_points
    from estimator.io import atomic_write_json, atomic_write_text
    from estimator.loading import load_estimator
    from estimator.roi import reference_box

    torch.set_num_threads(1)
    pvnet = load_estimator(a.pvnet)
    if pvnet.config.objective != "pvnet":
        p.error(f"--pvnet: expected a 'pvnet' objective network, got {pvnet.config.objective!r}")
    base = MonocularBaseline(pvnet)
    kp_obj = base.keypoints_obj  # (N, 3), the centre last
    spec, crop_h = pvnet.roi_spec, pvnet.config.image_height
    rng = np.random.default_rng(a.seed)
    rows: dict[str, list] = {"group": [], "scale": [], "kp_err_crop": [], "pvnet_success": []}
    noisy_success: dict[float, list[float]] = {s: [] for s in a.sigmas}
    noise_norm: list[float] = []  # median over a view's keypoints of |noise| at sigma 1
    start = time.perf_counter()
    for d in a.data:
        split = Path(d)
        obj = check_split_object(pvnet, split)
        scorer = metrics.PoseScorer.for_object(obj)
        pairs = index_split(split, int(obj.obj_id))
        n = len(pairs) if a.max_pairs == 0 else min(len(pairs), a.max_pairs)
        for i in np.linspace(0, len(pairs) - 1, n).round().astype(int):
            pair = load_pair(pairs.index[i], int(obj.obj_id))
            T_gt = np.asarray(pair.T_ref_obj, np.float64)
            K = np.asarray(pair.ref.K, np.float64)
            kp_cam = transform_points(T_gt, kp_obj)  # (N, 3)
            kp_gt, _ = project(kp_cam, K)  # (N, 2)
            box = reference_box(kp_cam[-1], K, spec)  # the crop at the true centre
            scale = crop_h / (box[3] - box[1])  # crop pixels per image pixel
            noise = rng.standard_normal(kp_gt.shape)  # one draw, scaled for every sigma
            noise_norm.append(float(np.median(np.linalg.norm(noise, axis=1))))
            for s in a.sigmas:
                noisy_success[s].append(
                    float(_pnp_succeeds(kp_gt + noise * s / scale, kp_obj, K, T_gt, scorer))
                )
            ref = base.encode_reference(pair.ref)
            vote = base._vote(ref.features, K)
            if vote is None or not vote.found:
                err, ok = np.inf, False
            else:
                err = float(np.median(np.linalg.norm(vote.keypoints - kp_gt, axis=1))) * scale
                ok = _pnp_succeeds(vote.keypoints, kp_obj, K, T_gt, scorer)
            rows["group"].append(f"{split.name}/{pair.ref.scene_id}")
            rows["scale"].append(scale)
            rows["kp_err_crop"].append(err)
            rows["pvnet_success"].append(float(ok))
    groups = rows["group"]
    curve = {s: bootstrap_mean(v, groups, a.n_boot) for s, v in noisy_success.items()}
    err = np.asarray(rows["kp_err_crop"])
    found = np.isfinite(err)
    pv = bootstrap_mean(rows["pvnet_success"], groups, a.n_boot)
    lines = [
        f"# PnP from one view against keypoint noise ({len(groups)} reference views, "
        f"{len(set(groups))} scenes; {', '.join(Path(d).name for d in a.data)})",
        "",
        "| keypoint noise sigma (crop px, 160x120) | its keypoint error, median (crop px) "
        "| ADD(-S) < 0.1 d, % [95 % CI] |",
        "|---|---|---|",
        *(
            f"| {s:g} | {s * np.median(noise_norm):.2f} | {curve[s].format()} |" for s in a.sigmas
        ),  # fmt: skip
        "",
        f"PVNet ({a.pvnet}): found {100 * found.mean():.1f} %; keypoint error of a view (the "
        "median over its keypoints), crop px: "
        + (
            f"median {np.median(err[found]):.2f}, quartiles {np.quantile(err[found], 0.25):.2f}"
            f" / {np.quantile(err[found], 0.75):.2f}"
            if found.any()
            else "none (nothing found)"
        )
        + f"; PnP of its keypoints: {pv.format()} %",
        f"crop px per image px: median {np.median(rows['scale']):.2f}",
    ]
    text = "\n".join(lines)
    print(text)
    out = Path(a.out)
    atomic_write_text(out / "pnp_precision.md", text + "\n")
    atomic_write_json(
        out / "pnp_precision.json",
        {
            "pvnet": a.pvnet,
            "data": a.data,
            "seed": a.seed,
            "curve": {str(s): v._asdict() for s, v in curve.items()},
            "pvnet_success": pv._asdict(),
            "pvnet_found": float(found.mean()),
            "pvnet_kp_err_crop_px": [None if not np.isfinite(e) else float(e) for e in err],
            "groups": groups,
            "elapsed_s": time.perf_counter() - start,
        },
    )


if __name__ == "__main__":
    main()
