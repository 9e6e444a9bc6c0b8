"""Calibrate an estimator's confidence on validation pairs and report the ECE on test pairs.

    python scripts/calibrate_confidence.py --val results/mug-val/results.json \
        --test results/mug-ours/results.json --method ours --kind isotonic \
        --out results/calibration-mug

Reads the ``per_pair`` records of ``scripts/evaluate_estimator.py`` runs for one method, every
pair included (a pair with no pose found has confidence 0 and is a failure), fits a monotone
map from confidence to probability of success on the ``--val`` pairs
(``estimator.calibration``) and prints the expected calibration error (ECE,
equal-width bins) of the raw and the calibrated confidence on the validation and the test
pairs, each with a 95 % bootstrap interval resampling whole groups (the records' ``group``:
scenes), and whether the test ECE meets the target (issue 18: ECE <= 0.05).

Writes to ``--out``: ``calibration.json`` (the map, the ECE figures, the reliability bins,
the input files and the command), ``reliability.png`` (the reliability diagram of the test
pairs, raw and calibrated, over a histogram of their confidences) and ``calibration.md``
(the table printed).
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

from estimator.calibration import (
    KINDS,
    Calibration,
    ReliabilityBins,
    ece_interval,
    fit_calibration,
    reliability_bins,
)
from estimator.evaluation.compare import load_per_pair
from estimator.evaluation.figures import save_figure
from estimator.evaluation.intervals import Interval
from estimator.evaluation.results import jsonable
from estimator.io import atomic_write_json, atomic_write_text, ensure_writable_dir

TARGET_ECE = 0.05
"""Issue 18's target for the calibrated confidence on the test pairs."""


class Scores(NamedTuple):
    """One method's pairs read from results files.

    Attributes:
        confidence: (N,) raw confidence in [0, 1] (0 where no pose was found).
        success: (N,) bool.
        groups: (N,) bootstrap unit, ``"<dataset>/<split>/<group>"``.
        found: pairs with a pose found.
    """

    confidence: np.ndarray
    success: np.ndarray
    groups: list[str]
    found: int


def load_scores(paths: list[str], method: str | list[str], arg: str) -> Scores:
    """The pairs of ``method`` (one name or several, pooled) in the results files ``paths``.

    Raises:
        ValueError: naming ``arg``, on a missing or malformed file or an absent method.
    """
    methods = [method] if isinstance(method, str) else list(method)
    conf, succ, groups, found = [], [], [], 0
    for path in paths:
        try:
            per_pair = load_per_pair(path, arg)
        except FileNotFoundError as e:  # this function raises ValueError for every bad input
            raise ValueError(str(e)) from None
        present = sorted({str(r.get("method")) for r in per_pair})
        for m in methods:
            if m not in present:
                raise ValueError(f"{arg}: {path} has no pairs of method {m!r}; it has {present}")
        rows = [r for r in per_pair if r.get("method") in methods]
        for r in rows:
            c = r.get("confidence")
            if not r.get("found"):  # not found: confidence 0, a failure
                c = 0.0 if c is None or not math.isfinite(float(c)) else float(c)
                succ.append(False)
            else:
                if c is None or not 0.0 <= float(c) <= 1.0:
                    raise ValueError(
                        f"{arg}: {path}: pair {r.get('scene_id')}/{r.get('im_id')}/"
                        f"{r.get('im_id_query')} has confidence {c!r}, expected one in [0, 1]"
                    )
                succ.append(bool(r["success"]))
                found += 1
            conf.append(float(c))
            unit = r.get("group") or str(r.get("scene_id"))
            groups.append(f"{r.get('dataset', '')}/{r.get('split', '')}/{unit}")
    return Scores(np.asarray(conf, np.float64), np.asarray(succ, bool), groups, found)


def _bins_dict(b: ReliabilityBins) -> dict:
    return jsonable({k: np.asarray(v).tolist() for k, v in b._asdict().items()})


def _interval_dict(iv: Interval) -> dict:
    return {"value": iv.value, "low": iv.low, "high": iv.high, "pairs": iv.n, "groups": iv.groups}


def plot_reliability(
    raw: ReliabilityBins,
    calibrated: ReliabilityBins,
    confidence: tuple[np.ndarray, np.ndarray],
    path: Path,
    title: str,
) -> Path:
    """Reliability diagram (raw and calibrated, with the diagonal) over a confidence histogram.

    Args:
        raw: bins of the raw confidence.
        calibrated: bins of the calibrated confidence (the same edges).
        confidence: ((N,) raw, (N,) calibrated) confidences, for the histogram.
        path: the PNG written (atomically).
        title: the figure's title.

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, hx) = plt.subplots(
        2, 1, figsize=(5, 6), sharex=True, gridspec_kw={"height_ratios": (3, 1)}
    )
    ax.plot([0, 1], [0, 1], "--", color="0.5", lw=1, label="perfectly calibrated")
    for name, b in (("raw", raw), ("calibrated", calibrated)):
        full = b.count > 0
        ax.plot(b.confidence[full], b.accuracy[full], marker="o", label=name)
    ax.set_ylabel("accuracy (fraction of successes)")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    for name, c in zip(("raw", "calibrated"), confidence, strict=True):
        hx.hist(c, bins=raw.edges, histtype="step", lw=1.5, label=name)
    hx.set_xlabel("confidence")
    hx.set_ylabel("pairs")
    hx.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def markdown(rows: list[dict], cal: Calibration, args: argparse.Namespace, met: bool) -> str:
    """The table of ECE raw and calibrated on each set, with a note on how it was measured."""
    lines = [
        f"Confidence calibration of `{' '.join(args.method)}` ({cal.kind}, fitted on val pairs)",
        "",
        "| pairs from | pairs | found | groups | accuracy (%) | mean confidence raw / "
        "calibrated (%) | ECE raw (%) | ECE calibrated (%) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['set']} | {r['pairs']} | {r['found']} | {r['groups']} | "
            f"{100 * r['accuracy']:.1f} | {100 * r['mean_raw']:.1f} / {100 * r['mean_cal']:.1f} "
            f"| {r['raw'].format()} | {r['calibrated'].format()} |"
        )
    test = rows[-1]["calibrated"]
    lines += [
        "",
        f"ECE over {args.num_bins} equal-width bins; 95 % intervals from {args.n_boot} bootstrap "
        f"resamples of the groups (scenes), seed {args.seed}. The val row's calibrated ECE is "
        "measured on the pairs the map was fitted on (optimistic).",
        f"Target ECE <= {100 * TARGET_ECE:.0f} % on the test pairs: "
        f"{'met' if met else 'not met'} ({100 * test.value:.1f} %, upper end "
        f"{100 * test.high:.1f} %).",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--val",
        nargs="+",
        required=True,
        help="results.json (or its evaluation folder) to fit the map on",
    )
    p.add_argument(
        "--test",
        nargs="+",
        required=True,
        help="results.json (or its evaluation folder) to report on",
    )
    p.add_argument(
        "--method",
        nargs="+",
        default=["ours"],
        help="the method whose confidence is calibrated (several: their pairs pooled, e.g. "
        "nview_k1 nview_k2 nview_k3 of scripts/evaluate_views.py)",
    )
    p.add_argument(
        "--apply-to",
        default=None,
        help="an estimator file (uncalibrated: the one the --val results came from) to store "
        "the fitted map in; with --save-as",
    )
    p.add_argument("--save-as", default=None, help="where the calibrated estimator is written")
    p.add_argument("--kind", choices=KINDS, default="isotonic", help="the calibration map")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--num-bins", type=int, default=10, help="equal-width ECE bins")
    p.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    args = p.parse_args(argv)
    if args.num_bins < 1:
        p.error(f"--num-bins: expected a positive integer, got {args.num_bins}")
    if args.n_boot < 1:
        p.error(f"--n-boot: expected a positive integer, got {args.n_boot}")
    if (args.apply_to is None) != (args.save_as is None):
        p.error("--apply-to, --save-as: give both (the estimator and where to write it) or none")
    model = None
    if args.apply_to is not None:
        from estimator.loading import load_estimator

        if not Path(args.apply_to).is_file():
            p.error(f"--apply-to: no file {args.apply_to}")
        model = load_estimator(args.apply_to)
        if not hasattr(model, "set_confidence_calibration"):
            p.error(f"--apply-to: {args.apply_to} is not a TwoViewEstimator file")
        if model.confidence_calibration is not None:
            p.error(
                f"--apply-to: {args.apply_to} is already calibrated; fit on the raw model's "
                "results and apply to the raw model"
            )
    try:
        val = load_scores(args.val, args.method, "--val")
        test = load_scores(args.test, args.method, "--test")
        out = ensure_writable_dir(args.out, "--out")
    except (ValueError, OSError) as e:
        p.error(str(e))

    cal = fit_calibration(val.confidence, val.success, args.kind)
    rows, bins = [], {}
    for name, sc in (("val (fit)", val), ("test", test)):
        calibrated = cal.apply(sc.confidence)
        ivs = {
            k: ece_interval(c, sc.success, sc.groups, args.num_bins, args.n_boot, args.seed)
            for k, c in (("raw", sc.confidence), ("calibrated", calibrated))
        }
        rows.append({
            "set": name, "pairs": sc.confidence.size, "found": sc.found,
            "groups": ivs["raw"].groups, "accuracy": float(sc.success.mean()),
            "mean_raw": float(sc.confidence.mean()), "mean_cal": float(calibrated.mean()), **ivs,
        })  # fmt: skip
        bins[name] = {
            k: reliability_bins(c, sc.success, args.num_bins)
            for k, c in (("raw", sc.confidence), ("calibrated", calibrated))
        }
    met = rows[-1]["calibrated"].value <= TARGET_ECE
    text = markdown(rows, cal, args, met)
    print(text, end="")

    record = {
        "method": " ".join(args.method),
        "calibration": cal.to_dict(),
        "num_bins": args.num_bins,
        "n_boot": args.n_boot,
        "seed": args.seed,
        "ece": {
            r["set"].split()[0]: {
                "pairs": r["pairs"],
                "found": r["found"],
                "accuracy": r["accuracy"],
                "raw": _interval_dict(r["raw"]),
                "calibrated": _interval_dict(r["calibrated"]),
            }
            for r in rows
        },
        "target_ece": TARGET_ECE,
        "target_met": bool(met),
        "reliability_test": {k: _bins_dict(b) for k, b in bins["test"].items()},
        "val_files": [str(Path(f)) for f in args.val],
        "test_files": [str(Path(f)) for f in args.test],
        "command": shlex.join(["python", "scripts/calibrate_confidence.py", *argv]),
    }
    atomic_write_json(out / "calibration.json", jsonable(record))
    raw_c, cal_c = test.confidence, cal.apply(test.confidence)
    title = (
        f"{' '.join(args.method)}, test pairs: ECE raw {100 * rows[-1]['raw'].value:.1f} %, "
        f"{cal.kind} {100 * rows[-1]['calibrated'].value:.1f} %"
    )
    plot_reliability(
        bins["test"]["raw"], bins["test"]["calibrated"], (raw_c, cal_c),
        out / "reliability.png", title,
    )  # fmt: skip
    atomic_write_text(out / "calibration.md", text)
    if model is not None:
        model.set_confidence_calibration(cal).save(args.save_as)
        print(f"wrote {args.save_as} (confidence calibrated: {cal.kind})")


if __name__ == "__main__":
    main()
