"""Training checkpoints: atomic writes, RNG state capture, ``weights_only`` loading.

A training checkpoint is a plain dict of tensors, lists, numbers and strings (no pickled
objects), so it loads with ``torch.load(weights_only=True)``:

* ``model``, ``optimizer``, ``scheduler``: state dicts;
* ``step``: optimizer steps done; ``best_metric``/``best_step``: the best validation score so far;
* ``rng``: Python, NumPy and torch (CPU and CUDA) generator states as tensors and lists;
* ``train_config``, ``estimator_config``: the two configs as plain dicts;
* ``object``: ``{"name", "obj_id"}`` of the target object.

Every file is written to a temporary file in the same folder, flushed to disk and renamed over
the destination (``os.replace``), so a run killed at any moment leaves either the old or the
new checkpoint, never a torn one.
"""

from __future__ import annotations

import os
import random
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "atomic_torch_save",
    "capture_rng_state",
    "ensure_writable_dir",
    "load_checkpoint",
    "restore_rng_state",
]


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temporary file next to ``path``, fsync, then ``os.replace``.

    Args:
        obj: what to save (plain containers of tensors for ``weights_only`` loading).
        path: destination file.

    Returns:
        The destination path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def ensure_writable_dir(path: str | os.PathLike, name: str = "out_dir") -> Path:
    """Create ``path`` if needed and check a file can be written there, before any work.

    Args:
        path: the output folder.
        name: the argument's name, for the message.

    Returns:
        The folder.

    Raises:
        OSError: (with the original errno) naming the argument and the folder, when the
            folder cannot be created or written (a path under a regular file, a read-only
            file system, no space left, no permission).
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test.", suffix=".tmp", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OSError(
            e.errno, f"{name}: cannot write to the folder {path} ({e.strerror or e})"
        ) from e
    return path


def remove_stale_temps(folder: str | os.PathLike) -> int:
    """Delete temporary files left by a killed :func:`atomic_torch_save`; returns how many."""
    n = 0
    for p in Path(folder).glob(".*.tmp"):
        p.unlink(missing_ok=True)
        n += 1
    return n


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """Load a checkpoint with ``weights_only=True``; a clear error for a corrupt file.

    Args:
        path: the checkpoint file.
        map_location: device for the tensors.

    Returns:
        The checkpoint dict.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise ValueError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(ckpt, dict):
        raise ValueError(f"{path}: expected a checkpoint dict, got {type(ckpt).__name__}")
    return ckpt


def capture_rng_state() -> dict:
    """Python, NumPy (legacy global) and torch generator states, ``weights_only``-safe.

    Returns:
        ``{"python": [version, [ints], gauss], "numpy": [name, tensor, pos, has_gauss, cached],
        "torch": uint8 tensor, "cuda": [uint8 tensors]}``.
    """
    version, state, gauss = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()
    out = {
        "python": [int(version), [int(x) for x in state], gauss],
        "numpy": [
            str(name),
            torch.from_numpy(keys.astype(np.int64)),
            int(pos),
            int(has_gauss),
            float(cached),
        ],
        "torch": torch.get_rng_state(),
        "cuda": [s for s in torch.cuda.get_rng_state_all()] if torch.cuda.is_available() else [],
    }
    return out


def restore_rng_state(state: dict) -> None:
    """Inverse of :func:`capture_rng_state`.

    Args:
        state: a dict from :func:`capture_rng_state` (possibly after a save/load round trip).
    """
    version, ints, gauss = state["python"]
    random.setstate((int(version), tuple(int(x) for x in ints), gauss))
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state(
        (
            str(name),
            np.asarray(keys, dtype=np.int64).astype(np.uint32),
            int(pos),
            int(has_gauss),
            float(cached),
        )
    )
    torch.set_rng_state(torch.as_tensor(state["torch"], dtype=torch.uint8).cpu())
    cuda = state.get("cuda", [])
    if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all([torch.as_tensor(s, dtype=torch.uint8).cpu() for s in cuda])
