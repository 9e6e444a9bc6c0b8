"""Render a BOP dataset of camera trajectories (pairs = adjacent views) around one object.

    python scripts/render_dataset.py --out data/mug --object mug --scenes 200 --views 8
    python scripts/render_dataset.py --out data/mug --object mug --split test --scenes 50
    python scripts/render_dataset.py --out data/mug --object mug --split test_occluded --occluded
    python scripts/render_dataset.py --out data/lmo-ape --object lmo:1 --scenes 100

Scene i uses seed base_seed + i; the base seed defaults to 0 for train* splits and 1_000_000
for the others, so train and test never share a scene. Killing the script and running it
again resumes: complete scenes are skipped, the interrupted one is rewritten.
"""

from __future__ import annotations

import argparse

from envs.dataset import TrajectoryConfig, render_dataset
from envs.scene import SceneConfig


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", required=True, help="dataset root folder")
    p.add_argument("--object", default="mug", help="built-in object name or lmo:<obj_id>")
    p.add_argument("--split", default="train", help="split folder: train, test, test_occluded, ...")
    p.add_argument("--scenes", type=int, default=10, help="number of scenes (trajectories)")
    p.add_argument("--views", type=int, default=8, help="views per scene")
    p.add_argument("--seed", type=int, default=None, help="base seed (default: by split)")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--fovy", type=float, default=45.0, help="vertical field of view, degrees")
    p.add_argument("--shadows", action="store_true", help="shadows on (slower)")
    p.add_argument("--occluded", action="store_true", help="distractors against the target")
    p.add_argument("--mean-baseline", type=float, default=0.17, help="metres (paper: 0.17)")
    p.add_argument("--min-baseline", type=float, default=0.004, help="metres (paper: 0.004)")
    p.add_argument("--distance", type=float, nargs=2, default=(0.45, 0.75), help="metres")
    p.add_argument("--elevation", type=float, nargs=2, default=(25.0, 65.0), help="degrees")
    p.add_argument("--no-progress-bar", action="store_true")
    args = p.parse_args(argv)

    stats = render_dataset(
        args.out,
        object_name=args.object,
        num_scenes=args.scenes,
        views_per_scene=args.views,
        seed=args.seed,
        scene_config=SceneConfig(
            width=args.width, height=args.height, fovy_deg=args.fovy, shadows=args.shadows
        ),
        trajectory=TrajectoryConfig(
            mean_baseline_m=args.mean_baseline,
            min_baseline_m=args.min_baseline,
            distance_m=tuple(args.distance),
            elevation_deg=tuple(args.elevation),
        ),
        split=args.split,
        occluded=args.occluded,
        progress=not args.no_progress_bar,
    )
    print(
        f"{stats.split_dir}: {stats.num_scenes} scenes ({stats.scenes_rendered} rendered now, "
        f"{stats.views_rendered} views, {stats.views_per_s:.1f} views/s)"
    )
    b = (stats.baseline_mean_m, stats.baseline_min_m, stats.baseline_max_m)
    print("adjacent baselines: mean {:.4f} m, min {:.4f} m, max {:.4f} m".format(*b))
    print(f"visible fraction: {stats.visib_fract_min:.2f} - {stats.visib_fract_max:.2f}")


if __name__ == "__main__":
    main()
