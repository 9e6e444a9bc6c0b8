"""The settings of an evaluation run."""

from __future__ import annotations

from dataclasses import dataclass

from estimator.depth_hypotheses import check_depth_hypotheses
from estimator.evaluation.methods import METHODS
from estimator.precision import check_precision
from estimator.stereo_localisation import (
    check_localisation,
    check_localisation_scale,
    check_scales_and_localisation,
)

__all__ = ["TRUE_CENTRE_METHODS", "EvalConfig"]

TRUE_CENTRE_METHODS = ("ours_coarse", "ours", "ours_svd")
"""The methods ``EvalConfig.true_centre`` applies to: ours and its ablations."""


@dataclass(frozen=True)
class EvalConfig:
    """Settings of an evaluation run."""

    methods: tuple[str, ...] = METHODS
    """Methods to run (names from :data:`~estimator.evaluation.methods.METHODS`)."""
    k: float = 0.1
    """Success threshold: ADD(-S) < k * diameter."""
    max_pairs: int = 0
    """At most this many pairs per split (evenly spaced); 0: all."""
    num_hypotheses: int = 128
    """Voting hypotheses per keypoint of the baselines."""
    seed: int = 0
    """Seed of the baselines' RANSAC voting."""
    occlusion_edges: tuple[float, ...] = (0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100)
    """Bin edges of the invisible-surface percentage (Fig. 4)."""
    baseline_edges: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5)
    """Bin edges of the camera baseline, metres."""
    num_hard_cases: int = 4
    """Pairs shown in Fig. 5 (the least visible ones)."""
    skip_bad: bool = False
    """Skip corrupt or missing images with a counted warning instead of failing."""
    progress: bool = True
    """Show a progress bar."""
    precision: str = "auto"
    """The network's convolutions: "auto" (bf16 where supported), "bf16" or "fp32"."""
    localisation: str | None = None
    """Which views pick the object's mask component (``stereo_localisation.LOCALISATIONS``;
    ours and late fusion); the monocular baseline has one view. None: each model's own (its
    file's, ``"reference"`` for a file that stores none); ``results.json`` records what ran."""
    localisation_scale: float | tuple[float, ...] | None = None
    """The whole-image localisation at this multiple of the networks' input size, or at each
    of several (a tuple, under a components localisation; ours and the baselines:
    ``TwoViewEstimator.set_localisation_scale``). None: each model's own (1 without)."""
    depth_hypotheses: tuple[float, ...] | None = None
    """Factors of the initial centre's depth ours estimates at, keeping the most confident
    (``estimator.depth_hypotheses``); the baselines use the centre as it is. None: each
    model's own (``(1.0,)`` without)."""
    true_centre: bool = False
    """A diagnostic, not a method's figure: ours starts from the object's true centre in the
    reference camera (from the ground truth) instead of its own localisation, so that a
    failure splits into finding the object and estimating its pose once found. Only the
    methods in :data:`TRUE_CENTRE_METHODS` (the baselines' crops come from their own masks)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", tuple(self.methods))
        bad = sorted(set(self.methods) - set(METHODS))
        if bad or not self.methods:
            raise ValueError(
                f"methods: expected a non-empty subset of {METHODS}, got {bad or '()'}"
            )
        check_precision(self.precision)
        if self.localisation is not None:
            check_localisation(self.localisation)
        if self.localisation_scale is not None:
            scale = check_localisation_scale(self.localisation_scale)
            object.__setattr__(self, "localisation_scale", scale)
            if self.localisation is not None:  # else checked against each model's own
                check_scales_and_localisation(scale, self.localisation)
        if self.depth_hypotheses is not None:
            hyps = check_depth_hypotheses(self.depth_hypotheses)
            object.__setattr__(self, "depth_hypotheses", hyps)
        if self.true_centre and not set(self.methods) <= set(TRUE_CENTRE_METHODS):
            others = sorted(set(self.methods) - set(TRUE_CENTRE_METHODS))
            raise ValueError(
                f"methods: true_centre gives ours its initial centre; expected a subset of "
                f"{TRUE_CENTRE_METHODS}, got also {others}"
            )
