"""Kill long jobs with SIGKILL at random points, resume them, and check nothing was lost.

    python scripts/fault_injection.py --work /tmp/faults [--kills 3] [--seed 0]
        [--only dataset,estimator,ppo]

Three jobs, each on a TINY configuration (seconds per run):

* ``dataset``: ``scripts/render_dataset.py`` (4 scenes x 6 views at 160 x 120);
* ``estimator``: ``scripts/train_estimator.py`` on the synthetic BOP set of
  ``tests/estimator/tiny_bop.py`` (preset "tiny", 60 steps, a checkpoint every 4);
* ``ppo``: ``scripts/train_agent.py`` with ``estimator=analytic`` (192 env steps, a checkpoint
  every 32).

For each job: one uninterrupted reference run; then a run that is SIGKILLed (the whole process
group, workers included) at a random point of its progress ``--kills`` times, each time checked
and resumed, and finally run to the end. Checks after every kill and at the end:

* no file is truncated or corrupt: every PNG decodes, every JSON parses, every ``.pt`` loads
  with ``torch.load(weights_only=True)``, every ``.zip`` passes ``ZipFile.testzip``;
* at most one checkpoint interval of work is lost (dataset: only the interrupted scene is
  rendered again; training: the resumed run starts from the last checkpoint, which is at most
  one interval behind the progress seen before the kill);
* the final result matches the reference (dataset: byte-identical files; training: the same
  final step and finite metrics; the weights' difference is printed).

Exit status 0 when every check passed; a line per check is printed. The logic lives in
functions that ``tests/robustness/test_fault_injection.py`` imports.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
ENV = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
TIMEOUT_S = 600


class FaultCheckError(AssertionError):
    """A fault-injection check failed."""


def _check(ok: bool, what: str) -> None:
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        raise FaultCheckError(what)


# ----------------------------------------------------------------------------- processes


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    f = open(log, "ab")  # noqa: SIM115 - closed by _finish/_kill
    p = subprocess.Popen(
        cmd, cwd=REPO, env=ENV, stdout=f, stderr=subprocess.STDOUT, start_new_session=True
    )
    p._log = f  # type: ignore[attr-defined]
    return p


def _kill(p: subprocess.Popen) -> None:
    """SIGKILL the process and everything in its session (vector-env workers, loaders)."""
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait()
    p._log.close()  # type: ignore[attr-defined]


def _finish(p: subprocess.Popen, log: Path) -> str:
    try:
        rc = p.wait(timeout=TIMEOUT_S)
    finally:
        p._log.close()  # type: ignore[attr-defined]
    out = log.read_text(errors="replace")
    if rc != 0:
        raise FaultCheckError(f"run failed (rc {rc}), log {log}:\n{out[-3000:]}")
    return out


def _run(cmd: list[str], log: Path) -> str:
    log.write_bytes(b"")
    return _finish(_start(cmd, log), log)


def _kill_when(p: subprocess.Popen, ready: Callable[[], bool], rng: random.Random, jitter_s: float):
    """Wait until ``ready()`` (or the process ends), sleep a random time, SIGKILL."""
    deadline = time.time() + TIMEOUT_S
    while not ready() and p.poll() is None and time.time() < deadline:
        time.sleep(0.005)
    time.sleep(rng.uniform(0.0, jitter_s))
    finished = p.poll() is not None
    _kill(p)
    return finished


# ----------------------------------------------------------------------------- integrity


def check_files(root: Path) -> int:
    """Decode/parse/load every PNG, JSON, .pt, .zip and .npz under ``root``; return the count.

    Temporary files (``.*.tmp``, left by a writer killed mid-file) are allowed and skipped:
    they are never read and are removed on resume.
    """
    import torch

    n = 0
    for path in sorted(root.rglob("*")):
        if not path.is_file() or path.name.endswith(".tmp"):
            continue
        suffix = path.suffix
        try:
            if suffix == ".png":
                ok = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) is not None
            elif suffix == ".json":
                json.loads(path.read_text())
                ok = True
            elif suffix == ".pt":
                ok = isinstance(torch.load(path, map_location="cpu", weights_only=True), dict)
            elif suffix == ".zip":
                with zipfile.ZipFile(path) as z:
                    ok = z.testzip() is None
            elif suffix == ".npz":
                with np.load(path) as z:
                    ok = len(z.files) > 0
            else:
                continue
        except Exception as e:  # noqa: BLE001 - any failure is a corrupt file
            ok = False
            print(f"     {path}: {type(e).__name__}: {e}")
        if not ok:
            raise FaultCheckError(f"corrupt file {path}")
        n += 1
    return n


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.endswith(".tmp")
    }


# ----------------------------------------------------------------------------- dataset


DATASET_SCENES, DATASET_VIEWS = 4, 6
DATASET_ARGS = [
    "--object",
    "mug",
    "--scenes",
    str(DATASET_SCENES),
    "--views",
    str(DATASET_VIEWS),
    "--width",
    "160",
    "--height",
    "120",
    "--no-progress-bar",
]


def fault_dataset(work: Path, kills: int, rng: random.Random) -> None:
    """Kill and resume ``render_dataset.py``; the result must be byte-identical."""
    script = str(REPO / "scripts" / "render_dataset.py")
    ref, run = work / "dataset_ref", work / "dataset_killed"
    _run([PY, script, "--out", str(ref), *DATASET_ARGS], work / "dataset_ref.log")
    n_views = DATASET_SCENES * DATASET_VIEWS
    for k in range(kills):
        log = work / f"dataset_kill{k}.log"
        p = _start([PY, script, "--out", str(run), *DATASET_ARGS], log)
        target = rng.randint(1, n_views - 1)  # kill after this many rgb images exist

        def ready(target=target):
            return len(list(run.glob("train/*/rgb/*.png"))) >= target

        finished = _kill_when(p, ready, rng, 0.02)
        n = check_files(run) if run.exists() else 0
        done = sorted(int(d.parent.name) for d in run.glob("train/*/.done"))
        _check(
            not finished,
            f"dataset kill {k + 1} after {target} of {n_views} views: {n} files "
            f"intact, complete scenes {done}",
        )
        # resume, check that only the incomplete scenes are rendered again
        out = _run([PY, script, "--out", str(run), *DATASET_ARGS], work / f"dataset_resume{k}.log")
        m = re.search(r"\((\d+) rendered now", out)
        redone = int(m.group(1)) if m else -1
        left = DATASET_SCENES - len(done)
        _check(
            redone == left,
            f"dataset resume {k + 1}: rendered the {redone} incomplete scene(s), expected {left} "
            "(work lost <= the one interrupted scene)",
        )
        a, b = _files(ref), _files(run)
        same = a.keys() == b.keys() and all(a[key] == b[key] for key in a)
        _check(same, f"dataset resume {k + 1}: {len(b)} files byte-identical to the reference")
        if k < kills - 1:
            import shutil

            shutil.rmtree(run / "train")  # the next kill starts the split again
    check_files(run)


# ----------------------------------------------------------------------------- estimator


EST_STEPS, EST_CKPT = 60, 4


def _tiny_bop_module():
    """``tests/estimator/tiny_bop.py`` (the tiny synthetic BOP dataset), loaded from its file."""
    import importlib.util

    path = REPO / "tests" / "estimator" / "tiny_bop.py"
    spec = importlib.util.spec_from_file_location("stereopose_tiny_bop", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _estimator_config(work: Path) -> Path:
    import yaml

    tiny_bop = _tiny_bop_module()
    OBJ_ID, make_tiny_bop = tiny_bop.OBJ_ID, tiny_bop.make_tiny_bop

    root = work / "tinybop"
    if not (root / "models").exists():
        make_tiny_bop(root, n_train=3, n_test=1, n_views=4)
    cfg = dict(
        data=[str(root / "train")],
        obj_id=OBJ_ID,
        preset="tiny",
        steps=EST_STEPS,
        batch_size=1,
        val_every=20,
        ckpt_every=EST_CKPT,
        val_scenes=1,
        val_max_pairs=2,
        warmup_steps=1,
        progress=False,
        threads=1,
        num_workers=0,
    )
    path = work / "estimator.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _saved_step(path: Path) -> int:
    import torch

    try:
        return int(torch.load(path, map_location="cpu", weights_only=True)["step"])
    except Exception:  # noqa: BLE001 - absent, or being renamed in this instant
        return -1


def fault_estimator(work: Path, kills: int, rng: random.Random) -> None:
    """Kill and resume ``train_estimator.py``; same final step, finite metrics."""
    import torch

    cfg = _estimator_config(work)
    script = str(REPO / "scripts" / "train_estimator.py")
    ref, run = work / "est_ref", work / "est_killed"

    def cli(out: Path, *extra: str) -> list[str]:
        return [PY, script, "--config", str(cfg), f"out_dir={out}", *extra]

    ref_out = _run(cli(ref), work / "est_ref.log")
    _check(f"final_step={EST_STEPS}" in ref_out, f"estimator reference reached step {EST_STEPS}")
    resume: list[str] = []
    for k in range(kills):
        log = work / f"est_kill{k}.log"
        p = _start(cli(run, *resume), log)
        before = max(_saved_step(run / "last.pt"), 0)
        room = max(1, (EST_STEPS - before) // EST_CKPT - 2)
        target = before + rng.randint(1, min(room, 4)) * EST_CKPT

        def ready(target=target):
            return _saved_step(run / "last.pt") >= target

        finished = _kill_when(p, ready, rng, 0.3)
        seen = _saved_step(run / "last.pt")
        n = check_files(run)
        _check(
            not finished and seen >= target and seen % EST_CKPT == 0,
            f"estimator kill {k + 1} (progress seen: step {target}): last.pt at step {seen} "
            f"loads with weights_only=True, {n} files intact",
        )
        resume = ["--resume"]
    out = _run(cli(run, "--resume"), work / "est_final.log")
    start = int(re.search(r"start_step=(\d+)", out).group(1))
    _check(
        start == seen,
        f"estimator resume started at the last checkpoint (step {start}); "
        f"work lost <= ckpt_every = {EST_CKPT} steps",
    )
    _check(f"final_step={EST_STEPS}" in out, f"estimator resumed run reached step {EST_STEPS}")
    check_files(run)
    acc = [float(re.search(r"best_accuracy=(\S+)", s).group(1)) for s in (ref_out, out)]
    _check(
        all(np.isfinite(acc)),
        f"estimator best accuracy finite: reference {acc[0]}, killed+resumed {acc[1]}",
    )
    a = torch.load(ref / "last.pt", weights_only=True)
    b = torch.load(run / "last.pt", weights_only=True)
    diff = max(
        float((a["model"][key].float() - b["model"][key].float()).abs().max()) for key in a["model"]
    )
    finite = all(torch.isfinite(v.float()).all() for v in b["model"].values())
    _check(
        a["step"] == b["step"] == EST_STEPS and finite,
        f"estimator final weights finite; max |w_ref - w_resumed| = {diff:.3g}",
    )


# ----------------------------------------------------------------------------- PPO


PPO_STEPS, PPO_CKPT = 192, 32


def _ppo_config(work: Path) -> Path:
    text = f"""StereoPose/Tabletop-v0:
  env_kwargs: {{object: mug, estimator: analytic}}
  n_envs: 1
  n_timesteps: {PPO_STEPS}
  seed: 0
  policy: MultiInputPolicy
  n_steps: 32
  batch_size: 32
  n_epochs: 1
  eval_freq: 64
  n_eval_episodes: 2
  checkpoint_freq: {PPO_CKPT}
  policy_kwargs: {{net_arch: [16]}}
  device: cpu
  torch_threads: 1
"""
    path = work / "ppo.yaml"
    path.write_text(text)
    return path


def _ppo_ckpt_steps(run: Path) -> int:
    steps = [
        int(m.group(1))
        for p in (run / "checkpoints").glob("ppo_*_steps.zip")
        if (m := re.match(r"ppo_(\d+)_steps\.zip$", p.name))
    ]
    return max(steps, default=0)


def fault_ppo(work: Path, kills: int, rng: random.Random) -> None:
    """Kill and resume ``train_agent.py``; same final step count, finite rewards."""
    cfg = _ppo_config(work)
    script = str(REPO / "scripts" / "train_agent.py")
    ref, run = work / "ppo_ref", work / "ppo_killed"

    def cli(out: Path, *extra: str) -> list[str]:
        return [
            PY,
            script,
            "--config",
            str(cfg),
            "--run-dir",
            str(out),
            "--no-progress-bar",
            *extra,
        ]

    ref_out = _run(cli(ref), work / "ppo_ref.log")
    _check(f"steps: {PPO_STEPS}" in ref_out, f"ppo reference reached {PPO_STEPS} steps")
    for k in range(kills):
        p = _start(cli(run, "--resume"), work / f"ppo_kill{k}.log")
        before = _ppo_ckpt_steps(run)
        target = min(before + rng.randint(1, 2) * PPO_CKPT, PPO_STEPS - PPO_CKPT)

        def ready(target=target):
            return _ppo_ckpt_steps(run) >= target

        finished = _kill_when(p, ready, rng, 1.0)
        seen = _ppo_ckpt_steps(run)
        n = check_files(run)
        _check(
            not finished and seen >= target,
            f"ppo kill {k + 1} (progress seen: {target} steps): last checkpoint {seen} steps, "
            f"{n} files intact",
        )
    out = _run(cli(run, "--resume"), work / "ppo_final.log")
    m = re.search(r"steps: (\d+) \(\+(\d+)", out)
    total, new = int(m.group(1)), int(m.group(2))
    _check(
        total == PPO_STEPS and new == PPO_STEPS - seen,
        f"ppo resumed from the last checkpoint ({seen}) to {total} steps (+{new}); "
        f"work lost <= checkpoint_freq = {PPO_CKPT}",
    )
    check_files(run)
    rewards = []
    for r in (ref, run):
        with np.load(r / "eval" / "evaluations.npz") as z:
            rewards.append(np.asarray(z["results"], float))
    _check(
        all(np.all(np.isfinite(x)) for x in rewards),
        f"ppo evaluation rewards finite: reference mean {rewards[0].mean():.3f}, "
        f"killed+resumed mean {rewards[1].mean():.3f}",
    )


JOBS = {"dataset": fault_dataset, "estimator": fault_estimator, "ppo": fault_ppo}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--work", required=True, help="scratch folder (created)")
    p.add_argument("--kills", type=int, default=3, help="SIGKILLs per job (>= 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the kill points")
    p.add_argument("--only", default=",".join(JOBS), help="comma-separated jobs")
    args = p.parse_args(argv)
    if args.kills < 1:
        raise SystemExit(f"--kills: expected >= 1, got {args.kills}")
    jobs = [j.strip() for j in args.only.split(",") if j.strip()]
    unknown = sorted(set(jobs) - set(JOBS))
    if unknown:
        raise SystemExit(f"--only: unknown jobs {unknown}; expected some of {sorted(JOBS)}")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    for job in jobs:
        t0 = time.perf_counter()
        (work / job).mkdir(exist_ok=True)
        JOBS[job](work / job, args.kills, rng)
        print(f"{job}: all checks passed in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
