# The fast set (zoo_configs/situations_fast/dqn.yml) with the rewards the learner trains on normalized
# (rl-zoo's normalize key: VecNormalize, rewards only; the evaluations score raw returns). SB3's DQN loss is the Huber
# loss (smooth L1, beta 1): a TD error above 1 pulls no harder than one of 1, so the 90-reward detour of a missed turn,
# paid once at the stop line, pulls like a couple of ordinary steps' errors (per-step rewards are about -0.5).
# Divided by the running scale of the discounted return, every error shrinks below 1 but the detour's, which then
# pulls as hard as Huber lets it against much smaller ones. Found on validation episodes (docs/situations.md); the
# same file for AdherenceDQN and DQN.
LaneChangeSituations-v0:
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  normalize: "dict(norm_obs=False, norm_reward=True)"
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
  env_kwargs:
    theta: 0.5
    baseline: paper
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback
