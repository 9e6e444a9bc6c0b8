"""One way to get an estimator: :func:`load_estimator` for the env, agents, benchmarks, evaluation.

Specs it accepts:

====================================  =========================================================
``"analytic"``                        the documented SURROGATE error model
                                      (``estimator.analytic``; needs ``object_model``)
a path to an exported estimator       ``TwoViewEstimator.save``'s file (``stereopose.estimator/1``)
a path to a training checkpoint       ``last.pt`` / ``best.pt`` (``stereopose.train/1``); the
                                      object comes from ``object_model`` or ``models_dir``
a ``PoseEstimator``                   returned as it is (its object is checked)
====================================  =========================================================

Heavy imports (torch, the network) happen only when a checkpoint is loaded.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from estimator.types import PoseEstimator, same_object

__all__ = ["ANALYTIC", "check_same_object", "load_estimator"]

ANALYTIC = "analytic"
"""The spec of the analytic surrogate."""


def check_same_object(estimator: Any, object_model: Any, name: str = "estimator") -> None:
    """``ValueError`` unless the estimator was made for ``object_model`` (keypoints, diameter)."""
    est_obj = estimator.object_model
    if not same_object(est_obj, object_model):
        raise ValueError(
            f"{name}: made for object {getattr(est_obj, 'name', '?')!r} (diameter "
            f"{float(est_obj.diameter):.4f} m), but the object is "
            f"{getattr(object_model, 'name', '?')!r} "
            f"(diameter {float(object_model.diameter):.4f} m)"
        )


def load_estimator(
    spec: Any,
    object_model: Any = None,
    *,
    models_dir: str | os.PathLike | None = None,
    prior_depth: float | None = None,
    analytic_config: Any = None,
    map_location: str = "cpu",
    precision: str | None = None,
    localisation: str | None = None,
    localisation_scale: float | Sequence[float] | None = None,
    depth_hypotheses: Sequence[float] | None = None,
) -> PoseEstimator:
    """Load or build an estimator from a spec (see the module docstring).

    Args:
        spec: ``"analytic"``, a checkpoint path, or a ``PoseEstimator``.
        object_model: the object; required for ``"analytic"``, checked against a
            checkpoint's or an instance's object when given.
        models_dir: BOP models folder to rebuild a training checkpoint's object from (when
            ``object_model`` is None).
        prior_depth: the surrogate's prior depth, metres (default 0.6); learned estimators
            keep their config's.
        analytic_config: the surrogate's ``AnalyticConfig`` (default parameters when None).
        map_location: device of a checkpoint's weights.
        precision: ``"auto"`` (bf16 where the device supports it), ``"bf16"`` or ``"fp32"``
            for a network's convolutions (:mod:`estimator.precision`); None keeps the
            estimator's own (``"auto"`` for a loaded checkpoint). The surrogate has no network
            and ignores it.
        localisation: one of ``stereo_localisation.LOCALISATIONS``: which views pick the
            object's mask component (``TwoViewEstimator.set_localisation``); None keeps the
            estimator's own (``"reference"`` for a loaded checkpoint). The surrogate ignores it.
        localisation_scale: the whole-image localisation at this multiple of the network's
            input size, in (0, 8], or at each of several (under a components localisation;
            ``TwoViewEstimator.set_localisation_scale``); None keeps the estimator's own (1).
            The surrogate ignores it.
        depth_hypotheses: factors of the initial centre's depth to estimate at, the most
            confident kept (``TwoViewEstimator.set_depth_hypotheses``, e.g. ``(0.8, 1.0,
            1.25)``); None keeps the estimator's own (``(1.0,)``). The surrogate ignores it.

    Returns:
        The estimator, in eval mode for a network.

    Raises:
        ValueError: for an unknown spec, a missing or foreign file, or another object.
    """
    settings = _checked_run_settings(  # a clear error for a bad value, whatever the estimator
        precision=precision,
        localisation=localisation,
        localisation_scale=localisation_scale,
        depth_hypotheses=depth_hypotheses,
    )
    if isinstance(spec, str) and spec == ANALYTIC:
        if object_model is None:
            raise ValueError("object_model: the analytic surrogate needs the target object")
        from estimator.analytic import AnalyticConfig, AnalyticStereoEstimator

        return AnalyticStereoEstimator(
            object_model,
            config=analytic_config or AnalyticConfig(),
            prior_depth=0.6 if prior_depth is None else float(prior_depth),
        )
    if isinstance(spec, (str, os.PathLike)):
        est = _load_checkpoint_file(Path(spec), object_model, models_dir, map_location)
    elif isinstance(spec, PoseEstimator):
        est = spec
    else:
        raise ValueError(
            f"estimator: expected {ANALYTIC!r}, a checkpoint path or a PoseEstimator, "
            f"got {type(spec).__name__}"
        )
    if object_model is not None:
        check_same_object(est, object_model)
    set_run_settings = getattr(est, "set_run_settings", None)  # networks only
    if set_run_settings is not None:
        set_run_settings(**settings)
    return est


def _checked_run_settings(**settings: Any) -> dict[str, Any]:
    """The run-time settings given (not None), each checked (``ValueError`` naming it)."""
    from estimator.depth_hypotheses import check_depth_hypotheses
    from estimator.precision import check_precision
    from estimator.stereo_localisation import check_localisation, check_localisation_scale

    checks = {
        "precision": check_precision,
        "localisation": check_localisation,
        "localisation_scale": check_localisation_scale,
        "depth_hypotheses": check_depth_hypotheses,
    }
    return {k: checks[k](v) for k, v in settings.items() if v is not None}


def _load_checkpoint_file(
    path: Path, object_model: Any, models_dir: str | os.PathLike | None, map_location: str
) -> PoseEstimator:
    from estimator.model import EstimatorConfig, TwoViewEstimator
    from estimator.training.checkpoints import CKPT_FORMAT, load_checkpoint

    if not path.is_file():
        raise ValueError(f"estimator: no checkpoint file at {path}")
    from estimator import manifest
    from estimator.model.checkpoint import from_payload

    manifest.verify(path)  # a shipped file must match its recorded SHA-256 before it is read
    try:
        ckpt = load_checkpoint(path, map_location)  # read once, weights_only=True
    except ValueError as e:
        raise ValueError(f"path: cannot read {path} as a checkpoint: {e}") from e
    if ckpt.get("format") != CKPT_FORMAT:
        # the caller's check_same_object names a foreign object ("estimator: made for ...")
        return from_payload(TwoViewEstimator, ckpt, None, map_location, str(path))
    obj_rec = ckpt["object"]
    if object_model is None:
        if models_dir is None:
            raise ValueError(
                f"models_dir: needed to rebuild the object of the training checkpoint {path} "
                "(or pass object_model)"
            )
        from estimator.objects import ObjectModel

        object_model = ObjectModel.from_bop(models_dir, int(obj_rec["obj_id"]))
    if abs(float(object_model.diameter) - float(obj_rec["diameter"])) > 1e-4:
        raise ValueError(
            f"{path}: checkpoint is for obj_id {int(obj_rec['obj_id'])} with diameter "
            f"{float(obj_rec['diameter']):.4f} m, the object has {object_model.diameter:.4f} m"
        )
    model = TwoViewEstimator(EstimatorConfig.from_dict(ckpt["estimator_config"]), object_model)
    model.load_state_dict(ckpt["model"])
    return model.to(map_location).eval()
