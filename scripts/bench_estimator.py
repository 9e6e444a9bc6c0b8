"""Benchmark ``TwoViewEstimator``: predict latency, FLOPs, achieved GFLOP/s vs the matmul peak.

For each preset, at the preset's own image size:
  * ``predict`` latency (median of ``--reps`` calls after warm-up; the paper preset uses
    ``--paper-reps``, it is much slower);
  * FLOPs of one ``predict``-equivalent forward with ``torch.utils.flop_counter.FlopCounterMode``
    (total, and the part in the 3D keypoint heads, i.e. the Conv3d layers);
  * achieved GFLOP/s overall (FLOPs / predict latency) and in the 3D heads (their FLOPs /
    their own median time on the real volumes);
  * one training step (forward + loss + backward, batch ``--train-batch``) for the fast preset.
Once per run: this machine's float32 matmul peak (2048 x 2048 matmuls, torch's thread count).
The measurements are ``estimator.benchmark``'s.

The weights are random (or ``--checkpoint``); the segmentation bias is forced positive so the
full pipeline runs (an untrained net would stop at ``found=False``).

Usage:
    .venv/bin/python scripts/bench_estimator.py [--presets fast paper] [--reps 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from estimator import benchmark as eb
from estimator.loading import load_estimator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["fast", "paper"])
    parser.add_argument("--reps", type=int, default=30, help="predict calls timed per preset")
    parser.add_argument("--paper-reps", type=int, default=5, help="predict calls for 'paper'")
    parser.add_argument("--train-batch", type=int, default=4)
    parser.add_argument("--train-reps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: all)")
    parser.add_argument("--checkpoint", default=None, help="bench a saved model instead")
    parser.add_argument(
        "--cpu-time",
        action="store_true",
        help="time with process CPU time instead of wall time (stable when other jobs share "
        "the cores; use with --threads 1, where CPU time = the time of one dedicated core)",
    )
    args = parser.parse_args()
    clock = time.process_time if args.cpu_time else time.perf_counter
    if args.threads:
        torch.set_num_threads(args.threads)
    peak = eb.matmul_peak(clock=clock)
    clock_name = "process CPU time" if args.cpu_time else "wall time"
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, timed by {clock_name}")
    print(f"float32 matmul peak (2048^3, median of 10): {peak:.1f} GFLOP/s\n")
    header = (
        f"{'preset':<7} {'size':>8} {'coarse':>9} {'fine':>9} {'reps':>4} {'predict ms':>10} "
        f"{'GFLOP':>6} {'GFLOP/s':>7} {'3D GFLOP':>13} {'3D ms':>6} {'3D GFLOP/s':>13} "
        f"{'3D %peak':>13}"
    )
    print(header)
    rng = np.random.default_rng(0)
    for preset in args.presets:
        if args.checkpoint:
            model = load_estimator(args.checkpoint)
        else:
            model = eb.make_model(preset)
        cfg = model.config
        pair = eb.random_inputs(cfg, rng)
        reps = args.paper_reps if preset == "paper" else args.reps
        b = eb.bench_predict(model, pair, reps, clock=clock)
        t_pred, useful_total = b.predict_s, b.flops
        useful, heads = b.heads_flops, b.heads_flops_executed
        t_heads = eb.heads_time(model, b.volumes, reps, clock=clock)
        fine = "x".join(map(str, model.fine_shape)) if cfg.use_fine else "-"
        pair_ = lambda a, b: f"{a:.1f} / {b:.1f}"  # noqa: E731
        pct = lambda a, b: f"{100 * a / peak:.0f}% / {100 * b / peak:.0f}%"  # noqa: E731
        print(
            f"{preset:<7} {cfg.image_width:>4}x{cfg.image_height:<3} "
            f"{'x'.join(map(str, cfg.coarse_shape)):>9} {fine:>9} {reps:>4} "
            f"{t_pred * 1e3:>10.1f} {useful_total / 1e9:>6.2f} {useful_total / t_pred / 1e9:>7.1f} "
            f"{pair_(useful / 1e9, heads / 1e9):>13} {t_heads * 1e3:>6.1f} "
            f"{pair_(useful / t_heads / 1e9, heads / t_heads / 1e9):>13} "
            f"{pct(useful / t_heads / 1e9, heads / t_heads / 1e9):>13}",
            flush=True,
        )
    print(
        "\n3D columns: useful / executed. A batch-1 keypoint head whose narrowest layer has "
        "C * D * H <= 20480 runs on a duplicated batch of 2 (PyTorch picks oneDNN only then; "
        "see TwoViewEstimator._head), so its executed FLOPs are twice the useful ones. "
        "GFLOP and GFLOP/s (whole predict) count useful FLOPs."
    )
    if "fast" in args.presets and not args.checkpoint:
        model = eb.make_model("fast")
        dt = eb.train_step_time(model, args.train_batch, args.train_reps, clock=clock)
        print(
            f"\nfast preset training step (forward + loss + backward), batch {args.train_batch}: "
            f"{dt * 1e3:.0f} ms (median of {args.train_reps})"
        )


if __name__ == "__main__":
    main()
