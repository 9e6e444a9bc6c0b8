# DQN for baseline selection on the agent protocol's episodes (issue 17): the 32 discrete moves
# of StereoPose/TabletopDiscrete-v0 (8 image-plane directions x 5, 10, 20, 30 cm), the episodes
# of configs/agent_occluded.yaml, the shipped estimator in the loop. With one-step episodes
# Q(s, a) is the expected reward of move a: DQN learns what the candidate scorer learns, from
# one move per episode and its own epsilon-greedy exploration.
# Train (resumable): python scripts/train_agent.py --config configs/dqn_occluded.yaml --run-dir runs/dqn-occluded [--resume]
# Score: python scripts/agent_protocol.py ... --dqn runs/dqn-occluded/final_model.zip
StereoPose/TabletopDiscrete-v0:
  algo: DQN
  env_config: configs/agent_occluded.yaml
  env_kwargs:
    estimator: checkpoints/estimator-mug.pt
  n_envs: 2
  n_timesteps: 30000
  seed: 0
  policy: MultiInputPolicy
  learning_rate: 1.0e-4
  buffer_size: 20000          # ~1 GB: two 64x64x3 crops per observation, obs and next obs
  learning_starts: 1000
  batch_size: 64
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 1000
  exploration_fraction: 0.3
  exploration_final_eps: 0.05
  eval_freq: 4000
  n_eval_episodes: 50
  checkpoint_freq: 2000
  device: cpu
  torch_threads: 1
