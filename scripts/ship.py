"""Copy a trained model into ``checkpoints/`` and record its hash and provenance.

    python scripts/ship.py runs/estimator-fast-mug-4k/estimator.pt checkpoints/estimator-mug.pt \
        --command "python scripts/train_estimator.py --config configs/estimator_fast.yaml" \
        --config configs/estimator_fast.yaml --seed 0 --wall-time-s 2400

The copy is atomic, and ``checkpoints/manifest.json`` gets the file's SHA-256, size, the
command, config, seed, wall time and machine; ``TwoViewEstimator.load`` and the demo refuse a
shipped file whose hash no longer matches.

With ``--localisation``, ``--localisation-scale`` or ``--depth-hypotheses`` an exported
estimator is written with those run-time settings stored in it (the weights unchanged;
``estimator.model.checkpoint``), so that it runs with them unless told otherwise, and the
manifest records them as ``run_settings``:

    python scripts/ship.py checkpoints/candidates/estimator-realism-lmo-glue.pt \
        checkpoints/estimator-real-lmo-glue.pt --command "..." \
        --localisation two-view-components --localisation-scale 1 2 3 \
        --depth-hypotheses 0.5 0.7 1.0 1.4 2.0
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
from pathlib import Path

from estimator import manifest
from estimator.io import atomic_write
from estimator.run_options import add_run_options, run_options


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("source", type=Path)
    p.add_argument("dest", type=Path)
    p.add_argument("--command", required=True, help="the command that produced the file")
    p.add_argument("--config", default=None, help="its config file")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--wall-time-s", type=float, default=None)
    p.add_argument("--note", action="append", default=[], help="key=value facts (repeatable)")
    add_run_options(p, precision=False, localisation=True, depth_hypotheses=True)
    args = p.parse_args(argv)
    if not args.source.is_file():
        p.error(f"source: no file at {args.source}")
    extra = {}
    for item in args.note:
        key, sep, value = item.partition("=")
        if not sep:
            p.error(f"--note: expected key=value, got {item!r}")
        extra[key] = value
    settings = run_options(p, args)
    if settings:
        from estimator.model.checkpoint import stored_run_settings
        from estimator.model.network import TwoViewEstimator

        try:
            model = TwoViewEstimator.load(args.source).set_run_settings(**settings)
        except ValueError as e:
            p.error(str(e))
        model.save(args.dest)  # atomic
        extra["run_settings"] = stored_run_settings(model)
    else:
        with open(args.source, "rb") as src:
            atomic_write(args.dest, lambda f: shutil.copyfileobj(src, f))
    machine = f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}"
    entry = manifest.record(
        args.dest,
        command=args.command,
        config=args.config,
        seed=args.seed,
        wall_time_s=args.wall_time_s,
        machine=machine,
        source=str(args.source),
        **extra,
    )
    print(f"{args.dest}: sha256 {entry['sha256'][:16]}..., {entry['bytes'] / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
