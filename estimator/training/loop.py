"""Training loop of the two-view estimator: AdamW, warmup + cosine, checkpoints, DDP.

One function, :func:`train`, driven by a :class:`~estimator.training.config.TrainConfig`.
It runs unchanged in one process or under ``torchrun --nproc_per_node=P``
(DistributedDataParallel; gloo on the CPU, nccl on CUDA; a ``DistributedSampler`` shards the
pairs; only rank 0 validates, writes and logs).

Files written under ``out_dir`` (all atomically, see :mod:`estimator.training.checkpoints`):

* ``last.pt``: the training checkpoint every ``ckpt_every`` steps (and at the end);
* ``best.pt``: the training checkpoint with the best validation ADD(-S) < 0.1d accuracy;
* ``estimator.pt``: the exported estimator (``TwoViewEstimator.save``, weights of ``best.pt``
  when there is one): the small file to ship and to load with ``TwoViewEstimator.load``;
* ``tb/``: TensorBoard scalars (every loss term, the learning rate, validation accuracy);
* ``train_config.yaml``: the config of the run.

``resume=True`` continues from ``last.pt`` (model, optimizer, scheduler, step, RNG states,
best score); a killed run loses at most ``ckpt_every`` steps. The configs stored there must
equal the current ones except for :data:`~estimator.training.config.RESUME_MAY_DIFFER`.
"""

from __future__ import annotations

import math
import os
import random
import time
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
import torch.distributed as dist
import yaml
from torch.utils.data import DataLoader, DistributedSampler

from estimator.data import PairDataset
from estimator.io import atomic_write_text, ensure_writable_dir
from estimator.model import EstimatorConfig, TwoViewEstimator
from estimator.objects import ObjectModel
from estimator.training.checkpoints import (
    atomic_torch_save,
    check_resume_compatible,
    init_from,
    load_checkpoint,
    remove_stale_temps,
    restore_rng_state,
    training_checkpoint,
)
from estimator.training.config import TrainConfig
from estimator.training.inputs import (
    SkipSampler,
    build_estimator,
    models_dir,
    split_scenes,
)
from estimator.training.step import train_step
from estimator.training.validation import ValResult, validate

__all__ = ["TrainResult", "lr_factor", "train"]


def kept_mean_add(ckpt: dict) -> float:
    """The best validation's mean ADD(-S) a checkpoint kept; ``inf`` where there is none.

    Checkpoints from before the tie-breaker lack it, and those written before
    ``validation.mean_found`` may hold NaN (a plain mean over pairs one of which had no
    pose): NaN never compares as better, so it would freeze the best checkpoint on resume.
    """
    kept = float(ckpt.get("best_mean_add", math.inf))
    return math.inf if math.isnan(kept) else kept


def is_better(accuracy: float, mean_add: float, best: float, best_add: float) -> bool:
    """Whether a validation beats the best so far.

    Higher accuracy wins; the same accuracy with a lower mean ADD(-S) wins too, so a run
    still at 0 % keeps its improving checkpoints instead of its first.

    Example:
        >>> is_better(0.0, 0.05, 0.0, 0.09), is_better(0.2, 0.5, 0.1, 0.01)
        (True, True)
        >>> is_better(0.1, 0.5, 0.1, 0.4)
        False
    """
    if accuracy != accuracy:  # NaN: no validation pairs
        return False
    return accuracy > best or (accuracy == best and mean_add < best_add)


def lr_factor(step: int, warmup_steps: int, total_steps: int, min_ratio: float) -> float:
    """Multiplier of the peak LR at ``step``: linear warmup, then cosine to ``min_ratio``.

    Args:
        step: optimizer steps done (0-based).
        warmup_steps: warmup length.
        total_steps: steps of the whole run.
        min_ratio: the final multiplier.

    Returns:
        The multiplier in [0, 1].
    """
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    span = max(1, total_steps - warmup_steps)
    progress = min(1.0, (step - warmup_steps) / span)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


class TrainResult(NamedTuple):
    """What a run did.

    Attributes:
        start_step: step the run started from (0, or the resumed checkpoint's step).
        final_step: step reached.
        best_accuracy: best validation accuracy (-1 when never validated).
        best_step: step of the best accuracy (-1 when never validated).
        last_val: the last validation, or None.
        out_dir: the output folder.
        seconds_per_step: mean wall time of an optimizer step in this run (rank 0).
    """

    start_step: int
    final_step: int
    best_accuracy: float
    best_step: int
    last_val: ValResult | None
    out_dir: Path
    seconds_per_step: float


def _device(cfg: TrainConfig, local_rank: int) -> torch.device:
    if cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise ValueError("device: 'cuda' requested but CUDA is not available")
        return torch.device("cuda", local_rank % torch.cuda.device_count())
    return torch.device("cpu")


# ----------------------------------------------------------------------------- train


def train(cfg: TrainConfig, resume: bool = False) -> TrainResult:
    """Train the estimator (single process or under ``torchrun``).

    Args:
        cfg: the run's settings.
        resume: continue from ``<out_dir>/last.pt`` (error when it is missing or its config
            differs); False with an existing ``last.pt`` is an error too (nothing overwritten).

    Returns:
        TrainResult (on every rank; the scores are rank 0's).
    """
    distributed = "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1
    rank = int(os.environ.get("RANK", 0)) if distributed else 0
    world = int(os.environ.get("WORLD_SIZE", 1)) if distributed else 1
    local_rank = int(os.environ.get("LOCAL_RANK", 0)) if distributed else 0
    device = _device(cfg, local_rank)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    own_group = False
    if distributed and not dist.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group(backend)
        own_group = True
    try:
        return _train(cfg, resume, rank, world, device, distributed)
    finally:
        if own_group:
            dist.destroy_process_group()


def _train(cfg, resume, rank, world, device, distributed) -> TrainResult:
    out = Path(cfg.out_dir)
    last_path, best_path = out / "last.pt", out / "best.pt"
    if rank == 0:
        ensure_writable_dir(out, "out_dir")  # a clear error before any work
        remove_stale_temps(out)
    if not resume and last_path.exists():
        raise ValueError(
            f"out_dir: {last_path} exists; pass resume=True (--resume) or a new out_dir"
        )
    if resume and not last_path.exists():
        raise ValueError(f"resume: no checkpoint at {last_path}")

    random.seed(cfg.seed + rank)
    np.random.seed(cfg.seed + rank)
    torch.manual_seed(cfg.seed)  # same init on every rank (DDP also broadcasts it)
    train_scenes, val_scenes = split_scenes(cfg)
    obj = ObjectModel.from_bop(models_dir(cfg), cfg.obj_id)
    base = EstimatorConfig.preset(cfg.preset, **dict(cfg.estimator))
    with warnings.catch_warnings():  # the calibration's view of the data, at the network size
        if cfg.skip_bad:
            warnings.simplefilter("default")
        probe = PairDataset(
            train_scenes, cfg.obj_id, (base.image_width, base.image_height), skip_bad=cfg.skip_bad
        )
    if len(probe) == 0:
        raise ValueError(f"data: no pairs of obj_id {cfg.obj_id} in {list(cfg.data)}")
    factor = None
    if cfg.roi and "size_depth_factor" not in cfg.estimator:  # calibrated on the training data
        factor = probe.size_depth_factor(float(obj.diameter))
    model = build_estimator(cfg, obj, probe.mean_object_depth, factor).to(device)
    if model.feature_net.front is not None and not resume:  # a new run starts from ImageNet
        model.feature_net.front.load_imagenet_weights()  # (init_from may then replace it)
    if cfg.init_from and not resume:  # a resumed run has its weights in last.pt
        widened, differ = init_from(model, cfg.init_from)
        if rank == 0:
            print(f"init_from {cfg.init_from}: widened {widened or 'nothing'}", flush=True)
            differ = [k for k in differ if k != "query_fusion"]  # the widening itself
            if differ:
                warnings.warn(
                    f"init_from: the source's estimator config differs in {differ}", stacklevel=2
                )
    model.set_precision(cfg.precision)  # convolutions in bf16 where supported (autocast)
    torch.manual_seed(cfg.seed + 1 + rank)  # distinct augmentation/jitter streams per rank
    est_cfg = model.config
    size = (est_cfg.image_width, est_cfg.image_height)
    spec = model.roi_spec if cfg.roi else None
    jitter = cfg.roi_jitter()
    train_ds = PairDataset(
        train_scenes, cfg.obj_id, size, cfg.augment, skip_bad=cfg.skip_bad, roi=spec,
        roi_jitter=jitter, geometric=cfg.geometric(), augment_config=cfg.photometric(),
        extra_queries=cfg.extra_queries,
    )  # fmt: skip
    val_loader = None
    if val_scenes and rank == 0:  # the RoI from the true mask without jitter
        val_ds = PairDataset(val_scenes, cfg.obj_id, size, False, skip_bad=cfg.skip_bad, roi=spec)
        n = min(len(val_ds), cfg.val_max_pairs)
        idx = np.linspace(0, len(val_ds) - 1, n).round().astype(int).tolist() if n else []
        val_loader = DataLoader(torch.utils.data.Subset(val_ds, idx), batch_size=cfg.batch_size)

    trainable = [p for p in model.parameters() if p.requires_grad]  # not a frozen encoder
    optimizer = torch.optim.AdamW(trainable, lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps, cfg.min_lr_ratio)
    )
    step, best, best_step, best_add = 0, -1.0, -1, math.inf
    if resume:
        ckpt = load_checkpoint(last_path, map_location="cpu")
        check_resume_compatible(ckpt, cfg, est_cfg)
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
        step, best, best_step = (
            int(ckpt["step"]),
            float(ckpt["best_metric"]),
            int(ckpt["best_step"]),
        )
        best_add = kept_mean_add(ckpt)
        restore_rng_state(ckpt["rng"])  # rank 0's states
        if distributed:  # distinct augmentation streams per rank after the restore
            torch.manual_seed(cfg.seed + 1 + rank + 7919 * step)
    start_step = step
    ddp = model
    if distributed:
        ddp = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )
    sampler = DistributedSampler(
        train_ds, num_replicas=world, rank=rank, shuffle=True, seed=cfg.seed, drop_last=True
    )
    steps_per_epoch = len(sampler) // cfg.batch_size
    if steps_per_epoch < 1:
        raise ValueError(
            f"batch_size: {cfg.batch_size} x {world} processes exceeds the {len(train_ds)} pairs"
        )

    writer = bar = None
    if rank == 0:
        from torch.utils.tensorboard import SummaryWriter

        # what was logged after last.pt is stale; what was logged at its step (the validation
        # and the losses before it was written) is kept
        writer = SummaryWriter(str(out / "tb"), purge_step=step + 1 if resume else None)
        atomic_write_text(out / "train_config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
        if cfg.progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.steps, initial=step, desc="train", dynamic_ncols=True)
    last_val: ValResult | None = None
    t_steps, n_timed = 0.0, 0
    ddp.train()
    while step < cfg.steps:
        epoch, skip = divmod(step, steps_per_epoch)
        sampler.set_epoch(epoch)
        loader = DataLoader(
            train_ds,
            batch_size=cfg.batch_size,
            sampler=SkipSampler(sampler, skip * cfg.batch_size),
            num_workers=cfg.num_workers,
            drop_last=True,
            persistent_workers=False,
        )
        for batch in loader:
            t0 = time.perf_counter()
            terms, gnorm = train_step(
                model, ddp, optimizer, batch, device, cfg.center_jitter_m, cfg.grad_clip
            )
            scheduler.step()
            step += 1
            t_steps += time.perf_counter() - t0
            n_timed += 1
            if rank == 0:
                vals = {k: float(v.detach()) for k, v in terms._asdict().items()}
                if step % cfg.log_every == 0 or step == cfg.steps:
                    for k, v in vals.items():
                        writer.add_scalar(f"train/{k}", v, step)
                    writer.add_scalar("train/lr", scheduler.get_last_lr()[0], step)
                    writer.add_scalar("train/grad_norm", float(gnorm), step)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(
                        {k: f"{v:.3g}" for k, v in vals.items() if k in _BAR_TERMS}, refresh=False
                    )
            if step % cfg.val_every == 0 or step == cfg.steps:
                if rank == 0 and val_loader is not None:
                    last_val = validate(model, val_loader, device)
                    writer.add_scalar("val/add_accuracy", last_val.accuracy, step)
                    writer.add_scalar("val/add_accuracy_coarse", last_val.accuracy_coarse, step)
                    writer.add_scalar("val/mean_add", last_val.mean_add, step)
                    for k, v in last_val.losses.items():
                        writer.add_scalar(f"val/{k}", v, step)
                    writer.flush()  # a run killed before the next flush keeps this point
                    if is_better(last_val.accuracy, last_val.mean_add, best, best_add):
                        best, best_step, best_add = last_val.accuracy, step, last_val.mean_add
                        atomic_torch_save(
                            training_checkpoint(
                                model, optimizer, scheduler, step, best, best_step, cfg, best_add
                            ),
                            best_path,
                        )
                    if bar is not None:
                        bar.write(
                            f"step {step}: val ADD(-S)<0.1d {last_val.accuracy:.3f} "
                            f"(coarse {last_val.accuracy_coarse:.3f}, best {best:.3f})"
                        )
                if distributed:
                    dist.barrier()
            if step % cfg.ckpt_every == 0 or step == cfg.steps:
                if rank == 0:
                    atomic_torch_save(
                        training_checkpoint(
                            model, optimizer, scheduler, step, best, best_step, cfg, best_add
                        ),
                        last_path,
                    )
                if distributed:
                    dist.barrier()
            if step >= cfg.steps:
                break
    if rank == 0:
        if bar is not None:
            bar.close()
        export = model
        if best_path.exists():  # the run's config: its calibrated prior depth and size factor
            export = TwoViewEstimator(est_cfg, obj)
            export.load_state_dict(load_checkpoint(best_path)["model"])
        export.save(out / "estimator.pt")
        writer.flush()
        writer.close()
    if distributed:
        dist.barrier()
    return TrainResult(start_step, step, best, best_step, last_val, out, t_steps / max(1, n_timed))


_BAR_TERMS = ("total", "pose_fine", "keypoint_fine", "seg", "vertex")
