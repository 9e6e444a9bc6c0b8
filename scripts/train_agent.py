"""Train (or resume) the PPO baseline-selection agent.

python scripts/train_agent.py --config configs/ppo.yaml --run-dir runs/ppo-analytic
python scripts/train_agent.py --config configs/ppo.yaml --run-dir runs/ppo-analytic --resume
python scripts/train_agent.py --config configs/ppo.yaml --estimator checkpoints/estimator-mug.pt
python scripts/train_agent.py --config configs/ppo.yaml --set ent_coef=0.01 --run-dir runs/ppo-ent
"""

from __future__ import annotations

import argparse
import dataclasses

from agents.train import load_config, train
from estimator.io import parse_setting


def _setting(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` -> (key, the value read as YAML: ``0.01``, ``[64, 64]``, ``lin_3e-4``)."""
    try:
        return parse_setting(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r}: {e}") from None


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", default="configs/ppo.yaml", help="rl-zoo style YAML")
    p.add_argument(
        "--env-id", default=None, help="top-level key of the config (default: its only one)"
    )
    p.add_argument("--run-dir", default="runs/ppo", help="checkpoints, logs and models go here")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument("--estimator", default=None, help="'analytic' or an estimator checkpoint path")
    p.add_argument("--total-timesteps", type=int, default=None, help="override n_timesteps")
    p.add_argument("--seed", type=int, default=None, help="override seed")
    p.add_argument(
        "--set",
        type=_setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a config key (repeatable), e.g. --set ent_coef=0.01",
    )
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--verbose", type=int, default=0)
    args = p.parse_args(argv)

    try:
        config = load_config(args.config, args.env_id, overrides=dict(args.set))
    except ValueError as e:
        p.error(f"--config/--set: {e}")
    changes: dict = {}
    if args.estimator is not None:
        changes["env_kwargs"] = {**config.env_kwargs, "estimator": args.estimator}
    if args.total_timesteps is not None:
        changes["n_timesteps"] = args.total_timesteps
    if args.seed is not None:
        changes["seed"] = args.seed
    config = dataclasses.replace(config, **changes)

    result = train(
        config,
        args.run_dir,
        resume=args.resume,
        progress_bar=not args.no_progress_bar,
        verbose=args.verbose,
    )
    print(
        f"model: {result.model_path}  steps: {result.num_timesteps} "
        f"(+{result.new_timesteps} in {result.elapsed_s:.1f} s, "
        f"{result.steps_per_s:.1f} env steps/s incl. evaluations)"
    )


if __name__ == "__main__":
    main()
