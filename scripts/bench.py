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
import dataclasses
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling bench_* scripts

SECTIONS = ("estimator", "accuracy", "env", "render", "agent")
ACCURACY_METHODS = ("monocular", "late_fusion_svd", "ours_coarse", "ours")
POLICY_ROWS = ("ppo", "best fixed", "random", "oracle")
COLUMNS = ("section", "item", "metric", "value", "unit", "note")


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


class Row(NamedTuple):
    """One line of the table.

    Attributes:
        section: section name (:data:`SECTIONS`).
        item: what is measured (a preset, a method, a policy...).
        metric: which quantity.
        value: the number, or None when skipped or failed.
        unit: unit of ``value``.
        note: context (checkpoint used, size, why skipped...).
    """

    section: str
    item: str
    metric: str
    value: float | None
    unit: str
    note: str = ""


class Section(NamedTuple):
    """A section's rows and how long it took (``status``: ok, skipped or failed)."""

    name: str
    rows: list[Row]
    elapsed_s: float
    status: str
    message: str = ""


# ----------------------------------------------------------------------------- helpers


def git_commit(repo: Path = REPO) -> str:
    """``git rev-parse --short HEAD`` (``"unknown"`` outside a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=repo,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def machine_info() -> dict[str, Any]:
    """Date, commit, CPU count, torch version and threads, Python, load average."""
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "commit": git_commit(),
        "cpu_count": os.cpu_count(),
        "machine": f"{platform.system()} {platform.machine()}",
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def _resolve(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() else REPO / p


def _exists(path: str) -> bool:
    return path != "analytic" and _resolve(path).is_file()


def _load_trained(config: BenchConfig):
    """The trained estimator of ``config.estimator`` (None when absent) and its label."""
    if not _exists(config.estimator):
        return None, f"no checkpoint at {config.estimator}"
    from estimator.evaluate import load_estimator

    models = _resolve(config.data).parent / "models"
    est = load_estimator(_resolve(config.estimator), models if models.is_dir() else None)
    return est, config.estimator


def _untrained(preset: str):
    from bench_estimator import make_model

    from envs.objects import builtin_object

    return make_model(preset, None, builtin_object("mug"))


def _pair(config: BenchConfig, rng: np.random.Generator, model) -> tuple[Any, ...]:
    """(ref, query, K, T_query_ref, label): the first pair of ``data``, else random images."""
    data = _resolve(config.data)
    if data.is_dir():
        from estimator import bop
        from estimator.geometry import invert_transform

        scenes = bop.list_scene_dirs(data)
        if scenes:
            views = bop.read_scene(scenes[0], load_depth=False)
            if len(views) >= 2:
                a, b = views[0], views[1]
                T_qr = np.asarray(b.T_cam_world) @ invert_transform(np.asarray(a.T_cam_world))
                return a.rgb, b.rgb, np.asarray(a.K), T_qr, f"pair {scenes[0].name}/0-1"
    from bench_estimator import inputs

    return (*inputs(model.config, rng), "random images")


def _median_ms(fn: Callable[[], Any], reps: int, warmup: int = 2) -> float:
    from bench_estimator import median_time

    return 1e3 * median_time(fn, reps, warmup=warmup)


# ----------------------------------------------------------------------------- sections


def estimator_rows(config: BenchConfig, trained=None, trained_label: str = "") -> list[Row]:
    """Predict latency / FLOPs / GFLOP/s / % peak per preset; baseline latency (fast model)."""
    from bench_estimator import bench_predict, matmul_peak

    from estimator.baselines import LateFusionBaseline, MonocularBaseline

    rows: list[Row] = []
    peak = matmul_peak(config.matmul_size, reps=5)
    n = config.matmul_size
    rows.append(Row("estimator", "float32 matmul", "peak", peak, "GFLOP/s", f"{n}^3, median of 5"))
    rng = np.random.default_rng(0)
    fast_model = fast_pair = None
    for preset in config.presets:
        if preset == "fast" and trained is not None:
            model, weights = trained, f"weights {trained_label}"
        else:
            model, weights = _untrained(preset), "untrained weights"
        ref, query, K, T, label = _pair(config, rng, model)
        reps = config.paper_reps if preset == "paper" else config.reps
        warmup = 1 if preset == "paper" else 2
        b, _ = bench_predict(model, ref, query, K, T, reps, warmup=warmup)
        cfg = model.config
        grids = "x".join(map(str, cfg.coarse_shape))
        grids += f" + {'x'.join(map(str, model.fine_shape))}" if cfg.use_fine else ""
        note = (
            f"{cfg.image_width}x{cfg.image_height}, grids {grids}, {weights}, {label}, "
            f"median of {reps}"
        )
        gflops = b.flops / b.predict_s / 1e9
        rows += [
            Row("estimator", preset, "predict latency", 1e3 * b.predict_s, "ms", note),
            Row("estimator", preset, "FLOPs", b.flops / 1e9, "GFLOP", "one predict"),
            Row("estimator", preset, "achieved", gflops, "GFLOP/s", ""),
            Row("estimator", preset, "of matmul peak", 100 * gflops / peak, "%", ""),
        ]
        if preset == "fast":
            fast_model, fast_pair = model, (ref, query, K, T, label, weights)
    if fast_model is None:
        fast_model = trained if trained is not None else _untrained("fast")
        weights = f"weights {trained_label}" if trained is not None else "untrained weights"
        fast_pair = (*_pair(config, rng, fast_model), weights)
    ref, query, K, T, label, weights = fast_pair
    note = f"fast feature net, {weights}, {label}, median of {config.reps}"
    for name, method in (
        ("monocular", MonocularBaseline(fast_model, config.num_hypotheses, 0)),
        ("late fusion", LateFusionBaseline(fast_model, "svd", config.num_hypotheses, 0)),
    ):
        ms = _median_ms(lambda m=method: m.predict(ref, query, K, T), config.reps)
        rows.append(Row("estimator", name, "predict latency", ms, "ms", note))
    return rows


def accuracy_rows(config: BenchConfig, trained=None, trained_label: str = "") -> list[Row]:
    """ADD(-S) < 0.1 d accuracy and median time per pair of each method on ``config.data``."""
    from estimator.evaluate import EvalConfig, accuracy_table, evaluate_split

    eval_cfg = EvalConfig(
        methods=ACCURACY_METHODS,
        max_pairs=config.pairs,
        num_hypotheses=config.num_hypotheses,
        progress=False,
    )
    results, ds, indices = evaluate_split(trained, _resolve(config.data), eval_cfg)
    table = accuracy_table(results, "bench")
    acc = dict(zip(table.columns[1:], table.rows[0][1:], strict=True))
    split = Path(config.data).name
    rows = [
        Row(
            "accuracy",
            "pairs",
            "evaluated",
            float(len(indices)),
            "pairs",
            f"{split}: {len(indices)} of {len(ds)}, evenly spaced; {trained_label}",
        )
    ]
    for m in ACCURACY_METHODS:
        times = [r.time_s for r in results if r.method == m]
        found = sum(r.found for r in results if r.method == m)
        rows.append(
            Row("accuracy", m, "ADD(-S) < 0.1d", float(acc[m]), "%", f"found {found}/{len(times)}")
        )
        rows.append(
            Row("accuracy", m, "median time", 1e3 * float(np.median(times)), "ms", "per pair")
        )
    return rows


def env_rows(config: BenchConfig, trained=None, trained_label: str = "") -> list[Row]:
    """Single-env steps/s with the analytic surrogate and the fast estimator."""
    from bench_env import bench_single

    fast = trained if trained is not None else _untrained("fast")
    weights = trained_label if trained is not None else "untrained weights"
    rows = []
    for kind, steps, est, note in (
        ("analytic", config.env_steps, None, "surrogate"),
        ("fast", config.fast_env_steps, fast, weights),
    ):
        r = bench_single(kind, steps, est, 1)
        torch.set_num_threads(config.threads)  # bench_env sets 1 for its env
        shares = ", ".join(f"{k} {v:.0f}%" for k, v in r.shares.items())
        rows.append(
            Row(
                "env", kind, "steps/s", r.steps_per_s, "steps/s", f"{note}; {steps} steps; {shares}"
            )
        )
    return rows


def render_rows(config: BenchConfig) -> list[Row]:
    """``TabletopScene`` rgb-only frames/s and full views/s per size (shadows, AA off)."""
    from bench_render import bench

    from envs.scene import SceneConfig

    rows = []
    for w, h in config.render_sizes:
        r = bench(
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
    env_kwargs: dict[str, Any] = {"object": "mug"}
    choice = config.policy_estimator
    run_cfg = next(
        (
            p
            for p in (
                _resolve(config.policy).parent / "config.yaml",
                _resolve(config.policy).parent.parent / "config.yaml",
            )
            if p.is_file()
        ),
        None,
    )
    if run_cfg is not None:
        from agents.train import load_config

        env_kwargs = dict(load_config(run_cfg).env_kwargs)
        env_kwargs.setdefault("object", "mug")
    if choice == "auto":
        choice = str(env_kwargs.get("estimator", config.estimator))
    if choice == "analytic":
        env_kwargs["estimator"] = "analytic"
        return env_kwargs, "env estimator analytic"
    if trained is not None and choice == config.estimator:
        env_kwargs["estimator"] = trained
        return env_kwargs, f"env estimator {choice}"
    if not _exists(choice):
        return None, f"the policy's estimator {choice} is missing"
    from estimator.evaluate import load_estimator

    models = _resolve(config.data).parent / "models"
    env_kwargs["estimator"] = load_estimator(_resolve(choice), models if models.is_dir() else None)
    return env_kwargs, f"env estimator {choice}"


def agent_rows(config: BenchConfig, env_kwargs: dict[str, Any], label: str) -> list[Row]:
    """PPO vs best fixed vs random vs oracle on the same ``config.episodes`` seeded episodes."""
    from stable_baselines3 import PPO

    from agents.evaluate import evaluate
    from agents.make_env import DEFAULT_ENV_ID, EVAL_SEED_OFFSET, make_env
    from agents.policies import OraclePolicy, RandomPolicy, discrete_candidates, fixed_policies

    env = make_env(DEFAULT_ENV_ID, seed=EVAL_SEED_OFFSET, **env_kwargs)()
    fixed = fixed_policies(float(env.unwrapped.max_baseline))
    oracle = OraclePolicy(discrete_candidates(env_kwargs), env_kwargs)
    policies = {
        "ppo": PPO.load(str(_resolve(config.policy)), device="cpu"),
        **fixed,
        "random": RandomPolicy(seed=0),
        "oracle": oracle,
    }
    try:
        ev = evaluate(policies, n_episodes=config.episodes, env=env)
    finally:
        env.close()
        oracle.close()
    torch.set_num_threads(config.threads)  # PPO.load may change it
    by_name = {s.policy: s for s in ev.summaries}
    best = max((s for s in ev.summaries if s.policy in fixed), key=lambda s: s.mean_reward)
    notes = {
        "ppo": f"{config.policy}; {label}",
        "best fixed": f"{best.policy} (best of {len(fixed)} by mean reward)",
        "random": "uniform in [-1, 1]^3",
        "oracle": f"ground truth: lowest ADD(-S) of {len(oracle.candidates_m)} candidates",
    }
    rows = [
        Row(
            "agent",
            "episodes",
            "per policy",
            float(config.episodes),
            "episodes",
            f"seeds {EVAL_SEED_OFFSET}..{EVAL_SEED_OFFSET + config.episodes - 1}",
        )
    ]
    for item in POLICY_ROWS:
        s = best if item == "best fixed" else by_name[item]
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
    rows["estimator"].append(("float32 matmul", "peak"))
    for p in config.presets:
        rows["estimator"] += [
            (p, m) for m in ("predict latency", "FLOPs", "achieved", "of matmul peak")
        ]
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
    t0 = time.perf_counter()
    if isinstance(fn, str):
        log(f"[{name}] SKIPPED: {fn}")
        rows, status, message = _placeholder(config, name, f"skipped: {fn}"), "skipped", fn
    else:
        log(f"[{name}] running ...")
        try:
            rows, status, message = fn(), "ok", ""
        except Exception as e:  # a benchmark reports every section it can
            traceback.print_exc()
            message = f"{type(e).__name__}: {e}"
            rows, status = _placeholder(config, name, f"failed: {message}"), "failed"
            log(f"[{name}] FAILED: {message}")
    elapsed = time.perf_counter() - t0
    torch.set_num_threads(config.threads)
    rows.append(Row(name, "section", "elapsed", elapsed, "s", status))
    log(f"[{name}] {status} in {elapsed:.1f} s")
    return Section(name, rows, elapsed, status, message)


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


# ----------------------------------------------------------------------------- output

_FORMATS = {"%": "{:.1f}", "ms": "{:.1f}", "s": "{:.1f}", "GFLOP": "{:.3f}", "cm": "{:.2f}"}


def format_value(value: float | None, unit: str) -> str:
    """A value with its unit (``-`` when None)."""
    if value is None:
        return "-"
    if not math.isfinite(value):
        return str(value)
    fmt = _FORMATS.get(unit, "{:.3f}" if unit == "" else "{:.1f}")
    return fmt.format(value)


def format_table(info: dict[str, Any], sections: Sequence[Section]) -> str:
    """The header lines and one Markdown table of every row."""
    header = [
        f"stereopose bench: {info['date']}, commit {info['commit']}",
        f"machine: {info['cpu_count']} CPUs ({info['machine']}), Python {info['python']}, "
        f"torch {info['torch']}, threads={info['torch_threads']}, load average "
        f"{', '.join(str(x) for x in info['load_average'])}",
        f"command: {info.get('command', '')}",
        "",
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    lines = [
        f"| {r.section} | {r.item} | {r.metric} | {format_value(r.value, r.unit)} | {r.unit} "
        f"| {r.note} |"
        for s in sections
        for r in s.rows
    ]
    return "\n".join(header + lines)


def to_json(info: dict[str, Any], config: BenchConfig, sections: Sequence[Section]) -> str:
    """The run as JSON (rows as objects; non-finite numbers as strings)."""

    def clean(v: Any) -> Any:
        return v if not isinstance(v, float) or math.isfinite(v) else str(v)

    data = {
        "meta": info,
        "config": dataclasses.asdict(config),
        "columns": list(COLUMNS),
        "sections": {
            s.name: {"status": s.status, "elapsed_s": s.elapsed_s, "message": s.message}
            for s in sections
        },
        "rows": [{k: clean(v) for k, v in r._asdict().items()} for s in sections for r in s.rows],
    }
    return json.dumps(data, indent=1)


def write_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temp file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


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
    out = write_atomic(_resolve(args.out), to_json(info, config, sections))
    print(f"wrote {out}")
    return 1 if any(s.status == "failed" for s in sections) else 0


if __name__ == "__main__":
    sys.exit(main())
