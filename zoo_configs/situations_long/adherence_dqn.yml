# The fast set (zoo_configs/situations_fast/adherence_dqn.yml) for a 500k-transition budget with a longer horizon: a
# probe of whether the learners' missed turns in LaneChangeSituations-v0 come from credit assignment
# (benchmarks/scenario_selection.py, preset long_horizon; validation episodes only). Three keys differ, each for a
# reason:
# - gamma 0.99: the missed turn's detour is paid at the stop line, some 40 decisions after the first one that decides
#   it; discounted at 0.95 it weighs 0.95^40 = 0.13 there, at 0.99 0.67;
# - buffer_size 500000: the whole run, so that rare situations (a right turn from the leftmost lane) stay in it;
# - exploration_fraction 0.1: epsilon decays over the first 50k transitions (0.3 of 500k would take 150k).
LaneChangeSituations-v0:
  # ~12,500 episodes of ~40 decisions.
  n_timesteps: !!float 5e5
  policy: MlpPolicy
  n_envs: 8
  policy_kwargs: "dict(net_arch=[128, 128], activation_fn=nn.ReLU, optimizer_kwargs=dict(fused=True))"
  learning_rate: !!float 1e-4
  gamma: 0.99
  batch_size: 64
  buffer_size: 500000
  learning_starts: 1000
  train_freq: 1
  gradient_steps: -1
  target_update_interval: 500
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.1
  # Online unbiased compliance estimate (theta_estimator: informative, the default); the baseline term is the
  # expectation over the driver's own choice where the env reports its probabilities (baseline_target default).
  env_kwargs:
    theta: 0.5
    baseline: paper
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback
