"""Seeded evaluation episodes and rl-zoo hyperparameter files, shared by the demo and the benchmarks."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

#: Scalars LaneChange-v0 puts in the info of an episode's final step, reported by evaluations and callbacks.
EPISODE_METRICS = ("travel_time", "average_speed_kmh", "lane_changes", "crashed")
#: Key of the final step's dict of summed reward components (speed, lane_change, safety, missed_lane_change).
REWARD_COMPONENTS_KEY = "episode_reward_components"


def run_episodes(
    recommend: Callable[[np.ndarray], int], env: gym.Env, seeds: Iterable[int]
) -> list[dict[str, float]]:
    """Play one episode per seed; return the episode-end metrics of each.

    :param recommend: observation -> recommended action
    :param env: the environment (its true compliance level is its own)
    :param seeds: one episode per seed, reset with that seed
    :return: per episode: ``return``, the :data:`EPISODE_METRICS` and each entry of the
        :data:`REWARD_COMPONENTS_KEY` dict found in the final step's info
    """
    episodes = []
    for seed in seeds:
        observation, _ = env.reset(seed=seed)
        episode_return, done, info = 0.0, False, {}
        while not done:
            observation, reward, terminated, truncated, info = env.step(recommend(observation))
            episode_return += float(reward)
            done = terminated or truncated
        episode = {"return": episode_return}
        episode.update({key: float(info[key]) for key in EPISODE_METRICS if key in info})
        episode.update({key: float(value) for key, value in info.get(REWARD_COMPONENTS_KEY, {}).items()})
        episodes.append(episode)
    return episodes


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
