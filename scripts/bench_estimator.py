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

The weights are random (or ``--checkpoint``); the segmentation bias is forced positive so the
full pipeline runs (an untrained net would stop at ``found=False``).

Usage:
    .venv/bin/python scripts/bench_estimator.py [--presets fast paper] [--reps 30]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import NamedTuple

import numpy as np
import torch
import trimesh
from torch.utils.flop_counter import FlopCounterMode

from estimator import geometry, volume
from estimator.features import ViewFeatures, normalize_rgb
from estimator.model import EstimatorConfig, EstimatorInput, EstimatorTargets, TwoViewEstimator
from estimator.objects import ObjectModel

CLOCK = time.perf_counter  # --cpu-time switches to time.process_time


def median_time(fn, reps: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t0 = CLOCK()
        fn()
        times.append(CLOCK() - t0)
    return statistics.median(times)


def matmul_peak(n: int = 2048, reps: int = 10) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    with torch.inference_mode():
        dt = median_time(lambda: a @ b, reps)
    return 2 * n**3 / dt / 1e9


def make_model(
    preset: str, checkpoint: str | None, object_model: ObjectModel | None = None
) -> TwoViewEstimator:
    """A saved model, or an untrained one (seed 0) for ``preset`` whose mask is never empty.

    Args:
        preset: ``EstimatorConfig.preset`` name (ignored with ``checkpoint``).
        checkpoint: an exported ``TwoViewEstimator`` file, or None for untrained weights.
        object_model: the untrained model's object (default: a 10 x 8 x 6 cm box).
    """
    if checkpoint:
        return TwoViewEstimator.load(checkpoint)
    obj = object_model
    if obj is None:
        obj = ObjectModel.from_mesh(trimesh.creation.box(extents=(0.1, 0.08, 0.06)), name="box")
    torch.manual_seed(0)
    model = TwoViewEstimator(EstimatorConfig.preset(preset), obj).eval()
    with torch.no_grad():
        model.feature_net.seg_head.bias.fill_(10.0)  # a non-empty mask: run every stage
    return model


def inputs(cfg: EstimatorConfig, rng: np.random.Generator):
    W, H = cfg.image_width, cfg.image_height
    ref = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    query = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    f = 0.9 * W
    K = np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1.0]])
    T = np.eye(4)
    T[0, 3] = -0.1
    return ref, query, K, T


def head_volumes(model: TwoViewEstimator, ref, query, K, T):
    """The coarse and fine volumes predict builds (fine at the coarse estimate's centre)."""
    with torch.inference_mode():
        feats = model.feature_net(normalize_rgb(np.stack([ref, query])))
        r, q = ViewFeatures(*(x[:1] for x in feats)), ViewFeatures(*(x[1:] for x in feats))
        K_t = torch.as_tensor(K, dtype=torch.float32)[None]
        T_t = torch.as_tensor(T, dtype=torch.float32)[None]
        out = model.forward_features(r, q, K_t, T_t)
        views = [
            ([r.full, r.quarter, torch.sigmoid(r.seg_logits)], K_t, torch.eye(4)[None]),
            ([q.full, q.quarter, torch.sigmoid(q.seg_logits)], K_t, T_t),
        ]
        vols = [volume.build_volume(views, model.image_size, out.coarse.cells)]
        if out.fine is not None:
            vols.append(volume.build_volume(views, model.image_size, out.fine.cells))
    return vols


def heads_time(model: TwoViewEstimator, vols: list[torch.Tensor], reps: int) -> float:
    """Median seconds of the 3D keypoint heads on the given volumes (as predict runs them)."""
    heads = [model.coarse_head] + ([model.fine_head] if model.fine_head is not None else [])

    def run():
        with torch.inference_mode():
            for head, vol in zip(heads, vols, strict=True):
                model._head(head, vol)

    return median_time(run, reps, warmup=2)


def flops_of(model: TwoViewEstimator, ref, query, K, T, vols) -> tuple[int, int, int]:
    """FLOPs of one predict: (total executed, 3D heads executed, 3D heads useful).

    "Executed" counts what ran: a batch-1 head may run on a duplicated batch of 2 (see
    ``TwoViewEstimator._head``); "useful" counts the heads on the batch-1 volumes.
    """
    counter = FlopCounterMode(display=False)
    with counter:
        model.predict(ref, query, K, T)
    counts = counter.get_flop_counts()
    total = sum(counts.get("Global", {}).values())
    heads = sum(counts.get("KeypointHead", {}).values())  # both heads (keyed by class name)
    useful = FlopCounterMode(display=False)
    with useful, torch.inference_mode():
        model.coarse_head(vols[0])
        if model.fine_head is not None:
            model.fine_head(vols[1])
    return int(total), int(heads), int(sum(useful.get_flop_counts()["Global"].values()))


class PredictBench(NamedTuple):
    """Latency and FLOPs of one ``predict``.

    Attributes:
        predict_s: median wall (or CPU, ``--cpu-time``) seconds of one ``predict`` call.
        flops: useful FLOPs of one predict (3D heads counted on the batch-1 volumes).
        heads_flops: useful FLOPs of the 3D keypoint heads.
        heads_flops_executed: FLOPs the 3D heads executed (a duplicated batch counts twice).
    """

    predict_s: float
    flops: int
    heads_flops: int
    heads_flops_executed: int


def bench_predict(
    model: TwoViewEstimator, ref, query, K, T, reps: int, warmup: int = 2
) -> tuple[PredictBench, list[torch.Tensor]]:
    """Time ``model.predict(ref, query, K, T)`` and count its FLOPs.

    Args:
        model: the estimator (eval mode).
        ref: (H, W, 3) uint8 reference image.
        query: (H, W, 3) uint8 query image.
        K: (3, 3) intrinsics of the images.
        T: (4, 4) ``T_query_ref``, metres.
        reps: timed calls (the median is reported).
        warmup: untimed calls first.

    Returns:
        (the measurements, the coarse [and fine] volumes, for :func:`heads_time`).
    """
    t_pred = median_time(lambda: model.predict(ref, query, K, T), reps, warmup=warmup)
    vols = head_volumes(model, ref, query, K, T)
    total, heads, useful = flops_of(model, ref, query, K, T, vols)
    return PredictBench(t_pred, total - heads + useful, useful, heads), vols


def train_step_time(model: TwoViewEstimator, batch: int, reps: int) -> float:
    cfg = model.config
    W, H = cfg.image_width, cfg.image_height
    f = 0.9 * W
    K = torch.tensor([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1.0]]).expand(batch, 3, 3)
    T_q = torch.eye(4).repeat(batch, 1, 1)
    T_q[:, 0, 3] = -0.1
    T_gt = torch.eye(4).repeat(batch, 1, 1)
    T_gt[:, 2, 3] = cfg.prior_depth
    center = geometry.transform_points(T_gt, model.keypoints_obj[-1:].expand(batch, 1, 3))[:, 0]
    inp = EstimatorInput(
        torch.randn(batch, 3, H, W), torch.randn(batch, 3, H, W), K, T_q, center + 0.02
    )
    tgt = EstimatorTargets(T_gt, torch.rand(batch, H, W) > 0.7, torch.rand(batch, H, W) > 0.7)
    model.train()

    def step():
        model.zero_grad(set_to_none=True)
        model.loss(model(inp), tgt).total.backward()

    dt = median_time(step, reps, warmup=2)
    model.eval()
    return dt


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
    if args.cpu_time:
        global CLOCK
        CLOCK = time.process_time
    if args.threads:
        torch.set_num_threads(args.threads)
    peak = matmul_peak()
    clock = "process CPU time" if args.cpu_time else "wall time"
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, timed by {clock}")
    print(f"float32 matmul peak (2048^3, median of 10): {peak:.1f} GFLOP/s\n")
    header = (
        f"{'preset':<7} {'size':>8} {'coarse':>9} {'fine':>9} {'reps':>4} {'predict ms':>10} "
        f"{'GFLOP':>6} {'GFLOP/s':>7} {'3D GFLOP':>13} {'3D ms':>6} {'3D GFLOP/s':>13} "
        f"{'3D %peak':>13}"
    )
    print(header)
    rng = np.random.default_rng(0)
    for preset in args.presets:
        model = make_model(preset if not args.checkpoint else "fast", args.checkpoint)
        cfg = model.config
        ref, query, K, T = inputs(cfg, rng)
        reps = args.paper_reps if preset == "paper" else args.reps
        bench, vols = bench_predict(model, ref, query, K, T, reps)
        t_pred, useful_total = bench.predict_s, bench.flops
        useful, heads = bench.heads_flops, bench.heads_flops_executed
        t_heads = heads_time(model, vols, reps)
        fine = "x".join(map(str, model.fine_shape)) if cfg.use_fine else "-"
        pair = lambda a, b: f"{a:.1f} / {b:.1f}"  # noqa: E731
        pct = lambda a, b: f"{100 * a / peak:.0f}% / {100 * b / peak:.0f}%"  # noqa: E731
        print(
            f"{preset:<7} {cfg.image_width:>4}x{cfg.image_height:<3} "
            f"{'x'.join(map(str, cfg.coarse_shape)):>9} {fine:>9} {reps:>4} "
            f"{t_pred * 1e3:>10.1f} {useful_total / 1e9:>6.2f} {useful_total / t_pred / 1e9:>7.1f} "
            f"{pair(useful / 1e9, heads / 1e9):>13} {t_heads * 1e3:>6.1f} "
            f"{pair(useful / t_heads / 1e9, heads / t_heads / 1e9):>13} "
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
        model = make_model("fast", None)
        dt = train_step_time(model, args.train_batch, args.train_reps)
        print(
            f"\nfast preset training step (forward + loss + backward), batch {args.train_batch}: "
            f"{dt * 1e3:.0f} ms (median of {args.train_reps})"
        )


if __name__ == "__main__":
    main()
