"""Dataset-writing throughput (render + PNG encode + atomic writes), views/s, at 320x240.

    python scripts/bench_dataset.py [--scenes 4] [--views 10] [--object mug]

Prints one line per shadow setting. Includes the per-scene reset (physics settling);
excludes building the scene (compiled once per run).
"""

from __future__ import annotations

import argparse
import tempfile
import warnings

from envs.dataset import render_dataset
from envs.scene import SceneConfig


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenes", type=int, default=4)
    p.add_argument("--views", type=int, default=10)
    p.add_argument("--object", default="mug")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", UserWarning)  # far-depth notes
    for shadows in (False, True):
        with tempfile.TemporaryDirectory() as out:
            stats = render_dataset(
                out,
                object_name=args.object,
                num_scenes=args.scenes,
                views_per_scene=args.views,
                scene_config=SceneConfig(width=args.width, height=args.height, shadows=shadows),
                progress=False,
            )
        print(
            f"dataset writing {args.width}x{args.height} shadows={'on ' if shadows else 'off'}: "
            f"{stats.views_per_s:6.1f} views/s ({stats.views_rendered} views, "
            f"{args.views} per scene; rgb+depth+mask+mask_visib PNGs + JSONs)"
        )


if __name__ == "__main__":
    main()
