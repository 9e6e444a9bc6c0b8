"""Training of the two-view estimator: config, loop, validation, checkpoints (atomic, resumable).

=================  ==========================================================================
``config``         ``TrainConfig`` (frozen, a docstring per field) and ``load_config`` (YAML)
``loop``           ``train`` (single process or ``torchrun``), ``lr_factor``
``inputs``         the run's estimator, scene split and batches (``batch_to_model``)
``validation``     ``validate`` (ADD(-S) < 0.1 d accuracy, mean losses)
``checkpoints``    atomic ``torch.save``, ``weights_only`` loading, RNG states, resuming
=================  ==========================================================================
"""

from estimator.training.config import (
    RESUME_MAY_DIFFER,
    TrainConfig,
    load_config,
    read_config_mapping,
)
from estimator.training.loop import TrainResult, lr_factor, train
from estimator.training.validation import ValResult, validate

__all__ = [
    "RESUME_MAY_DIFFER",
    "TrainConfig",
    "TrainResult",
    "ValResult",
    "load_config",
    "lr_factor",
    "read_config_mapping",
    "train",
    "validate",
]
