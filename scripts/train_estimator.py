"""Train the two-view estimator from a YAML config (see estimator/training/).

Usage:
    python scripts/train_estimator.py --config configs/estimator_fast.yaml [--resume] [k=v ...]
    torchrun --nproc_per_node=2 scripts/train_estimator.py --config ... (DDP, unchanged)

Overrides are TrainConfig fields, values parsed as YAML (``steps=200 data=[a/train,b/train]``).
"""

from __future__ import annotations

import argparse
import os
import sys

from estimator.io import parse_setting
from estimator.training import load_config, train


def parse_overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        try:
            key, value = parse_setting(item)
        except ValueError as e:
            raise SystemExit(f"override {item!r}: {e}") from None
        out[key] = value
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--config", required=True, help="YAML file of TrainConfig fields")
    parser.add_argument("--resume", action="store_true", help="continue from <out_dir>/last.pt")
    parser.add_argument(
        "overrides", nargs="*", help="TrainConfig fields as key=value (YAML values)"
    )
    args = parser.parse_args(argv)
    cfg = load_config(args.config, parse_overrides(args.overrides))
    result = train(cfg, resume=args.resume)
    if int(os.environ.get("RANK", "0")) != 0:
        return 0
    print(
        f"start_step={result.start_step} final_step={result.final_step} "
        f"best_accuracy={result.best_accuracy:.4f} best_step={result.best_step} "
        f"seconds_per_step={result.seconds_per_step:.3f} out_dir={result.out_dir}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
