"""Issue 16's realism ablation: what each render / augmentation setting adds on real frames.

    python scripts/ablate_realism.py --object lmo:1 --config configs/estimator_fast_lmo_ape.yaml \
        --plain-data data/lmo-ape-wild --steps 6000

Every row renders the training splits (``train``, ``train_occluded``, ``val`` of
``scripts/render_wild.py``: the seeds, cameras and counts of the plain data) with the row's
``SceneConfig`` settings into ``<data>/<row>``, trains the estimator config with the row's
``TrainConfig`` changes into ``<runs>/<row>``, and scores it (ours coarse + fine, and coarse
only) on the real development pairs (``--real``) and the plain held-out renders
(``<plain-data>/test``, ``test_occluded``) into ``<results>/<row>``, and its localisation on
the real pairs (``scripts/evaluate_real_dev.py``: mask IoU, centroid error) beside it. Rows
whose scene equals the plain one train on ``--plain-data`` itself. A finished step is not
redone (renders resume scene by scene, training from ``last.pt``). The table (each split's
accuracy with its 95 % interval and the paired difference to ``plain``) is printed and
written to ``<results>/table.md``, with the localisation's table under it (where every
row's real-frame pose accuracy is 0 %, the localisation still tells the rows apart).

Rows (``configs/scene_realism.yaml`` holds the scene settings of ``all``):
  plain            the shipped models' renders and training
  texture          the target's vertex colours as a baked UV texture (``object_texture``)
  surfaces         procedural table, floor and backdrop-wall textures
  lights           0-3 extra spot lights, coloured lights, wider light ranges
  clutter          the other LM-O objects among the distractors, up to 8
  sensor           white balance, tone curve, motion blur and JPEG in the augmentation
  all              every row above together

``--checkpoint-row NAME=PATH`` adds a row scored from a trained estimator (nothing rendered or
trained), e.g. ``shipped=checkpoints/estimator-lmo-ape.pt``: the plain recipe trained once
more, so that its difference to ``plain`` shows how far two runs of one recipe differ (the
intervals resample pairs, not training runs).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

import yaml

from estimator.evaluation.ablation import (
    LOCALISATION_FILE,
    ablation_table,
    localisation_table,
    run_queue,
    train_command,
)
from estimator.io import atomic_write_text

REALISM = "configs/scene_realism.yaml"

SCENE_ROWS: dict[str, dict] = {
    "texture": {"object_texture": True},
    "surfaces": {"random_textures": True, "backdrop": True},
    "lights": {
        "extra_lights": [0, 3],
        "light_colour": 0.3,
        "light_diffuse": [0.35, 1.0],
        "light_ambient": [0.1, 0.4],
        "light_elevation_deg": [20.0, 88.0],
    },  # fmt: skip
    "clutter": {"distractor_models_dir": "../shared/data/lmo/models", "max_distractors": 8},
}
"""Scene settings (``SceneConfig`` fields) of the rows that change the renders."""

SENSOR = {"augment_config": {"channel_gain": 0.15, "gamma": 0.2, "motion_blur_prob": 0.2,
                             "jpeg_prob": 0.3}}  # fmt: skip
"""The ``sensor`` row's ``TrainConfig`` change."""


def rows(realism_file: str = REALISM) -> dict[str, tuple[dict, dict]]:
    """Row name -> (``SceneConfig`` changes, ``TrainConfig`` changes)."""
    all_scene = yaml.safe_load(Path(realism_file).read_text())
    out: dict[str, tuple[dict, dict]] = {"plain": ({}, {})}
    out.update({name: (scene, {}) for name, scene in SCENE_ROWS.items()})
    out["sensor"] = ({}, SENSOR)
    out["all"] = (all_scene, SENSOR)
    return out


def _job(
    name: str,
    scene: dict,
    train: dict,
    args: argparse.Namespace,
    write: bool = True,
    checkpoint: str | None = None,
) -> list[list[str]]:
    """The commands of one row: render (unless plain), train, evaluate.

    ``write`` writes the row's ``scene.yaml`` the render reads (``--dry-run`` writes nothing);
    ``checkpoint``: the row's trained estimator, only evaluated (``scene`` and ``train`` unused).
    """
    run_dir, res_dir = Path(args.runs) / name, Path(args.results) / name
    model = checkpoint or str(run_dir / "estimator.pt")
    if checkpoint:
        scene, train = {}, {}
    data = Path(args.plain_data) if not scene else Path(args.data) / name
    cmds = []
    if scene:
        scene_file = res_dir / "scene.yaml"
        if write:
            res_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(scene_file, yaml.safe_dump(scene))
        cmds.append([sys.executable, "scripts/render_wild.py", "--out", str(data),
                     "--object", args.object, "--splits", "train", "train_occluded", "val",
                     "--scene-config", str(scene_file)])  # fmt: skip
    train_cmd = None if checkpoint else train_command(
        args.config, run_dir, train,
        {"data": [str(data / "train"), str(data / "train_occluded")],
         "val_data": [str(data / "val")], "steps": args.steps, "out_dir": str(run_dir),
         "progress": False},
    )  # fmt: skip
    if train_cmd:
        cmds.append(train_cmd)
    if not (res_dir / "results.json").exists():
        held_out = [str(Path(args.plain_data) / s) for s in ("test", "test_occluded")]
        cmds.append([sys.executable, "scripts/evaluate_estimator.py",
                     "--checkpoint", model, "--data", args.real,
                     *held_out, "--out", str(res_dir), "--methods", "ours_coarse", "ours",
                     "--hard-cases", "0", "--no-progress-bar"])  # fmt: skip
    if not (res_dir / LOCALISATION_FILE).exists():
        cmds.append([sys.executable, "scripts/evaluate_real_dev.py",
                     "--estimator", model, "--object", args.object,
                     "--scene", str(Path(args.real) / "000002"),
                     "--json", str(res_dir / LOCALISATION_FILE)])  # fmt: skip
    return cmds


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--object", default="lmo:1", help="the target (lmo:<id>)")
    p.add_argument("--config", default="configs/estimator_fast_lmo_ape.yaml")
    p.add_argument("--plain-data", default="data/lmo-ape-wild", help="the plain renders' root")
    p.add_argument("--real", default="../shared/data/lmo/real_dev", help="real pairs (BOP)")
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--data", default="data/realism", help="where the rows' renders go")
    p.add_argument("--runs", default="runs/realism")
    p.add_argument("--results", default="results/realism")
    p.add_argument("--rows", nargs="+", default=None, help="a subset of the rows, in order")
    p.add_argument("--parallel", type=int, default=1)
    p.add_argument("--dry-run", action="store_true", help="print the commands only")
    p.add_argument("--table-only", action="store_true", help="only print the table")
    p.add_argument("--n-boot", type=int, default=2000)
    p.add_argument(
        "--checkpoint-row", action="append", default=[], metavar="NAME=PATH",
        help="a row scored from a trained estimator (nothing rendered or trained)",
    )  # fmt: skip
    args = p.parse_args(argv)
    all_rows = rows()
    names = args.rows or list(all_rows)
    unknown = sorted(set(names) - set(all_rows))
    if unknown:
        raise SystemExit(f"--rows: unknown {unknown}; expected some of {list(all_rows)}")
    checkpoints = {}
    for item in args.checkpoint_row:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise SystemExit(f"--checkpoint-row: expected NAME=PATH, got {item!r}")
        if name in all_rows or name in checkpoints:
            raise SystemExit(f"--checkpoint-row: {name!r} is already a row")
        if not Path(path).is_file():
            raise SystemExit(f"--checkpoint-row: {path} is not a file")
        checkpoints[name] = path
    jobs = {n: _job(n, *all_rows[n], args, write=not args.dry_run) for n in names}
    jobs.update({n: _job(n, {}, {}, args, checkpoint=c) for n, c in checkpoints.items()})
    names = [*names, *checkpoints]
    if args.dry_run:
        for n, cmds in jobs.items():
            print(f"# {n}")
            print("\n".join(" ".join(c[1:]) for c in cmds))
        return
    if not args.table_only:
        log_dir = Path("logs/realism")
        log_dir.mkdir(parents=True, exist_ok=True)
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # stop the running rows too
        run_queue(jobs, args.parallel, log_dir)
    footer = f"{args.steps} steps per row ({args.config}, {args.object});"
    names = ["plain", *[n for n in names if n != "plain"]]
    text = ablation_table(names, Path(args.results), Path(args.runs), "plain", args.n_boot, footer)
    loc = localisation_table(names, Path(args.results), "plain", args.n_boot)
    text += f"\n{loc}" if loc else ""
    print(text)
    atomic_write_text(Path(args.results) / "table.md", text)


if __name__ == "__main__":
    main()
