"""Running the evaluation: every method on every pair of BOP splits, then tables and files.

:func:`evaluate_split` reads each pair as two ``View`` objects at their native
size and calls every method (``make_methods``) through the ``PoseEstimator`` protocol,
``encode_reference(ref)`` then ``estimate(ref, query, T_query_ref)``, collecting one
:class:`~estimator.evaluation.results.PairResult` per pair and method (ADD(-S), success, 3D
keypoint error, visible fraction, baseline, time). :func:`run_evaluation` does everything for
a list of checkpoints and BOP split folders and writes ``results.json``, ``tables.md``, the
PNGs and the BOP results CSVs.

Timing: each method encodes the views it uses itself, inside its timed
``encode_reference`` + ``estimate``, so times are comparable and include the encoding.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from estimator import metrics
from estimator.evaluation.config import EvalConfig
from estimator.evaluation.figures import (
    HardCase,
    binned_accuracy,
    hard_cases,
    plot_accuracy_vs,
    plot_hard_cases,
)
from estimator.evaluation.methods import make_methods
from estimator.evaluation.results import PairResult, jsonable, write_bop_results
from estimator.evaluation.splits import (
    BAD_INPUT,
    SplitPairs,
    check_split_object,
    dataset_obj_ids,
    index_split,
    models_dir_for,
    read_render_info,
)
from estimator.evaluation.tables import (
    Table,
    accuracy_table,
    coarse_fine_table,
    keypoint_table,
    methods_in,
)
from estimator.geometry import transform_points
from estimator.io import atomic_write_json, atomic_write_text, sha256_file
from estimator.loading import load_estimator
from estimator.model import TwoViewEstimator
from estimator.model.checkpoint import stored_run_settings
from estimator.types import Estimate, PoseEstimator

__all__ = ["EvalReport", "SplitRun", "evaluate_split", "run_evaluation"]


class SplitRun(NamedTuple):
    """What :func:`evaluate_split` returns.

    Attributes:
        results: one PairResult per evaluated pair and method.
        pairs: the split's pairs (``len`` of all indexed, ``num_skipped`` bad files).
        indices: the pair indices evaluated (evenly spaced, ``max_pairs``).
    """

    results: list[PairResult]
    pairs: SplitPairs
    indices: list[int]


def _score(
    est: Estimate, T_gt: np.ndarray, scorer: metrics.PoseScorer, kp_gt: np.ndarray
) -> tuple[float, float]:
    if not est.found or not np.all(np.isfinite(est.T_ref_obj)):
        return math.inf, math.inf
    err = scorer.error(est.T_ref_obj, T_gt)
    kp = np.asarray(est.keypoints_ref, np.float64)
    kerr = metrics.keypoint_error(kp, kp_gt) if np.all(np.isfinite(kp)) else math.inf
    return float(err), float(kerr)


def evaluate_split(
    estimator: TwoViewEstimator,
    split_dir: str | Path,
    config: EvalConfig | None = None,
    methods: dict[str, PoseEstimator] | None = None,
    pvnet: TwoViewEstimator | None = None,
) -> SplitRun:
    """Run every method on every pair of one BOP split folder.

    Args:
        estimator: the trained estimator for the split's object.
        split_dir: a BOP split folder (``.../test``) with scenes of that object.
        config: evaluation settings (None: the defaults).
        methods: ``{name: PoseEstimator}`` (built by ``make_methods`` when None).
        pvnet: the separately trained PVNet of the baselines (``make_methods``), or None.

    Returns:
        SplitRun(results, pairs, indices).

    Raises:
        ValueError: when the split does not hold the estimator's object, or (without
            ``config.skip_bad``) on a corrupt image, naming the file.
    """
    config = EvalConfig() if config is None else config
    split_dir = Path(split_dir)
    obj = check_split_object(estimator, split_dir)
    scorer = metrics.PoseScorer.for_object(obj)  # all mesh vertices, as the BOP toolkit
    methods = make_methods(estimator, config, pvnet) if methods is None else methods
    pairs = index_split(split_dir, int(obj.obj_id), config.skip_bad)
    n = len(pairs) if config.max_pairs <= 0 else min(len(pairs), config.max_pairs)
    indices = np.linspace(0, len(pairs) - 1, n).round().astype(int).tolist() if n else []
    kp_obj = np.asarray(estimator.keypoints_obj.double().cpu().numpy())
    results: list[PairResult] = []
    it: Any = indices
    if config.progress:
        from tqdm import tqdm

        it = tqdm(indices, desc=f"eval {split_dir.name}", dynamic_ncols=True)
    n_bad = 0
    for i in it:
        try:
            pair = pairs.pair(i)
        except BAD_INPUT as e:
            if not config.skip_bad:
                raise
            n_bad += 1
            warnings.warn(f"skipped (skip_bad, {n_bad} so far): {e}", stacklevel=2)
            continue
        T_gt = np.asarray(pair.T_ref_obj, np.float64)
        kp_gt = transform_points(T_gt, kp_obj)
        group = pairs.groups[i] if pairs.groups else str(pair.ref.scene_id)
        vf = math.nan if pair.ref.visib_fract is None else float(pair.ref.visib_fract)
        center_gt = T_gt[:3, :3] @ np.asarray(obj.center, np.float64) + T_gt[:3, 3]  # (3,)
        center = center_gt if config.true_centre else None
        for name, method in methods.items():
            t0 = time.perf_counter()
            ref = method.encode_reference(pair.ref)
            est = method.estimate(ref, pair.query, pair.T_query_ref, center=center)
            dt = time.perf_counter() - t0
            err, kerr = _score(est, T_gt, scorer, kp_gt)
            results.append(
                PairResult(
                    split_dir.parent.name,
                    split_dir.name,
                    name,
                    int(obj.obj_id),
                    str(obj.name),
                    int(pair.ref.scene_id),
                    int(pair.ref.im_id),
                    int(pair.query.im_id),
                    err,
                    bool(scorer.success(err, config.k)),
                    kerr,
                    vf,
                    pair.baseline_m,
                    float(dt),
                    bool(est.found),
                    float(est.confidence),
                    np.asarray(est.T_ref_obj, np.float64).tolist(),
                    float(center_gt[2]),
                    group,
                )
            )
    pairs = dataclasses.replace(pairs, num_skipped=pairs.num_skipped + n_bad)
    if pairs.num_skipped:
        warnings.warn(
            f"{split_dir}: skipped {n_bad} pairs, {pairs.num_skipped} bad files (skip_bad)",
            stacklevel=2,
        )
    return SplitRun(results, pairs, indices)


class EvalReport(NamedTuple):
    """What :func:`run_evaluation` produced.

    Attributes:
        results: every per-pair result.
        tables: ``{name: Table}`` (per split and over all splits).
        files: ``{name: path}`` of the files written.
    """

    results: list[PairResult]
    tables: dict[str, Table]
    files: dict[str, Path]


def run_evaluation(
    checkpoints: Sequence[str | Path],
    data_dirs: Sequence[str | Path],
    out_dir: str | Path,
    config: EvalConfig | None = None,
    log: Callable[[str], None] = print,
    pvnet_checkpoints: Sequence[str | Path] = (),
) -> EvalReport:
    """Evaluate checkpoints on BOP splits; write tables, figures, ``results.json`` and CSVs.

    Each split is evaluated with the checkpoint whose object it annotates (a split with none
    is an error, naming the objects); one checkpoint per object.

    Args:
        checkpoints: exported estimators or training checkpoints (one per object).
        data_dirs: BOP split folders (``.../test``, ``.../test_occluded``, LM-O renders, ...).
        out_dir: results folder.
        config: evaluation settings (None: the defaults).
        log: where the tables are printed.
        pvnet_checkpoints: separately trained PVNets (``objective="pvnet"``), at most one per
            object, that the baselines of that object run on (``make_methods``); an object
            without one: the baselines use its estimator's feature network.

    Returns:
        EvalReport.
    """
    config = EvalConfig() if config is None else config
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    models = models_dir_for(Path(data_dirs[0])) if data_dirs else None

    def by_object(paths: Sequence[str | Path], arg: str, is_kind, kind: str, noun: str) -> dict:
        """``{obj_id: (network, path)}``, one file per object, each of the expected kind."""
        found: dict[int, tuple[TwoViewEstimator, Path]] = {}
        for c in map(Path, paths):
            net = load_estimator(
                c,
                models_dir=models,
                precision=config.precision,
                localisation=config.localisation,
                localisation_scale=config.localisation_scale,
                depth_hypotheses=config.depth_hypotheses,  # ours only; baselines ignore it
            )
            if not is_kind(net):
                raise ValueError(f"{arg}: {c} is not {kind} ({type(net).__name__})")
            oid = int(net.object_model.obj_id)
            if oid in found:
                raise ValueError(f"{arg}: two {noun} for obj_id {oid}: {found[oid][1]}, {c}")
            found[oid] = (net, c)
        return found

    pvnets = by_object(
        pvnet_checkpoints, "pvnet_checkpoints",
        lambda n: isinstance(n, TwoViewEstimator) and n.config.objective == "pvnet",
        "a PVNet (objective 'pvnet')", "PVNets",
    )  # fmt: skip
    estimators = by_object(
        checkpoints, "checkpoints", lambda n: isinstance(n, TwoViewEstimator),
        "a two-view estimator (the evaluation's methods are built around one)", "checkpoints",
    )  # fmt: skip
    unused = sorted(set(pvnets) - set(estimators))
    if unused:
        raise ValueError(f"pvnet_checkpoints: no estimator checkpoint for obj_ids {unused}")
    all_results: list[PairResult] = []
    per_split: dict[str, list[PairResult]] = {}
    pair_counts: dict[str, dict[str, Any]] = {}
    hard: list[HardCase] = []
    hard_points = None
    for d in data_dirs:
        d = Path(d)
        ids = dataset_obj_ids(d)
        match = [oid for oid in estimators if oid in ids]
        if not match:
            names = {oid: str(e.object_model.name) for oid, (e, _) in estimators.items()}
            raise ValueError(
                f"checkpoint: no checkpoint for the objects of {d} (obj_ids {sorted(ids)}); "
                f"the checkpoints are for {names}"
            )
        # one table per folder, every object of it in it; the parent's name where two
        # folders share a name (data/a/test, data/b/test)
        key = d.name if d.name not in per_split else f"{d.parent.name}/{d.name}"
        for oid in match:
            est, _ = estimators[oid]
            pvnet = pvnets[oid][0] if oid in pvnets else None
            res, pairs, idx = evaluate_split(est, d, config, pvnet=pvnet)
            pair_counts[f"{key} obj {oid}"] = {
                "indexed": len(pairs), "evaluated": len(idx), "listed": pairs.listed,
                "left_out_by_motion_check": pairs.num_disagreeing,
            }  # fmt: skip
            per_split.setdefault(key, []).extend(res)
            all_results.extend(res)
            if not hard or "occl" in d.name:
                hard = hard_cases(res, pairs, idx, config.num_hard_cases)
                hard_points = np.asarray(est.object_model.points)
    tables: dict[str, Table] = {}
    given = ", the true centre given" if config.true_centre else ""
    for split, rs in per_split.items():
        tables[f"table1_{split}"] = accuracy_table(rs, f"Table I ({split}{given})")
        tables[f"table2_{split}"] = keypoint_table(rs, f"Table II ({split}{given})")
        tables[f"table3_{split}"] = coarse_fine_table(rs, f"Table III ({split}{given})")
    if len(per_split) > 1:
        tables["table1_all"] = accuracy_table(all_results, f"Table I (all splits{given})")
    files: dict[str, Path] = {}
    md = "\n\n".join(t.to_markdown() for t in tables.values()) + "\n"
    atomic_write_text(out / "tables.md", md)
    files["tables"] = out / "tables.md"
    log(md)
    occl = binned_accuracy(
        all_results, lambda r: 100.0 * (1.0 - r.visib_fract), config.occlusion_edges
    )
    files["fig4"] = plot_accuracy_vs(
        occl,
        config.occlusion_edges,
        out / "fig4_accuracy_vs_occlusion.png",
        "invisible surface (%)",
        "Accuracy vs occlusion (all splits)",
    )
    base = binned_accuracy(all_results, lambda r: r.baseline_m, config.baseline_edges)
    files["baseline"] = plot_accuracy_vs(
        base,
        config.baseline_edges,
        out / "accuracy_vs_baseline.png",
        "camera baseline (m)",
        "Accuracy vs baseline (all splits)",
    )
    if hard:
        files["fig5"] = plot_hard_cases(hard, hard_points, out / "fig5_hard_cases.png")
    files.update(write_bop_results(all_results, out / "bop"))
    timing = {
        m: float(np.median([r.time_s for r in all_results if r.method == m]))
        for m in methods_in(all_results)
    }
    summary = {
        "tables": {k: t.to_dict() for k, t in tables.items()},
        "fig4_accuracy_vs_occlusion": {"edges": list(config.occlusion_edges), "accuracy": occl},
        "accuracy_vs_baseline": {"edges": list(config.baseline_edges), "accuracy": base},
        "median_time_s": timing,
        "eval_config": dataclasses.asdict(config),
        "checkpoints": [
            {
                "path": str(p),
                "sha256": sha256_file(p),
                "obj_id": oid,
                "object": str(e.object_model.name),
                "estimator_config": e.config.to_dict(),
                "precision": e.precision,
                "run_settings": stored_run_settings(e),
            }
            for oid, (e, p) in estimators.items()
        ],
        "pvnet_checkpoints": [
            {
                "path": str(p),
                "sha256": sha256_file(p),
                "obj_id": oid,
                "estimator_config": e.config.to_dict(),
            }
            for oid, (e, p) in pvnets.items()
        ],  # fmt: skip
        "data": [str(Path(d).resolve()) for d in data_dirs],
        "pairs": pair_counts,
        "seeds": {
            "vote_seed": config.seed,
            "scene_ids": {s: sorted({r.scene_id for r in rs}) for s, rs in per_split.items()},
            "render": {str(Path(d)): read_render_info(d) for d in data_dirs},
            "render_seed_rule": "scripts/render_dataset.py: scene seed = base seed + scene_id; "
            "base 0 for train* splits, 1_000_000 for the others unless --seed was given",
        },
        "per_pair": [r._asdict() for r in all_results],
    }
    atomic_write_json(out / "results.json", jsonable(summary), indent=1)
    files["results"] = out / "results.json"
    log(f"median time per pair (s): {json.dumps({k: round(v, 4) for k, v in timing.items()})}")
    log(f"wrote {', '.join(str(p) for p in files.values())}")
    return EvalReport(all_results, tables, files)
