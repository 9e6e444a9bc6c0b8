"""``TrainConfig``: every setting of an estimator training run, and its YAML loader.

A frozen dataclass with a docstring per field, read from YAML with ``yaml.safe_load`` by
:func:`load_config` (unknown keys are errors). Paths are relative to the working directory.

A config file may name another as its ``base`` (a path relative to the file's folder), as
mmdetection's ``_base_`` does: the base's mapping is read first (its own ``base`` too), and
the file's keys replace it, nested mappings (``estimator``, ``augment_config``) key by key.
Per-object configs of one recipe then hold only what differs: data, object, run folder.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from estimator.data.augment import AugmentConfig
from estimator.data.geometric import GeometricAugment
from estimator.model import EstimatorConfig
from estimator.precision import check_precision
from estimator.roi import RoiJitter

__all__ = ["BASE_KEY", "RESUME_MAY_DIFFER", "TrainConfig", "load_config", "read_config_mapping"]

BASE_KEY = "base"
"""The key naming the config a YAML file extends (see the module docstring)."""

RESUME_MAY_DIFFER = frozenset(
    {
        "num_workers",
        "threads",
        "device",
        "precision",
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
    """Without ``roi``: std (metres, per axis) of the jitter added to the training initial
    centre (the ground-truth mask centroid at ``prior_depth``); unused with ``roi``."""
    roi: bool = True
    """Train on crops around the object (``estimator.roi``, as the estimator runs); False:
    whole images resized (the first round's data path, kept for old configs)."""
    roi_shift: float = 0.15
    """RoI jitter: the initial centre's image shift, up to this fraction of the mask extent."""
    roi_depth_scale: tuple[float, float] = (0.8, 1.25)
    """RoI jitter: its depth is scaled by a log-uniform factor in this range."""
    roi_jitter_samples: str = ""
    """RoI jitter drawn from measured test-time errors instead of the ranges: a JSON written
    by ``scripts/measure_centre_error.py --json`` (its ``samples``), measured on held-out
    data; empty: the ranges ``roi_shift`` / ``roi_depth_scale``."""
    geometric_augment: Mapping[str, Any] | None = None
    """PVNet-style per-view geometric augmentation of the crops (in-plane rotation, zoom,
    shift; ``estimator.data.geometric.GeometricAugment`` fields, ``{}`` its defaults) or
    None (none); needs ``roi``."""
    extra_queries: int = 0
    """N-view training: each pair gets ``k`` more query views of its scene, ``k`` drawn
    uniformly from ``0 .. extra_queries`` (so K = 1 + k query views); needs
    ``estimator.query_fusion: mean_var``. 0: two-view pairs."""
    init_from: str = ""
    """Start from a trained estimator's weights (an exported ``estimator.pt`` or a training
    checkpoint) instead of a random init; a weight whose input channels grew (a "concat"
    model's heads in a "mean_var" model) keeps the old values in its first channels and
    zeros in the new ones, so the new model starts as the old one at K = 1. Empty: none."""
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
    augment_config: Mapping[str, Any] | None = None
    """``AugmentConfig`` fields that differ from its defaults (e.g. ``{channel_gain: 0.15,
    jpeg_prob: 0.3}``: sensor-like casts and artefacts for real frames); None: the defaults."""
    skip_bad: bool = False
    """Skip corrupt or missing dataset files with a counted warning instead of failing."""
    threads: int = 2
    """``torch.set_num_threads`` per process (0: leave torch's default)."""
    device: str = "auto"
    """"auto" (CUDA when present), "cpu" or "cuda"."""
    precision: str = "auto"
    """Convolutions in "bf16" (autocast; parameters, BatchNorm statistics, optimizer state and
    losses stay float32), "fp32", or "auto": bf16 where the device has bf16 units
    (:mod:`estimator.precision`)."""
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
        check_precision(self.precision)
        if self.preset not in EstimatorConfig.PRESETS:
            raise ValueError(
                f"preset: expected one of {EstimatorConfig.PRESETS}, got {self.preset!r}"
            )
        if self.roi_jitter_samples:
            if not self.roi:
                raise ValueError("roi_jitter_samples: jitters the RoI centre; expected roi: true")
            self.roi_jitter()  # a clear error on a missing or malformed file now
        if self.augment_config is not None:
            object.__setattr__(self, "augment_config", dict(self.augment_config))
            self.photometric()  # unknown fields and bad ranges fail at load time
        if self.geometric_augment is not None:
            object.__setattr__(self, "geometric_augment", dict(self.geometric_augment))
            if not self.roi:
                raise ValueError("geometric_augment: warps RoI crops; expected roi: true")
            self.geometric()  # a clear error on a bad field or range now
        if int(self.extra_queries) < 0:
            raise ValueError(f"extra_queries: expected an int >= 0, got {self.extra_queries}")
        if self.extra_queries and self.estimator.get("query_fusion", "concat") != "mean_var":
            raise ValueError(
                "extra_queries: more query views need estimator.query_fusion: mean_var, got "
                f"{self.estimator.get('query_fusion', 'concat')!r}"
            )
        if self.extra_queries and not self.roi:
            raise ValueError("extra_queries: the extra views are cut as RoI crops; expected roi")
        names = {f.name for f in dataclasses.fields(EstimatorConfig)}
        unknown = sorted(set(self.estimator) - names)
        if unknown:
            raise ValueError(f"estimator: unknown EstimatorConfig fields {unknown}")

    def roi_jitter(self) -> RoiJitter | None:
        """The run's ``RoiJitter`` (None without ``roi``)."""
        if not self.roi:
            return None
        if not self.roi_jitter_samples:
            return RoiJitter(self.roi_shift, tuple(self.roi_depth_scale))
        path = Path(self.roi_jitter_samples)
        try:
            samples = json.loads(path.read_text())["samples"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(
                f"roi_jitter_samples: expected a JSON with 'samples' from "
                f"scripts/measure_centre_error.py --json at {path} ({e})"
            ) from e
        if not isinstance(samples, list) or not samples:
            raise ValueError(f"roi_jitter_samples: {path} holds no samples")
        try:
            return RoiJitter(samples=tuple(tuple(float(x) for x in s) for s in samples))
        except (TypeError, ValueError) as e:
            raise ValueError(f"roi_jitter_samples: {path}: {e}") from e

    def photometric(self) -> AugmentConfig:
        """The run's ``AugmentConfig`` (its defaults updated by ``augment_config``)."""
        if not self.augment_config:
            return AugmentConfig()
        fields = {f.name for f in dataclasses.fields(AugmentConfig)}
        unknown = sorted(set(self.augment_config) - fields)
        if unknown:
            raise ValueError(f"augment_config: unknown fields {unknown} (valid: {sorted(fields)})")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in self.augment_config.items()}
        return AugmentConfig(**kw)

    def geometric(self) -> GeometricAugment | None:
        """The run's ``GeometricAugment`` (None without ``geometric_augment``)."""
        if self.geometric_augment is None:
            return None
        fields = {f.name for f in dataclasses.fields(GeometricAugment)}
        unknown = sorted(set(self.geometric_augment) - fields)
        if unknown:
            raise ValueError(
                f"geometric_augment: unknown fields {unknown} (valid: {sorted(fields)})"
            )
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in self.geometric_augment.items()}
        return GeometricAugment(**kw)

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


def _merged(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``top``'s keys replacing its own; mappings in both merged key by key."""
    out = dict(base)
    for k, v in top.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merged(out[k], v)
        else:
            out[k] = v
    return out


def read_config_mapping(path: str | os.PathLike, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The mapping a YAML config file holds (``yaml.safe_load``), its ``base`` resolved.

    Args:
        path: the YAML file: a mapping of TrainConfig fields, optionally with ``base:`` naming
            a file (relative to this file's folder) whose mapping it extends.

    Returns:
        The merged mapping, without ``base``.

    Raises:
        ValueError: not valid YAML, not a mapping, a ``base`` that is missing, not a string or
            names a file already being read (a cycle); the message names the file.
    """
    path = Path(path)
    if path.resolve() in _seen:
        chain = " -> ".join(str(p) for p in (*_seen, path.resolve()))
        raise ValueError(f"{path}: {BASE_KEY}: a cycle of configs ({chain})")
    try:
        d = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e})") from e
    if not isinstance(d, dict):
        raise ValueError(
            f"{path}: expected a mapping of TrainConfig fields, got {type(d).__name__}"
        )
    if BASE_KEY not in d:
        return d
    base = d.pop(BASE_KEY)
    if not isinstance(base, str) or not base:
        raise ValueError(f"{path}: {BASE_KEY}: expected a config file's path, got {base!r}")
    base_path = path.parent / base
    if not base_path.is_file():
        raise ValueError(f"{path}: {BASE_KEY}: no such config file {base_path}")
    return _merged(read_config_mapping(base_path, (*_seen, path.resolve())), d)


def load_config(path: str | os.PathLike, overrides: Mapping[str, Any] | None = None) -> TrainConfig:
    """Read a TrainConfig from YAML (:func:`read_config_mapping`), then apply ``overrides``.

    Args:
        path: the YAML file (a mapping of TrainConfig fields, optionally with a ``base``).
        overrides: fields to replace (e.g. from the command line; each replaces the whole
            field, as ``key=value`` on the command line always has).

    Returns:
        The config.
    """
    d = read_config_mapping(path)
    d.update(overrides or {})
    return TrainConfig.from_dict(d)
