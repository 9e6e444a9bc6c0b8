"""Two evaluations on the same pairs, side by side: accuracy with intervals, paired difference.

Reads the ``per_pair`` records of two ``results.json`` files (``run_evaluation``), matches
the pairs by ``(dataset, split, obj_id, scene_id, im_id, im_id_query)`` and reports, per split
and over all of them, each side's ADD(-S) < k d accuracy with its 95 % bootstrap interval over
scenes and the interval of the paired difference A - B.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from estimator.evaluation.intervals import Interval, bootstrap_mean, paired_difference

__all__ = ["Comparison", "compare", "load_per_pair", "pair_key", "resampling_group"]


class Comparison(NamedTuple):
    """One row: a split (or ``"all"``) with both sides' accuracy and their paired difference.

    Attributes:
        split: ``dataset/split`` or ``"all"``.
        pairs: pairs present in both evaluations.
        a: accuracy of A (fraction) with its interval.
        b: accuracy of B with its interval.
        diff: mean of A - B (fraction) with its interval.
    """

    split: str
    pairs: int
    a: Interval
    b: Interval
    diff: Interval


def load_per_pair(path: str | os.PathLike, arg: str = "path") -> list[dict[str, Any]]:
    """The ``per_pair`` records of a ``results.json``, or of the evaluation folder holding one.

    Args:
        path: the file or folder.
        arg: the name the error messages give ``path`` (a script's option, e.g. ``--test``).

    Raises:
        FileNotFoundError: ``path`` is neither a file nor a folder with a ``results.json``.
        ValueError: the file is not an evaluation's ``results.json`` (no ``per_pair`` list).
    """
    file = Path(path)
    if file.is_dir():
        file = file / "results.json"
    if not file.is_file():
        raise FileNotFoundError(
            f"{arg}: expected a results.json of scripts/evaluate_estimator.py or the folder "
            f"holding one, got {str(path)!r}"
        )
    try:
        data = json.loads(file.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{arg}: {str(file)!r} is not JSON ({e})") from None
    if not isinstance(data, dict) or not isinstance(data.get("per_pair"), list):
        raise ValueError(
            f"{arg}: {str(file)!r} has no 'per_pair' list (not a results.json of "
            "scripts/evaluate_estimator.py)"
        )
    return data["per_pair"]


def pair_key(r: Mapping[str, Any]) -> tuple:
    """What identifies a pair across evaluations: dataset, split, object, scene, both views."""
    return (
        r.get("dataset", ""), r["split"], r["obj_id"], r["scene_id"], r["im_id"], r["im_id_query"]
    )  # fmt: skip


def resampling_group(r: Mapping[str, Any]) -> tuple:
    """The bootstrap's resampling unit of a pair: dataset, split and ``PairResult.group``.

    ``group`` labels the pairs that share images (the real pairs of one connected set of
    frames); where a record has none, its scene.
    """
    return (r.get("dataset", ""), r["split"], str(r.get("group") or r["scene_id"]))


def compare(
    per_pair_a: Sequence[Mapping[str, Any]],
    per_pair_b: Sequence[Mapping[str, Any]],
    method_a: str = "ours",
    method_b: str = "ours",
    n_boot: int = 2000,
) -> list[Comparison]:
    """Accuracy of method A in one evaluation against method B in another, on shared pairs.

    Args:
        per_pair_a: ``per_pair`` records of evaluation A.
        per_pair_b: ``per_pair`` records of evaluation B.
        method_a: the method taken from A.
        method_b: the method taken from B.
        n_boot: bootstrap resamples.

    Returns:
        One Comparison per ``dataset/split``, then ``"all"``.
    """
    a = {pair_key(r): r for r in per_pair_a if r["method"] == method_a}
    b = {pair_key(r): r for r in per_pair_b if r["method"] == method_b}
    shared = sorted(set(a) & set(b))
    if not shared:
        raise ValueError(
            f"per_pair_b: no pairs shared with A for methods {method_a!r} / {method_b!r}"
        )
    splits: dict[str, list[tuple]] = {}
    for k in shared:
        splits.setdefault(f"{k[0]}/{k[1]}", []).append(k)
    splits["all"] = shared
    rows = []
    for name, keys in splits.items():
        sa = np.array([float(a[k]["success"]) for k in keys])
        sb = np.array([float(b[k]["success"]) for k in keys])
        groups = [(*k[:3], str(a[k].get("group") or k[3])) for k in keys]  # PairResult.group
        rows.append(
            Comparison(
                name,
                len(keys),
                bootstrap_mean(sa, groups, n_boot),
                bootstrap_mean(sb, groups, n_boot),
                paired_difference(sa, sb, groups, n_boot),
            )
        )
    return rows
