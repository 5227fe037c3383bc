# zoo_configs/situations_norm/dqn.yml with the situation also said relative to the ego's lane
# (sb3_adherence.torch_layers.SituationFeaturesExtractor): it differs ONLY in policy_kwargs, as
# zoo_configs/situations_relative/adherence_dqn.yml does from its situations_norm file.
LaneChangeSituations-v0:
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
  env_kwargs:
    theta: 0.5
    baseline: paper
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback
