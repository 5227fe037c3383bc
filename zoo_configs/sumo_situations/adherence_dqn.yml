# zoo_configs/situations/adherence_dqn.yml (the tuned set, unchanged) with a LaneChangeSumoSituations-v0 section of the same
# hyperparameters, where the human's own choice is SUMO's lane-change model (the env's default baseline 'sumo'). A
# set of its own: a section added to zoo_configs/sumo/ would change the run-cache keys of every run made with it.
# Nothing was tuned on SUMO.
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

LaneChangeSumoSituations-v0:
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
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback
