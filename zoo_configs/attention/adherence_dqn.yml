# zoo_configs/tuned/adherence_dqn.yml with the ego-attention network: it differs ONLY in policy_kwargs (see there).
# Below, the tuned file's lines as they are.
# Faster-learning set for adherence_dqn, the same for AdherenceDQN and DQN so that they compare. Chosen by hand
# on validation episodes (seeds 2000000+, never the benchmark's test episodes); lr 5e-4 did worse in a trial
# on an earlier version of the env. benchmarks/paper_table.py --preset quick trains 20k steps with it.
LaneChange-v0:
  # ~1500 episodes of ~40 decisions.
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  # The ONLY difference from zoo_configs/tuned/adherence_dqn.yml (whose other lines are copied unchanged, so that the two
  # compare): ego-attention over the key vehicles (sb3_adherence.torch_layers, Leurent & Mercat 2019) instead
  # of the MLP on the flat observation, with rl-agents' sizes (embeddings of 64, 2 heads, a 64x64 head).
  # benchmarks/network_choice.py compares the two on validation episodes.
  policy_kwargs: "dict(features_extractor_class=EgoAttentionExtractor, features_extractor_kwargs=dict(embedding_size=64, n_heads=2), net_arch=[64, 64], activation_fn=nn.ReLU)"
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
