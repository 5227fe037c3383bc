# Regular DQN ("Regular RL" in the paper) with the hyperparameters of the paper's Table I, for comparison with
# adherence_dqn.yml. The recommendation is the action; the partially compliant driver is part of the env.
LaneChange-v0:
  # 3000 episodes x ~40 decisions per episode ~= 120000 steps (see adherence_dqn.yml).
  n_timesteps: !!float 1.2e5
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[128], activation_fn=nn.ReLU)"
  learning_rate: !!float 1e-6
  gamma: 0.95
  batch_size: 32
  train_freq: [1, "episode"]
  gradient_steps: -1
  # SB3's DQN has no per-episode decay, only a linear schedule over a fraction of the steps. 0.995 per episode
  # gives as many random actions in total as ~200 episodes at epsilon 1; a linear ramp over 0.133 of 3000 episodes
  # gives the same number (it reaches 0.001 after ~400 episodes instead of ~1380).
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.001
  exploration_fraction: 0.133
  # Not in the paper (same as adherence_dqn.yml).
  buffer_size: 150000
  learning_starts: 32
  target_update_interval: 1000
  env_kwargs:
    theta: 0.5
    baseline: paper
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback
