"""Rendering benchmark: rgb-only frames/s, rgb+depth+masks views/s and reset time.

Usage:
    .venv/bin/python scripts/bench_render.py [--object mug] [--width 320 --height 240]
        [--frames 300] [--views 100] [--resets 30]

Prints one row per setting (shadows off / on, anti-aliasing off / on) at the given size.
Cameras are sampled on the default cap around the target; scenes use the default
distractor range, reset once per 10 views.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import NamedTuple

import numpy as np

from envs.scene import SceneConfig, TabletopScene


class BenchRow(NamedTuple):
    """One measured setting."""

    setting: str
    rgb_fps: float  # rgb-only frames per second
    full_vps: float  # rgb + depth + both masks, views per second
    reset_ms: float  # mean TabletopScene.reset time, milliseconds
    reset_ms_max: float  # slowest reset, milliseconds


def bench(target: str, config: SceneConfig, frames: int, views: int, resets: int) -> BenchRow:
    """Measure one scene configuration."""
    with TabletopScene(target, config) as scene:
        times = []
        for seed in range(resets):
            t0 = time.perf_counter()
            scene.reset(seed)
            times.append(time.perf_counter() - t0)
        rng = np.random.default_rng(0)
        scene.reset(0)
        poses = [scene.sample_camera(rng) for _ in range(16)]
        scene.render_rgb(poses[0])  # warm-up
        t0 = time.perf_counter()
        for i in range(frames):
            scene.render_rgb(poses[i % len(poses)])
        rgb_fps = frames / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        for i in range(views):
            if i % 10 == 0:
                scene.reset(1000 + i)
                poses = [scene.sample_camera(rng) for _ in range(10)]
            scene.render(poses[i % 10])
        elapsed = time.perf_counter() - t0
        n_resets = (views + 9) // 10
        full_vps = views / max(elapsed - n_resets * float(np.mean(times)), 1e-9)
    shadows = "on " if config.shadows else "off"
    aa = "on " if config.antialias else "off"
    return BenchRow(
        f"shadows {shadows} aa {aa}",
        rgb_fps,
        full_vps,
        1e3 * float(np.mean(times)),
        1e3 * max(times),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="mug", help="target object (built-in name)")
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--frames", type=int, default=300, help="rgb-only frames per setting")
    parser.add_argument("--views", type=int, default=100, help="full views per setting")
    parser.add_argument("--resets", type=int, default=30, help="resets timed per setting")
    args = parser.parse_args()

    settings = [(False, False), (True, False), (False, True)]
    rows = []
    for shadows, antialias in settings:
        config = SceneConfig(
            width=args.width, height=args.height, shadows=shadows, antialias=antialias
        )
        rows.append(bench(args.object, config, args.frames, args.views, args.resets))

    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"TabletopScene({args.object!r}) at {args.width}x{args.height}; load average {load}")
    print(f"| {'setting':<20} | rgb-only frames/s | rgb+depth+masks views/s | reset ms (max) |")
    print(f"|{'-' * 22}|{'-' * 19}|{'-' * 25}|{'-' * 16}|")
    for r in rows:
        reset = f"{r.reset_ms:.1f} ({r.reset_ms_max:.1f})"
        print(f"| {r.setting:<20} | {r.rgb_fps:17.0f} | {r.full_vps:23.0f} | {reset:>14} |")


if __name__ == "__main__":
    main()
