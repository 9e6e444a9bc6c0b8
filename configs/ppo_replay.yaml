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
StereoPose/TabletopDiscrete-v0:
  algo: PPO
  env_config: configs/agent_occluded.yaml
  env_kwargs:
    estimator: checkpoints/estimator-mug.pt
  replay_data: results/scorer-data/mug-occluded.json
  replay_held_out: 0.2          # 300 of the 1500 episodes: evaluation and the model kept
  n_envs: 8                     # in-process replay envs (a step costs microseconds)
  n_timesteps: 150000           # 125 visits of each of the 1200 training episodes
  seed: 0
  policy: MultiInputPolicy      # NatureCNN on the 64x64 "ref"/"query" crops + MLP on "state"
  policy_kwargs:
    # 64 features per crop, not SB3's 256: with 2 x 256 the 17-d state (the estimated centre,
    # whose depth decides the best move most: README) is lost among the image features
    features_extractor_kwargs: {cnn_output_dim: 64}
  learning_rate: lin_3e-4
  n_steps: 128                  # per env: rollouts of 1024 one-step episodes
  batch_size: 256
  n_epochs: 4
  gamma: 0.99                   # no effect (one-step episodes)
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  eval_freq: 8192
  n_eval_episodes: 300
  checkpoint_freq: 16384
  device: cpu
  torch_threads: 1
