"""The paper's Tables I-III and Fig. 4 over several objects, every cell with its interval.

Works on the ``per_pair`` records of one or more ``results.json`` (``run_evaluation``; one
evaluation per object, or one of several checkpoints). Every cell is a 95 % bootstrap
interval over scenes (``intervals``); the "mean over objects" rows count each object once and
resample scenes within each object (``intervals.mean_over_strata``). Differences between two
methods are paired: the same pairs, the per-pair difference resampled by scene.

==================  =========================================================================
``accuracy_table``  Table I: ADD(-S) < k d (%) per split and object, and a paired difference
``keypoint_table``  Table II: mean 3D keypoint error (cm), late fusion (triangulated) vs ours
``coarse_fine_table``  Table III: coarse vs coarse + fine: recall, median ADD(-S), difference
``occlusion_curves``   Fig. 4: accuracy per bin of invisible surface, with intervals
==================  =========================================================================
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from estimator.evaluation.compare import pair_key, resampling_group
from estimator.evaluation.config import EvalConfig
from estimator.evaluation.intervals import Interval, bootstrap_mean, mean_over_strata
from estimator.evaluation.methods import METHODS
from estimator.evaluation.tables import Table

__all__ = [
    "accuracy_table",
    "coarse_fine_table",
    "keypoint_table",
    "number",
    "occlusion_curves",
    "plot_occlusion_curves",
]

Record = Mapping[str, Any]
"""One ``per_pair`` record of a ``results.json`` (a ``PairResult`` as a dict)."""

LATE_FUSION = ("late_fusion_soft_ransac", "late_fusion_svd")
"""Late fusion's methods; both solve from the same triangulated keypoints."""


def number(x: Any) -> float:
    """A JSON number of ``results.json`` as a float (``"inf"``/``"-inf"`` strings, None = NaN)."""
    if x is None:
        return math.nan
    if isinstance(x, str):
        if x not in ("inf", "-inf"):
            raise ValueError(f"x: expected a number, 'inf' or '-inf', got {x!r}")
        return math.inf if x == "inf" else -math.inf
    return float(x)


def _interval(values: Sequence[float], sel: Sequence[Record], by_object: bool) -> Interval:
    groups = [resampling_group(r) for r in sel]
    if by_object:
        return mean_over_strata(values, groups, [r["obj_name"] for r in sel])
    return bootstrap_mean(values, groups)


def _paired(
    records: Sequence[Record], a: str, b: str, ok: Callable[[Record], bool] = lambda r: True
) -> list[tuple[Record, Record]]:
    """The pairs both methods ran on (and ``ok`` holds for both), as (A's, B's) records."""
    by_key = {pair_key(r): r for r in records if r["method"] == b and ok(r)}
    return [
        (r, by_key[pair_key(r)])
        for r in records
        if r["method"] == a and ok(r) and pair_key(r) in by_key
    ]


def _strata(records: Sequence[Record]) -> list[tuple[str, str, list[Record], bool]]:
    """Row blocks ``(split label, object label, records, by_object)``.

    One per split and object, then a "mean over N objects" block per split name when there
    are several objects (a method's cells there only where it was scored on all N).
    """
    seen = set()
    for r in records:
        k = (*pair_key(r), r["method"])
        if k in seen:
            raise ValueError(f"records: pair {k} appears twice (the same results.json twice?)")
        seen.add(k)
    out = []
    keys = sorted({(r.get("dataset", ""), r["split"], r["obj_name"]) for r in records})
    for dataset, split, name in keys:
        sel = [
            r
            for r in records
            if r.get("dataset", "") == dataset and r["split"] == split and r["obj_name"] == name
        ]
        out.append((f"{dataset}/{split}" if dataset else split, name, sel, False))
    if len({r["obj_name"] for r in records}) > 1:
        for split in sorted({r["split"] for r in records}):
            sel = [r for r in records if r["split"] == split]
            n = len({r["obj_name"] for r in sel})
            out.append((split, f"mean over {n} objects", sel, n > 1))
    return out


def _signed(iv: Interval, scale: float = 100.0) -> str:
    return f"{scale * iv.value:+.1f} [{scale * iv.low:+.1f}, {scale * iv.high:+.1f}]"


def _covers(subset: Sequence[Record], block: Sequence[Record]) -> bool:
    """Whether ``subset`` has every object of ``block``.

    A mean over objects is shown only for a method scored on all of them; the per-object rows
    show what exists.
    """
    return {r["obj_name"] for r in subset} == {r["obj_name"] for r in block}


def _diff_cell(
    sel: Sequence[Record],
    a: str,
    b: str,
    value: Callable[[Record], float],
    by_object: bool,
    ok: Callable[[Record], bool] = lambda r: True,
    scale: float = 100.0,
) -> str:
    pairs = _paired(sel, a, b, ok)
    if not pairs or (by_object and not _covers([ra for ra, _ in pairs], sel)):
        return "-"
    d = [value(ra) - value(rb) for ra, rb in pairs]
    return _signed(_interval(d, [ra for ra, _ in pairs], by_object), scale)


def _success(r: Record) -> float:
    return float(bool(r["success"]))


def accuracy_table(
    records: Sequence[Record], diff: tuple[str, str] | None = None, title: str = "Table I"
) -> Table:
    """Table I: ADD(-S) < k d (%) of every method per split and object, with intervals.

    Args:
        records: per-pair records of one or more evaluations.
        diff: ``(A, B)``: also the paired difference A - B (points) on the same pairs.
        title: caption.

    Returns:
        One row per ``dataset/split`` and object, then a mean over objects per split name.
    """
    present = [m for m in METHODS if any(r["method"] == m for r in records)]
    if diff is not None and not set(diff) <= set(present):
        raise ValueError(f"diff: expected two of the evaluated methods {present}, got {diff}")
    columns = ["split", "object", "pairs", *present]
    if diff:
        columns.append(f"{diff[0]} - {diff[1]} (points)")
    rows = []
    for split, name, sel, by_obj in _strata(records):
        row: list[Any] = [split, name]
        cells = []
        for m in present:
            ms = [r for r in sel if r["method"] == m]
            shown = ms and (not by_obj or _covers(ms, sel))
            cells.append(
                _interval([_success(r) for r in ms], ms, by_obj).format() if shown else "-"
            )
        n = len({pair_key(r) for r in sel})  # the pairs any method ran on
        row += [n, *cells]
        if diff:
            row.append(_diff_cell(sel, diff[0], diff[1], _success, by_obj))
        rows.append(row)
    return Table(f"{title}: ADD(-S) < 0.1 d (%), 95 % intervals", columns, rows)


def keypoint_table(records: Sequence[Record], title: str = "Table II") -> Table:
    """Table II: mean 3D keypoint L2 error (cm), late fusion's triangulated keypoints vs ours.

    On the pairs where both found the object, with intervals and the paired difference.
    """
    present = {r["method"] for r in records}
    lf = next((m for m in LATE_FUSION if m in present), None)
    if lf is None or "ours" not in present:
        raise ValueError(f"records: expected 'ours' and one of {LATE_FUSION}, got {present}")

    def found(r: Record) -> bool:
        return math.isfinite(number(r["keypoint_error"]))

    def err(r: Record) -> float:
        return number(r["keypoint_error"])

    rows = []
    for split, name, sel, by_obj in _strata(records):
        pairs = _paired(sel, "ours", lf, found)
        if not pairs or (by_obj and not _covers([ra for ra, _ in pairs], sel)):
            rows.append([split, name, len(pairs), "-", "-", "-"])
            continue
        ours = [ra for ra, _ in pairs]
        cells = [
            _interval([err(rb) for _, rb in pairs], ours, by_obj).format(100.0, 2),
            _interval([err(ra) for ra, _ in pairs], ours, by_obj).format(100.0, 2),
            _diff_cell(sel, "ours", lf, err, by_obj, found),
        ]
        rows.append([split, name, len(pairs), *cells])
    return Table(
        f"{title}: mean 3D keypoint error (cm) on the pairs both found, 95 % intervals",
        ["split", "object", "pairs", "late fusion (cm)", "ours (cm)", "ours - late fusion (cm)"],
        rows,
    )


def coarse_fine_table(records: Sequence[Record], title: str = "Table III") -> Table:
    """Table III: ours coarse vs coarse + fine.

    Recall (%) with intervals, median ADD(-S) (cm; a mean row: the mean of the objects'
    medians), and the paired difference of recall.
    """
    present = {r["method"] for r in records}
    if not {"ours", "ours_coarse"} <= present:
        raise ValueError(f"records: expected 'ours' and 'ours_coarse', got {present}")
    rows = []
    for split, name, sel, by_obj in _strata(records):
        row: list[Any] = [split, name]
        cells = []
        for m in ("ours_coarse", "ours"):
            ms = [r for r in sel if r["method"] == m]
            cells.append(_interval([_success(r) for r in ms], ms, by_obj).format())
            objs = sorted({r["obj_name"] for r in ms})  # the mean row: the objects' medians
            med = np.mean([np.median([number(r["add"]) for r in ms if r["obj_name"] == o])
                           for o in objs])  # fmt: skip
            cells.append(f"{100.0 * float(med):.2f}")
        n = sum(1 for r in sel if r["method"] == "ours")
        row += [n, *cells, _diff_cell(sel, "ours", "ours_coarse", _success, by_obj)]
        rows.append(row)
    return Table(
        f"{title}: coarse vs coarse + fine, ADD(-S) < 0.1 d (%) with 95 % intervals",
        ["split", "object", "pairs", "coarse (%)", "coarse median ADD(-S) (cm)",
         "coarse + fine (%)", "coarse + fine median (cm)", "fine - coarse (points)"],
        rows,
    )  # fmt: skip


def occlusion_curves(
    records: Sequence[Record],
    edges: Sequence[float] = EvalConfig.occlusion_edges,
    methods: Sequence[str] | None = None,
    min_pairs: int = 10,
) -> dict[str, list[Interval | None]]:
    """Fig. 4: accuracy per bin of invisible surface (%, ``100 (1 - visib_fract)``).

    Args:
        records: per-pair records (several objects: each bin is the mean over the objects
            with pairs in it, scenes resampled within each object; a method not scored on
            every object is left out).
        edges: (B + 1,) bin edges, percent; the last bin includes its upper edge.
        methods: the methods to draw (default: all present).
        min_pairs: bins with fewer pairs of a method are None (no point drawn).

    Returns:
        ``{method: [Interval (fractions) or None per bin]}``.
    """
    edges = np.asarray(edges, float)
    methods = methods or [m for m in METHODS if any(r["method"] == m for r in records)]
    by_obj = len({r["obj_name"] for r in records}) > 1
    out: dict[str, list[Interval | None]] = {}
    for m in methods:
        ms = [r for r in records if r["method"] == m and math.isfinite(number(r["visib_fract"]))]
        if by_obj and not _covers(ms, records):
            continue  # a mean over the objects needs the method on every one of them
        inv = np.array([100.0 * (1.0 - number(r["visib_fract"])) for r in ms])
        idx = np.clip(np.searchsorted(edges, inv, side="right") - 1, 0, len(edges) - 2)
        curve: list[Interval | None] = []
        for b in range(len(edges) - 1):
            sel = [r for r, i in zip(ms, idx, strict=True) if i == b]
            ok = len(sel) >= min_pairs
            curve.append(_interval([_success(r) for r in sel], sel, by_obj) if ok else None)
        out[m] = curve
    return out


def plot_occlusion_curves(
    curves: Mapping[str, Sequence[Interval | None]],
    edges: Sequence[float],
    path: str | Path,
    title: str,
) -> Path:
    """Fig. 4 with 95 % interval bands, as a PNG (``figures.plot_accuracy_vs``)."""
    from estimator.evaluation.figures import plot_accuracy_vs

    def pct(curve: Sequence[Interval | None], k: int) -> list[float]:
        return [np.nan if c is None else 100.0 * c[k] for c in curve]

    accs = {m: [None if c is None else 100.0 * c.value for c in cv] for m, cv in curves.items()}
    bands = {m: (pct(cv, 1), pct(cv, 2)) for m, cv in curves.items()}
    return plot_accuracy_vs(accs, edges, path, "invisible surface (%)", title, bands)
