"""Several initial depths along the localised ray; the most confident estimate is kept.

The initial centre's depth comes from the mask's apparent size (``roi.center_from_region``):
``z = size_depth_factor * f * diameter / extent``. Far away the mask at 160x120 is a few
tens of pixels wide, and a few pixels of error in its extent move ``z`` by tens of
centimetres, up to and past half the coarse volume's depth (16 cells of 3 cm in the fast
preset): the object then lies outside the volume, and the pose fails whatever the network
sees. On the glue's held-out
renders, its 3000-step model's median depth error is 0.6 cm at 0.3-0.7 m and 46 cm at 1.0-1.3 m
(``scripts/pose_error_parts.py --by-depth``), where the real LM-O frames are.

With ``factors = (0.8, 1.0, 1.25)`` the estimate runs once per factor, the reference and
query crops cut around ``factor * centre`` (the same pixel, another depth), and the estimate
with the highest confidence is kept (the first on a tie, so ``(1.0,)`` is the plain
estimate). Training jitters the depth of its crops' centre by ``roi_depth_scale``
(x0.8-1.25 in the shipped configs), so crops at these factors look like training crops. A
run-time setting of the estimator (``TwoViewEstimator.set_depth_hypotheses``), kept in its
exported file (``estimator.model.checkpoint``); it costs one reference crop, the query
crops and the volumes per factor.
It applies to the reference's own localised centre (``estimate`` with ``center`` None or
``ref.center_ref``, as the env and the evaluations call it); another given centre is used
as it is.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["DEFAULT", "check_depth_hypotheses"]

DEFAULT: tuple[float, ...] = (1.0,)
"""One hypothesis: the localised centre as it is."""


def check_depth_hypotheses(factors: Sequence[float], name: str = "depth_hypotheses") -> tuple:
    """The factors as a tuple of floats, or a ``ValueError`` naming ``name``.

    Args:
        factors: depth factors, each finite and in [0.25, 4] (the initial centre is scaled
            by each), at least one, no repeats.
        name: the argument's name in the error.

    Returns:
        ``tuple(float(f) for f in factors)``.
    """
    if isinstance(factors, (str, bytes)) or not isinstance(factors, Sequence):
        raise ValueError(f"{name}: expected a sequence of depth factors, got {factors!r}")
    out = tuple(float(f) for f in factors)
    if not out:
        raise ValueError(f"{name}: expected at least one depth factor, got none")
    bad = [f for f in out if not (math.isfinite(f) and 0.25 <= f <= 4.0)]
    if bad:
        raise ValueError(f"{name}: expected finite factors in [0.25, 4], got {bad}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name}: expected distinct factors, got {list(out)}")
    return out
