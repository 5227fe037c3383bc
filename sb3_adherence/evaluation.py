"""Seeded evaluation episodes and rl-zoo hyperparameter files, shared by the demo and the benchmarks."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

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


def read_zoo_hyperparameters(path: str, env_id: str) -> tuple[dict[str, Any], dict[str, Any], int]:
    """Read an rl-zoo hyperparameter file as the zoo would: algorithm kwargs, env kwargs and ``n_timesteps``.

    :param path: the YAML file
    :param env_id: the entry to read
    :return: (algorithm constructor kwargs, ``env_kwargs``, ``n_timesteps``)
    """
    import torch as th

    if not os.path.exists(path):
        raise FileNotFoundError(f"No hyperparameter file {path!r}: run from the repository root or pass its path.")
    with open(path) as file:
        entries = yaml.safe_load(file)
    if env_id not in entries:
        raise KeyError(f"{path} has no entry for {env_id!r} (it has {sorted(entries)}).")
    hyperparameters = dict(entries[env_id])
    n_timesteps = int(float(hyperparameters.pop("n_timesteps")))
    env_kwargs = dict(hyperparameters.pop("env_kwargs", None) or {})
    # Keys that configure the zoo's own machinery, not the algorithm.
    for zoo_key in ("policy", "callback", "normalize", "n_envs", "frame_stack", "env_wrapper", "vec_env_wrapper"):
        hyperparameters.pop(zoo_key, None)
    if isinstance(hyperparameters.get("policy_kwargs"), str):
        # rl-zoo evaluates this string too, with torch.nn in scope as ``nn``.
        hyperparameters["policy_kwargs"] = eval(hyperparameters["policy_kwargs"], {"nn": th.nn, "dict": dict})
    if isinstance(hyperparameters.get("train_freq"), list):
        hyperparameters["train_freq"] = tuple(hyperparameters["train_freq"])
    return hyperparameters, env_kwargs, n_timesteps
