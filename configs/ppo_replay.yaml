# PPO for baseline selection, trained on replayed episodes (issue 17): the 1500 training
# episodes of scripts/train_scorer.py (seeds 500,000+, configs/agent_occluded.yaml, the shipped
# estimator in the loop), every one of TabletopDiscrete-v0's 32 moves scored there once and
# replayed (agents.replay.ReplayDiscreteEnv: the live env restricted to those seeds, checked in
# tests/agents/test_replay.py). PPO sees only the reward of the move it takes, the candidate
# scorer all 32: same episodes, so the two compare what RL's exploration costs.
# Data (resumable, ~1.5 h):
#   python scripts/train_scorer.py --env-config configs/agent_occluded.yaml \
#       --estimator checkpoints/estimator-mug.pt --episodes 1500 \
#       --data results/scorer-data/mug-occluded.json --out runs/scorer-mug.pt
# Train (resumable): python scripts/train_agent.py --config configs/ppo_replay.yaml --run-dir runs/ppo-replay [--resume]
# Score: python scripts/agent_protocol.py ... --ppo-discrete runs/ppo-replay/best_model.zip
# RL Zoo style for a contextual bandit: large rollouts and minibatches (one noisy reward per
# episode), a linearly decaying learning rate, an entropy bonus against an early collapse onto
# one move; the model kept is the best on the 300 held-out training episodes (replay_held_out).
# Also tried (docs/results/agent.md): lr 1e-3 constant, no entropy bonus, 10 epochs; rollouts of 4096 in
# minibatches of 1024; none does better on the held-out episodes.
StereoPose/TabletopDiscrete-v0:
  algo: PPO
  env_config: configs/agent_occluded.yaml
  env_kwargs:
    estimator: checkpoints/estimator-mug.pt
  replay_data: results/scorer-data/mug-occluded.json
  replay_held_out: 0.2          # 300 of the 1500 episodes: evaluation and the model kept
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
  n_eval_episodes: 300
  checkpoint_freq: 65536
  device: cpu
  torch_threads: 1
