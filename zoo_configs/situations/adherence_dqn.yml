# The tuned set (zoo_configs/tuned/adherence_dqn.yml) on LaneChangeSituations-v0, unchanged, so that the two scenarios
# compare at equal hyperparameters; the same for AdherenceDQN and DQN. benchmarks/scenario_selection.py trains with it
# (validation episodes only).
LaneChangeSituations-v0:
  # ~1500 episodes of ~40 decisions.
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[128, 128], activation_fn=nn.ReLU)"
  learning_rate: !!float 1e-4
  gamma: 0.95
  batch_size: 64
  buffer_size: 50000
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  target_update_interval: 500
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.3
  # Online unbiased compliance estimate (theta_estimator: informative, the default); the baseline term is the
  # expectation over the driver's own choice where the env reports its probabilities (baseline_target default).
  env_kwargs:
    theta: 0.5
    baseline: paper
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback
