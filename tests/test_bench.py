"""scripts/bench.py: every promised row and column is in the table, skips and failures reported.

Tiny settings (one rep, a 256^3 matmul, a few env steps, one agent episode, an untrained PPO,
the tiny synthetic BOP split): checks the table's shape and the counts it reports, not timings.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.estimator.tiny_bop import make_tiny_bop, tiny_object
from tests.scripts import load_script

bench = load_script("bench")

COLUMNS = ["section", "item", "metric", "value", "unit", "note"]

# Written out by hand (not from bench.promised_rows): what the issue asks the table to hold
# for presets ("fast",) and one render size 80x60.
EXPECTED = (
    [("estimator", "float32 matmul", "peak"), ("estimator", "bf16 matmul", "peak")]
    + [
        ("estimator", "fast", m)
        for m in ("predict latency", "FLOPs", "achieved", "of matmul peak", "of bf16 matmul peak")
    ]
    + [
        ("estimator", "monocular", "predict latency"),
        ("estimator", "late fusion", "predict latency"),
    ]
    + [("estimator", "section", "elapsed"), ("accuracy", "pairs", "evaluated")]
    + [
        ("accuracy", m, metric)
        for m in ("monocular", "late_fusion_svd", "ours_coarse", "ours")
        for metric in ("ADD(-S) < 0.1d", "median time")
    ]
    + [("accuracy", "section", "elapsed")]
    + [("env", "analytic", "steps/s"), ("env", "fast", "steps/s"), ("env", "section", "elapsed")]
    + [("render", "80x60", "rgb only"), ("render", "80x60", "rgb+depth+masks")]
    + [("render", "section", "elapsed"), ("agent", "episodes", "per policy")]
    + [
        ("agent", p, m)
        for p in ("ppo", "best fixed", "random", "oracle")
        for m in ("mean reward", "success", "mean ADD(-S)", "mean travel")
    ]
    + [("agent", "section", "elapsed")]
)


def _tiny(**changes) -> bench.BenchConfig:
    base = dict(
        estimator="analytic",
        presets=("fast",),
        reps=1,
        matmul_size=256,
        pairs=2,
        num_hypotheses=16,
        env_steps=2,
        fast_env_steps=1,
        render_sizes=((80, 60),),
        render_frames=2,
        render_views=1,
        episodes=1,
    )
    base.update(changes)
    return bench.BenchConfig(**base)


def _table_rows(text: str) -> tuple[list[str], list[list[str]]]:
    lines = [x for x in text.splitlines() if x.startswith("| ")]
    cells = [[c.strip() for c in x.strip("|").split("|")] for x in lines]
    return cells[0], cells[1:]


@pytest.fixture(scope="module")
def untrained_ppo(tmp_path_factory) -> Path:
    """An untrained PPO for the analytic env (the table's shape does not need learning)."""
    from stable_baselines3 import PPO

    from agents.make_env import make_env

    env = make_env(estimator="analytic")()
    path = tmp_path_factory.mktemp("ppo") / "ppo.zip"
    PPO("MultiInputPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu").save(path)
    env.close()
    torch.set_num_threads(1)
    return path


def test_table_has_every_row_and_column(untrained_ppo, tmp_path):
    config = _tiny(policy=str(untrained_ppo), policy_estimator="analytic", data=str(tmp_path))
    logs: list[str] = []
    sections = bench.run(config, log=logs.append)
    assert [s.name for s in sections] == list(bench.SECTIONS)
    status = {s.name: s.status for s in sections}
    # no trained estimator: accuracy is skipped with a note, everything else runs
    assert status == {
        "estimator": "ok",
        "accuracy": "skipped",
        "env": "ok",
        "render": "ok",
        "agent": "ok",
    }
    assert any("[accuracy] SKIPPED: needs a trained estimator" in x for x in logs)
    info = bench.machine_info()
    columns, rows = _table_rows(bench.format_table(info, sections))
    assert columns == COLUMNS
    assert [tuple(r[:3]) for r in rows] == EXPECTED
    assert [tuple(r[:3]) for r in rows] == bench.promised_rows(config)
    values = {tuple(r[:3]): r[3] for r in rows}
    for key, value in values.items():
        if key[0] in ("estimator", "env", "render", "agent"):
            assert value != "-", key  # measured
            assert np.isfinite(float(value)), key
        elif key[1] != "section":
            assert value == "-", key  # skipped accuracy rows have no value
    assert float(values[("agent", "episodes", "per policy")]) == 1.0
    assert 0 <= float(values[("agent", "oracle", "success")]) <= 100
    text = bench.format_table(info, sections)
    assert f"commit {info['commit']}" in text and "torch" in text and "CPUs" in text


def test_accuracy_counts_the_pairs(tmp_path):
    from estimator.model import EstimatorConfig, TwoViewEstimator

    root = make_tiny_bop(tmp_path, n_train=0, n_test=1, n_views=3)  # 2 adjacent pairs
    ckpt = root / "est.pt"
    TwoViewEstimator(EstimatorConfig.preset("tiny"), tiny_object()).eval().save(ckpt)
    config = _tiny(estimator=str(ckpt), data=str(root / "occluded"), sections=("accuracy",))
    (section,) = [s for s in bench.run(config, log=lambda s: None) if s.name == "accuracy"]
    assert section.status == "ok", section.message
    by_key = {(r.item, r.metric): r for r in section.rows}
    assert by_key[("pairs", "evaluated")].value == 2.0
    assert "2 of 2" in by_key[("pairs", "evaluated")].note
    for m in bench.ACCURACY_METHODS:
        assert 0.0 <= by_key[(m, "ADD(-S) < 0.1d")].value <= 100.0
        assert by_key[(m, "median time")].value > 0


def test_failed_section_is_reported_not_raised(monkeypatch):
    def boom(config):
        raise RuntimeError("no renderer")

    monkeypatch.setattr(bench, "render_rows", boom)
    config = _tiny(sections=("render",))
    sections = {s.name: s for s in bench.run(config, log=lambda s: None)}
    assert sections["render"].status == "failed"
    assert "RuntimeError: no renderer" in sections["render"].message
    assert [r.value for r in sections["render"].rows[:2]] == [None, None]
    assert sections["agent"].status == "skipped"


def test_main_writes_json_atomically_and_skips_missing_inputs(tmp_path, capsys):
    out = tmp_path / "res" / "bench.json"
    rc = bench.main(
        [
            "--quick",
            "--sections",
            "render",
            "--policy",
            str(tmp_path / "none.zip"),
            "--out",
            str(out),
        ]
    )
    torch.set_num_threads(1)
    assert rc == 0
    printed = capsys.readouterr().out
    assert "[agent] SKIPPED: not selected" in printed
    data = json.loads(out.read_text())
    assert data["columns"] == COLUMNS
    assert data["sections"]["render"]["status"] == "ok"
    assert data["config"]["episodes"] == 30 and data["config"]["pairs"] == 60  # --quick
    assert {"date", "commit", "cpu_count", "torch", "torch_threads"} <= set(data["meta"])
    rendered = [r for r in data["rows"] if r["section"] == "render" and r["item"] != "section"]
    assert [(r["item"], r["metric"]) for r in rendered] == [
        ("320x240", "rgb only"),
        ("320x240", "rgb+depth+masks"),
        ("160x120", "rgb only"),
        ("160x120", "rgb+depth+masks"),
    ]
    assert all(r["value"] > 0 for r in rendered)
    assert [p.name for p in out.parent.iterdir()] == ["bench.json"]  # no temp file left


def test_config_checks():
    with pytest.raises(ValueError, match="sections"):
        bench.BenchConfig(sections=("estimator", "gpu"))
    with pytest.raises(ValueError, match="episodes"):
        bench.BenchConfig(episodes=0)
    q = bench.BenchConfig.quick(episodes=5)
    assert (q.episodes, q.pairs, q.paper_reps) == (5, 60, 1)
    assert bench.format_value(None, "ms") == "-"
    assert bench.format_value(12.345, "%") == "12.3"


def test_env_bench_counts_nested_estimator_calls_once():
    from collections import defaultdict

    from envs.benchmark import _timed

    spent: dict[str, float] = defaultdict(float)
    depth = [0]
    inner = _timed(lambda: sum(range(10_000)), spent, "estimator", depth)
    outer = _timed(lambda: inner() + inner(), spent, "estimator", depth)
    outer()
    assert depth == [0] and list(spent) == ["estimator"]
    t_outer = spent["estimator"]
    spent.clear()
    inner()
    assert 0 < spent["estimator"] < t_outer  # the outer call alone was counted, not 1 + 2 calls


def test_estimator_bench_pair_reads_the_split(tmp_path):
    from estimator import benchmark
    from estimator.model import EstimatorConfig

    cfg = EstimatorConfig.preset("tiny")
    rng = np.random.default_rng(0)
    random = benchmark.bench_pair(tmp_path / "missing", cfg, rng)
    assert random.label == "random images"
    assert random.ref.shape == (cfg.image_height, cfg.image_width, 3)
    root = make_tiny_bop(tmp_path, n_train=0, n_test=1, n_views=2)
    pair = benchmark.bench_pair(root / "occluded", cfg, rng)
    assert pair.label.startswith("pair ") and pair.label.endswith("/0-1")
    T = pair.T_query_ref
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
