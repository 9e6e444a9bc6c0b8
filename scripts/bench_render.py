"""Rendering benchmark: rgb-only frames/s, rgb+depth+masks views/s and reset time.

Usage:
    .venv/bin/python scripts/bench_render.py [--object mug] [--width 320 --height 240]
        [--frames 300] [--views 100] [--resets 30] [--scene-config configs/scene_realism.yaml]

Prints one row per setting (shadows off / on, anti-aliasing off / on) at the given size.
Cameras are sampled on the default cap around the target; scenes use the default
distractor range, reset once per 10 views. The measurements are ``envs.benchmark``'s.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from envs.benchmark import bench_render
from envs.scene_config import SceneConfig, load_scene_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="mug", help="target object (built-in name)")
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--frames", type=int, default=300, help="rgb-only frames per setting")
    parser.add_argument("--views", type=int, default=100, help="full views per setting")
    parser.add_argument("--resets", type=int, default=30, help="resets timed per setting")
    parser.add_argument(
        "--scene-config", default=None,
        help="also a row for this YAML of SceneConfig fields (e.g. configs/scene_realism.yaml)",
    )  # fmt: skip
    args = parser.parse_args()

    settings = [(False, False), (True, False), (False, True)]
    rows = []
    for shadows, antialias in settings:
        config = SceneConfig(
            width=args.width, height=args.height, shadows=shadows, antialias=antialias
        )
        rows.append(bench_render(args.object, config, args.frames, args.views, args.resets))
    if args.scene_config:
        config = load_scene_config(args.scene_config, width=args.width, height=args.height)
        label = f"{Path(args.scene_config).stem}"
        rows.append(bench_render(args.object, config, args.frames, args.views, args.resets, label))

    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"TabletopScene({args.object!r}) at {args.width}x{args.height}; load average {load}")
    print(f"| {'setting':<20} | rgb-only frames/s | rgb+depth+masks views/s | reset ms (max) |")
    print(f"|{'-' * 22}|{'-' * 19}|{'-' * 25}|{'-' * 16}|")
    for r in rows:
        reset = f"{r.reset_ms:.1f} ({r.reset_ms_max:.1f})"
        print(f"| {r.setting:<20} | {r.rgb_fps:17.0f} | {r.full_vps:23.0f} | {reset:>14} |")


if __name__ == "__main__":
    main()
