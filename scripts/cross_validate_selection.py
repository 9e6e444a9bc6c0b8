"""Cross-validate a choice among evaluations: each group of pairs held out in turn.

Each candidate is one evaluation (``results.json`` of ``evaluate_estimator.py``, or its folder)
of a configuration over all the objects, scored on the same pairs: the models, the
localisation, the run-time settings. The rule "take the candidate with the best mean over
objects" (``--per-object``: the best candidate for each object) chooses on all the groups of
pairs but one and is scored on that one (leave one group out; ``PairResult.group``, the real
pairs that share images); the held-out successes of every fold together are the rule's figure
(``estimator.evaluation.selection``). Prints every candidate on all the pairs, each fold's
choice, the rule's held-out figure per object and over them, and the choice on all the pairs
scored on them (the optimistic figure) beside it.

Usage:
    python scripts/cross_validate_selection.py \
        x1=results/real-dev-8obj-set-ls1 x2=results/real-dev-8obj-set-ls2 \
        x3=results/real-dev-8obj-set-ls3 [--per-object] [--method ours]
"""

from __future__ import annotations

import argparse

from estimator.evaluation.compare import load_per_pair
from estimator.evaluation.selection import cross_validate_selection


def _candidate(text: str) -> tuple[str, str]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(
            f"expected NAME=PATH (a results.json or its folder), got {text!r}"
        )
    return name, path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("candidates", nargs="+", type=_candidate, metavar="NAME=PATH",
                   help="one evaluation per candidate; the first listed wins ties")  # fmt: skip
    p.add_argument("--method", default="ours", help="the method compared (default: ours)")
    p.add_argument("--per-object", action="store_true",
                   help="choose a candidate for each object instead of one for all")  # fmt: skip
    p.add_argument("--n-boot", type=int, default=2000)
    args = p.parse_args()
    names = [n for n, _ in args.candidates]
    if len(set(names)) != len(names):
        raise SystemExit(f"candidates: expected distinct names, got {names}")
    try:
        records = {n: load_per_pair(path, arg=f"candidate {n}") for n, path in args.candidates}
        sel = cross_validate_selection(records, args.method, args.per_object, args.n_boot)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None

    print("| candidate | on all pairs, mean over objects (%) |")
    print("|---|---|")
    for n, iv in sel.candidates.items():
        print(f"| {n} | {iv.format()} |")
    print(
        "\n| held-out group | pairs | chosen on the others | their score there (%) | held out (%) |"
    )
    print("|---|---|---|---|---|")
    for f in sel.folds:
        chosen = sorted(set(f.chosen.values()))
        text = (
            chosen[0] if len(chosen) == 1 else ", ".join(f"{o}: {c}" for o, c in f.chosen.items())
        )
        print(
            f"| {f.group} | {f.pairs} | {text} | {100 * f.train_score:.1f} | "
            f"{100 * f.held_out_score:.1f} |"
        )
    print("\n| object | held out (%) | chosen on all pairs |")
    print("|---|---|---|")
    for o, iv in sel.held_out_by_object.items():
        print(f"| {o} | {iv.format()} | {sel.chosen_on_all.get(o, '-')} |")
    rule = "the best candidate for each object" if args.per_object else "the best candidate"
    print(f"| **mean over objects** | **{sel.held_out.format()}** | |")
    print(
        f"\nThe rule ({rule}, chosen on the other groups) held out: {sel.held_out.format()} %; "
        f"its choice on all pairs scored on them: {sel.on_all.format()} %.\n"
        f"95 % bootstrap intervals over the groups ({args.n_boot} resamples, seed 0), each "
        "fold's choice held fixed."
    )


if __name__ == "__main__":
    main()
