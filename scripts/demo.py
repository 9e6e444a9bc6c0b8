"""The main job: ``gym.make("StereoPose/TabletopDiscrete-v0")`` rollouts with the shipped models.

    python scripts/demo.py [--episodes 5] [--out demo.png]

Runs a few seeded episodes of the agent protocol's occluded tabletop
(``configs/agent_occluded.yaml``: the reference camera 0.3-1.3 m away, the mug anywhere in the
image, 4-6 distractors against it)
with the shipped estimator (``checkpoints/estimator-mug.pt``) and the PPO policy that picks one
of the env's 32 moves (``checkpoints/ppo-discrete-mug.zip``, trained on replayed episodes,
issue 17), prints a row per episode (chosen displacement, ADD(-S), success, camera travel, time
per step) beside the same episodes under the fixed move chosen on the protocol's validation
episodes, and writes ``demo.png``: reference view | chosen query view | the estimated model
points over the reference view, one row per episode. Without the shipped files it says so and
renders a scene picture instead. No GPU or display needed (``MUJOCO_GL=egl``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

import envs  # noqa: F401  (sets MUJOCO_GL, registers the env ids)
from estimator.io import atomic_write_bytes

REPO = Path(__file__).resolve().parents[1]

ENV_CONFIG = REPO / "configs" / "agent_occluded.yaml"
"""The episodes the shipped policy was trained and scored on."""

POLICY_FILE = "ppo-discrete-mug.zip"

DEMO_SEED_OFFSET = 40_000_000
"""Disjoint from training (< 1e6), evaluation (1e7+) and the protocol's val / test (2e7+, 3e7+)."""


def _write_png(path: Path, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as a PNG, atomically."""
    ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError(f"could not encode {path} as PNG")
    atomic_write_bytes(path, png.tobytes())


def _scene_picture(out: Path) -> None:
    from envs import TabletopScene

    scene = TabletopScene("mug")
    scene.reset(0)
    view = scene.render(scene.sample_camera(np.random.default_rng(0)))
    scene.close()
    _write_png(out, view.rgb)
    print(f"wrote {out} (a rendered scene; train and ship the models for the full demo)")


def _best_fixed_name(manifest: Path, default: str = "up-left-30cm") -> str:
    """The fixed move the protocol chose on validation episodes (the policy's manifest entry)."""
    if manifest.is_file():
        entry = json.loads(manifest.read_text()).get(POLICY_FILE, {})
        return str(entry.get("best_fixed_policy", default))
    return default


def _fixed_action(name: str, candidates_m: np.ndarray, max_baseline: float) -> int:
    """The discrete env's action index of a fixed move named like ``"up-left-30cm"``."""
    from agents.protocol import fixed_moves

    move = fixed_moves(max_baseline).get(name)
    if move is None:
        raise ValueError(f"best_fixed_policy: no fixed move named {name!r}")
    hits = np.flatnonzero(np.linalg.norm(candidates_m - move, axis=1) < 1e-9)
    if len(hits) != 1:
        raise ValueError(f"best_fixed_policy: {name!r} is not one of the discrete env's moves")
    return int(hits[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--checkpoints", type=Path, default=REPO / "checkpoints")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--out", type=Path, default=REPO / "demo.png")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (1 is fastest on a shared 2-core CPU)"
    )
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes: expected >= 1, got {args.episodes}")

    est_path = args.checkpoints / "estimator-mug.pt"
    ppo_path = args.checkpoints / POLICY_FILE
    if not (est_path.is_file() and ppo_path.is_file()):
        print(f"shipped models not found ({est_path.name}, {ppo_path.name} in {args.checkpoints})")
        _scene_picture(args.out)
        return 0

    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    from agents.make_env import load_env_kwargs
    from estimator import manifest

    torch.set_num_threads(args.threads)
    manifest.verify(ppo_path)  # the estimator is verified by TwoViewEstimator.load
    kwargs = load_env_kwargs(ENV_CONFIG, estimator=str(est_path))
    env = gym.make("StereoPose/TabletopDiscrete-v0", **kwargs)
    base = env.unwrapped
    fixed_name = _best_fixed_name(args.checkpoints / manifest.MANIFEST_NAME)
    fixed = _fixed_action(fixed_name, base.candidate_displacements, base.max_baseline)
    ppo = PPO.load(ppo_path, device="cpu")
    policies = {
        "ppo": lambda obs: int(ppo.predict(obs, deterministic=True)[0]),
        fixed_name: lambda obs: fixed,
    }
    header = (
        f"{'episode':>8} {'policy':<13} {'displacement (m, ref frame)':>30} "
        f"{'ADD(-S) mm':>10} {'success':>7} {'travel m':>8} {'step ms':>8}"
    )
    print(header)
    print("-" * len(header))
    rows, totals = [], {name: [] for name in policies}
    t_start = time.perf_counter()
    for i in range(args.episodes):
        seed = DEMO_SEED_OFFSET + i
        for name, policy in policies.items():
            obs, _ = env.reset(seed=seed)
            action = policy(obs)
            t0 = time.perf_counter()
            obs, reward, terminated, truncated, info = env.step(action)
            step_ms = 1000 * (time.perf_counter() - t0)
            d = np.asarray(info["displacement_ref"])
            print(
                f"{seed:>8} {name:<13} {np.array2string(d, precision=3, suppress_small=True):>30} "
                f"{1000 * info['add_or_add_s']:>10.1f} {'yes' if info['is_success'] else 'no':>7} "
                f"{info['travel_m']:>8.3f} {step_ms:>8.0f}"
            )
            totals[name].append((info["is_success"], info["add_or_add_s"], info["travel_m"]))
            if name == "ppo":
                rows.append(env.render())
    env.close()
    print("-" * len(header))
    for name, vals in totals.items():
        s, a, t = (np.array(x, float) for x in zip(*vals, strict=True))
        print(
            f"{name:<13} success {s.mean():.2f}  median ADD(-S) {1000 * np.median(a):.1f} mm  "
            f"mean travel {t.mean():.3f} m"
        )
    print(f"{2 * args.episodes} episodes in {time.perf_counter() - t_start:.1f} s")

    picture = np.concatenate(rows, axis=0)
    _write_png(args.out, picture)
    print(
        f"wrote {args.out}: reference | PPO's query view | estimated model points, "
        "one row per episode"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
