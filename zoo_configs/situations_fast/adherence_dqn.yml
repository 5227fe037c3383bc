# The situations set (zoo_configs/situations/adherence_dqn.yml) on the fast path: the same hyperparameters, trained on 8 envs
# of the native vector env with one gradient step per transition, and torch's fused Adam. Both change the numerics
# (the transitions are collected in another order; fused Adam rounds differently), so its runs are not those of
# zoo_configs/situations/ (docs/performance.md). With n_envs 8: train_freq 1 is one vector step (8 transitions),
# gradient_steps -1 as many gradient steps as transitions collected (8); n_timesteps, learning_starts, buffer_size,
# target_update_interval and the exploration schedule count transitions (SB3 updates the target network every
# target_update_interval // 8 vector steps).
LaneChangeSituations-v0:
  # ~1500 episodes of ~40 decisions.
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  n_envs: 8
  policy_kwargs: "dict(net_arch=[128, 128], activation_fn=nn.ReLU, optimizer_kwargs=dict(fused=True))"
  learning_rate: !!float 1e-4
  gamma: 0.95
  batch_size: 64
  buffer_size: 50000
  learning_starts: 1000
  train_freq: 1
  gradient_steps: -1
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
