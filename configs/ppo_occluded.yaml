# PPO for baseline selection on the agent protocol's episodes (issue 17): the reference camera
# anywhere at 0.3-1.3 m, 4-6 distractors against the mug (configs/agent_occluded.yaml, the
# episodes scripts/agent_protocol.py scores), the shipped estimator in the loop.
# Train (resumable): python scripts/train_agent.py --config configs/ppo_occluded.yaml --run-dir runs/ppo-occluded [--resume]
# Tuned the way the RL Zoo tunes PPO for short episodes: larger rollouts and minibatches (the
# return is one noisy reward), a linearly decaying learning rate, a small entropy bonus so the
# Gaussian does not collapse onto the first good move. No VecNormalize: the state vector is in
# metres and already O(1), SB3 scales the images by 1/255, and one-step returns need no
# discounting or reward scaling.
StereoPose/Tabletop-v0:
  env_config: configs/agent_occluded.yaml
  env_kwargs:
    estimator: checkpoints/estimator-mug.pt
  n_envs: 2                  # SubprocVecEnv workers (2-core machine)
  n_timesteps: 30000
  seed: 0
  policy: MultiInputPolicy   # NatureCNN on the 64x64 "ref"/"query" crops + MLP on "state"
  learning_rate: lin_3e-4
  n_steps: 256               # per env: rollouts of 512 one-step episodes
  batch_size: 128
  n_epochs: 10
  gamma: 0.99                # no effect (one-step episodes)
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.005
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
  eval_freq: 4000            # env steps (total over the workers), seeds 10,000,000+ (not the protocol's)
  n_eval_episodes: 50
  checkpoint_freq: 2000
  device: cpu
  torch_threads: 1
