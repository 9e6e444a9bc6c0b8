"""How faithfully the renderer draws the LM-O meshes' scanned colours (issue 16).

For each object: the mean absolute RGB difference (1/255) between the rendered pixel and the
vertex colour at every visible vertex, lit by ambient light only
(``envs.appearance.vertex_colour_errors``), for the baked UV texture
(``SceneConfig.object_texture``) and the k-means colour parts (the shipped models' renders).

Usage:
    python scripts/check_appearance.py --objects lmo:1 lmo:5 lmo:6 lmo:8 lmo:9 lmo:10 lmo:11 lmo:12
"""

from __future__ import annotations

import argparse

import numpy as np

from envs.appearance import vertex_colour_errors
from envs.objects import resolve_object


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--objects", nargs="+", default=["lmo:1", "lmo:8", "lmo:9"])
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    a = p.parse_args()
    print("| object | visible vertices | texture: median / mean (1/255) | shades: median / mean |")
    print("|---|---|---|---|")
    for name in a.objects:
        obj = resolve_object(name)
        t = vertex_colour_errors(obj, True, (a.width, a.height))
        s = vertex_colour_errors(obj, False, (a.width, a.height))
        print(f"| {name} ({obj.name}) | {len(t)} | {np.median(t):.1f} / {t.mean():.1f} | "
              f"{np.median(s):.1f} / {s.mean():.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
