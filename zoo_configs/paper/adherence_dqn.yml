# Adherence-aware DQN with the hyperparameters of the paper's Table I (Sun, Bang, Malikopoulos 2025).
# Keys the paper does not give are marked "not in the paper".
LaneChange-v0:
  # 3000 episodes. rl_zoo3 counts steps: episodes last ~25-60 decisions (1 decision per simulated second),
  # so 3000 episodes x ~40 decisions ~= 120000 steps. Check rollout/ep_len_mean and adjust if it differs.
  n_timesteps: !!float 1.2e5
  policy: MlpPolicy
  # One hidden layer of 128 ReLU units (rl_zoo3 evaluates this string with torch's `nn` in scope).
  policy_kwargs: "dict(net_arch=[128], activation_fn=nn.ReLU)"
  learning_rate: !!float 1e-6
  gamma: 0.95
  batch_size: 32
  # The network is updated after each episode, one gradient step per step of that episode.
  train_freq: [1, "episode"]
  gradient_steps: -1
  # Epsilon 1 -> 0.001, multiplied by 0.995 after each episode (reaches 0.001 after ~1380 episodes).
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.001
  exploration_decay: 0.995
  # Not in the paper: keeps all 3000 episodes; one batch before the first update; target net every ~25 episodes.
  buffer_size: 150000
  learning_starts: 32
  target_update_interval: 1000
  # The paper's compliance estimate (running mean of executed == recommended, biased upward when the
  # recommendation equals the driver's own choice) and its sampled baseline term Q(x', u_b').
  theta_estimator: paper
  baseline_target: sampled
  env_kwargs:
    theta: 0.5
    baseline: paper
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback
