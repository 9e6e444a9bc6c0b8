"""Running an ablation: one training + evaluation job per row, a table against a baseline.

Used by ``scripts/ablate_training.py`` (issue 19: training choices) and
``scripts/ablate_realism.py`` (issue 16: render realism). A row is a list of commands run in
order (render, train, evaluate), each skipped by its script when its output exists;
``run_queue`` runs ``parallel`` rows at once, one torch thread each by default.
``ablation_table`` scores every evaluated row against the baseline row on the same pairs:
each split's ADD(-S) < 0.1 d with its 95 % bootstrap interval and the paired difference.
``localisation_table`` does the same for the localisation on real frames (mask IoU, centre
within 10 px), which tells rows apart where every row's pose accuracy is still 0 %.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from estimator.evaluation.compare import compare, load_per_pair
from estimator.evaluation.intervals import bootstrap_mean, paired_difference

__all__ = [
    "CENTRE_PX",
    "LOCALISATION_FILE",
    "ablation_table",
    "best_val",
    "localisation_table",
    "merge_overrides",
    "run_queue",
    "train_command",
]

LOCALISATION_FILE = "real_dev_localisation.json"
"""A row's ``scripts/evaluate_real_dev.py --json`` output, beside its ``results.json``."""

CENTRE_PX = 10.0
"""A real-frame localisation counts as on the object within this centroid error (px at 160x120)."""


def merge_overrides(base: Mapping, *changes: Mapping) -> dict:
    """``base`` updated by each of ``changes`` in turn; nested dicts are merged one level."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for ch in changes:
        for k, v in ch.items():
            if isinstance(v, dict) and isinstance(out.get(k), dict):
                out[k] = {**out[k], **v}
            else:
                out[k] = v
    return out


def train_command(config: str | os.PathLike, run_dir: Path, *changes: Mapping) -> list[str] | None:
    """The ``scripts/train_estimator.py`` command of one row; None once it has exported.

    Args:
        config: the row's base training config (its ``estimator`` block is merged, not
            replaced, by a change's).
        run_dir: the row's run folder (``--resume`` when it holds a ``last.pt``).
        changes: the row's overrides, applied in turn (see ``merge_overrides``).

    Returns:
        ``[python, train_estimator.py, --config, config, (--resume), key=value ...]``, each value
        JSON (which YAML reads), or None when ``run_dir/estimator.pt`` exists.
    """
    from estimator.training.config import read_config_mapping

    run_dir = Path(run_dir)
    if (run_dir / "estimator.pt").exists():
        return None
    base = read_config_mapping(config)
    merged = merge_overrides({"estimator": base.get("estimator") or {}}, *changes)
    kv = [f"{k}={json.dumps(v)}" for k, v in merged.items()]
    resume = ["--resume"] if (run_dir / "last.pt").exists() else []
    return [sys.executable, "scripts/train_estimator.py", "--config", str(config), *resume, *kv]


def run_queue(
    jobs: Mapping[str, Sequence[Sequence[str]]],
    parallel: int,
    log_dir: Path,
    env: Mapping[str, str] | None = None,
    stop_on_failure: bool = False,
    poll_s: float = 5.0,
) -> list[str]:
    """Run each row's commands in order, ``parallel`` rows at once; logs in ``log_dir``.

    A kill of this process (an exception, ``SystemExit`` from a SIGTERM handler, Ctrl-C)
    terminates the commands still running: no orphaned trainings.

    Args:
        jobs: ``{row: [command, ...]}`` (rows with no commands are done).
        parallel: rows at once.
        log_dir: one ``<row>.log`` per row (appended); created if missing.
        env: the environment (default: this one with one OpenMP thread, passive waiting).
        stop_on_failure: at the first failed command start nothing more and terminate the
            running ones; otherwise only that row stops.
        poll_s: seconds between looks at the running commands.

    Returns:
        The rows whose command failed (their later commands are not run).
    """
    env = dict(env or {**os.environ, "OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"})
    Path(log_dir).mkdir(parents=True, exist_ok=True)
    pending = [(n, list(c)) for n, c in jobs.items() if c]
    running: dict[str, tuple[subprocess.Popen, list, object]] = {}
    failed: list[str] = []

    def start(name: str, cmds: list, log: object) -> None:
        running[name] = (subprocess.Popen(cmds[0], stdout=log, stderr=log, env=env), cmds[1:], log)

    try:
        while pending or running:
            while pending and len(running) < parallel:
                name, cmds = pending.pop(0)
                log = open(Path(log_dir) / f"{name}.log", "a")  # noqa: SIM115 - closed at the end
                print(f"start {name}: {' '.join(cmds[0][1:3])}", flush=True)
                start(name, cmds, log)
            time.sleep(poll_s)
            for name in list(running):
                proc, rest, log = running[name]
                if proc.poll() is None:
                    continue
                if proc.returncode != 0:
                    log.close()
                    del running[name]
                    failed.append(name)
                    print(f"FAILED {name} (exit {proc.returncode}); see {log_dir / name}.log")
                    if stop_on_failure:
                        pending.clear()
                        return failed  # the others are terminated below
                    continue
                if rest:
                    print(f"{name}: {' '.join(rest[0][1:3])}", flush=True)
                    start(name, rest, log)
                else:
                    log.close()
                    del running[name]
                    print(f"done {name}", flush=True)
        return failed
    finally:
        for proc, _, log in running.values():
            proc.terminate()
            proc.wait()
            log.close()


def best_val(run_dir: Path) -> str:
    """``"<best val accuracy %> @ <step>"`` of a training run's ``best.pt`` (``-`` if none)."""
    import torch

    best = Path(run_dir) / "best.pt"
    if not best.exists():
        return "-"
    ckpt = torch.load(best, map_location="cpu", weights_only=True)
    return f"{100 * float(ckpt['best_metric']):.1f} @ {int(ckpt['best_step'])}"


def ablation_table(
    names: Sequence[str],
    results_dir: Path,
    runs_dir: Path,
    baseline: str = "baseline",
    n_boot: int = 2000,
    footer: str = "",
) -> str:
    """The markdown tables (coarse + fine, coarse only) of the evaluated rows vs ``baseline``.

    Args:
        names: the rows, in table order (``baseline`` among them).
        results_dir: ``<row>/results.json`` of ``scripts/evaluate_estimator.py`` per row.
        runs_dir: ``<row>/best.pt`` per row (the best validation accuracy column).
        baseline: the row the differences are taken against.
        n_boot: bootstrap resamples.
        footer: a line under the tables (the budget, the data).
    """
    base_path = Path(results_dir) / baseline / "results.json"
    if not base_path.exists():
        raise SystemExit(f"{base_path}: the baseline is not evaluated yet")
    base = load_per_pair(base_path)
    lines = []
    for method, label in (("ours", "coarse + fine"), ("ours_coarse", "coarse only")):
        splits = None
        body = []
        for name in names:
            path = Path(results_dir) / name / "results.json"
            if not path.exists():
                continue
            cmp = compare(load_per_pair(path), base, method, method, n_boot)
            splits = splits or [r.split for r in cmp]
            cells = []
            for r in cmp:
                diff = "-" if name == baseline else r.diff.format()
                cells += [r.a.format(), diff]
            body.append(
                f"| {name} | {best_val(Path(runs_dir) / name)} | " + " | ".join(cells) + " |"
            )
        if not splits:
            continue
        head = " | ".join(f"{s} (%) | vs {baseline} (points)" for s in splits)
        lines += [f"ADD(-S) < 0.1 d, {label} (`{method}`):", "",
                  f"| row | best val (%) @ step | {head} |",
                  "|---|---|" + "---|---|" * len(splits), *body, ""]  # fmt: skip
    lines.append(
        f"{footer} 95 % bootstrap intervals over scenes ({n_boot} resamples); differences "
        "paired on the same pairs."
    )
    return "\n".join(lines) + "\n"


def _localisation(path: Path) -> dict[tuple[int, int], tuple[float, float, float]]:
    """``{(ref, query): (mask IoU, centre within CENTRE_PX, centroid px)}`` of one row."""
    pairs = json.loads(Path(path).read_text())["pairs"]
    return {
        (int(p["ref"]), int(p["query"])): (
            float(p["mask_iou"]),
            float(float(p["center_px"]) < CENTRE_PX),
            float(p["center_px"]),
        )
        for p in pairs
    }


def localisation_table(
    names: Sequence[str], results_dir: Path, baseline: str = "baseline", n_boot: int = 2000
) -> str:
    """The markdown table of each row's localisation on the real pairs vs ``baseline``.

    Args:
        names: the rows, in table order (``baseline`` among them).
        results_dir: ``<row>/real_dev_localisation.json`` (``LOCALISATION_FILE``) per row.
        baseline: the row the differences are taken against (on the pairs both have).
        n_boot: bootstrap resamples (grouped by reference frame).

    Returns:
        The table, or ``""`` when the baseline has no localisation file yet.
    """
    base_path = Path(results_dir) / baseline / LOCALISATION_FILE
    if not base_path.exists():
        return ""
    base = _localisation(base_path)
    body = []
    for name in names:
        path = Path(results_dir) / name / LOCALISATION_FILE
        if not path.exists():
            continue
        row = _localisation(path)
        keys = sorted(set(row) & set(base))
        if not keys:
            continue
        groups = [k[0] for k in keys]
        cells = []
        for i, (scale, digits) in enumerate(((1.0, 2), (100.0, 1))):  # IoU, within (%)
            a = np.array([row[k][i] for k in keys])
            b = np.array([base[k][i] for k in keys])
            cells.append(bootstrap_mean(a, groups, n_boot).format(scale, digits))
            diff = paired_difference(a, b, groups, n_boot).format(scale, digits)
            cells.append("-" if name == baseline else diff)
        centre = np.array([row[k][2] for k in keys])
        cells.append(f"{np.median(centre):.1f}")
        body.append(f"| {name} | {len(keys)} | " + " | ".join(cells) + " |")
    return "\n".join([
        f"Localisation on the real pairs (the reference image's mask vs the object's silhouette; "
        f"centre: the mask's centroid within {CENTRE_PX:.0f} px of the object's at 160x120):",
        "",
        f"| row | pairs | mask IoU | vs {baseline} | centre within {CENTRE_PX:.0f} px (%) "
        f"| vs {baseline} (points) | median centroid error (px) |",
        "|---|---|---|---|---|---|---|",
        *body,
        "",
    ])  # fmt: skip
