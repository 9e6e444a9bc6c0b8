"""Evaluation of the estimator and the paper's baselines: tables, figures, BOP results.

Every method answers ``predict(ref_rgb, query_rgb, K, T_query_ref, ...) -> Estimate`` on the
same pairs with the same feature network (:func:`make_methods`):

=========================  =================================================================
``monocular``              PVNet voting + EPnP/iterative PnP on the reference view
``late_fusion_svd``        voted 2D keypoints of both views, triangulated, plain SVD
``late_fusion_soft_ransac`` the same, soft RANSAC (our solver)
``ours_coarse``            ours, coarse level only (ablation)
``ours``                   ours, coarse + fine (the paper's method)
``ours_svd``               ours with plain SVD instead of soft RANSAC at both levels (ablation)
=========================  =================================================================

:func:`evaluate_split` collects one :class:`PairResult` per pair and method (ADD(-S), success,
3D keypoint error, visible fraction, baseline, time); the table functions and plots turn them
into the paper's Table I-III and Fig. 4/5 (plus accuracy vs camera baseline);
:func:`run_evaluation` does everything for a list of checkpoints and BOP split folders and
writes ``results.json``, the tables (Markdown), the PNGs and BOP results CSVs.

Timing: both views are encoded once per pair and the encoding time is added to every method
that uses it (the reference view's share for ``monocular``), so times are comparable.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from estimator import bop, metrics
from estimator.baselines import LateFusionBaseline, MonocularBaseline
from estimator.checkpoint import load_checkpoint
from estimator.data import PairDataset
from estimator.features import ViewFeatures
from estimator.geometry import project, transform_points
from estimator.model import EstimatorConfig, TwoViewEstimator
from estimator.objects import ObjectModel
from estimator.types import Estimate

__all__ = [
    "METHODS",
    "EvalConfig",
    "PairResult",
    "Table",
    "accuracy_table",
    "coarse_fine_table",
    "dataset_obj_ids",
    "evaluate_split",
    "keypoint_table",
    "load_estimator",
    "make_methods",
    "plot_accuracy_vs",
    "plot_hard_cases",
    "run_evaluation",
    "sha256_file",
]

METHODS = (
    "monocular",
    "late_fusion_svd",
    "late_fusion_soft_ransac",
    "ours_coarse",
    "ours",
    "ours_svd",
)
"""Method names, in the order of the tables."""

_FEATURE_USE = {  # which encoded views a method uses (for its share of the encode time)
    "monocular": ("ref",),
    "late_fusion_svd": ("ref", "query"),
    "late_fusion_soft_ransac": ("ref", "query"),
    "ours_coarse": ("ref",),
    "ours": ("ref",),
    "ours_svd": ("ref",),
}


@dataclass(frozen=True)
class EvalConfig:
    """Settings of an evaluation run."""

    methods: tuple[str, ...] = METHODS
    """Methods to run (names from :data:`METHODS`)."""
    k: float = 0.1
    """Success threshold: ADD(-S) < k * diameter."""
    max_pairs: int = 0
    """At most this many pairs per split (evenly spaced); 0: all."""
    num_hypotheses: int = 128
    """Voting hypotheses per keypoint of the baselines."""
    seed: int = 0
    """Seed of the baselines' RANSAC voting."""
    occlusion_edges: tuple[float, ...] = (0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100)
    """Bin edges of the invisible-surface percentage (Fig. 4)."""
    baseline_edges: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5)
    """Bin edges of the camera baseline, metres."""
    num_hard_cases: int = 4
    """Pairs shown in Fig. 5 (the least visible ones)."""
    skip_bad: bool = False
    """Skip corrupt or missing images with a counted warning instead of failing."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", tuple(self.methods))
        bad = sorted(set(self.methods) - set(METHODS))
        if bad or not self.methods:
            raise ValueError(
                f"methods: expected a non-empty subset of {METHODS}, got {bad or '()'}"
            )


class PairResult(NamedTuple):
    """One method on one pair.

    Attributes:
        dataset: the dataset root's folder name (``mug``, ``lmo-ape``, ...).
        split: split folder name (``test``, ``test_occluded``, ...).
        method: method name.
        obj_id: BOP object id.
        obj_name: object name.
        scene_id: BOP scene id.
        im_id: reference image id.
        im_id_query: query image id.
        add: ADD(-S) error, metres (ADD-S for symmetric objects, BOP ``add``/``adi`` on all
            mesh vertices); inf when not found.
        success: ``add < k * diameter``.
        keypoint_error: mean 3D keypoint L2 error in the reference camera, metres (inf if not
            found).
        visib_fract: visible fraction of the target in the reference view (NaN if unknown).
        baseline_m: camera baseline of the pair, metres.
        time_s: wall time of the method including its share of the feature encoding, seconds.
        found: whether the method returned a pose.
        confidence: the method's confidence in [0, 1].
        T_ref_obj: (4, 4) estimated pose as nested lists (identity-like placeholder if not found).
    """

    dataset: str
    split: str
    method: str
    obj_id: int
    obj_name: str
    scene_id: int
    im_id: int
    im_id_query: int
    add: float
    success: bool
    keypoint_error: float
    visib_fract: float
    baseline_m: float
    time_s: float
    found: bool
    confidence: float
    T_ref_obj: list


class Table(NamedTuple):
    """A printable table.

    Attributes:
        title: caption.
        columns: column names.
        rows: rows of cells (str or float; floats are formatted by ``fmt``).
        fmt: format of float cells.
    """

    title: str
    columns: list[str]
    rows: list[list[Any]]
    fmt: str = "{:.1f}"

    def to_markdown(self) -> str:
        """The table as GitHub Markdown, with its title above."""

        def cell(x: Any) -> str:
            return self.fmt.format(x) if isinstance(x, float) else str(x)

        lines = [
            f"**{self.title}**",
            "",
            "| " + " | ".join(self.columns) + " |",
            "|" + "---|" * len(self.columns),
        ]
        lines += ["| " + " | ".join(cell(x) for x in r) + " |" for r in self.rows]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for JSON."""
        return {"title": self.title, "columns": self.columns, "rows": self.rows}


# ----------------------------------------------------------------------------- methods


class _Ours:
    """Our estimator or one of its ablations, with the baselines' ``predict`` signature."""

    def __init__(self, estimator: TwoViewEstimator, name: str):
        self.estimator = estimator
        self.name = name

    def predict(self, ref_rgb, query_rgb, K, T_query_ref, ref_features=None, query_features=None):
        """``TwoViewEstimator.predict`` (``query_features`` is recomputed there)."""
        return self.estimator.predict(ref_rgb, query_rgb, K, T_query_ref, ref_features=ref_features)


def _variant(estimator: TwoViewEstimator, **changes: Any) -> TwoViewEstimator:
    config = dataclasses.replace(estimator.config, **changes)
    model = TwoViewEstimator(config, estimator.object_model)
    missing, _ = model.load_state_dict(estimator.state_dict(), strict=False)
    if missing:
        raise RuntimeError(f"ablation {changes}: weights missing for {missing[:3]}")
    return model.to(estimator.keypoints_obj.device).eval()


def make_methods(estimator: TwoViewEstimator, config: EvalConfig = EvalConfig()) -> dict[str, Any]:
    """Every method of ``config.methods`` around one trained estimator (shared features).

    Args:
        estimator: the trained estimator.
        config: evaluation settings (methods, voting hypotheses, seed).

    Returns:
        ``{name: method}``; each has ``predict(ref_rgb, query_rgb, K, T_query_ref,
        ref_features=None, query_features=None) -> Estimate``.
    """
    out: dict[str, Any] = {}
    nh, seed = config.num_hypotheses, config.seed
    for name in config.methods:
        if name == "monocular":
            out[name] = MonocularBaseline(estimator, nh, seed)
        elif name == "late_fusion_svd":
            out[name] = LateFusionBaseline(estimator, "svd", nh, seed)
        elif name == "late_fusion_soft_ransac":
            out[name] = LateFusionBaseline(estimator, "soft_ransac", nh, seed)
        elif name == "ours":
            out[name] = _Ours(_variant(estimator, use_fine=True), name)
        elif name == "ours_coarse":
            out[name] = _Ours(_variant(estimator, use_fine=False), name)
        elif name == "ours_svd":
            out[name] = _Ours(_variant(estimator, solver="svd", use_fine=True), name)
    return out


# ----------------------------------------------------------------------------- loading


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_estimator(path: str | Path, models_dir: str | Path | None = None) -> TwoViewEstimator:
    """Load an exported estimator (``TwoViewEstimator.save``) or a training checkpoint.

    Args:
        path: ``estimator.pt`` (exported) or ``last.pt``/``best.pt`` (training).
        models_dir: BOP models folder; needed for a training checkpoint (the object is rebuilt
            from it), ignored otherwise.

    Returns:
        The estimator in eval mode on the CPU.
    """
    path = Path(path)
    ckpt = load_checkpoint(path)
    if ckpt.get("format") == "stereopose.train/1":
        if models_dir is None:
            raise ValueError(f"models_dir: needed to load the training checkpoint {path}")
        obj_id = int(ckpt["object"]["obj_id"])
        obj = ObjectModel.from_bop(models_dir, obj_id)
        if abs(float(obj.diameter) - float(ckpt["object"]["diameter"])) > 1e-4:
            raise ValueError(
                f"{path}: checkpoint is for obj_id {obj_id} with diameter "
                f"{ckpt['object']['diameter']:.4f} m, {models_dir} has {obj.diameter:.4f} m"
            )
        model = TwoViewEstimator(EstimatorConfig.from_dict(ckpt["estimator_config"]), obj)
        model.load_state_dict(ckpt["model"])
        return model.eval()
    return TwoViewEstimator.load(path)


def bop_method_name(method: str) -> str:
    """A method's name in BOP results files: ``late_fusion_svd`` -> ``latefusionsvd``.

    The BOP toolkit splits result file names at ``_``, so the name holds none.
    """
    return method.replace("_", "")


def read_render_info(split_dir: str | Path) -> dict[str, Any] | None:
    """How a rendered split was made (``render_info.json``: base seed, scene seeds, settings).

    Returns:
        The recorded dict, or None for a split without the file (real data, or rendered
        before the file was written).
    """
    p = Path(split_dir) / bop.RENDER_INFO
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise bop.BopFormatError(f"{p}: corrupt JSON ({e})") from e


def dataset_obj_ids(split_dir: str | Path) -> set[int]:
    """Object ids annotated in a BOP split (or scene) folder's ``scene_gt.json`` files."""
    ids: set[int] = set()
    for scene in bop.list_scene_dirs(split_dir):
        p = scene / "scene_gt.json"
        if not p.is_file():
            continue
        try:
            gt = json.loads(p.read_text())
        except json.JSONDecodeError as e:
            raise bop.BopFormatError(f"{p}: corrupt JSON ({e})") from e
        for entries in gt.values():
            ids.update(int(e["obj_id"]) for e in entries)
    return ids


def _models_dir_for(split_dir: Path) -> Path | None:
    for cand in (split_dir.parent / "models", split_dir / "models"):
        if (cand / "models_info.json").is_file():
            return cand
    return None


def _check_object(estimator: TwoViewEstimator, split_dir: Path) -> Any:
    """The object used for the metrics; ``ValueError`` if the split is of another object."""
    obj_id = int(estimator.object_model.obj_id)
    ids = dataset_obj_ids(split_dir)
    if obj_id not in ids:
        raise ValueError(
            f"checkpoint: the estimator is for obj_id {obj_id} "
            f"({estimator.object_model.name!r}), but {split_dir} annotates obj_ids {sorted(ids)}"
        )
    models = _models_dir_for(split_dir)
    if models is None:
        return estimator.object_model
    obj = ObjectModel.from_bop(models, obj_id)
    if abs(float(obj.diameter) - estimator.diameter) > 1e-3:
        raise ValueError(
            f"checkpoint: obj_id {obj_id} has diameter {estimator.diameter:.4f} m in the "
            f"checkpoint but {obj.diameter:.4f} m in {models} (a different object?)"
        )
    return obj


# ----------------------------------------------------------------------------- evaluation


def _to_uint8(img: torch.Tensor) -> np.ndarray:
    """(3, H, W) float in [0, 1] -> (H, W, 3) uint8."""
    return (img.clamp(0, 1) * 255.0).round().to(torch.uint8).permute(1, 2, 0).numpy().copy()


def _encode(estimator: TwoViewEstimator, rgb: np.ndarray) -> tuple[ViewFeatures, float]:
    t0 = time.perf_counter()
    feats = estimator.encode_view(rgb)
    return feats, time.perf_counter() - t0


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
    config: EvalConfig = EvalConfig(),
    methods: dict[str, Any] | None = None,
) -> tuple[list[PairResult], PairDataset, list[int]]:
    """Run every method on every pair of one BOP split folder.

    Args:
        estimator: the trained estimator for the split's object.
        split_dir: a BOP split folder (``.../test``) with scenes of that object.
        config: evaluation settings.
        methods: from :func:`make_methods` (built here when None).

    Returns:
        (results, the pair dataset, the dataset indices evaluated).

    Raises:
        ValueError: when the split does not hold the estimator's object.
    """
    split_dir = Path(split_dir)
    obj = _check_object(estimator, split_dir)
    scorer = metrics.PoseScorer.for_object(obj)  # all mesh vertices, as the BOP toolkit
    methods = make_methods(estimator, config) if methods is None else methods
    size = (estimator.config.image_width, estimator.config.image_height)
    with warnings.catch_warnings():
        if config.skip_bad:
            warnings.simplefilter("always")
        ds = PairDataset([split_dir], int(obj.obj_id), size, False, skip_bad=config.skip_bad)
    n = len(ds) if config.max_pairs <= 0 else min(len(ds), config.max_pairs)
    indices = np.linspace(0, len(ds) - 1, n).round().astype(int).tolist() if n else []
    kp_obj = np.asarray(estimator.keypoints_obj.double().cpu().numpy())
    results: list[PairResult] = []
    it: Any = indices
    if config.progress:
        from tqdm import tqdm

        it = tqdm(indices, desc=f"eval {split_dir.name}", dynamic_ncols=True)
    n_substituted = 0
    for i in it:
        s = ds[i]
        want = ds.pairs[i]
        if (int(s.scene_id), int(s.im_id), int(s.im_id_query)) != (
            want.ref.scene_id,
            want.ref.im_id,
            want.query.im_id,
        ):  # skip_bad returned the next loadable pair instead of a bad one: skip this index
            n_substituted += 1
            continue
        ref, query = _to_uint8(s.ref_rgb), _to_uint8(s.query_rgb)
        K = s.K.double().numpy()
        T_qr = s.T_query_ref.double().numpy()
        T_gt = s.T_ref_obj.double().numpy()
        kp_gt = transform_points(T_gt, kp_obj)
        f_ref, t_ref = _encode(estimator, ref)
        f_query, t_query = _encode(estimator, query)
        share = {"ref": t_ref, "query": t_query}
        for name, method in methods.items():
            t0 = time.perf_counter()
            est = method.predict(ref, query, K, T_qr, ref_features=f_ref, query_features=f_query)
            dt = time.perf_counter() - t0 + sum(share[v] for v in _FEATURE_USE[name])
            err, kerr = _score(est, T_gt, scorer, kp_gt)
            vf = float(s.visib_fract_ref)
            results.append(
                PairResult(
                    split_dir.parent.name,
                    split_dir.name,
                    name,
                    int(obj.obj_id),
                    str(obj.name),
                    int(s.scene_id),
                    int(s.im_id),
                    int(s.im_id_query),
                    err,
                    bool(scorer.success(err, config.k)),
                    kerr,
                    vf,
                    float(s.baseline_m),
                    float(dt),
                    bool(est.found),
                    float(est.confidence),
                    np.asarray(est.T_ref_obj, np.float64).tolist(),
                )
            )
    if ds.num_skipped:
        warnings.warn(
            f"{split_dir}: skipped {n_substituted} pairs, {ds.num_skipped} bad files (skip_bad)",
            stacklevel=2,
        )
    return results, ds, indices


# ----------------------------------------------------------------------------- tables


def _group(results: Sequence[PairResult], key: Callable[[PairResult], Any]) -> dict[Any, list]:
    out: dict[Any, list] = {}
    for r in results:
        out.setdefault(key(r), []).append(r)
    return out


def _methods_in(results: Sequence[PairResult]) -> list[str]:
    present = {r.method for r in results}
    return [m for m in METHODS if m in present]


def accuracy_table(results: Sequence[PairResult], title: str = "Table I") -> Table:
    """Table I: ADD(-S) < 0.1d accuracy (%) per object (rows) and method (columns) + average.

    Args:
        results: per-pair results (any number of objects).
        title: caption.

    Returns:
        Table with columns ``object`` + the methods; the last row is the mean over objects.
    """
    methods = _methods_in(results)
    rows = []
    per_obj = _group(results, lambda r: (r.obj_id, r.obj_name))
    for (obj_id, name), rs in sorted(per_obj.items()):
        by_m = _group(rs, lambda r: r.method)
        rows.append(
            [f"{name} ({obj_id})"]
            + [
                100.0 * float(np.mean([r.success for r in by_m.get(m, [])]))
                if by_m.get(m)
                else float("nan")
                for m in methods
            ]
        )
    if rows:
        avg = np.nanmean(np.array([r[1:] for r in rows], float), axis=0)
        rows.append(["average"] + [float(x) for x in avg])
    return Table(f"{title}: ADD(-S) < 0.1d (%)", ["object"] + methods, rows)


def keypoint_table(results: Sequence[PairResult], title: str = "Table II") -> Table:
    """Table II: mean 3D keypoint L2 error (cm, found estimates) per object, late fusion vs ours.

    Late fusion's keypoints are the triangulated ones (the same for both of its solvers).
    """
    cols = [m for m in ("late_fusion_svd", "ours") if m in {r.method for r in results}]
    rows = []
    for (obj_id, name), rs in sorted(_group(results, lambda r: (r.obj_id, r.obj_name)).items()):
        by_m = _group(rs, lambda r: r.method)
        row: list[Any] = [f"{name} ({obj_id})"]
        for m in cols:
            e = [r.keypoint_error for r in by_m.get(m, []) if math.isfinite(r.keypoint_error)]
            row.append(100.0 * float(np.mean(e)) if e else float("nan"))
            row.append(len(e))
        rows.append(row)
    columns = ["object"]
    for m in cols:
        columns += [f"{'late_fusion' if m != 'ours' else m} error (cm)", f"{m} found"]
    return Table(f"{title}: mean 3D keypoint error", columns, rows, "{:.2f}")


def coarse_fine_table(results: Sequence[PairResult], title: str = "Table III") -> Table:
    """Table III: coarse vs coarse+fine: mean and median ADD(-S) (cm) and recall (%)."""
    rows = []
    for m in ("ours_coarse", "ours", "ours_svd"):
        rs = [r for r in results if r.method == m]
        if not rs:
            continue
        e = np.array([r.add for r in rs])
        fin = e[np.isfinite(e)]
        rows.append(
            [
                m,
                100.0 * float(fin.mean()) if fin.size else float("nan"),
                100.0 * float(np.median(e)) if np.isfinite(np.median(e)) else float("inf"),
                100.0 * float(np.mean([r.success for r in rs])),
                len(rs),
            ]
        )
    return Table(
        f"{title}: coarse vs coarse + fine",
        ["method", "mean ADD(-S) (cm, found)", "median ADD(-S) (cm)", "recall (%)", "pairs"],
        rows,
        "{:.2f}",
    )


# ----------------------------------------------------------------------------- figures


def binned_accuracy(
    results: Sequence[PairResult], values: Callable[[PairResult], float], edges: Sequence[float]
) -> dict[str, list[float | None]]:
    """Accuracy (%) per bin of ``values`` for each method (None for empty bins)."""
    edges = np.asarray(edges, float)
    out: dict[str, list[float | None]] = {}
    for m in _methods_in(results):
        rs = [r for r in results if r.method == m]
        v = np.array([values(r) for r in rs], float)
        s = np.array([r.success for r in rs], bool)
        idx = np.searchsorted(edges, v, side="right") - 1
        idx = np.where(v == edges[-1], len(edges) - 2, idx)
        accs: list[float | None] = []
        for b in range(len(edges) - 1):
            sel = (idx == b) & np.isfinite(v)
            accs.append(100.0 * float(s[sel].mean()) if sel.any() else None)
        out[m] = accs
    return out


def plot_accuracy_vs(
    curves: dict[str, list[float | None]],
    edges: Sequence[float],
    path: str | Path,
    xlabel: str,
    title: str,
) -> Path:
    """Plot binned accuracy curves (one per method) to a PNG (matplotlib Agg, atomic write)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.asarray(edges, float)
    centres = 0.5 * (edges[1:] + edges[:-1])
    fig, ax = plt.subplots(figsize=(6, 4))
    for m, accs in curves.items():
        y = np.array([np.nan if a is None else a for a in accs], float)
        ax.plot(centres, y, marker="o", label=m)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("ADD(-S) < 0.1d (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save_fig(fig, Path(path))


def _save_fig(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


class HardCase(NamedTuple):
    """A pair shown in Fig. 5: images, intrinsics, ground truth and every method's pose.

    Attributes:
        ref_rgb: (H, W, 3) uint8 reference image.
        query_rgb: (H, W, 3) uint8 query image.
        K: (3, 3) intrinsics.
        T_gt: (4, 4) ground-truth ``T_ref_obj``.
        poses: ``{method: (4, 4) T_ref_obj or None when not found}``.
        label: caption.
    """

    ref_rgb: np.ndarray
    query_rgb: np.ndarray
    K: np.ndarray
    T_gt: np.ndarray
    poses: dict[str, np.ndarray | None]
    label: str


def plot_hard_cases(cases: Sequence[HardCase], points_obj: np.ndarray, path: str | Path) -> Path:
    """Fig. 5: model points projected with each method's pose on the reference view.

    Args:
        cases: the pairs to show (one row each).
        points_obj: (M, 3) model points, object frame, metres (subsampled for drawing).
        path: output PNG.

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = np.asarray(points_obj, float)
    pts = pts[np.linspace(0, len(pts) - 1, min(len(pts), 300)).astype(int)]
    methods = list(cases[0].poses) if cases else []
    ncol = 2 + len(methods)
    fig, axes = plt.subplots(
        max(1, len(cases)), ncol, figsize=(2.2 * ncol, 1.8 * max(1, len(cases))), squeeze=False
    )
    for r, c in enumerate(cases):
        panels = [("query view", None, c.query_rgb), ("ground truth", c.T_gt, c.ref_rgb)]
        panels += [(m, c.poses[m], c.ref_rgb) for m in methods]
        for j, (name, T, img) in enumerate(panels):
            ax = axes[r, j]
            ax.imshow(img)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(name, fontsize=7)
            if j == 0:
                ax.set_ylabel(c.label, fontsize=6)
            if T is not None:
                uv, z = project(transform_points(np.asarray(T, float), pts), c.K)
                uv = uv[z > 0]
                ax.scatter(uv[:, 0], uv[:, 1], s=0.5, c="lime" if j == 1 else "magenta")
                ax.set_xlim(0, img.shape[1] - 1)
                ax.set_ylim(img.shape[0] - 1, 0)
            elif j > 1:
                ax.text(2, 10, "not found", color="red", fontsize=6)
    fig.tight_layout()
    return _save_fig(fig, Path(path))


def _hard_cases(results, ds, indices, n) -> list[HardCase]:
    """The ``n`` evaluated pairs with the lowest visible fraction, with every method's pose."""
    by_pair = _group(results, lambda r: (r.scene_id, r.im_id, r.im_id_query))
    order = sorted(by_pair, key=lambda k: (np.nan_to_num(by_pair[k][0].visib_fract, nan=1.0), k))
    pos = {
        (int(ds.pairs[i].ref.scene_id), int(ds.pairs[i].ref.im_id), int(ds.pairs[i].query.im_id)): i
        for i in indices
    }
    cases = []
    for key in order[:n]:
        s = ds[pos[key]]
        rs = by_pair[key]
        cases.append(
            HardCase(
                _to_uint8(s.ref_rgb),
                _to_uint8(s.query_rgb),
                s.K.double().numpy(),
                s.T_ref_obj.double().numpy(),
                {r.method: np.asarray(r.T_ref_obj) if r.found else None for r in rs},
                f"s{key[0]} i{key[1]} vis {rs[0].visib_fract:.2f}",
            )
        )
    return cases


# ----------------------------------------------------------------------------- the run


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


def _atomic_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return _jsonable(x.item())
    return x


def run_evaluation(
    checkpoints: Sequence[str | Path],
    data_dirs: Sequence[str | Path],
    out_dir: str | Path,
    config: EvalConfig = EvalConfig(),
    log: Callable[[str], None] = print,
) -> EvalReport:
    """Evaluate checkpoints on BOP splits; write tables, figures, ``results.json`` and CSVs.

    Each split is evaluated with the checkpoint whose object it annotates (a split with none
    is an error, naming the objects); one checkpoint per object.

    Args:
        checkpoints: exported estimators or training checkpoints (one per object).
        data_dirs: BOP split folders (``.../test``, ``.../test_occluded``, LM-O renders, ...).
        out_dir: results folder.
        config: evaluation settings.
        log: where the tables are printed.

    Returns:
        EvalReport.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    estimators: dict[int, tuple[TwoViewEstimator, Path]] = {}
    for c in checkpoints:
        c = Path(c)
        models = _models_dir_for(Path(data_dirs[0])) if data_dirs else None
        est = load_estimator(c, models)
        oid = int(est.object_model.obj_id)
        if oid in estimators:
            raise ValueError(
                f"checkpoints: two checkpoints for obj_id {oid}: {estimators[oid][1]}, {c}"
            )
        estimators[oid] = (est, c)
    all_results: list[PairResult] = []
    per_split: dict[str, list[PairResult]] = {}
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
        for oid in match:
            est, _ = estimators[oid]
            res, ds, idx = evaluate_split(est, d, config)
            key = d.name if d.name not in per_split else f"{d.parent.name}/{d.name}"
            per_split.setdefault(key, []).extend(res)
            all_results.extend(res)
            if not hard or "occl" in d.name:
                hard = _hard_cases(res, ds, idx, config.num_hard_cases)
                hard_points = np.asarray(est.object_model.points)
    tables: dict[str, Table] = {}
    for split, rs in per_split.items():
        tables[f"table1_{split}"] = accuracy_table(rs, f"Table I ({split})")
        tables[f"table2_{split}"] = keypoint_table(rs, f"Table II ({split})")
        tables[f"table3_{split}"] = coarse_fine_table(rs, f"Table III ({split})")
    if len(per_split) > 1:
        tables["table1_all"] = accuracy_table(all_results, "Table I (all splits)")
    files: dict[str, Path] = {}
    md = "\n\n".join(t.to_markdown() for t in tables.values()) + "\n"
    _atomic_text(out / "tables.md", md)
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
    for (dataset, split, method), rs in sorted(
        _group(all_results, lambda r: (r.dataset, r.split, r.method)).items()
    ):
        rows = [
            bop.ResultRow(
                r.scene_id,
                r.im_id,
                r.obj_id,
                r.confidence,
                np.asarray(r.T_ref_obj)[:3, :3],
                np.asarray(r.T_ref_obj)[:3, 3],
                r.time_s,
            )
            for r in rs
            if r.found
        ]
        name = bop.results_filename(bop_method_name(method), bop.bop_dataset_name(dataset), split)
        bop.write_results_csv(out / "bop" / name, bop.per_image_times(rows))
        files[f"bop/{name}"] = out / "bop" / name
    timing = {
        m: float(np.median([r.time_s for r in all_results if r.method == m]))
        for m in _methods_in(all_results)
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
            }
            for oid, (e, p) in estimators.items()
        ],
        "data": [str(Path(d).resolve()) for d in data_dirs],
        "seeds": {
            "vote_seed": config.seed,
            "scene_ids": {s: sorted({r.scene_id for r in rs}) for s, rs in per_split.items()},
            "render": {str(Path(d)): read_render_info(d) for d in data_dirs},
            "render_seed_rule": "scripts/render_dataset.py: scene seed = base seed + scene_id; "
            "base 0 for train* splits, 1_000_000 for the others unless --seed was given",
        },
        "per_pair": [r._asdict() for r in all_results],
    }
    _atomic_text(out / "results.json", json.dumps(_jsonable(summary), indent=1))
    files["results"] = out / "results.json"
    log(f"median time per pair (s): {json.dumps({k: round(v, 4) for k, v in timing.items()})}")
    log(f"wrote {', '.join(str(p) for p in files.values())}")
    return EvalReport(all_results, tables, files)
