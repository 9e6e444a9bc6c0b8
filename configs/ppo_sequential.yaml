# PPO on StereoPose/TabletopSequential-v0 (issue 18): up to three views fused by the N-view mug
# estimator, a stop action, reward = improvement of the score minus 0.1 per metre travelled.
# Trained on replayed episodes (agents.sequential_replay: every subset of the six candidates
# scored once per episode, so a step costs microseconds). Data (resumable, ~3.2 s an episode):
#   python scripts/score_subsets.py --env-config configs/agent_occluded.yaml \
#       --estimator checkpoints/estimator-nview-mug.pt \
#       --candidates up-left-30cm up-right-30cm left-30cm right-20cm up-20cm up-right-10cm \
#       --max-views 3 --split train --episodes 1500 --out results/subsets/mug-train.json
# Train (docs/results/n-views.md: 9 runs, ent_coef 0.003 / 0.01 / 0.03 x seed 0-2, 90 s each; the validation
# episodes chose ent_coef 0.03, seed 2):
#   python scripts/train_agent.py --config configs/ppo_sequential.yaml --set ent_coef=0.03 --seed 2 \
#       --run-dir runs/ppo-sequential/ent0.03-s2 --no-progress-bar
# Compare (val chooses, test scores): python scripts/sequential_protocol.py \
#   --val results/subsets/mug-val.json --test results/subsets/mug-test.json \
#   --ppo runs/ppo-sequential/ent*/best_model.zip --max-moves 3 --live 20 --out results/sequential-protocol
StereoPose/TabletopSequential-v0:
  algo: PPO
  env_config: configs/agent_occluded.yaml
  env_kwargs:
    estimator: checkpoints/estimator-nview-mug.pt
  replay_data: results/subsets/mug-train.json
  replay_held_out: 0.2          # 300 of the 1500 episodes: evaluation and the model kept
  n_envs: 8                     # in-process replay envs
  n_timesteps: 400000
  seed: 0
  # the live env's state vector: last displacement (3), views taken, confidence, keypoint
  # spreads, estimated centre; all within about [-1, 3]
  policy: MlpPolicy
  policy_kwargs: {net_arch: [64, 64]}
  learning_rate: lin_3e-4
  n_steps: 128                  # per env: rollouts of 1024 steps (about 350 episodes)
  batch_size: 256
  n_epochs: 4
  gamma: 1.0                    # a return is the final score minus travel: no discount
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
