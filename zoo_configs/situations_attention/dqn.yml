# zoo_configs/situations_norm/dqn.yml with the ego-attention network (docs/networks.md) for the harder scene of
# LaneChangeSituations-v0 (issue 21, item 4): it differs ONLY in policy_kwargs. Compared with the MLP on validation
# episodes by benchmarks.scenario_selection --preset long_attention.
LaneChangeSituations-v0:
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  normalize: "dict(norm_obs=False, norm_reward=True)"
  n_envs: 8
  # The ONLY difference from zoo_configs/situations_norm/ (whose other lines are copied unchanged, so that the two
  # compare): ego-attention over the key vehicles (sb3_adherence.torch_layers, Leurent & Mercat 2019), the sizes of
  # zoo_configs/attention/ (embeddings of 64, 2 heads, a 64x64 head); the destination and the stopped vehicle are
  # the ego's context (fields after the key vehicles).
  policy_kwargs: "dict(features_extractor_class=EgoAttentionExtractor, features_extractor_kwargs=dict(embedding_size=64, n_heads=2), net_arch=[64, 64], activation_fn=nn.ReLU, optimizer_kwargs=dict(fused=True))"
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
