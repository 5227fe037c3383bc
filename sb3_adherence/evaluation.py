"""Seeded evaluation episodes: the one evaluation loop and the one "driver alone", for the demo and the benchmarks."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

#: Scalars LaneChange-v0 puts in the info of an episode's final step, reported by evaluations and callbacks.
EPISODE_METRICS = ("travel_time", "average_speed_kmh", "lane_changes", "crashed")
#: Key of the final step's dict of summed reward components (speed, lane_change, safety, missed_lane_change).
REWARD_COMPONENTS_KEY = "episode_reward_components"


#: The env of the paper's scenario, the default of :func:`run_driver_alone`.
LANE_CHANGE_ENV_ID = "LaneChange-v0"


def run_episodes(
    recommend: Callable[[np.ndarray], int],
    env: gym.Env,
    seeds: Iterable[int],
    final_keys: Sequence[str] = EPISODE_METRICS,
    step_metrics: Mapping[str, Callable[[gym.Env], float]] | None = None,
) -> list[dict[str, float]]:
    """Play one episode per seed; return the episode-end metrics of each.

    This is the one evaluation loop of the project (the demo, the paper table and the scenario check use it).

    :param recommend: observation -> recommended action
    :param env: the environment (its true compliance level is its own)
    :param seeds: one episode per seed, reset with that seed
    :param final_keys: scalars to record from the final step's info, where present
    :param step_metrics: {name: env -> value}, evaluated after every step and averaged over the episode
    :return: per episode: ``return``, ``truncated`` (1.0 for a time-out), the ``final_keys`` found in the final
        step's info, each entry of its :data:`REWARD_COMPONENTS_KEY` dict and the mean of each step metric
    """
    step_metrics = dict(step_metrics or {})
    episodes = []
    for seed in seeds:
        observation, _ = env.reset(seed=seed)
        episode_return, done, info, steps = 0.0, False, {}, 0
        sums = dict.fromkeys(step_metrics, 0.0)
        while not done:
            observation, reward, terminated, truncated, info = env.step(recommend(observation))
            episode_return += float(reward)
            steps += 1
            for name, metric in step_metrics.items():
                sums[name] += float(metric(env))
            done = terminated or truncated
        episode = {"return": episode_return, "truncated": float(truncated and not terminated)}
        episode.update({key: float(info[key]) for key in final_keys if key in info})
        episode.update({key: float(value) for key, value in info.get(REWARD_COMPONENTS_KEY, {}).items()})
        episode.update({name: total / steps for name, total in sums.items()})
        episodes.append(episode)
    return episodes


def run_driver_alone(
    env_kwargs: Mapping[str, Any], seeds: Iterable[int], env_id: str = LANE_CHANGE_ENV_ID, **run_kwargs: Any
) -> list[dict[str, float]]:
    """Episodes of the driver alone, the reference every recommender is compared with.

    The env is made with ``theta = 0``: the human executes its own (baseline) choice at every step, whatever is
    recommended, with the same seeded draws as at any other theta.

    :param env_kwargs: the env's kwargs (``theta`` is overridden)
    :param seeds: one episode per seed
    :param env_id: the env
    :param run_kwargs: ``final_keys`` or ``step_metrics`` of :func:`run_episodes`
    :return: as :func:`run_episodes`
    """
    env = gym.make(env_id, **{**env_kwargs, "theta": 0.0})
    return run_episodes(lambda observation: 1, env, seeds, **run_kwargs)
