"""Train (or resume) the PPO baseline-selection agent.

python scripts/train_agent.py --config configs/ppo.yaml --run-dir runs/ppo-analytic
python scripts/train_agent.py --config configs/ppo.yaml --run-dir runs/ppo-analytic --resume
python scripts/train_agent.py --config configs/ppo.yaml --estimator checkpoints/estimator-mug.pt
"""

from __future__ import annotations

import argparse
import dataclasses

from agents.train import load_config, train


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
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--verbose", type=int, default=0)
    args = p.parse_args(argv)

    config = load_config(args.config, args.env_id)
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
