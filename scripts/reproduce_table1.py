"""Table I end to end: data, both models per object, the held-out evaluation, the tables.

    python scripts/reproduce_table1.py --objects mug ape duck driller --jobs 2 --out results/table1
    python scripts/reproduce_table1.py --objects ape can cat driller duck eggbox glue holepuncher \
        --out results/table1-lmo8    # LM-O's eight objects (issue 16)

For each object, the project's own commands (each resumable, so a killed run goes on where it
stopped when started again):

1. its wild splits, where missing (``scripts/render_wild.py``): ``test`` and
   ``test_occluded``, and ``train``, ``train_occluded`` and ``val`` where a model trains;
2. the two-view estimator and the separately trained PVNet: the shipped
   ``checkpoints/{estimator,pvnet}-<name>.pt`` when present, else trained with
   ``scripts/train_estimator.py --config configs/{estimator,pvnet}_fast[_lmo_<name>].yaml``
   (``--resume`` when the run has a ``last.pt``), ``--jobs`` trainings at a time, one torch
   thread each;
3. ``scripts/evaluate_estimator.py`` on the held-out ``test`` and ``test_occluded`` splits
   with ours (coarse, coarse + fine), PVNet monocular and late fusion on PVNet's keypoints;
4. ``scripts/paper_tables.py`` over the objects: Tables I-III and Fig. 4 with 95 % intervals
   and the paired difference ours - late fusion.

``--dry-run`` prints the commands without running them.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from pathlib import Path

from estimator.evaluation.ablation import run_queue
from estimator.stereo_localisation import LOCALISATIONS
from estimator.training.config import read_config_mapping

OBJECTS: dict[str, tuple[str, str]] = {
    "mug": ("mug", ""),
    "ape": ("lmo:1", "_lmo_ape"),
    "duck": ("lmo:9", "_lmo_duck"),
    "driller": ("lmo:8", "_lmo_driller"),
    # the rest of LM-O's eight (issue 16), all shipped (the glue and holepuncher with steps=3000)
    "can": ("lmo:5", "_lmo_can"),
    "cat": ("lmo:6", "_lmo_cat"),
    "eggbox": ("lmo:10", "_lmo_eggbox"),
    "glue": ("lmo:11", "_lmo_glue"),
    "holepuncher": ("lmo:12", "_lmo_holepuncher"),
}
"""name -> (the ``--object`` of the renderers, the configs' suffix)."""
DEFAULT_OBJECTS = ("mug", "ape", "duck", "driller")
"""The objects of the shipped Table I (those with trained models)."""

METHODS = ("ours_coarse", "ours", "monocular", "late_fusion_soft_ransac")


def _file_stem(name: str) -> str:
    return name if name == "mug" else f"lmo-{name}"


def _model(kind: str, name: str) -> tuple[Path, list[str]]:
    """(the model file to use, the training command or [] when it is shipped)."""
    config = Path(f"configs/{kind}_fast{OBJECTS[name][1]}.yaml")
    shipped = Path(f"checkpoints/{kind}-{_file_stem(name)}.pt")
    out_dir = Path(read_config_mapping(config)["out_dir"])
    cmd = [sys.executable, "scripts/train_estimator.py", "--config", str(config)]
    if (out_dir / "last.pt").exists():
        cmd.append("--resume")
    cmd += ["threads=1", "num_workers=0"]
    if shipped.exists():
        return shipped, []
    return out_dir / "estimator.pt", cmd


def _run_all(commands: list[list[str]], jobs: int, dry: bool, logs: Path) -> None:
    """Run the commands, ``jobs`` at a time; stop (and stop the others) at the first failure."""
    for c in commands:
        print("+", " ".join(c), flush=True)
    if dry or not commands:
        return
    failed = run_queue({f"job{i}": [c] for i, c in enumerate(commands)}, jobs, logs,
                       env=dict(os.environ), stop_on_failure=True)  # fmt: skip
    if failed:
        raise SystemExit(f"failed: {failed[0]}; see {logs / failed[0]}.log")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--objects", nargs="+", default=list(DEFAULT_OBJECTS), choices=list(OBJECTS))
    p.add_argument("--jobs", type=int, default=2, help="processes at a time (one core each)")
    p.add_argument("--out", default="results/table1")
    p.add_argument("--dry-run", action="store_true")
    p.add_argument(
        "--localisation",
        default="reference",
        choices=LOCALISATIONS,
        help="which views pick the mask component (evaluate_estimator.py --localisation)",
    )
    a = p.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the children's cleanup
    if a.jobs < 1:
        p.error(f"--jobs: expected >= 1, got {a.jobs}")
    out = Path(a.out)
    renders, trainings, evaluations, results = [], [], [], []
    for name in a.objects:
        obj, _ = OBJECTS[name]
        data = Path(f"data/{_file_stem(name)}-wild")
        models, here = {}, []
        for kind in ("estimator", "pvnet"):
            models[kind], cmd = _model(kind, name)
            if cmd:  # a finished run resumed only exports its best checkpoint again
                here.append(cmd)
        trainings += here
        splits = (("train", "train_occluded", "val") if here else ()) + ("test", "test_occluded")
        missing = [s for s in splits if not (data / s / "render_info.json").exists()]
        if missing:
            renders.append([sys.executable, "scripts/render_wild.py", "--object", obj,
                            "--out", str(data), "--splits", *missing])  # fmt: skip
        res = out / name / "results.json"
        results.append(str(res))
        evaluations.append([
            sys.executable, "scripts/evaluate_estimator.py", "--checkpoint",
            str(models["estimator"]), "--pvnet", str(models["pvnet"]), "--data",
            str(data / "test"), str(data / "test_occluded"), "--out", str(res.parent),
            "--methods", *METHODS, "--localisation", a.localisation, "--no-progress-bar",
        ])  # fmt: skip
    logs = out / "logs"
    _run_all(renders, a.jobs, a.dry_run, logs / "render")
    _run_all(trainings, a.jobs, a.dry_run, logs / "train")
    _run_all(evaluations, a.jobs, a.dry_run, logs / "evaluate")
    tables = [sys.executable, "scripts/paper_tables.py", *results, "--out", str(out),
              "--diff", "ours", "late_fusion_soft_ransac"]  # fmt: skip
    print("+", " ".join(tables), flush=True)
    if not a.dry_run:
        subprocess.run(tables, check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
