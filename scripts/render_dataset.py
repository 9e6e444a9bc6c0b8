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

from envs.dataset import render_dataset
from envs.scene_config import load_scene_config
from envs.viewpoints import ViewpointConfig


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
    p.add_argument("--lookalikes", type=int, default=0, help="target copies among distractors")
    d = ViewpointConfig()
    p.add_argument("--distance", type=float, nargs=2, default=d.distance_m, help="metres")
    p.add_argument("--elevation", type=float, nargs=2, default=d.elevation_deg, help="degrees")
    p.add_argument(
        "--image-fraction", type=float, default=d.image_fraction,
        help="target centre anywhere in this central fraction of the image (0: looked at)",
    )  # fmt: skip
    p.add_argument("--roll", type=float, default=d.roll_deg, help="roll in +-this, degrees")
    p.add_argument("--mean-baseline", type=float, default=d.mean_baseline_m, help="metres")
    p.add_argument("--min-baseline", type=float, default=d.min_baseline_m, help="metres")
    p.add_argument(
        "--env-move-prob", type=float, default=d.env_move_prob,
        help="share of trajectory steps that are env-style moves",
    )  # fmt: skip
    p.add_argument("--max-move", type=float, default=d.max_move_m, help="env move, metres")
    p.add_argument(
        "--fixation-offset", type=float, default=d.fixation_offset_m,
        help="env moves fixate target + N(0, this) along the ray, metres",
    )  # fmt: skip
    p.add_argument(
        "--min-visib", type=float, default=d.min_visib_fract,
        help="re-draw views showing less of the target than this (--occluded: at least 0.1)",
    )  # fmt: skip
    p.add_argument(
        "--scene-config", default=None,
        help="YAML of SceneConfig fields (e.g. configs/scene_realism.yaml); the flags above win",
    )  # fmt: skip
    p.add_argument("--no-progress-bar", action="store_true")
    args = p.parse_args(argv)

    stats = render_dataset(
        args.out,
        object_name=args.object,
        num_scenes=args.scenes,
        views_per_scene=args.views,
        seed=args.seed,
        scene_config=load_scene_config(
            args.scene_config,
            width=args.width,
            height=args.height,
            fovy_deg=args.fovy,
            shadows=args.shadows,
            target_lookalikes=args.lookalikes,
        ),
        viewpoints=ViewpointConfig(
            distance_m=tuple(args.distance),
            elevation_deg=tuple(args.elevation),
            image_fraction=args.image_fraction,
            roll_deg=args.roll,
            mean_baseline_m=args.mean_baseline,
            min_baseline_m=args.min_baseline,
            env_move_prob=args.env_move_prob,
            max_move_m=args.max_move,
            fixation_offset_m=args.fixation_offset,
            min_visib_fract=args.min_visib,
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
