"""Shortcut probes of an estimator (``envs.probes``): figures with 95 % bootstrap intervals.

    python scripts/probe_estimator.py --estimator checkpoints/estimator-mug.pt
    python scripts/probe_estimator.py --estimator checkpoints/estimator-lmo-ape.pt --object lmo:1

(a) the predicted mask's centroid error (pixels at 160 x 120) with the camera aimed at the
object and 10 / 25 / 40 % of the image width away; (b) success with the query camera looking
at the true centre vs 10 cm off, on the same pairs; (c) found on blank, noise and
object-absent reference images; (d) found and success with the object at 0.35 m and 1.2 m
(``--depths``), with ``--true-centre`` also given the true centre (the network alone).
``--probes d`` runs only some of them.
Scenes are drawn from held-out seeds (``--seed``, default 3_000_000: no training or test
split uses them).
"""

from __future__ import annotations

import argparse

import numpy as np

from envs.objects import resolve_object
from envs.probes import absent_probe, aim_probe, depth_probe, fixation_probe
from estimator.evaluation.intervals import bootstrap_mean, paired_difference
from estimator.io import atomic_write_json
from estimator.loading import load_estimator
from estimator.run_options import add_run_options, run_options


def _pct(x: np.ndarray) -> str:
    iv = bootstrap_mean(np.asarray(x, np.float64))
    return f"{100 * iv.value:5.1f} % [{100 * iv.low:5.1f}, {100 * iv.high:5.1f}]"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--estimator", required=True, help="exported estimator or checkpoint")
    p.add_argument("--object", default="mug", help="built-in name or lmo:<obj_id>")
    p.add_argument("--seed", type=int, default=3_000_000, help="first scene seed")
    p.add_argument("--aim-scenes", type=int, default=100)
    p.add_argument("--fixation-pairs", type=int, default=200)
    p.add_argument("--absent-scenes", type=int, default=50)
    p.add_argument("--depth-scenes", type=int, default=100)
    p.add_argument("--depths", type=float, nargs="+", default=[0.35, 1.2], help="(d), metres")
    p.add_argument(
        "--true-centre", action="store_true", help="(d) again with the true centre given, paired"
    )
    p.add_argument("--probes", nargs="+", default=list("abcd"), choices=list("abcd"))
    add_run_options(p, localisation=True, depth_hypotheses=True)
    p.add_argument("--json", default=None, help="also write the figures here")
    args = p.parse_args(argv)
    counts = {"a": "aim_scenes", "b": "fixation_pairs", "c": "absent_scenes", "d": "depth_scenes"}
    for name in (counts[k] for k in args.probes):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}: expected >= 1, got {getattr(args, name)}")
    if any(not (0.1 <= z <= 3.0) for z in args.depths):
        p.error(f"--depths: expected distances in [0.1, 3] metres, got {args.depths}")

    obj = resolve_object(args.object)
    est = load_estimator(args.estimator, obj, **run_options(p, args))
    s0 = args.seed
    report: dict = {"estimator": args.estimator, "object": args.object, "seed": s0}

    if "a" in args.probes:
        _aim(est, obj, args, report)
    if "b" in args.probes:
        _fixation(est, obj, args, report)
    if "c" in args.probes:
        _absent(est, obj, args, report)
    if "d" in args.probes:
        _depth(est, obj, args, report)
    if args.json:
        atomic_write_json(args.json, report)
        print(f"wrote {args.json}")


def _aim(est, obj, args, report: dict) -> None:
    s0 = args.seed
    aim = aim_probe(est, range(s0, s0 + args.aim_scenes), object_model=obj)
    print(f"(a) mask centroid error at 160x120, {args.aim_scenes} scenes, camera at 0.6 m")
    report["aim"] = {}
    for o, err in aim.items():
        found = np.isfinite(err)
        med = float(np.median(err[found])) if found.any() else float("nan")
        iv = bootstrap_mean(found.astype(float))
        print(
            f"    offset {100 * o:4.0f} % of W: median {med:5.2f} px, 90th pct "
            f"{np.percentile(err[found], 90) if found.any() else np.nan:5.2f} px, "
            f"found {100 * iv.value:5.1f} %"
        )
        report["aim"][str(o)] = {"median_px": med, "found": iv.value, "errors": err.tolist()}


def _fixation(est, obj, args, report: dict) -> None:
    s1 = args.seed + 10_000
    fix = fixation_probe(est, range(s1, s1 + args.fixation_pairs), object_model=obj)
    diff = paired_difference(fix["off"].astype(float), fix["true"].astype(float))
    print(f"(b) fixation, {args.fixation_pairs} pairs (query moved 10-30 cm sideways/up/down)")
    print(f"    looking at the true centre: {_pct(fix['true'])}")
    print(f"    looking 10 cm off it:       {_pct(fix['off'])}")
    print(
        f"    off - true: {100 * diff.value:+5.1f} points "
        f"[{100 * diff.low:+5.1f}, {100 * diff.high:+5.1f}]"
    )
    report["fixation"] = {k: v.tolist() for k, v in fix.items()}
    report["fixation"]["difference"] = diff._asdict()


def _absent(est, obj, args, report: dict) -> None:
    s2 = args.seed + 20_000
    absent = absent_probe(est, range(s2, s2 + args.absent_scenes), object_model=obj)
    print(f"(c) found on images without the object, {args.absent_scenes} each")
    for k in ("blank", "noise", "absent"):
        print(
            f"    {k:6s}: found {_pct(absent[k])}, "
            f"mean confidence {absent[k + '_confidence'].mean():.3f}"
        )
    report["absent"] = {k: v.tolist() for k, v in absent.items()}


def _depth(est, obj, args, report: dict) -> None:
    seeds = range(args.seed + 30_000, args.seed + 30_000 + args.depth_scenes)
    depth = depth_probe(est, seeds, depths=args.depths, object_model=obj)
    print(f"(d) object near and far, {args.depth_scenes} scenes")
    for z, r in depth.items():
        dz = r["center_depth_error"][np.isfinite(r["center_depth_error"])]
        med = 100 * float(np.median(dz)) if dz.size else float("nan")
        print(
            f"    {z:.2f} m: found {_pct(r['found'])}, ADD(-S) < 0.1 d {_pct(r['success'])}, "
            f"initial centre's depth off by {med:.1f} cm (median)"
        )
    report["depth"] = {str(z): {k: v.tolist() for k, v in r.items()} for z, r in depth.items()}
    if not args.true_centre:
        return
    given = depth_probe(est, seeds, depths=args.depths, object_model=obj, true_center=True)
    print("    the same pairs with the true centre given (the network alone):")
    report["depth_true_centre"] = {}
    for z, r in given.items():
        diff = paired_difference(r["success"].astype(float), depth[z]["success"].astype(float))
        print(
            f"    {z:.2f} m: ADD(-S) < 0.1 d {_pct(r['success'])}, given - localised "
            f"{100 * diff.value:+5.1f} points [{100 * diff.low:+5.1f}, {100 * diff.high:+5.1f}]"
        )
        report["depth_true_centre"][str(z)] = {k: v.tolist() for k, v in r.items()}


if __name__ == "__main__":
    main()
