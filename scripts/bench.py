"""One benchmark run that compares everything, side by side, in one process: one table + JSON.

Sections (each prints its elapsed time; a section whose input is missing is skipped with a
printed note, its rows kept with no value):

``estimator``  ``predict`` latency per preset (``fast`` with ``--estimator`` when it exists,
               else untrained weights; ``paper`` untrained, few reps), FLOPs
               (``torch.utils.flop_counter``), achieved GFLOP/s, % of the measured float32
               matmul peak; monocular and late-fusion latency on the same pair.
``accuracy``   ADD(-S) < 0.1 d of monocular, late fusion (SVD), ours coarse, ours coarse+fine
               on the same held-out pairs of ``--data`` (evenly spaced, the same every run),
               and each method's median time per pair.
``env``        env steps/s (one-step episodes, resets included) with ``analytic`` and with the
               fast estimator.
``render``     rgb-only frames/s and rgb+depth+masks views/s of ``TabletopScene``.
``agent``      PPO vs the best fixed policy (highest mean reward on these episodes) vs random
               vs oracle on the same seeded episodes, in the env the policy was trained with.

Untrained estimators have their segmentation bias forced positive so every stage runs
(timings only). Torch runs with ``--threads`` threads (default 1: on a small shared CPU more
threads spin-wait and run slower).

Usage:
    .venv/bin/python scripts/bench.py [--quick] [--estimator checkpoints/estimator-mug.pt]
        [--policy checkpoints/ppo-mug.zip] [--data data/mug/test_occluded]
        [--out results/bench.json] [--threads 1] [--sections estimator accuracy ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.bench_report import (  # format_value, COLUMNS: part of this module's face
    COLUMNS,  # noqa: F401
    Row,
    Section,
    format_table,
    format_value,  # noqa: F401
    run_section,
    to_json,
)
from agents.benchmark import POLICY_ROWS, compare_policies, policy_env_kwargs
from envs.benchmark import bench_render, bench_single_env
from estimator import benchmark as est_bench
from estimator.benchmark import ACCURACY_METHODS
from estimator.io import atomic_write_text
from estimator.loading import load_estimator

REPO = Path(__file__).resolve().parents[1]

SECTIONS = ("estimator", "accuracy", "env", "render", "agent")


@dataclass(frozen=True)
class BenchConfig:
    """What to run and how much of it (defaults: the full run; :meth:`quick` for ``--quick``)."""

    estimator: str = "checkpoints/estimator-mug.pt"
    """Trained fast estimator (exported or a training checkpoint), or ``"analytic"`` (none)."""
    policy: str = "checkpoints/ppo-mug.zip"
    """PPO policy zip."""
    policy_estimator: str = "auto"
    """Estimator of the agent's env: ``"analytic"``, a checkpoint path, or ``"auto"`` (the
    ``config.yaml`` beside the policy if it names one, else ``estimator``)."""
    data: str = "data/mug/test_occluded"
    """BOP split folder of held-out (occluded) pairs."""
    sections: tuple[str, ...] = SECTIONS
    """Sections to run (the others are reported as skipped)."""
    presets: tuple[str, ...] = ("fast", "paper")
    """Estimator presets timed."""
    reps: int = 30
    """Timed ``predict`` calls for the fast (and tiny) preset and for each baseline."""
    paper_reps: int = 3
    """Timed ``predict`` calls for the paper preset (one warm-up)."""
    matmul_size: int = 2048
    """Side of the square float32 matmuls that measure the peak."""
    pairs: int = 0
    """Pairs of ``data`` evaluated (evenly spaced); 0: all."""
    num_hypotheses: int = 128
    """Voting hypotheses per keypoint of the baselines."""
    env_steps: int = 300
    """Steps timed with the analytic surrogate."""
    fast_env_steps: int = 60
    """Steps timed with the fast estimator."""
    render_sizes: tuple[tuple[int, int], ...] = ((320, 240), (160, 120))
    """(width, height) of the render benchmark, pixels."""
    render_frames: int = 300
    """Rgb-only frames per size."""
    render_views: int = 100
    """Full views (rgb + depth + masks) per size."""
    episodes: int = 100
    """Agent evaluation episodes per policy (seeds ``EVAL_SEED_OFFSET + i``)."""
    threads: int = 1
    """``torch.set_num_threads``."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "sections", tuple(self.sections))
        bad = sorted(set(self.sections) - set(SECTIONS))
        if bad:
            raise ValueError(f"sections: expected a subset of {SECTIONS}, got unknown {bad}")
        for name in ("reps", "paper_reps", "episodes", "env_steps", "fast_env_steps", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected >= 1, got {getattr(self, name)}")
        if self.pairs < 0:
            raise ValueError(f"pairs: expected >= 0 (0: all), got {self.pairs}")

    @classmethod
    def quick(cls, **changes: Any) -> BenchConfig:
        """The ``--quick`` settings (under 10 minutes on a 2-core CPU), with ``changes``."""
        base = dict(
            reps=10,
            paper_reps=1,
            pairs=60,
            env_steps=100,
            fast_env_steps=20,
            render_frames=100,
            render_views=20,
            episodes=30,
        )
        base.update(changes)
        return cls(**base)


# ----------------------------------------------------------------------------- helpers


def machine_info() -> dict[str, Any]:
    """Date, commit, CPU count, torch version and threads, Python, load average."""
    return est_bench.machine_info(REPO)


def _resolve(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() else REPO / p


def _exists(path: str) -> bool:
    return path != "analytic" and _resolve(path).is_file()


def _models_dir(config: BenchConfig) -> Path | None:
    models = _resolve(config.data).parent / "models"
    return models if models.is_dir() else None


def _load_trained(config: BenchConfig):
    """The trained estimator of ``config.estimator`` (None when absent) and its label."""
    if not _exists(config.estimator):
        return None, f"no checkpoint at {config.estimator}"
    est = load_estimator(_resolve(config.estimator), models_dir=_models_dir(config))
    return est, config.estimator


def _untrained(preset: str):
    from envs.objects import builtin_object

    return est_bench.make_model(preset, builtin_object("mug"))


# ----------------------------------------------------------------------------- sections


def estimator_rows(config: BenchConfig, trained=None, trained_label: str = "") -> list[Row]:
    """Predict latency / FLOPs / GFLOP/s / % peak per preset; baseline latency (fast model)."""
    rows: list[Row] = []
    peak = est_bench.matmul_peak(config.matmul_size, reps=5)
    n = config.matmul_size
    rows.append(Row("estimator", "float32 matmul", "peak", peak, "GFLOP/s", f"{n}^3, fastest of 5"))
    peak_bf16 = est_bench.matmul_peak(config.matmul_size, reps=5, dtype=torch.bfloat16)
    rows.append(
        Row("estimator", "bf16 matmul", "peak", peak_bf16, "GFLOP/s", f"{n}^3, fastest of 5")
    )
    rng = np.random.default_rng(0)
    data = _resolve(config.data)
    fast_model = fast_pair = None
    for preset in config.presets:
        if preset == "fast" and trained is not None:
            model, weights = trained, f"weights {trained_label}"
        else:
            model, weights = _untrained(preset), "untrained weights"
        pair = est_bench.bench_pair(data, model.config, rng)
        reps = config.paper_reps if preset == "paper" else config.reps
        warmup = 1 if preset == "paper" else 2
        b = est_bench.bench_predict(model, pair, reps, warmup=warmup)
        cfg = model.config
        grids = "x".join(map(str, cfg.coarse_shape))
        grids += f" + {'x'.join(map(str, model.fine_shape))}" if cfg.use_fine else ""
        note = (
            f"{cfg.image_width}x{cfg.image_height}, grids {grids}, {weights}, {pair.label}, "
            f"{model.precision}, median of {reps}"
        )
        gflops = b.flops / b.predict_s / 1e9
        rows += [
            Row("estimator", preset, "predict latency", 1e3 * b.predict_s, "ms", note),
            Row("estimator", preset, "FLOPs", b.flops / 1e9, "GFLOP", "one predict"),
            Row("estimator", preset, "achieved", gflops, "GFLOP/s", ""),
            Row("estimator", preset, "of matmul peak", 100 * gflops / peak, "%", "float32 peak"),
            Row("estimator", preset, "of bf16 matmul peak", 100 * gflops / peak_bf16, "%", ""),
        ]
        if preset == "fast":
            fast_model, fast_pair = model, (pair, weights)
    if fast_model is None:
        fast_model = trained if trained is not None else _untrained("fast")
        weights = f"weights {trained_label}" if trained is not None else "untrained weights"
        fast_pair = (est_bench.bench_pair(data, fast_model.config, rng), weights)
    pair, weights = fast_pair
    note = f"fast feature net, {weights}, {pair.label}, median of {config.reps}"
    latencies = est_bench.baseline_latencies(fast_model, pair, config.reps, config.num_hypotheses)
    for name, seconds in latencies.items():
        rows.append(Row("estimator", name, "predict latency", 1e3 * seconds, "ms", note))
    return rows


def accuracy_rows(config: BenchConfig, trained=None, trained_label: str = "") -> list[Row]:
    """ADD(-S) < 0.1 d accuracy and median time per pair of each method on ``config.data``."""
    acc = est_bench.accuracy(
        trained, _resolve(config.data), config.pairs, config.num_hypotheses, ACCURACY_METHODS
    )
    split = Path(config.data).name
    rows = [
        Row(
            "accuracy",
            "pairs",
            "evaluated",
            float(acc.pairs),
            "pairs",
            f"{split}: {acc.pairs} of {acc.total}, evenly spaced; {trained_label}",
        )
    ]
    for m in ACCURACY_METHODS:
        found = f"found {acc.found[m]}/{acc.pairs}"
        rows.append(Row("accuracy", m, "ADD(-S) < 0.1d", acc.accuracy[m], "%", found))
        rows.append(Row("accuracy", m, "median time", 1e3 * acc.median_s[m], "ms", "per pair"))
    return rows


def env_rows(config: BenchConfig, trained=None, trained_label: str = "") -> list[Row]:
    """Single-env steps/s with the analytic surrogate and the fast estimator."""
    fast = trained if trained is not None else _untrained("fast")
    weights = trained_label if trained is not None else "untrained weights"
    rows = []
    for kind, steps, est, note in (
        ("analytic", config.env_steps, None, "surrogate"),
        ("fast", config.fast_env_steps, fast, weights),
    ):
        r = bench_single_env(kind, steps, est, 1)
        torch.set_num_threads(config.threads)  # the env bench sets 1 for its env
        shares = ", ".join(f"{k} {v:.0f}%" for k, v in r.shares.items())
        rows.append(
            Row(
                "env", kind, "steps/s", r.steps_per_s, "steps/s", f"{note}; {steps} steps; {shares}"
            )
        )
    return rows


def render_rows(config: BenchConfig) -> list[Row]:
    """``TabletopScene`` rgb-only frames/s and full views/s per size (shadows, AA off)."""
    from envs.scene import SceneConfig

    rows = []
    for w, h in config.render_sizes:
        r = bench_render(
            "mug", SceneConfig(width=w, height=h), config.render_frames, config.render_views, 3
        )
        item = f"{w}x{h}"
        rows.append(
            Row("render", item, "rgb only", r.rgb_fps, "frames/s", f"reset {r.reset_ms:.0f} ms")
        )
        rows.append(Row("render", item, "rgb+depth+masks", r.full_vps, "views/s", ""))
    return rows


def _policy_env_kwargs(config: BenchConfig, trained) -> tuple[dict[str, Any] | None, str]:
    """The agent env's kwargs (the estimator the policy was trained with), or None + why."""
    return policy_env_kwargs(
        config.policy,
        config.policy_estimator,
        default_estimator=config.estimator,
        loaded=trained,
        models_dir=_models_dir(config),
        root=REPO,
    )


def agent_rows(config: BenchConfig, env_kwargs: dict[str, Any], label: str) -> list[Row]:
    """PPO vs best fixed vs random vs oracle on the same ``config.episodes`` seeded episodes."""
    cmp = compare_policies(_resolve(config.policy), env_kwargs, config.episodes)
    torch.set_num_threads(config.threads)  # PPO.load may change it
    notes = {
        "ppo": f"{config.policy}; {label}",
        "best fixed": f"{cmp.best_fixed} (best of {cmp.n_fixed} by mean reward)",
        "random": "uniform in [-1, 1]^3",
        "oracle": f"ground truth: lowest ADD(-S) of {cmp.n_candidates} candidates",
    }
    first = cmp.first_seed
    rows = [
        Row(
            "agent",
            "episodes",
            "per policy",
            float(config.episodes),
            "episodes",
            f"seeds {first}..{first + config.episodes - 1}",
        )
    ]
    for item in POLICY_ROWS:
        s = cmp.summaries[item]
        rows += [
            Row("agent", item, "mean reward", s.mean_reward, "", notes[item]),
            Row("agent", item, "success", 100 * s.success_rate, "%", "ADD(-S) < 0.1d"),
            Row("agent", item, "mean ADD(-S)", 100 * s.mean_add, "cm", ""),
            Row("agent", item, "mean travel", 100 * s.mean_travel_m, "cm", ""),
        ]
    return rows


def promised_rows(config: BenchConfig) -> list[tuple[str, str, str]]:
    """(section, item, metric) of every row the table holds for ``config``, in table order."""
    rows: dict[str, list[tuple[str, str]]] = {s: [] for s in SECTIONS}
    rows["estimator"] += [("float32 matmul", "peak"), ("bf16 matmul", "peak")]
    metrics = ("predict latency", "FLOPs", "achieved", "of matmul peak", "of bf16 matmul peak")
    for p in config.presets:
        rows["estimator"] += [(p, m) for m in metrics]
    rows["estimator"] += [("monocular", "predict latency"), ("late fusion", "predict latency")]
    rows["accuracy"].append(("pairs", "evaluated"))
    for m in ACCURACY_METHODS:
        rows["accuracy"] += [(m, "ADD(-S) < 0.1d"), (m, "median time")]
    rows["env"] += [("analytic", "steps/s"), ("fast", "steps/s")]
    for w, h in config.render_sizes:
        rows["render"] += [(f"{w}x{h}", "rgb only"), (f"{w}x{h}", "rgb+depth+masks")]
    rows["agent"].append(("episodes", "per policy"))
    for p in POLICY_ROWS:
        rows["agent"] += [(p, m) for m in ("mean reward", "success", "mean ADD(-S)", "mean travel")]
    return [(s, i, m) for s in SECTIONS for i, m in [*rows[s], ("section", "elapsed")]]


def _placeholder(config: BenchConfig, section: str, note: str) -> list[Row]:
    """The section's promised rows with no value; ``note`` on the first, "skipped" on the rest."""
    keys = [k for k in promised_rows(config) if k[0] == section and k[1] != "section"]
    short = note.split(":", 1)[0]
    return [Row(s, i, m, None, "", note if j == 0 else short) for j, (s, i, m) in enumerate(keys)]


def _run_section(
    config: BenchConfig, name: str, fn: Callable[[], list[Row]] | str, log: Callable[[str], None]
) -> Section:
    """Run one section (``fn`` a reason string: skip it); time it; never raise."""
    section = run_section(name, fn, lambda note: _placeholder(config, name, note), log)
    torch.set_num_threads(config.threads)
    return section


def run(config: BenchConfig, log: Callable[[str], None] = print) -> list[Section]:
    """Every section of ``config`` in order (missing inputs: skipped, with a printed note)."""
    torch.set_num_threads(config.threads)
    trained, label = None, ""
    want = set(config.sections)
    if want & {"estimator", "accuracy", "env", "agent"}:
        try:
            trained, label = _load_trained(config)
        except Exception as e:  # a bad checkpoint: report, run the rest with untrained weights
            trained, label = None, f"could not load {config.estimator}: {type(e).__name__}: {e}"
        log(f"estimator: {label if trained is not None else label + ' (untrained weights)'}")
    data_ok = _resolve(config.data).is_dir()
    plan: list[tuple[str, Callable[[], list[Row]] | str]] = []
    for name in SECTIONS:
        if name not in want:
            plan.append((name, "not selected (--sections)"))
        elif name == "estimator":
            plan.append((name, lambda: estimator_rows(config, trained, label)))
        elif name == "accuracy":
            if trained is None:
                plan.append((name, f"needs a trained estimator ({label})"))
            elif not data_ok:
                plan.append((name, f"no data at {config.data}"))
            else:
                plan.append((name, lambda: accuracy_rows(config, trained, label)))
        elif name == "env":
            plan.append((name, lambda: env_rows(config, trained, label)))
        elif name == "render":
            plan.append((name, lambda: render_rows(config)))
        elif name == "agent":
            if not _exists(config.policy):
                plan.append((name, f"no policy at {config.policy}"))
                continue
            env_kwargs, why = _policy_env_kwargs(config, trained)
            if env_kwargs is None:
                plan.append((name, why))
            else:
                plan.append((name, lambda k=env_kwargs, w=why: agent_rows(config, k, w)))
    return [_run_section(config, name, fn, log) for name, fn in plan]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    d = BenchConfig()
    p.add_argument("--quick", action="store_true", help="small settings (< 10 min on 2 cores)")
    p.add_argument("--estimator", default=d.estimator, help="trained fast estimator, or 'analytic'")
    p.add_argument("--policy", default=d.policy, help="PPO zip")
    p.add_argument(
        "--policy-estimator",
        default=d.policy_estimator,
        help="the agent env's estimator: 'analytic', a checkpoint, or 'auto' (config.yaml beside "
        "the policy, else --estimator)",
    )
    p.add_argument("--data", default=d.data, help="BOP split of held-out pairs")
    p.add_argument("--out", default="results/bench.json", help="JSON output (atomic write)")
    p.add_argument("--threads", type=int, default=d.threads, help="torch threads (default 1)")
    p.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=SECTIONS)
    p.add_argument("--episodes", type=int, default=None, help="agent episodes (override)")
    p.add_argument("--pairs", type=int, default=None, help="pairs evaluated (override; 0: all)")
    p.add_argument("--reps", type=int, default=None, help="fast predict reps (override)")
    args = p.parse_args(argv)
    changes: dict[str, Any] = {
        "estimator": args.estimator,
        "policy": args.policy,
        "policy_estimator": args.policy_estimator,
        "data": args.data,
        "threads": args.threads,
        "sections": tuple(args.sections),
    }
    for name in ("episodes", "pairs", "reps"):
        if getattr(args, name) is not None:
            changes[name] = getattr(args, name)
    try:
        config = BenchConfig.quick(**changes) if args.quick else BenchConfig(**changes)
    except ValueError as e:
        p.error(str(e))
    torch.set_num_threads(config.threads)
    start = time.perf_counter()
    info = machine_info()
    info["command"] = " ".join(["scripts/bench.py", *(sys.argv[1:] if argv is None else argv)])
    print(format_table(info, []))
    sections = run(config)
    info["elapsed_s"] = time.perf_counter() - start
    print()
    print(format_table(info, sections))
    print(f"\ntotal {info['elapsed_s']:.1f} s")
    out = atomic_write_text(_resolve(args.out), to_json(info, config, sections))
    print(f"wrote {out}")
    return 1 if any(s.status == "failed" for s in sections) else 0


if __name__ == "__main__":
    sys.exit(main())
