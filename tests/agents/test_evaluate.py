from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.evaluate import (
    EpisodeRecord,
    PolicySummary,
    candidate_sweep,
    eval_seeds,
    evaluate,
    format_table,
    summarize,
    to_json_dict,
    write_json,
)
from agents.heuristic import HeuristicPolicy
from agents.plots import plot_displacements, plot_learning_curve, read_monitor_csvs
from agents.policies import FixedPolicy, OraclePolicy, RandomPolicy

CANDS = np.array([[0.05, 0.0, 0.0], [-0.1, 0.0, 0.0], [0.0, -0.2, 0.0], [0.3, 0.0, 0.0]])


def _record(seed, reward, add, ok, travel):
    return EpisodeRecord(seed, reward, add, ok, travel, travel, np.array([travel, 0, 0]), 1)


def test_summarize_hand_computed():
    recs = [
        _record(0, 1.0, 0.01, True, 0.1),
        _record(1, -0.5, 0.03, False, 0.3),
        _record(2, 0.5, 0.05, True, 0.2),
    ]
    s = summarize("p", recs)
    assert s.n_episodes == 3
    assert s.mean_reward == pytest.approx(1.0 / 3)
    assert s.success_rate == pytest.approx(2 / 3)
    assert s.mean_add == pytest.approx(0.03)
    assert s.median_add == pytest.approx(0.03)
    assert s.mean_travel_m == pytest.approx(0.2)
    with pytest.raises(ValueError, match="records"):
        summarize("p", [])


def test_every_policy_runs_through_evaluate(monitor_env, tmp_path):
    obj = monitor_env.unwrapped.object_model
    oracle = OraclePolicy(CANDS, env_kwargs={"estimator": "analytic"})
    policies = {
        "right-10cm": FixedPolicy([0.1, 0, 0]),
        "random": RandomPolicy(0),
        "heuristic": HeuristicPolicy.from_object(obj),
        "oracle": oracle,
    }
    try:
        ev = evaluate(policies, n_episodes=3, env=monitor_env)
    finally:
        oracle.close()
    assert [s.policy for s in ev.summaries] == list(policies)
    for s in ev.summaries:
        assert set(PolicySummary._fields) <= set(s._asdict())
        assert s.n_episodes == 3 and 0 <= s.success_rate <= 1 and s.mean_add > 0
    assert [r.seed for r in ev.records["random"]] == eval_seeds(3)
    # the fixed policy's query camera sits at its displacement in the reference frame
    for r in ev.records["right-10cm"]:
        np.testing.assert_allclose(r.displacement_ref, [0.1, 0, 0], atol=1e-6)
        assert r.baseline_m == pytest.approx(0.1, abs=1e-6)
    # the oracle is never worse than any of its candidates (same seeds, same env)
    sweep = candidate_sweep(CANDS, eval_seeds(3), estimator="analytic")
    oracle_add = np.array([r.add for r in ev.records["oracle"]])
    np.testing.assert_allclose(oracle_add, sweep.add.min(1), rtol=1e-6)  # float32 actions
    table = format_table(ev.summaries)
    assert all(name in table for name in policies)
    path = write_json(tmp_path / "eval.json", to_json_dict(ev, {"estimator": "analytic"}))
    data = json.loads(path.read_text())
    assert data["summaries"][0]["policy"] == "right-10cm"
    assert len(data["episodes"]["oracle"]) == 3
    assert not list(tmp_path.glob(".*tmp"))
    png = plot_displacements(ev.records, tmp_path / "disp.png", max_baseline=0.3)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_read_monitor_csvs_and_learning_curve(tmp_path):
    mon = tmp_path / "monitor"
    mon.mkdir()
    for rank, t0 in ((0, 100.0), (1, 100.5)):
        (mon / f"{rank}.monitor.csv").write_text(
            f'#{{"t_start": {t0}, "env_id": "x"}}\n'
            "r,l,t,is_success\n"
            f"1.0,1,0.1,True\n-0.5,1,0.9,False\n"
        )
    data = read_monitor_csvs(mon)
    np.testing.assert_allclose(data["t"], [100.1, 100.6, 100.9, 101.4])
    np.testing.assert_allclose(data["r"], [1.0, 1.0, -0.5, -0.5])
    np.testing.assert_allclose(data["is_success"], [1, 1, 0, 0])
    np.testing.assert_allclose(data["timesteps"], [1, 2, 3, 4])
    png = plot_learning_curve(tmp_path, tmp_path / "curve.png", window=2, reference_lines={"a": 0})
    assert png.stat().st_size > 1000


def test_evaluate_agent_workers_give_the_same_table(tmp_path):
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[2] / "scripts" / "evaluate_agent.py"
    out = {}
    for workers in (1, 2):
        d = tmp_path / f"w{workers}"
        args = ["--n-episodes", "2", "--policies", "random,heuristic,oracle"]
        args += ["--workers", str(workers), "--out-dir", str(d)]
        proc = subprocess.run(
            [sys.executable, str(script), *args], capture_output=True, text=True, timeout=300
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        out[workers] = json.loads((d / "evaluation.json").read_text())["summaries"]
    assert [s["policy"] for s in out[1]] == ["random", "heuristic", "oracle"]
    assert out[1] == out[2]
