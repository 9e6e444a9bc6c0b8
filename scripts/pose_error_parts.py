"""Where each method's pose error lies: depth, image plane, rotation (per object and split).

    python scripts/pose_error_parts.py results/ape-ours/results.json \
        results/ape-pvnet-test/results.json results/ape-pvnet-occl/results.json

Reads the per-pair poses of ``scripts/evaluate_estimator.py`` runs and the ground truth from
the BOP split folders they were evaluated on (``results.json``'s ``data``), and prints, for
every method and split over the pairs it found: the median depth error ``|dz|`` (along the
reference camera's optical axis), the median error across it, the median rotation error, and
the share of pairs whose depth error alone exceeds the ADD threshold 0.1 d (95 % bootstrap
interval over scenes). A monocular method's failures are mostly the first; this says whether
a baseline fails for the reason its design predicts or for another.

A second table bins every pair (found or not) by ADD(-S) in units of the threshold: the
successes, the near misses (1-1.5x and 1.5-2x the threshold) and the rest. A finer fine grid
only helps where the fine level's quantisation is what fails a pair, so the near misses bound
what it can win (issue 15: the fine cell against the paper's 0.5 cm); the fine cell of each
checkpoint is printed in units of the threshold.

``--by-depth 0.3 0.7 1.0 1.3`` splits every row by the object's true depth in the reference
view (metres), as ``accuracy_intervals.py --by-depth`` does; pairs outside the bins are left out.
"""

from __future__ import annotations

import argparse
import functools
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from envs.objects import resolve_object
from estimator.bop.read import read_scene_meta
from estimator.evaluation.intervals import bootstrap_mean
from estimator.evaluation.results import depth_bin
from estimator.metrics import depth_lateral_error, rotation_error_deg
from estimator.model.config import EstimatorConfig


def _split_dirs(results: dict) -> dict[str, Path]:
    """The split name -> its BOP folder, from a results file's ``data``."""
    return {Path(d).name: Path(d) for d in results["data"]}


@functools.cache
def _diameter(split_dir: Path, obj_id: int, render_spec: str | None) -> float:
    """The object's diameter, metres (read once per split and object).

    From the dataset's ``models/models_info.json`` (BOP, millimetres), else from the object
    the split was rendered with.
    """
    info = split_dir.parent / "models" / "models_info.json"
    if info.exists():
        entry = json.loads(info.read_text()).get(str(obj_id))
        if entry and "diameter" in entry:
            return float(entry["diameter"]) / 1000.0
    if render_spec is None:
        raise SystemExit(f"{split_dir}: no models_info.json entry nor render record of {obj_id}")
    return float(resolve_object(render_spec).diameter)


def _objects(results: dict) -> dict[int, str]:
    """obj_id -> the object spec its splits were rendered with (``lmo:1``, ``mug``)."""
    out = {}
    for info in results.get("seeds", {}).get("render", {}).values():
        if info and "obj_id" in info and "object" in info:  # real frames have no render record
            out[int(info["obj_id"])] = str(info["object"])
    return out


def _label(r: dict, depth_edges: list[float] | None) -> str | None:
    """The row's split label: the split, or the split and its depth bin (None: no bin)."""
    if depth_edges is None:
        return r["split"]
    return depth_bin(r["split"], float(r.get("depth_m", float("nan"))), depth_edges)


def error_parts(
    paths: list[str], n_boot: int = 2000, depth_edges: list[float] | None = None
) -> list[dict]:
    """One row per (object, split, method) of the results files' found pairs.

    ``depth_edges`` (metres) splits each split by the object's true depth (``depth_bin``).
    """
    gt_cache: dict[tuple, dict[int, np.ndarray]] = {}
    acc: dict[tuple, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for path in paths:
        res = json.loads(Path(path).read_text())
        dirs, objects = _split_dirs(res), _objects(res)
        for r in res["per_pair"]:
            if not r.get("found") or r.get("T_ref_obj") is None:
                continue
            label = _label(r, depth_edges)
            if label is None:
                continue
            obj_id, split = int(r["obj_id"]), r["split"]
            if split not in dirs:
                raise SystemExit(f"{path}: split {split!r} is not among its data {list(dirs)}")
            diameter = _diameter(dirs[split], obj_id, objects.get(obj_id))
            key = (str(dirs[split]), int(r["scene_id"]), obj_id)
            if key not in gt_cache:
                scene = dirs[split] / f"{int(r['scene_id']):06d}"
                gt_cache[key] = {m.im_id: m.T_cam_obj for m in read_scene_meta(scene, obj_id)}
            T_gt = gt_cache[key][int(r["im_id"])]
            T_est = np.asarray(r["T_ref_obj"], np.float64)
            dz, dxy = depth_lateral_error(T_est, T_gt)
            a = acc[(r.get("obj_name", str(obj_id)), label, r["method"])]
            a["dz"].append(dz)
            a["dxy"].append(dxy)
            a["rot"].append(rotation_error_deg(T_est, T_gt))
            a["depth_fails"].append(float(dz > 0.1 * diameter))
            a["scene"].append(str(r.get("group") or r["scene_id"]))  # PairResult.group
    rows = []
    for (obj, split, method), a in sorted(acc.items()):
        rows.append({
            "object": obj, "split": split, "method": method, "found": len(a["dz"]),
            "median_dz_cm": 100 * float(np.median(a["dz"])),
            "median_dxy_cm": 100 * float(np.median(a["dxy"])),
            "median_rot_deg": float(np.median(a["rot"])),
            "depth_alone_fails": bootstrap_mean(a["depth_fails"], a["scene"], n_boot),
        })  # fmt: skip
    return rows


NEAR_MISS_EDGES = (1.0, 1.5, 2.0)
"""ADD(-S) bin edges, in units of the threshold 0.1 d."""


def near_misses(
    paths: list[str], n_boot: int = 2000, depth_edges: list[float] | None = None
) -> list[dict]:
    """One row per (object, split, method): every pair binned by ADD(-S) / (0.1 d).

    A pair that was not found counts in the last bin; ``depth_edges`` as in
    :func:`error_parts`. Returns the share of each bin (the near-miss bins with 95 % bootstrap
    intervals over scenes) and the checkpoint's fine cell over the threshold.
    """
    acc: dict[tuple, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    cells: dict[str, float] = {}
    for path in paths:
        res = json.loads(Path(path).read_text())
        dirs, objects = _split_dirs(res), _objects(res)
        for ck in res.get("checkpoints", []):
            cfg = ck.get("estimator_config", {})
            if cfg.get("use_fine") and ck.get("object") and dirs:
                obj_id = int(ck["obj_id"])  # the diameter as the pairs below read it
                d = _diameter(next(iter(dirs.values())), obj_id, objects.get(obj_id))
                _, cell = EstimatorConfig.from_dict(cfg).fine_grid(d)
                cells[str(ck["object"])] = cell / (0.1 * d)
        for r in res["per_pair"]:
            label = _label(r, depth_edges)
            if label is None:
                continue
            split = r["split"]
            d = _diameter(dirs[split], int(r["obj_id"]), objects.get(int(r["obj_id"])))
            ratio = float(r["add"]) / (0.1 * d) if r.get("found") else float("inf")
            a = acc[(r.get("obj_name", str(r["obj_id"])), label, r["method"])]
            a["ratio"].append(ratio)
            a["scene"].append(str(r.get("group") or r["scene_id"]))  # PairResult.group
    rows = []
    lo, mid, hi = NEAR_MISS_EDGES
    for (obj, split, method), a in sorted(acc.items()):
        x = np.asarray(a["ratio"])
        rows.append({
            "object": obj, "split": split, "method": method, "pairs": x.size,
            "success": float(np.mean(x < lo)),
            "near_1_15": bootstrap_mean((x >= lo) & (x < mid), a["scene"], n_boot),
            "near_15_2": bootstrap_mean((x >= mid) & (x < hi), a["scene"], n_boot),
            "worse": float(np.mean(x >= hi)),
            "fine_cell_over_threshold": cells.get(obj, float("nan")),
        })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("results", nargs="+", help="results.json of scripts/evaluate_estimator.py")
    p.add_argument("--n-boot", type=int, default=2000)
    p.add_argument("--by-depth", type=float, nargs="+", default=None, help="depth bin edges, m")
    args = p.parse_args(argv)
    for path in args.results:
        if not Path(path).is_file():
            p.error(f"results: no file {path}")
    edges = args.by_depth
    try:
        parts = error_parts(args.results, args.n_boot, edges)
        misses = near_misses(args.results, args.n_boot, edges)
    except ValueError as e:
        p.error(f"--by-depth: {e}")
    print("| object | split | method | found | median depth error | median image-plane error "
          "| median rotation error | depth error alone > 0.1 d (%) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for r in parts:
        print(f"| {r['object']} | {r['split']} | {r['method']} | {r['found']} | "
              f"{r['median_dz_cm']:.2f} cm | {r['median_dxy_cm']:.2f} cm | "
              f"{r['median_rot_deg']:.1f} deg | {r['depth_alone_fails'].format()} |")  # fmt: skip
    print()
    print("| object | split | method | pairs | success (%) | 1-1.5x threshold (%) "
          "| 1.5-2x (%) | > 2x or not found (%) | fine cell / threshold |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for r in misses:
        print(f"| {r['object']} | {r['split']} | {r['method']} | {r['pairs']} | "
              f"{100 * r['success']:.1f} | {r['near_1_15'].format()} | {r['near_15_2'].format()} | "
              f"{100 * r['worse']:.1f} | {r['fine_cell_over_threshold']:.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
