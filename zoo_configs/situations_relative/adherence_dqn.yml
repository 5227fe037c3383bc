# zoo_configs/situations_norm/adherence_dqn.yml with the situation also said relative to the ego's lane
# (sb3_adherence.torch_layers.SituationFeaturesExtractor: the lane changes still to make to the destination, the
# stopped vehicle's lane offset): it differs ONLY in policy_kwargs. Tried on validation episodes by
# benchmarks.scenario_selection (method adherence_dqn_shield_relative, docs/situations.md).
LaneChangeSituations-v0:
  # ~1500 episodes of ~40 decisions.
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  normalize: "dict(norm_obs=False, norm_reward=True)"
  n_envs: 8
  policy_kwargs: "dict(features_extractor_class=SituationFeaturesExtractor, net_arch=[128, 128], activation_fn=nn.ReLU, optimizer_kwargs=dict(fused=True))"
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
