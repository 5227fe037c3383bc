"""The main job: a short AdherenceDQN training run on LaneChange-v0 that says what it learnt.

    python -m sb3_adherence.demo [--timesteps 20000] [--theta 0.5] [--tensorboard-log logs/tb]

Trains with the ``zoo_configs/tuned`` hyperparameters (fewer steps), leaves tensorboard logs
(``.venv/bin/tensorboard --logdir logs/tb``), then compares on seeded test episodes the driver alone, the driver
receiving the learnt recommendations and the driver receiving the best constant advice (always left, keep or right:
the recommender that needs no learning, on the same episodes), and prints theta_hat against the true compliance
level.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_adherence import AdherenceDQN
from sb3_adherence.callbacks import EpisodeMetricsCallback, ProgressLineCallback
from sb3_adherence.evaluation import run_driver_alone, run_episodes
from sb3_adherence.zoo_config import read_zoo_hyperparameters

ENV_ID = "LaneChange-v0"
ACTION_NAMES = ("left", "keep", "right")


def summary_mean(episodes: list[dict[str, float]], key: str) -> float:
    """Mean of an episode metric; a drive that crashed or timed out has no travel time (NaN), left out."""
    return float(np.nanmean([episode[key] for episode in episodes]))


def summarize(episodes: list[dict[str, float]]) -> str:
    """One line of mean episode metrics."""
    travel_time, speed = summary_mean(episodes, "travel_time"), summary_mean(episodes, "average_speed_kmh")
    episode_return, changes = summary_mean(episodes, "return"), summary_mean(episodes, "lane_changes")
    return (
        f"travel time {travel_time:6.2f} s | average speed {speed:5.2f} km/h | return {episode_return:7.2f} | "
        f"lane changes {changes:4.2f} | crashes {summary_mean(episodes, 'crashed'):.0%}"
    )


def best_constant_advice(env_kwargs: dict[str, Any], seeds: range) -> tuple[str, list[dict[str, float]]]:
    """The constant recommendation (a name of :data:`ACTION_NAMES`) with the best return on ``seeds``, and its episodes.

    The driver follows it with the env's probability theta, as it follows the learnt recommendations.
    """
    episodes = {
        name: run_episodes(lambda observation, action=action: action, gym.make(ENV_ID, **env_kwargs), seeds)
        for action, name in enumerate(ACTION_NAMES)
    }
    best = max(episodes, key=lambda name: summary_mean(episodes[name], "return"))
    return best, episodes[best]


def main(argv: list[str] | None = None) -> None:
    """Train, evaluate and report."""
    parser = argparse.ArgumentParser(description="Short AdherenceDQN training run on LaneChange-v0.")
    parser.add_argument("--timesteps", type=int, default=20_000)
    parser.add_argument("--theta", type=float, default=0.5, help="the simulated driver's true compliance level")
    parser.add_argument("--config", default="zoo_configs/tuned/adherence_dqn.yml")
    parser.add_argument("--tensorboard-log", default="logs/tb")
    parser.add_argument("--save", default="logs/demo_adherence_dqn.zip")
    parser.add_argument("--test-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    kwargs, env_kwargs, _ = read_zoo_hyperparameters(args.config, ENV_ID)
    env_kwargs["theta"] = args.theta
    print(f"Training AdherenceDQN on {ENV_ID} (true theta {args.theta}) for {args.timesteps} steps ...")
    started = time.perf_counter()
    model = AdherenceDQN(
        "MlpPolicy", gym.make(ENV_ID, **env_kwargs), tensorboard_log=args.tensorboard_log, seed=args.seed, **kwargs
    )
    # Per-episode travel time, speed and reward components go to tensorboard next to theta_hat; a progress
    # line every 10% of the steps goes to the terminal.
    model.learn(args.timesteps, callback=[EpisodeMetricsCallback(), ProgressLineCallback()], tb_log_name="AdherenceDQN")
    model.save(args.save)
    print(f"... done in {time.perf_counter() - started:.0f} s; model saved to {args.save}")

    estimator = model.compliance_estimator
    print(
        f"\ntheta_hat = {model.theta_hat:.3f} (true {args.theta}) from {estimator.n_informative} informative steps; "
        f"the paper's estimator (every step counts) would say {estimator.observed_compliance_rate:.3f}"
    )
    seeds = range(10_000, 10_000 + args.test_episodes)
    recommendations = []

    def recommend(observation: np.ndarray) -> int:
        action = int(model.predict(observation, deterministic=True)[0])
        recommendations.append(action)
        return action

    print(f"\nEvaluating on {args.test_episodes} seeded test episodes: the driver alone, with the learnt "
          "recommendations and with the best constant advice ...")  # fmt: skip
    alone = run_driver_alone(env_kwargs, seeds, ENV_ID)
    assisted = run_episodes(recommend, gym.make(ENV_ID, **env_kwargs), seeds)
    constant, advised = best_constant_advice(env_kwargs, seeds)
    print(f"  driver alone        : {summarize(alone)}")
    print(f"  with recommendations: {summarize(assisted)}")
    print(f"  always {constant:<13}: {summarize(advised)}")
    change = summary_mean(assisted, "travel_time") / summary_mean(alone, "travel_time") - 1
    counts = np.bincount(recommendations, minlength=3) / len(recommendations)
    shares = ", ".join(f"{name} {share:.0%}" for name, share in zip(ACTION_NAMES, counts, strict=True))
    print(f"  travel time {change:+.1%} with recommendations; recommended: {shares}")
    difference = summary_mean(assisted, "return") - summary_mean(advised, "return")
    print(f"  return {difference:+.2f} with the learnt recommendations against always {constant}, the best constant "
          "advice on these episodes")
    print(f"\nTensorboard logs: .venv/bin/tensorboard --logdir {args.tensorboard_log}")


if __name__ == "__main__":
    main()
