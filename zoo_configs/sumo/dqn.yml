# A copy of zoo_configs/tuned/dqn.yml (whose hash is in the run cache's keys, so it is not edited) with a
# LaneChangeSumo-v0 section of the same hyperparameters: the human's own choice there is SUMO's lane-change
# model (the env's default baseline 'sumo'). The LaneChange-v0 section is the tuned one, for the transfer runs.
# Nothing was tuned on SUMO.
# Faster-learning set for plain DQN, the same for AdherenceDQN and DQN so that they compare. Chosen by hand
# on validation episodes (seeds 2000000+, never the benchmark's test episodes); lr 5e-4 did worse in a trial
# on an earlier version of the env. benchmarks/paper_table.py --preset quick trains 20k steps with it.
LaneChange-v0:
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
  env_kwargs:
    theta: 0.5
    baseline: paper
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback

LaneChangeSumo-v0:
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
  env_kwargs:
    theta: 0.5
  callback: sb3_adherence.callbacks.EpisodeMetricsCallback
