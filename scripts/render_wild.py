"""Render an object's five "wild" splits, the data every shipped model and table uses.

    python scripts/render_wild.py --object mug --out data/mug-wild
    python scripts/render_wild.py --object lmo:1 --out data/lmo-ape-wild
    python scripts/render_wild.py --object lmo:9 --out data/lmo-duck-wild --splits train val

The splits, with the seeds and settings of README "Training the shipped models" (cameras
drawn by ``envs.viewpoints``: the object anywhere in the central 80 % of the image, 0.3-1.3 m
away): ``train`` (600 scenes x 10 views, a quarter of the steps the env's own moves, one
target lookalike), ``train_occluded`` (200, seed 500000), ``val`` (20, seed 700000), and the
held-out ``test`` (40, paper trajectories only) and ``test_occluded`` (60, seed 2000000).
Each is ``scripts/render_dataset.py`` (resumable scene by scene; ~6.5 min for all five at
320x240 on a 2-core CPU). ``--scene-config`` renders them with other scene settings (e.g.
``configs/scene_realism.yaml``); ``--distance LO HI`` draws every split's cameras at another
range of distances (e.g. ``0.5 1.5``, LM-O's real frames are 0.75-1.44 m away);
``--image-fraction 1`` puts the object's centre anywhere up to the image's border (the real
LM-O eggbox sits at the right edge).
"""

from __future__ import annotations

import argparse
import subprocess
import sys

from envs.viewpoints import ViewpointConfig

SPLITS = {
    "train": ["--scenes", "600", "--views", "10", "--env-move-prob", "0.25", "--lookalikes",
              "1", "--min-visib", "0.05"],
    "train_occluded": ["--occluded", "--seed", "500000", "--scenes", "200", "--views", "10",
                       "--env-move-prob", "0.25", "--lookalikes", "1"],
    "val": ["--seed", "700000", "--scenes", "20", "--views", "10", "--env-move-prob", "0"],
    "test": ["--scenes", "40", "--views", "10", "--env-move-prob", "0"],
    "test_occluded": ["--occluded", "--seed", "2000000", "--scenes", "60", "--views", "10",
                      "--env-move-prob", "0"],
}  # fmt: skip
"""Each split's ``render_dataset.py`` flags."""

DEFAULT_DISTANCE = ViewpointConfig().distance_m
"""The cameras' distances without ``--distance`` (``envs.viewpoints``), metres."""

DEFAULT_IMAGE_FRACTION = ViewpointConfig().image_fraction
"""The central fraction of the image the object's centre lands in without ``--image-fraction``."""


def _checked(flag: str, **fields) -> ViewpointConfig:
    """``ViewpointConfig(**fields)``, the sampler's own bounds, before any split is rendered.

    Its error ("distance_m: expected ...") names the command-line ``flag`` instead.
    """
    try:
        return ViewpointConfig(**fields)
    except ValueError as e:
        raise ValueError(f"{flag}: {str(e).split(': ', 1)[1]}") from e


def commands(
    obj: str,
    out: str,
    splits=tuple(SPLITS),
    scene_config: str | None = None,
    distance: tuple[float, float] | None = None,
    image_fraction: float | None = None,
):
    """The ``render_dataset.py`` command of each split.

    ``distance`` = (low, high) metres; ``image_fraction``: the object's centre anywhere in
    this central fraction of the image's width and height (``envs.viewpoints``; 1: up to the
    border, the object partly cut off there).
    """
    extra = ["--scene-config", scene_config] if scene_config else []
    if distance is not None:
        lo, hi = _checked("distance", distance_m=distance).distance_m
        extra += ["--distance", repr(lo), repr(hi)]
    if image_fraction is not None:
        _checked("image-fraction", image_fraction=image_fraction)
        extra += ["--image-fraction", repr(float(image_fraction))]
    return [
        [sys.executable, "scripts/render_dataset.py", "--out", out, "--object", obj,
         "--split", s, *SPLITS[s], *extra]
        for s in splits
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--object", required=True, help="built-in name or lmo:<obj_id>")
    p.add_argument("--out", required=True, help="dataset root (e.g. data/lmo-duck-wild)")
    p.add_argument("--splits", nargs="+", default=list(SPLITS), choices=list(SPLITS))
    p.add_argument("--scene-config", default=None, help="YAML of SceneConfig fields")
    p.add_argument(
        "--distance",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="camera distances of every split, metres (default {} {})".format(*DEFAULT_DISTANCE),
    )
    p.add_argument(
        "--image-fraction",
        type=float,
        default=None,
        metavar="F",
        help="the object's centre anywhere in this central fraction of the image "
        f"(default {DEFAULT_IMAGE_FRACTION}; 1: up to the border)",
    )
    a = p.parse_args(argv)
    try:
        cmds = commands(a.object, a.out, a.splits, a.scene_config, a.distance, a.image_fraction)
    except ValueError as e:
        p.error(f"--{e}")
    for cmd in cmds:
        print(" ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
