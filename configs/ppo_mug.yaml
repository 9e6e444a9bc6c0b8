# The shipped PPO policy: baseline selection with the shipped fast estimator (checkpoints/).
# Train: python scripts/train_agent.py --config configs/ppo_mug.yaml --run-dir runs/ppo-mug
# (configs/ppo.yaml is the same with the analytic surrogate, for quick experiments.)
# PPO for baseline selection, rl-baselines3-zoo layout: the top-level key is the env id;
# keys are PPOConfig fields (agents/train.py), unknown keys are an error.
# Tabletop-v0 episodes are one step long: gamma / gae_lambda have no effect there.
StereoPose/Tabletop-v0:
  env_kwargs:
    object: mug
    estimator: checkpoints/estimator-mug.pt   # the shipped fast estimator
  n_envs: 2                  # SubprocVecEnv workers (2-core machine)
  n_timesteps: 24000          # trained as 12000 + 12000 (--resume); see README
  seed: 0
  policy: MultiInputPolicy   # NatureCNN on the 64x64 "ref"/"query" crops + MLP on "state"
  learning_rate: 3.0e-4
  n_steps: 128               # per env: rollout of 256 one-step episodes
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
  eval_freq: 3000            # env steps (total over the workers)
  n_eval_episodes: 30        # same fixed seeds (10_000_000 + ...) at every evaluation
  checkpoint_freq: 2000
  device: cpu
  torch_threads: 1          # in the training process (2 cores, 2 env workers)
