"""The colour of each object's visible pixels in the real frames against its renders (issue 16).

    python scripts/appearance_gap.py --objects lmo:1 lmo:8 lmo:10 \
        --rendered "data/lmo-{name}-wild/train" "data/lmo-{name}-wild-realism/train"

Prints one row per object and source: views, pixels, the median RGB, HSV value (brightness)
and saturation, and the fraction of saturated pixels (``estimator.evaluation.appearance``).
The real frames (default: the LM-O development frames) have no masks: the object's
silhouette less the annotated objects nearer the camera; unannotated objects in front of it
stay in (for an unsaturated object, its saturated fraction shows them). ``{name}`` in a
``--rendered`` folder is the object's name; a folder that does not exist is skipped.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from envs.objects import resolve_object
from estimator import bop
from estimator.evaluation.appearance import SATURATED, summarise, visible_pixels
from estimator.objects import LMO_NAMES, default_lmo_dir

LMO = default_lmo_dir()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--objects", nargs="+", default=[f"lmo:{i}" for i in LMO_NAMES])
    p.add_argument(
        "--real",
        default=None if LMO is None else str(LMO / "real_dev"),
        help="real BOP split or scene folder (default: the LM-O development frames)",
    )
    p.add_argument("--rendered", nargs="*", default=[], help="rendered split folders")
    p.add_argument("--max-views", type=int, default=300, help="views read per source")
    p.add_argument("--erode", type=int, default=2, help="pixels eroded from each mask")
    a = p.parse_args(argv)
    if a.max_views < 1:
        p.error(f"--max-views: expected >= 1, got {a.max_views}")
    if a.erode < 0:
        p.error(f"--erode: expected >= 0, got {a.erode}")
    if a.real is None:
        p.error("--real: the LM-O data (../shared/data/lmo) is not found; name the real frames")
    try:
        real = bop.list_scene_dirs(a.real)
        objs = [resolve_object(o) for o in a.objects]
        occluders = [resolve_object(f"lmo:{i}") for i in LMO_NAMES]
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None
    print(
        f"| object | source | views | pixels | median RGB | value | saturation "
        f"| saturation > {SATURATED} |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for obj in objs:
        others = [o for o in occluders if o.obj_id != obj.obj_id]
        sources = [("real", real)]
        for pattern in a.rendered:
            folder = Path(pattern.format(name=obj.name))
            if folder.is_dir():
                sources.append((str(folder), bop.list_scene_dirs(folder)))
        for label, scenes in sources:
            pixels = visible_pixels(scenes, obj, others, a.erode, a.max_views)
            if not pixels:
                print(f"| {obj.name} | {label} | 0 | 0 | - | - | - | - |")
                continue
            s = summarise(pixels)
            rgb = " ".join(f"{c:.0f}" for c in s.rgb)
            print(
                f"| {obj.name} | {label} | {s.views} | {s.pixels} | {rgb} | {s.value:.0f} "
                f"| {s.saturation:.0f} | {100 * s.saturated:.1f} % |"
            )


if __name__ == "__main__":
    main()
