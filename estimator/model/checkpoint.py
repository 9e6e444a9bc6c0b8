"""The exported estimator file (``stereopose.estimator/1``): weights, config and the object.

The file holds only tensors, ints, floats, bools, strings, lists and dicts, so
``torch.load(path, weights_only=True)`` reads it:

* ``format``: :data:`CHECKPOINT_FORMAT`;
* ``config``: ``EstimatorConfig.to_dict()``;
* ``state_dict``: the module's weights and buffers (CPU);
* ``object``: name, obj_id, keypoints (N, 3), points (at most 2000, (M, 3)), diameter,
  symmetries (S, 4, 4) (metres, object frame) and is_symmetric;
* ``confidence_calibration`` (optional): ``Calibration.to_dict()`` of the map from the raw
  confidence to the probability of success, fitted on validation pairs
  (``scripts/calibrate_confidence.py``); absent: the raw confidence;
* ``run_settings`` (optional): the run-time settings the model runs with unless told
  otherwise, :data:`STORED_RUN_SETTINGS` of ``TwoViewEstimator.run_settings()`` (a model
  shipped for real frames keeps the localisation it was measured with; the precision depends
  on the machine and is not stored); absent (files written before them): the defaults.

It is written atomically (``estimator.io.atomic_write``) and, when the folder's manifest lists
it, checked against its recorded SHA-256 before loading (``estimator.manifest.verify``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from estimator import manifest
from estimator.calibration import Calibration
from estimator.io import atomic_write
from estimator.model.config import EstimatorConfig
from estimator.model.records import StoredObject
from estimator.types import same_object

if TYPE_CHECKING:
    from estimator.model.network import TwoViewEstimator

__all__ = [
    "CHECKPOINT_FORMAT",
    "MAX_STORED_POINTS",
    "STORED_RUN_SETTINGS",
    "load",
    "save",
    "stored_run_settings",
]

CHECKPOINT_FORMAT = "stereopose.estimator/1"
"""The ``format`` of an exported estimator file."""

MAX_STORED_POINTS = 2000
"""At most this many model points are stored (evenly spaced over the object's points)."""

STORED_RUN_SETTINGS = ("localisation", "localisation_scale", "depth_hypotheses")
"""The run-time settings an exported file keeps (``TwoViewEstimator.set_run_settings``)."""


def stored_run_settings(model: TwoViewEstimator) -> dict[str, Any]:
    """The model's :data:`STORED_RUN_SETTINGS` as plain strings, floats and lists.

    What :func:`save` writes, what ``results.json`` records per checkpoint and what
    ``scripts/ship.py`` puts in the manifest.
    """
    s = model.run_settings()
    scale = s["localisation_scale"]
    return {
        "localisation": str(s["localisation"]),
        "localisation_scale": [float(v) for v in scale]
        if isinstance(scale, tuple)
        else float(scale),
        "depth_hypotheses": [float(v) for v in s["depth_hypotheses"]],
    }


def save(model: TwoViewEstimator, path: str | os.PathLike) -> None:
    """Write weights, config and the object's data atomically (temp file + rename).

    Args:
        model: the estimator.
        path: destination file (its folder is created).
    """
    obj = model.object_model
    points = np.asarray(obj.points, dtype=np.float64)
    if len(points) > MAX_STORED_POINTS:
        points = points[np.linspace(0, len(points) - 1, MAX_STORED_POINTS).astype(int)]
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config": model.config.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "object": {
            "name": str(obj.name),
            "obj_id": int(obj.obj_id),
            "keypoints": torch.tensor(np.asarray(obj.keypoints, dtype=np.float64)),
            "points": torch.tensor(points),
            "diameter": float(obj.diameter),
            "symmetries": torch.tensor(
                np.asarray(obj.symmetries, dtype=np.float64).reshape(-1, 4, 4)
            ),
            "is_symmetric": bool(obj.is_symmetric),
        },
    }
    if model.confidence_calibration is not None:
        payload["confidence_calibration"] = model.confidence_calibration.to_dict()
    payload["run_settings"] = stored_run_settings(model)
    atomic_write(path, lambda f: torch.save(payload, f))


def load(
    cls: type[TwoViewEstimator],
    path: str | os.PathLike,
    object_model: Any = None,
    map_location: str | torch.device = "cpu",
) -> TwoViewEstimator:
    """Rebuild an estimator from :func:`save`'s file (read with ``weights_only=True``).

    Args:
        cls: the estimator class to build.
        path: the checkpoint.
        object_model: the object to use; must match the stored keypoints and diameter.
            None: a :class:`StoredObject` built from the stored arrays.
        map_location: device for the weights.

    Returns:
        The estimator in eval mode.

    Raises:
        ValueError: for a missing, truncated or foreign file, or a mismatching object.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"path: no checkpoint file at {path}")
    manifest.verify(path)  # a shipped file must match its recorded SHA-256
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises several types for a bad file
        raise ValueError(
            f"path: cannot read {path} as a torch checkpoint (truncated or not a "
            f"{CHECKPOINT_FORMAT} file): {type(e).__name__}: {e}"
        ) from e
    return from_payload(cls, ckpt, object_model, map_location, str(path))


def from_payload(
    cls: type[TwoViewEstimator],
    ckpt: Any,
    object_model: Any = None,
    map_location: str | torch.device = "cpu",
    source: str = "checkpoint",
) -> TwoViewEstimator:
    """Build an estimator from :func:`save`'s payload, already read with ``weights_only=True``.

    Args:
        cls: the estimator class to build.
        ckpt: the loaded payload.
        object_model: as in :func:`load`.
        map_location: device for the weights.
        source: where the payload came from, for the messages.

    Returns:
        The estimator in eval mode.
    """
    fmt = ckpt.get("format") if isinstance(ckpt, dict) else None
    if fmt != CHECKPOINT_FORMAT:
        raise ValueError(
            f"path: expected a {CHECKPOINT_FORMAT!r} checkpoint, got format {fmt!r} ({source})"
        )
    config = EstimatorConfig.from_dict(ckpt["config"])
    o = ckpt["object"]
    stored = StoredObject(
        name=o["name"],
        obj_id=int(o["obj_id"]),
        keypoints=o["keypoints"].double().numpy(),
        points=o["points"].double().numpy(),
        diameter=float(o["diameter"]),
        symmetries=o["symmetries"].double().numpy(),
        is_symmetric=bool(o["is_symmetric"]),
    )
    if object_model is None:
        object_model = stored
    elif not same_object(object_model, stored):
        raise ValueError(
            f"object_model: checkpoint is for object {stored.name!r} "
            f"(obj_id {stored.obj_id}, diameter {stored.diameter:.4f} m), got "
            f"{getattr(object_model, 'name', '?')!r} with other keypoints/diameter"
        )
    model = cls(config, object_model)
    model.load_state_dict(ckpt["state_dict"])
    if ckpt.get("confidence_calibration") is not None:
        try:
            cal = Calibration.from_dict(ckpt["confidence_calibration"])
        except (TypeError, ValueError, KeyError) as e:
            raise ValueError(f"path: bad confidence_calibration in {source}: {e}") from e
        model.set_confidence_calibration(cal)
    settings = ckpt.get("run_settings")
    if settings is not None:
        if not isinstance(settings, dict) or not set(settings) <= set(STORED_RUN_SETTINGS):
            raise ValueError(
                f"path: bad run_settings in {source}: expected a mapping of "
                f"{STORED_RUN_SETTINGS}, got {settings!r}"
            )
        try:
            model.set_run_settings(**settings)
        except ValueError as e:
            raise ValueError(f"path: bad run_settings in {source}: {e}") from e
    model.to(map_location)
    return model.eval()
