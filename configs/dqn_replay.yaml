# DQN for baseline selection, trained on replayed episodes (issue 17): the same 1500 training
# episodes as configs/ppo_replay.yaml and the candidate scorer (see there for the data
# command), TabletopDiscrete-v0's 32 moves replayed. With one-step episodes Q(s, a) is the
# expected reward of move a: DQN learns what the scorer learns, from one move per visit and
# its own epsilon-greedy exploration.
# Train (resumable): python scripts/train_agent.py --config configs/dqn_replay.yaml --run-dir runs/dqn-replay [--resume]
# Score: python scripts/agent_protocol.py ... --dqn runs/dqn-replay/best_model.zip
StereoPose/TabletopDiscrete-v0:
  algo: DQN
  env_config: configs/agent_occluded.yaml
  env_kwargs:
    estimator: checkpoints/estimator-mug.pt
  replay_data: results/scorer-data/mug-occluded.json
  replay_held_out: 0.2
  n_envs: 8
  n_timesteps: 150000
  seed: 0
  policy: MultiInputPolicy
  policy_kwargs:
    # the estimated centre only (depth, image position): a NatureCNN on the crops learns the
    # 1200 training episodes, not scenes (agents.features, docs/results/agent.md)
    features_extractor_class: agents.features.CentreFeatures
    # (z, u, v) scaled to about [-1, 1] from configs/agent_occluded.yaml's ranges (depth
    # 0.3-1.3 m; the central 80 % of the image); raw, PPO's policy ignored them (docs/results/agent.md)
    features_extractor_kwargs: {image_features: 0, centre_mean: [0.8, 0.0, 0.0], centre_scale: [0.5, 0.45, 0.35]}
  learning_rate: 1.0e-4
  buffer_size: 50000            # ~2.5 GB at two 64x64x3 crops per obs and next obs
  learning_starts: 2000
  batch_size: 64
  train_freq: 4                 # per env: one update every 32 transitions...
  gradient_steps: 4             # ...of 4 minibatches
  target_update_interval: 2000
  exploration_fraction: 0.3
  exploration_final_eps: 0.05
  eval_freq: 8192
  n_eval_episodes: 300
  checkpoint_freq: 16384
  device: cpu
  torch_threads: 1
