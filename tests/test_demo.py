"""The demo's best constant advice: the constant recommendation with the highest return on the demo's own episodes."""

import gymnasium as gym
import numpy as np

from sb3_adherence import demo
from sb3_adherence.evaluation import run_episodes
from sb3_adherence.zoo_config import read_zoo_hyperparameters


def test_the_best_constant_advice_is_the_constant_recommendation_with_the_highest_return_on_the_same_episodes():
    _, env_kwargs, _ = read_zoo_hyperparameters("zoo_configs/tuned/adherence_dqn.yml", demo.ENV_ID)
    env_kwargs["theta"] = 1.0  # the driver follows every recommendation (keep and left both stay in lane 0)
    seeds = range(10_000, 10_002)
    name, episodes = demo.best_constant_advice(env_kwargs, seeds)
    returns = {}
    for action, constant in enumerate(demo.ACTION_NAMES):
        own = run_episodes(lambda observation, action=action: action, gym.make(demo.ENV_ID, **env_kwargs), seeds)
        returns[constant] = np.mean([episode["return"] for episode in own])
        if constant == name:
            assert own == episodes
    assert len(set(returns.values())) > 1 and returns[name] == max(returns.values())
