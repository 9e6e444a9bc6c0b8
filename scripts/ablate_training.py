"""Issue 19's training ablation: each change alone and all together, same data and budget.

    python scripts/ablate_training.py --config configs/estimator_fast.yaml --steps 2500 \
        --data data/mug-wild/test data/mug-wild/test_occluded

Every row trains ``scripts/train_estimator.py`` with the config plus the row's overrides
(same seed, data, steps and schedule), into ``<runs>/<row>``, keeps the best checkpoint on
the config's validation split, then scores it with ``scripts/evaluate_estimator.py`` (ours,
coarse + fine, and coarse only) on the held-out ``--data`` splits into ``<results>/<row>``.
``--parallel`` rows run at once (one torch thread each). A finished row is not redone; a
killed one resumes from its ``last.pt``. The table (accuracy per split with its 95 %
bootstrap interval over scenes, and the paired difference to the baseline on the same
pairs) is printed and written to ``<results>/table.md``.

Rows:
  baseline          the config as it is (the shipped models' training)
  kl_paper          KL as the paper writes it: D_KL(Q^v || Q^k), summed over the keypoints
  centres_measured  RoI jitter drawn from the measured test-time centre errors (val split)
  fine_center_grad  the fine level's losses reach the coarse level through its centre
  geometric         per-view geometric augmentation (in-plane rotation, zoom, shift)
  registration      quarter features sampled on the stem's true grid ("strided")
  all               all of the above
  kl_paper_beta3    kl_paper with beta3 = 0.02: the paper gives no beta3, and its KL is ~60x
                    the shipped KL's size (measured in the `all` run), so at beta3 = 1 it
                    crowds out the pose terms; 0.02 brings it back to the shipped KL's size
  baseline_seed1    the baseline with seed 1 (init, data order, augmentation): how far two
                    trainings of the same config land apart, which the intervals over test
                    scenes do not include
  fine_05cm         the paper's 0.5 cm fine cells over the shipped 1.5 d cube (issue 15)
  fine_05cm_1d      0.5 cm fine cells over a 1.0 d cube
and any combination named with ``--combine NAME=change+change+...`` (e.g. the changes that
won alone), trained and scored the same way.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from estimator.evaluation.ablation import ablation_table, merge_overrides, run_queue, train_command
from estimator.io import atomic_write_text

CHANGES: dict[str, dict] = {
    "kl_paper": {"estimator": {"kl_direction": "paper", "kl_keypoint_reduction": "sum"}},
    "centres_measured": {"roi_jitter_samples": "configs/centre_error_mug_val.json"},
    "fine_center_grad": {"estimator": {"fine_center_grad": True}},
    "geometric": {"geometric_augment": {}},
    "registration": {"estimator": {"feature_registration": "strided"}},
}


VARIANTS: dict[str, dict] = {
    "kl_paper_beta3": {
        "estimator": {"kl_direction": "paper", "kl_keypoint_reduction": "sum", "beta3": 0.02}
    },
    "baseline_seed1": {"seed": 1},
    # issue 15: the paper's 0.5 cm fine cells, over the shipped 1.5 d (38^3 cells for the mug,
    # 13x the shipped 16^3) and over 1.0 d (25^3, 3.8x)
    "fine_05cm": {"estimator": {"fine_shape": None, "fine_spacing": 0.005}},
    "fine_05cm_1d": {
        "estimator": {"fine_shape": None, "fine_spacing": 0.005, "fine_range_factor": 1.0}
    },
}
"""Rows that vary a change (not part of ``all``)."""


def rows(centres_file: str, combine: list[str] = ()) -> dict[str, dict]:
    """Row name -> TrainConfig overrides (the baseline has none).

    Args:
        centres_file: the measured centre errors of ``centres_measured``.
        combine: extra rows ``NAME=change+change+...`` of names in :data:`CHANGES`.
    """
    ch = dict(CHANGES)
    ch["centres_measured"] = {"roi_jitter_samples": centres_file}
    out = {"baseline": {}, **ch, "all": merge_overrides({}, *ch.values()), **VARIANTS}
    for spec in combine:
        name, _, parts = spec.partition("=")
        names = [p for p in parts.split("+") if p]
        bad = sorted(set(names) - set(ch))
        if not name or not names or bad or name in out:
            raise SystemExit(
                f"--combine {spec!r}: expected NEW_NAME=change+change with changes in {list(ch)}"
            )
        out[name] = merge_overrides({}, *(ch[n] for n in names))
    return out


def _job(name: str, overrides: dict, args: argparse.Namespace) -> list[list[str]]:
    """The commands of one row: train (or resume), then evaluate."""
    run_dir = Path(args.runs) / name
    res_dir = Path(args.results) / name
    train_cmd = train_command(
        args.config, run_dir, overrides,
        {"steps": args.steps, "out_dir": str(run_dir), "progress": False},
    )  # fmt: skip
    cmds = [train_cmd] if train_cmd else []
    if not (res_dir / "results.json").exists():
        cmds.append([sys.executable, "scripts/evaluate_estimator.py",
                     "--checkpoint", str(run_dir / "estimator.pt"), "--data", *args.data,
                     "--out", str(res_dir), "--methods", "ours_coarse", "ours",
                     "--hard-cases", "0"])  # fmt: skip
    return cmds


def table(names: list[str], args: argparse.Namespace) -> str:
    """The markdown table of the evaluated rows against the baseline."""
    footer = f"{args.steps} steps per row, same seed, data and schedule ({args.config});"
    return ablation_table(
        names, Path(args.results), Path(args.runs), "baseline", args.n_boot, footer
    )


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", default="configs/estimator_fast.yaml")
    p.add_argument("--steps", type=int, default=2500)
    p.add_argument(
        "--data", nargs="+", default=["data/mug-wild/test", "data/mug-wild/test_occluded"]
    )
    p.add_argument(
        "--centres",
        default="configs/centre_error_mug_val.json",
        help="measured centre errors (scripts/measure_centre_error.py --json)",
    )
    p.add_argument("--runs", default="runs/ablation")
    p.add_argument("--results", default="results/ablation")
    p.add_argument("--rows", nargs="+", default=None, help="a subset of the rows, in this order")
    p.add_argument(
        "--combine", nargs="*", default=[], help="extra rows NAME=change+change (see above)"
    )
    p.add_argument("--parallel", type=int, default=2)
    p.add_argument("--table-only", action="store_true", help="only print the table")
    p.add_argument("--n-boot", type=int, default=2000)
    args = p.parse_args(argv)
    all_rows = rows(args.centres, args.combine)
    names = args.rows or list(all_rows)
    unknown = sorted(set(names) - set(all_rows))
    if unknown:
        raise SystemExit(f"--rows: unknown {unknown}; expected some of {list(all_rows)}")
    if not args.table_only:
        log_dir = Path("logs/ablation")
        log_dir.mkdir(parents=True, exist_ok=True)
        Path(args.results).mkdir(parents=True, exist_ok=True)
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # stop the running rows too
        run_queue({n: _job(n, all_rows[n], args) for n in names}, args.parallel, log_dir)
    text = table(["baseline", *[n for n in names if n != "baseline"]], args)
    print(text)
    atomic_write_text(Path(args.results) / "table.md", text)


if __name__ == "__main__":
    main()
