r"""Benchmark ``TwoViewEstimator`` in float32 and bf16: peaks, predict latency, training throughput.

In one run, on one process (use ``--threads 1`` on a shared machine):
  * the float32 and the bf16 matmul peaks (2048^3, the bf16 one on AMX-BF16 where present);
  * for each preset and precision: ``predict`` latency (median of ``--reps``; ``--paper-reps``
    for the paper preset), FLOPs of one predict (``torch.utils.flop_counter``), achieved
    GFLOP/s, and the 3D keypoint heads alone: time, GFLOP/s and the share of the bf16 peak
    (and of the float32 peak);
  * training throughput of the fast preset in pairs/s for both precisions, data loading
    included (``estimator.training.throughput``: PairDataset with augmentation, a
    DataLoader with ``--workers`` processes, forward, loss, backward, AdamW) on ``--data``;
    without data, one synthetic training step (no data loading) instead.
The measurements are ``estimator.benchmark``'s and ``estimator.training.throughput``'s.

Weights are random (or ``--checkpoint``); the segmentation bias is forced positive so the whole
pipeline runs (an untrained net would stop at ``found=False``).

Usage:
    .venv/bin/python scripts/bench_estimator.py --threads 1 [--presets fast paper] \
        [--checkpoint checkpoints/estimator-mug.pt] [--data data/mug/train --obj-id 8]
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np
import torch

from estimator import benchmark as eb
from estimator import precision as prec_lib
from estimator.loading import load_estimator
from estimator.model import EstimatorConfig
from estimator.training.throughput import train_throughput


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["fast", "paper"])
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"])
    parser.add_argument("--reps", type=int, default=30, help="predict calls timed per preset")
    parser.add_argument("--paper-reps", type=int, default=3, help="predict calls for 'paper'")
    parser.add_argument("--train-batch", type=int, default=4)
    parser.add_argument("--train-steps", type=int, default=20, help="timed training steps")
    parser.add_argument("--workers", type=int, default=1, help="data-loader processes")
    parser.add_argument("--data", default="data/mug/train", help="BOP split for throughput")
    parser.add_argument("--obj-id", type=int, default=8, help="object of --data (8: the mug)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: all)")
    parser.add_argument("--checkpoint", default=None, help="bench a saved fast model instead")
    parser.add_argument(
        "--pair-data", default="data/mug-wild/test", help="BOP split whose first pair the "
        "--checkpoint model is timed on"
    )  # fmt: skip
    parser.add_argument(
        "--profile",
        action="store_true",
        help="also print torch.profiler's top operators of a fast training step and predict",
    )
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    precisions = list(dict.fromkeys(prec_lib.resolve_precision(p) for p in args.precisions))
    peak = {"fp32": eb.matmul_peak()}
    if "bf16" in precisions:
        peak["bf16"] = eb.matmul_peak(dtype=torch.bfloat16)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, wall time")
    for p, v in peak.items():
        print(f"{p} matmul peak (2048^3, fastest of 10): {v:.1f} GFLOP/s")
    ref_peak = peak.get("bf16", peak["fp32"])
    print(
        f"\n{'preset':<6} {'prec':<5} {'size':>8} {'predict ms':>10} {'GFLOP':>7} {'GFLOP/s':>8}"
        f" {'3D ms':>6} {'3D GFLOP/s':>10} {'3D %bf16 peak':>13} {'3D %fp32 peak':>13}"
    )
    rng = np.random.default_rng(0)
    for preset in args.presets:
        base = load_estimator(args.checkpoint) if args.checkpoint else None
        if base is None or base.config.image_width != EstimatorConfig.preset(preset).image_width:
            base = eb.make_model(preset)  # --checkpoint is the fast preset's
        # a trained model finds nothing in random images (and stops after the localisation):
        # time it on a rendered pair; the untrained models find a forced whole-image mask
        pair = (
            eb.bench_pair(args.pair_data, base.config, rng)
            if args.checkpoint and base is not None and preset == "fast"
            else eb.random_inputs(base.config, rng)
        )
        reps = args.paper_reps if preset == "paper" else args.reps
        for p in precisions:
            model = base.set_precision(p)
            b = eb.bench_predict(model, pair, reps)
            t_heads = eb.heads_time(model, b.volumes, reps)
            g3d = b.heads_flops / t_heads / 1e9
            cfg = model.config
            print(
                f"{preset:<6} {p:<5} {cfg.image_width:>4}x{cfg.image_height:<3} "
                f"{b.predict_s * 1e3:>10.1f} {b.flops / 1e9:>7.2f} "
                f"{b.flops / b.predict_s / 1e9:>8.1f}"
                f" {t_heads * 1e3:>6.1f} {g3d:>10.1f} {100 * g3d / ref_peak:>12.0f}%"
                f" {100 * g3d / peak['fp32']:>12.0f}%"
                + ("" if b.found else "  (NOT FOUND: localisation only)"),
                flush=True,
            )
    print(
        "\n3D: the keypoint heads alone on the real volumes, useful FLOPs (a batch-1 head may "
        "run on a duplicated batch: TwoViewEstimator._head). bf16 predict runs the networks as "
        "bf16 copies with BatchNorm folded in (estimator.model.fused)."
    )
    print(f"\ntraining, fast preset, batch {args.train_batch}:")
    fast = eb.make_model("fast")
    rates = {}
    for p in precisions:
        model = copy.deepcopy(fast).set_precision(p)
        if Path(args.data).is_dir():
            r = train_throughput(
                model, [args.data], args.obj_id, args.train_batch, args.train_steps,
                num_workers=args.workers,
            )  # fmt: skip
            rates[p] = r.pairs_per_s
            print(
                f"  {p}: {r.pairs_per_s:.2f} pairs/s ({r.step_s * 1e3:.0f} ms/step, data loading "
                f"included, {args.workers} loader process(es), {r.steps} steps, {args.data})",
                flush=True,
            )
        else:
            dt = eb.train_step_time(model, args.train_batch, 5)
            rates[p] = args.train_batch / dt
            print(f"  {p}: {rates[p]:.2f} pairs/s (one synthetic step {dt * 1e3:.0f} ms; "
                  f"no data at {args.data}, so no data loading)")  # fmt: skip
    if "fp32" in rates and "bf16" in rates:
        print(f"  bf16 / fp32: {rates['bf16'] / rates['fp32']:.2f}x")
    if args.profile:
        _profile(fast, precisions, args.train_batch)
    print(f"\n({time.strftime('%Y-%m-%d %H:%M:%S')})")


def _profile(fast: torch.nn.Module, precisions: list[str], batch: int) -> None:
    """Where the time goes: torch.profiler's top operators (self CPU time)."""
    from torch.profiler import ProfilerActivity, profile

    pair = eb.random_inputs(fast.config, np.random.default_rng(0))
    for p in precisions:
        model = copy.deepcopy(fast).set_precision(p)
        jobs = {
            "training step": lambda m=model: eb.train_step_time(m, batch, 2),
            "predict": lambda m=model: [
                m.predict(pair.ref, pair.query, pair.K, pair.T_query_ref) for _ in range(5)
            ],
        }
        for name, job in jobs.items():
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                job()
            print(f"\n{p} {name}: top operators by self CPU time")
            print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))


if __name__ == "__main__":
    main()
