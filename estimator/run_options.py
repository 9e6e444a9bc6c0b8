"""The estimator's run-time options on a command line: one definition for every script.

Four settings change how a trained estimator runs, not what it learned: the convolutions'
``precision`` (``estimator.precision``), the ``localisation`` that picks the object's mask
component (``estimator.stereo_localisation``), the ``localisation_scale`` it runs at and the
``depth_hypotheses``
(``estimator.depth_hypotheses``). A script adds the ones it supports with
:func:`add_run_options`, and hands :func:`run_options`'s dict to ``load_estimator`` or
``EvalConfig``; a bad value is an argparse error that names the flag. The last three default
to the model's own (an exported file keeps them, ``estimator.model.checkpoint``): a flag not
given is left out of the dict.

    p = argparse.ArgumentParser()
    add_run_options(p, localisation=True, depth_hypotheses=True)
    a = p.parse_args()
    est = load_estimator(path, obj, **run_options(p, a))
"""

from __future__ import annotations

import argparse

from estimator.depth_hypotheses import check_depth_hypotheses
from estimator.precision import PRECISIONS
from estimator.stereo_localisation import (
    LOCALISATIONS,
    check_localisation_scale,
    check_scales_and_localisation,
)


def add_run_options(
    parser: argparse.ArgumentParser,
    *,
    precision: bool = True,
    localisation: bool = False,
    depth_hypotheses: bool = False,
    localisation_scope: str = "",
    hypotheses_scope: str = "",
) -> None:
    """Add ``--precision`` and, where asked, the localisation's and the depths' flags.

    Args:
        parser: the script's parser.
        precision: add ``--precision`` (a script that only writes a model file has no use
            for it).
        localisation: add ``--localisation`` (``stereo_localisation.LOCALISATIONS``) and
            ``--localisation-scale``.
        depth_hypotheses: add ``--depth-hypotheses FACTOR [FACTOR ...]``.
        localisation_scope: appended to ``--localisation``'s help where a script runs other
            methods beside the estimator, e.g. "ours and late fusion".
        hypotheses_scope: the same for ``--depth-hypotheses``, e.g. "ours only".
    """
    if precision:
        parser.add_argument(
            "--precision",
            default="auto",
            choices=PRECISIONS,
            help="the network's convolutions (auto: bf16 where the CPU/GPU has bf16 units)",
        )
    if localisation:
        parser.add_argument(
            "--localisation",
            default=None,
            choices=LOCALISATIONS,
            help="which views pick the object's mask component (two-view: the one the query "
            "agrees with; components: each of the reference's most probable ones, the most "
            "confident estimate kept; two-view-components: each of those the query agrees "
            f"with best, the most confident kept){_scope(localisation_scope)}; default: the "
            "model's own (reference for a file that stores none)",
        )
        parser.add_argument(
            "--localisation-scale",
            type=float,
            nargs="+",
            default=None,
            metavar="SCALE",
            help="localise on the whole image resized to SCALE times the network's input size "
            "(1: the size it was trained at; 2: far objects twice as large); several, e.g. "
            "1 2 3: the components localisations try the components of each"
            f"{_scope(localisation_scope)}; default: the model's own (1 for a file without)",
        )
    if depth_hypotheses:
        parser.add_argument(
            "--depth-hypotheses",
            type=float,
            nargs="+",
            default=None,
            metavar="FACTOR",
            help="estimate at each factor of the initial centre's depth and keep the most "
            f"confident, e.g. 0.8 1.0 1.25 (estimator.depth_hypotheses){_scope(hypotheses_scope)}"
            "; default: the model's own (1.0 for a file without)",
        )


def _scope(text: str) -> str:
    """``"; text"``, or nothing for no text (a flag's help suffix)."""
    return f"; {text}" if text else ""


def run_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict:
    """The parsed run-time options as keyword arguments (the keys the parser has).

    Returns:
        ``{["precision": str, "localisation": str, "localisation_scale": float | tuple,
        "depth_hypotheses": tuple[float, ...]]}``: the flags the parser has and the command
        line gave (``--precision`` always has its default), the keywords of
        ``load_estimator`` and ``EvalConfig``.

    Raises:
        SystemExit: (argparse's error) a depth factor or a scale out of range, or several
            scales with a one-component localisation, naming the flag.
    """
    out = {"precision": args.precision} if hasattr(args, "precision") else {}
    if getattr(args, "localisation", None) is not None:
        out["localisation"] = args.localisation
    checked = (
        ("localisation_scale", check_localisation_scale, "--localisation-scale"),
        ("depth_hypotheses", check_depth_hypotheses, "--depth-hypotheses"),
    )
    for key, check, flag in checked:
        if getattr(args, key, None) is not None:
            try:
                out[key] = check(getattr(args, key), name=flag)
            except ValueError as e:
                parser.error(str(e))
    if "localisation" in out and "localisation_scale" in out:
        try:
            check_scales_and_localisation(
                out["localisation_scale"], out["localisation"], "--localisation-scale"
            )
        except ValueError as e:
            parser.error(str(e))
    return out
