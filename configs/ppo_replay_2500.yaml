# configs/ppo_replay.yaml on 2500 scored training episodes instead of 1500 (issue 17: does more
# data close more of the fixed-to-oracle gap?). Data (resumable, ~2.7 h):
#   python scripts/train_scorer.py --env-config configs/agent_occluded.yaml \
#       --estimator checkpoints/estimator-mug.pt --episodes 2500 --workers 1 \
#       --data results/scorer-data/mug-occluded-2500.json --out runs/scorer-mug-2500.pt
# Train: python scripts/train_agent.py --config configs/ppo_replay_2500.yaml --run-dir runs/ppo-replay-2500 --no-progress-bar
# Everything else as configs/ppo_replay.yaml (whose comments explain the settings).
StereoPose/TabletopDiscrete-v0:
  algo: PPO
  env_config: configs/agent_occluded.yaml
  env_kwargs:
    estimator: checkpoints/estimator-mug.pt
  replay_data: results/scorer-data/mug-occluded-2500.json
  replay_held_out: 0.2          # 500 of the 2500 episodes: evaluation and the model kept
  n_envs: 8                     # in-process replay envs (a step costs microseconds)
  n_timesteps: 300000
  seed: 0
  policy: MultiInputPolicy
  policy_kwargs:
    # the estimated centre only (depth, image position; agents.features): with SB3's NatureCNN
    # on the crops the value head fits the training episodes (explained variance 0.89) and the
    # held-out reward stays at the best single move's; with 8 crop features the same (docs/results/agent.md)
    features_extractor_class: agents.features.CentreFeatures
    # (z, u, v) scaled to about [-1, 1] from configs/agent_occluded.yaml's ranges (depth
    # 0.3-1.3 m; the central 80 % of the image); raw, PPO's policy ignored them (docs/results/agent.md)
    features_extractor_kwargs: {image_features: 0, centre_mean: [0.8, 0.0, 0.0], centre_scale: [0.5, 0.45, 0.35]}
  learning_rate: lin_3e-4
  n_steps: 128                  # per env: rollouts of 1024 one-step episodes
  batch_size: 256
  n_epochs: 4
  gamma: 0.99                   # no effect (one-step episodes)
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.003
  vf_coef: 0.5
  max_grad_norm: 0.5
  eval_freq: 16384
  n_eval_episodes: 500
  checkpoint_freq: 65536
  device: cpu
  torch_threads: 1
