"""Choosing among evaluated configurations without scoring on the pairs that chose them.

A figure measured on the pairs that picked the configuration (a run-time setting, a
localisation, which model of each object) is optimistic: among many candidates, one is best
on these pairs partly by chance. ``cross_validate_selection`` measures the *rule* "take the
candidate with the best mean over objects" instead: each group of pairs that share images
(``compare.resampling_group``: the real pairs of one connected set of frames; a rendered
scene) is held out in turn, the rule chooses on the other groups and is scored on the held-out
one only (leave one group out). The held-out results of all the folds together are the
rule's figure, with a bootstrap interval over the groups, beside what the choice on all pairs
scores on them.

What it does not remove: a candidate that was *designed* after looking at all the pairs (a
recipe tried because of what these pairs showed) is still in the list; only the choice among
the listed candidates is cross-validated.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from estimator.evaluation.compare import pair_key, resampling_group
from estimator.evaluation.intervals import Interval, mean_over_strata

__all__ = ["FoldChoice", "Selection", "cross_validate_selection"]

Record = Mapping[str, Any]
"""One ``per_pair`` record of a ``results.json``."""


class FoldChoice(NamedTuple):
    """What the rule chose with one group held out.

    Attributes:
        group: the held-out group (``resampling_group`` as text).
        pairs: pairs in the held-out group.
        chosen: the candidate chosen for each object (the same name for every object unless
            the selection is per object).
        train_score: the chosen candidates' mean over objects on the other groups (fraction).
        held_out_score: their successes on the held-out group (fraction of its pairs).
    """

    group: str
    pairs: int
    chosen: dict[str, str]
    train_score: float
    held_out_score: float


class Selection(NamedTuple):
    """The cross-validated figure of a selection rule, and what it is compared with.

    Attributes:
        held_out: the rule's held-out successes, mean over objects, with its interval
            (groups resampled; the fold's choices held fixed).
        held_out_by_object: the same per object.
        folds: one FoldChoice per held-out group.
        chosen_on_all: the rule's choice on all the pairs, per object.
        on_all: that choice scored on the pairs that chose it (the optimistic figure).
        candidates: every candidate on all the pairs, mean over objects.
    """

    held_out: Interval
    held_out_by_object: dict[str, Interval]
    folds: list[FoldChoice]
    chosen_on_all: dict[str, str]
    on_all: Interval
    candidates: dict[str, Interval]


def _table(
    candidates: Mapping[str, Sequence[Record]], method: str
) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Names, successes (C, n), group labels (n,) and objects (n,), the pairs in key order."""
    if len(candidates) < 1:
        raise ValueError("candidates: expected at least one evaluation, got none")
    names = list(candidates)
    tables = {}
    for name in names:
        rows = {pair_key(r): r for r in candidates[name] if r["method"] == method}
        if not rows:
            raise ValueError(f"candidates: {name!r} has no pairs of method {method!r}")
        tables[name] = rows
    keys = sorted(tables[names[0]])
    for name in names[1:]:
        if set(tables[name]) != set(keys):
            extra = len(set(tables[name]) - set(keys))
            missing = len(set(keys) - set(tables[name]))
            raise ValueError(
                f"candidates: {name!r} was not evaluated on the pairs of {names[0]!r} "
                f"({missing} of them missing, {extra} others); every candidate must be scored "
                "on the same pairs"
            )
    first = tables[names[0]]
    success = np.array([[float(bool(tables[n][k]["success"])) for k in keys] for n in names])
    groups = np.array(["/".join(map(str, resampling_group(first[k]))) for k in keys])
    objects = np.array([str(first[k]["obj_name"]) for k in keys])
    return names, success, groups, objects


def _choose(
    success: np.ndarray, objects: np.ndarray, mask: np.ndarray, per_object: bool
) -> tuple[dict[str, int], float]:
    """The candidate index chosen for each object on the pairs in ``mask``, and its score.

    Ties go to the candidate listed first (scores compared to 12 decimals).
    """
    present = [o for o in dict.fromkeys(objects.tolist()) if np.any(mask & (objects == o))]
    by_object = np.stack(
        [success[:, mask & (objects == o)].mean(1) for o in present], axis=1
    )  # (C, O)
    if per_object:
        best = {o: int(np.argmax(np.round(by_object[:, j], 12))) for j, o in enumerate(present)}
        score = float(np.mean([by_object[best[o], j] for j, o in enumerate(present)]))
    else:
        mean = by_object.mean(1)  # (C,)
        c = int(np.argmax(np.round(mean, 12)))
        best, score = {o: c for o in present}, float(mean[c])
    return best, score


def cross_validate_selection(
    candidates: Mapping[str, Sequence[Record]],
    method: str = "ours",
    per_object: bool = False,
    n_boot: int = 2000,
    seed: int = 0,
) -> Selection:
    """Leave-one-group-out figure of "choose the candidate with the best mean over objects".

    Args:
        candidates: name -> ``per_pair`` records of one evaluation (one configuration over
            all the objects), all scored on the same pairs; the order breaks ties.
        method: the method whose successes are compared (``"ours"``).
        per_object: choose a candidate for each object on its own pairs instead of one for
            all of them.
        n_boot: bootstrap resamples of the intervals.
        seed: the resampling seed.

    Returns:
        The Selection: the held-out figure, each fold's choice, the choice on all pairs.

    Raises:
        ValueError: no candidates, a candidate without pairs of ``method``, candidates scored
            on different pairs, or fewer than two groups to hold out.
    """
    names, success, groups, objects = _table(candidates, method)
    labels = list(dict.fromkeys(groups.tolist()))
    if len(labels) < 2:
        raise ValueError(
            f"candidates: expected pairs from at least two groups to hold out, got {labels}"
        )
    held_out = np.full(groups.shape, np.nan)
    folds = []
    for label in labels:
        test = groups == label
        train = ~test
        best, score = _choose(success, objects, train, per_object)
        for o in dict.fromkeys(objects[test].tolist()):
            sel = test & (objects == o)
            # an object with no pairs outside this group: the first candidate
            held_out[sel] = success[best.get(o, 0), sel]
        folds.append(
            FoldChoice(
                label,
                int(test.sum()),
                {o: names[c] for o, c in best.items()},
                score,
                float(held_out[test].mean()),
            )
        )
    every = np.ones(groups.shape, bool)
    best_all, _ = _choose(success, objects, every, per_object)
    on_all = np.array([success[best_all[o], i] for i, o in enumerate(objects)])
    glist, olist = groups.tolist(), objects.tolist()
    by_object = {}
    for o in dict.fromkeys(olist):
        sel = objects == o
        by_object[o] = mean_over_strata(
            held_out[sel], groups[sel].tolist(), objects[sel].tolist(), n_boot, seed
        )
    return Selection(
        held_out=mean_over_strata(held_out, glist, olist, n_boot, seed),
        held_out_by_object=by_object,
        folds=folds,
        chosen_on_all={o: names[c] for o, c in best_all.items()},
        on_all=mean_over_strata(on_all, glist, olist, n_boot, seed),
        candidates={
            n: mean_over_strata(success[c], glist, olist, n_boot, seed) for c, n in enumerate(names)
        },
    )
