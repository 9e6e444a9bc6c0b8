"""Training loop of the two-view estimator: AdamW, warmup + cosine, checkpoints, DDP.

One function, :func:`train`, driven by a :class:`TrainConfig` (a frozen dataclass, loaded
from YAML by :func:`load_config`). It runs unchanged in one process or under
``torchrun --nproc_per_node=P`` (DistributedDataParallel; gloo on the CPU, nccl on CUDA; a
``DistributedSampler`` shards the pairs; only rank 0 validates, writes and logs).

Files written under ``out_dir`` (all atomically, see :mod:`estimator.checkpoint`):

* ``last.pt``: the training checkpoint every ``ckpt_every`` steps (and at the end);
* ``best.pt``: the training checkpoint with the best validation ADD(-S) < 0.1d accuracy;
* ``estimator.pt``: the exported estimator (``TwoViewEstimator.save``, weights of ``best.pt``
  when there is one): the small file to ship and to load with ``TwoViewEstimator.load``;
* ``tb/``: TensorBoard scalars (every loss term, the learning rate, validation accuracy);
* ``train_config.yaml``: the config of the run.

``resume=True`` continues from ``last.pt`` (model, optimizer, scheduler, step, RNG states,
best score); a killed run loses at most ``ckpt_every`` steps. The configs stored there must
equal the current ones except for :data:`RESUME_MAY_DIFFER`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
import time
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.distributed as dist
import yaml
from torch.utils.data import DataLoader, DistributedSampler, Sampler

from estimator import bop, metrics
from estimator.checkpoint import (
    atomic_torch_save,
    capture_rng_state,
    ensure_writable_dir,
    load_checkpoint,
    remove_stale_temps,
    restore_rng_state,
)
from estimator.data import PairDataset
from estimator.features import IMAGENET_MEAN, IMAGENET_STD
from estimator.model import EstimatorConfig, EstimatorInput, EstimatorTargets, TwoViewEstimator
from estimator.objects import ObjectModel

__all__ = [
    "RESUME_MAY_DIFFER",
    "TrainConfig",
    "TrainResult",
    "ValResult",
    "batch_to_model",
    "build_estimator",
    "load_config",
    "lr_factor",
    "train",
    "validate",
]

CKPT_FORMAT = "stereopose.train/1"

RESUME_MAY_DIFFER = frozenset(
    {
        "num_workers",
        "threads",
        "device",
        "log_every",
        "progress",
        "out_dir",
        "val_every",
        "ckpt_every",
    }
)
"""TrainConfig fields that may change between a run and its resumption (they do not change
what is learned); any other difference is a ``ValueError`` naming the fields."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs (paths relative to the working directory)."""

    data: tuple[str, ...] = ()
    """BOP split folders (or scene folders) with the training pairs, e.g. ``data/mug/train``."""
    val_data: tuple[str, ...] = ()
    """BOP folders for validation; empty: the last ``val_scenes`` scenes of ``data``."""
    val_scenes: int = 2
    """Scenes of ``data`` reserved for validation when ``val_data`` is empty."""
    val_max_pairs: int = 48
    """At most this many validation pairs (evenly spaced over the held-out pairs)."""
    models_dir: str = ""
    """BOP ``models`` folder of the object; empty: ``<data[0]>/../models``."""
    obj_id: int = 1
    """BOP id of the target object."""
    preset: str = "fast"
    """``EstimatorConfig.preset`` name ("fast", "paper", "tiny")."""
    estimator: Mapping[str, Any] = field(default_factory=dict)
    """Overrides of EstimatorConfig fields; ``prior_depth`` defaults to the training pairs' mean
    object depth (the paper's rule) unless given here."""
    steps: int = 3000
    """Optimizer steps in total."""
    batch_size: int = 4
    """Pairs per optimizer step, per process."""
    lr: float = 1e-3
    """Peak learning rate of AdamW."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    warmup_steps: int = 100
    """Linear warmup from 0 to ``lr`` over this many steps."""
    min_lr_ratio: float = 0.05
    """The cosine decays from ``lr`` to ``min_lr_ratio * lr`` at ``steps``."""
    grad_clip: float = 5.0
    """Gradient norm clipping (L2 over all parameters); 0 disables it."""
    center_jitter_m: float = 0.03
    """Std (metres, per axis) of the jitter added to the training initial centre (the ground-truth
    mask centroid unprojected at ``prior_depth``, as at test time with a perfect mask)."""
    val_every: int = 250
    """Validate every this many steps (and at the end)."""
    ckpt_every: int = 100
    """Write ``last.pt`` every this many steps (and at the end)."""
    log_every: int = 10
    """TensorBoard training scalars every this many steps."""
    out_dir: str = "runs/estimator"
    """Output folder (checkpoints, TensorBoard, exported estimator)."""
    seed: int = 0
    """Seed of the model init, the data order and the augmentation."""
    num_workers: int = 0
    """DataLoader worker processes per training process."""
    augment: bool = True
    """Photometric augmentation of the training images."""
    skip_bad: bool = False
    """Skip corrupt or missing dataset files with a counted warning instead of failing."""
    threads: int = 2
    """``torch.set_num_threads`` per process (0: leave torch's default)."""
    device: str = "auto"
    """"auto" (CUDA when present), "cpu" or "cuda"."""
    progress: bool = True
    """Show a tqdm progress bar (rank 0)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", tuple(str(d) for d in self.data))
        object.__setattr__(self, "val_data", tuple(str(d) for d in self.val_data))
        object.__setattr__(self, "estimator", dict(self.estimator))
        for name in ("steps", "batch_size", "val_every", "ckpt_every", "log_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected a positive int, got {getattr(self, name)}")
        for name in ("warmup_steps", "val_scenes", "num_workers", "threads"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name}: expected a non-negative int, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"lr: expected a positive value, got {self.lr}")
        if not 0 <= self.min_lr_ratio <= 1:
            raise ValueError(f"min_lr_ratio: expected a value in [0, 1], got {self.min_lr_ratio}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device: expected 'auto', 'cpu' or 'cuda', got {self.device!r}")
        if self.preset not in EstimatorConfig.PRESETS:
            raise ValueError(
                f"preset: expected one of {EstimatorConfig.PRESETS}, got {self.preset!r}"
            )
        names = {f.name for f in dataclasses.fields(EstimatorConfig)}
        unknown = sorted(set(self.estimator) - names)
        if unknown:
            raise ValueError(f"estimator: unknown EstimatorConfig fields {unknown}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (tuples as lists) for checkpoints and YAML."""
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrainConfig:
        """Build from a plain dict; unknown keys raise ``ValueError`` listing them."""
        if not isinstance(d, Mapping):
            raise ValueError(
                f"config: expected a mapping of TrainConfig fields, got {type(d).__name__}"
            )
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"config: unknown TrainConfig keys {unknown} (valid: {sorted(names)})")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        if "estimator" in kw and kw["estimator"] is None:
            kw["estimator"] = {}
        return cls(**kw)


def load_config(path: str | os.PathLike, overrides: Mapping[str, Any] | None = None) -> TrainConfig:
    """Read a TrainConfig from YAML (``yaml.safe_load``), then apply ``overrides``.

    Args:
        path: the YAML file (a mapping of TrainConfig fields).
        overrides: fields to replace (e.g. from the command line).

    Returns:
        The config.
    """
    path = Path(path)
    try:
        d = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e})") from e
    if not isinstance(d, dict):
        raise ValueError(
            f"{path}: expected a mapping of TrainConfig fields, got {type(d).__name__}"
        )
    d.update(overrides or {})
    return TrainConfig.from_dict(d)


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


class ValResult(NamedTuple):
    """One validation pass.

    Attributes:
        accuracy: fraction of pairs with ADD(-S) < 0.1 d (coarse + fine).
        accuracy_coarse: the same for the coarse level alone.
        mean_add: mean ADD(-S), metres.
        losses: mean of every loss term.
        num_pairs: pairs evaluated.
    """

    accuracy: float
    accuracy_coarse: float
    mean_add: float
    losses: dict[str, float]
    num_pairs: int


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


# ----------------------------------------------------------------------------- helpers


def _normalize(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) RGB in [0, 1] -> ImageNet-normalised (as ``features.normalize_rgb``)."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def batch_to_model(
    batch: Any,
    model: TwoViewEstimator,
    device: torch.device,
    center_jitter_m: float | None = None,
) -> tuple[EstimatorInput, EstimatorTargets]:
    """Turn a collated ``PairSample`` batch into the estimator's input and targets.

    Args:
        batch: a collated ``data.PairSample`` (images (B, 3, H, W) in [0, 1] at the config size).
        model: the estimator (its ``initial_center`` and config are used).
        device: where the tensors go.
        center_jitter_m: None: the initial centre is left to the model (predicted mask, as at
            test time); else the ground-truth visible mask's centroid unprojected at the prior
            depth plus Gaussian jitter of this std (metres), or the true centre where the mask
            is empty.

    Returns:
        (EstimatorInput, EstimatorTargets) on ``device``.
    """
    K = batch.K.to(device)
    T_ref_obj = batch.T_ref_obj.to(device)
    mask_ref = batch.mask_ref.to(device)
    center = None
    if center_jitter_m is not None:
        logits = (mask_ref.float() * 20.0 - 10.0)[:, None]  # (B, 1, H, W) ~ a perfect mask
        center = model.initial_center(logits, K)  # (B, 3)
        c_obj = model.keypoints_obj[-1].to(T_ref_obj.dtype)
        true_center = T_ref_obj[:, :3, :3] @ c_obj + T_ref_obj[:, :3, 3]  # (B, 3)
        empty = mask_ref.flatten(1).sum(1) == 0  # (B,)
        center = torch.where(empty[:, None], true_center, center)
        center = center + torch.randn(center.shape, device="cpu").to(device) * center_jitter_m
    inp = EstimatorInput(
        _normalize(batch.ref_rgb.to(device)),
        _normalize(batch.query_rgb.to(device)),
        K,
        batch.T_query_ref.to(device),
        center,
    )
    return inp, EstimatorTargets(T_ref_obj, mask_ref, batch.mask_query.to(device))


def build_estimator(
    cfg: TrainConfig, object_model: Any, prior_depth: float | None
) -> TwoViewEstimator:
    """The estimator of a run: the preset, the overrides and the dataset's prior depth."""
    overrides = dict(cfg.estimator)
    if "prior_depth" not in overrides and prior_depth is not None:
        overrides["prior_depth"] = round(float(prior_depth), 4)
    config = EstimatorConfig.preset(cfg.preset, **overrides)
    return TwoViewEstimator(config, object_model)


def _models_dir(cfg: TrainConfig) -> Path:
    if cfg.models_dir:
        return Path(cfg.models_dir)
    if not cfg.data:
        raise ValueError("data: expected at least one BOP folder, got none")
    first = Path(cfg.data[0])
    for cand in (first.parent / "models", first.parent.parent / "models"):
        if (cand / "models_info.json").is_file():
            return cand
    raise ValueError(f"models_dir: no models/models_info.json next to {first}; set models_dir")


def _split_scenes(cfg: TrainConfig) -> tuple[list[Path], list[Path]]:
    if not cfg.data:
        raise ValueError("data: expected at least one BOP folder, got none")
    scenes = [s for d in cfg.data for s in bop.list_scene_dirs(d)]
    if not scenes:
        raise ValueError(f"data: no BOP scene folder under {list(cfg.data)}")
    if cfg.val_data:
        return scenes, [s for d in cfg.val_data for s in bop.list_scene_dirs(d)]
    if cfg.val_scenes == 0:
        return scenes, []
    if len(scenes) <= cfg.val_scenes:
        raise ValueError(
            f"val_scenes: expected fewer than the {len(scenes)} scenes of data to hold out, "
            f"got {cfg.val_scenes} (or give val_data)"
        )
    return scenes[: -cfg.val_scenes], scenes[-cfg.val_scenes :]


class _SkipSampler(Sampler):
    """Yield a sampler's indices after dropping the first ``skip`` (resuming mid-epoch)."""

    def __init__(self, sampler: Sampler, skip: int):
        self.sampler = sampler
        self.skip = int(skip)

    def __iter__(self) -> Iterator[int]:
        for k, i in enumerate(self.sampler):
            if k >= self.skip:
                yield i

    def __len__(self) -> int:
        return max(0, len(self.sampler) - self.skip)


def _config_diff(
    saved: Mapping[str, Any], current: Mapping[str, Any], ignore=frozenset()
) -> list[str]:
    keys = (set(saved) | set(current)) - set(ignore)
    return sorted(k for k in keys if _plain(saved.get(k)) != _plain(current.get(k)))


def _plain(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in sorted(v.items())}
    return v


def check_resume_compatible(
    ckpt: Mapping[str, Any], cfg: TrainConfig, est_cfg: EstimatorConfig
) -> None:
    """Raise ``ValueError`` naming the fields where a checkpoint's configs differ from these."""
    if ckpt.get("format") != CKPT_FORMAT:
        raise ValueError(f"checkpoint: expected format {CKPT_FORMAT!r}, got {ckpt.get('format')!r}")
    diff = _config_diff(ckpt["train_config"], cfg.to_dict(), RESUME_MAY_DIFFER)
    ediff = _config_diff(ckpt["estimator_config"], est_cfg.to_dict())
    if diff or ediff:
        parts = [
            f"{k}: saved {ckpt['train_config'].get(k)!r} vs now {cfg.to_dict().get(k)!r}"
            for k in diff
        ]
        parts += [
            f"estimator.{k}: saved {ckpt['estimator_config'].get(k)!r} vs now "
            f"{est_cfg.to_dict().get(k)!r}"
            for k in ediff
        ]
        raise ValueError(
            "resume: the checkpoint's config differs from this run's: " + "; ".join(parts)
        )


def _device(cfg: TrainConfig, local_rank: int) -> torch.device:
    if cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise ValueError("device: 'cuda' requested but CUDA is not available")
        return torch.device("cuda", local_rank % torch.cuda.device_count())
    return torch.device("cpu")


def _unwrap(model: torch.nn.Module) -> TwoViewEstimator:
    return model.module if hasattr(model, "module") else model


@torch.no_grad()
def validate(
    model: TwoViewEstimator, loader: DataLoader, device: torch.device, k: float = 0.1
) -> ValResult:
    """ADD(-S) < k d accuracy and mean losses on a validation loader (predicted-mask centre).

    Args:
        model: the (unwrapped) estimator; put in eval mode for the pass, then restored.
        loader: batches of ``data.PairSample``.
        device: where to run.
        k: success threshold as a fraction of the diameter.

    Returns:
        ValResult.
    """
    was_training = model.training
    model.eval()
    obj = model.object_model
    # validation selects checkpoints only: the training subsample of surface points suffices
    # (the evaluation scores on all mesh vertices, as the BOP toolkit does)
    scorer = metrics.PoseScorer(obj.points, bool(obj.is_symmetric), float(obj.diameter))
    errs, errs_c, sums, n_batches = [], [], {}, 0
    try:
        for batch in loader:
            inp, tgt = batch_to_model(batch, model, device, None)
            out = model(inp)
            terms = model.loss(out, tgt)
            for name, v in terms._asdict().items():
                sums[name] = sums.get(name, 0.0) + float(v)
            n_batches += 1
            T_gt = tgt.T_ref_obj.double().cpu().numpy()
            for T_est, dst in ((out.T_ref_obj, errs), (out.coarse.solver.T_ref_obj, errs_c)):
                T_np = T_est.double().cpu().numpy()
                for b in range(len(T_gt)):
                    ok = np.all(np.isfinite(T_np[b]))
                    dst.append(scorer.error(T_np[b], T_gt[b]) if ok else float("inf"))
    finally:
        model.train(was_training)
    if not errs:
        return ValResult(float("nan"), float("nan"), float("nan"), {}, 0)
    e, ec = np.asarray(errs), np.asarray(errs_c)
    return ValResult(
        float(np.mean(metrics.add_success(e, model.diameter, k))),
        float(np.mean(metrics.add_success(ec, model.diameter, k))),
        float(np.mean(np.where(np.isfinite(e), e, np.nan)))
        if np.isfinite(e).any()
        else float("inf"),
        {name: v / n_batches for name, v in sums.items()},
        len(errs),
    )


def _checkpoint(model, optimizer, scheduler, step, best, best_step, cfg, est) -> dict:
    obj = est.object_model
    return {
        "format": CKPT_FORMAT,
        "model": {k: v.detach().cpu() for k, v in est.state_dict().items()},
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "step": int(step),
        "best_metric": float(best),
        "best_step": int(best_step),
        "rng": capture_rng_state(),
        "train_config": cfg.to_dict(),
        "estimator_config": est.config.to_dict(),
        "object": {
            "name": str(obj.name),
            "obj_id": int(obj.obj_id),
            "diameter": float(est.diameter),
        },
    }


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
    train_scenes, val_scenes = _split_scenes(cfg)
    obj = ObjectModel.from_bop(_models_dir(cfg), cfg.obj_id)
    with warnings.catch_warnings():
        if cfg.skip_bad:
            warnings.simplefilter("default")
        probe = PairDataset(train_scenes, cfg.obj_id, (8, 8), skip_bad=cfg.skip_bad)
    if len(probe) == 0:
        raise ValueError(f"data: no pairs of obj_id {cfg.obj_id} in {list(cfg.data)}")
    model = build_estimator(cfg, obj, probe.mean_object_depth).to(device)
    torch.manual_seed(cfg.seed + 1 + rank)  # distinct augmentation/jitter streams per rank
    est_cfg = model.config
    size = (est_cfg.image_width, est_cfg.image_height)
    train_ds = PairDataset(train_scenes, cfg.obj_id, size, cfg.augment, skip_bad=cfg.skip_bad)
    val_loader = None
    if val_scenes and rank == 0:
        val_ds = PairDataset(val_scenes, cfg.obj_id, size, False, skip_bad=cfg.skip_bad)
        n = min(len(val_ds), cfg.val_max_pairs)
        idx = np.linspace(0, len(val_ds) - 1, n).round().astype(int).tolist() if n else []
        val_loader = DataLoader(torch.utils.data.Subset(val_ds, idx), batch_size=cfg.batch_size)

    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps, cfg.min_lr_ratio)
    )
    step, best, best_step = 0, -1.0, -1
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

        writer = SummaryWriter(str(out / "tb"), purge_step=step if resume else None)
        _atomic_text(out / "train_config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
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
            sampler=_SkipSampler(sampler, skip * cfg.batch_size),
            num_workers=cfg.num_workers,
            drop_last=True,
            persistent_workers=False,
        )
        for batch in loader:
            t0 = time.perf_counter()
            inp, tgt = batch_to_model(batch, model, device, cfg.center_jitter_m)
            outputs = ddp(inp)
            terms = model.loss(outputs, tgt)
            optimizer.zero_grad(set_to_none=True)
            terms.total.backward()
            if cfg.grad_clip > 0:
                gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            else:
                gnorm = torch.zeros(())
            optimizer.step()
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
                    if last_val.accuracy > best:
                        best, best_step = last_val.accuracy, step
                        atomic_torch_save(
                            _checkpoint(
                                ddp, optimizer, scheduler, step, best, best_step, cfg, model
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
                        _checkpoint(ddp, optimizer, scheduler, step, best, best_step, cfg, model),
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
        if best_path.exists():
            export = build_estimator(cfg, obj, est_cfg.prior_depth)
            export.load_state_dict(load_checkpoint(best_path)["model"])
        export.save(out / "estimator.pt")
        writer.flush()
        writer.close()
    if distributed:
        dist.barrier()
    return TrainResult(start_step, step, best, best_step, last_val, out, t_steps / max(1, n_timed))


_BAR_TERMS = ("total", "pose_fine", "keypoint_fine", "seg", "vertex")


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
