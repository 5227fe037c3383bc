"""LaneChangeEnv.fork and the rollout planner (envs/lane_change/planner.py): the simulator as a reference."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_adherence  # noqa: F401  (registers the envs)
from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, RIGHT
from sb3_adherence.envs.lane_change.planner import RolloutPlanner
from sb3_adherence.envs.lane_change.recommenders import RULES, rule_policy
from sb3_adherence.evaluation import run_episodes

SITUATIONS = "LaneChangeSituations-v0"


def play(env, actions):
    """Observations and rewards of ``env`` (already reset) under the fixed ``actions``, until the episode ends."""
    trace = []
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        trace.append((observation.copy(), reward))
        if terminated or truncated:
            break
    return trace


def test_forks_leave_the_env_as_it_was_and_forks_with_one_seed_agree():
    actions = np.random.default_rng(3).integers(3, size=400).tolist()
    env = gym.make(SITUATIONS, theta=0.5).unwrapped
    env.reset(seed=11)
    alone = play(env, actions)
    env.reset(seed=11)
    trace = []
    for step, action in enumerate(actions):
        if step % 5 == 0:  # forks taken and played on the way change nothing of the episode
            first, second = play(env.fork(step), actions[step:]), play(env.fork(step), actions[step:])
            assert len(first) == len(second) > 0
            assert all(np.array_equal(a[0], b[0]) and a[1] == b[1] for a, b in zip(first, second, strict=True))
        observation, reward, terminated, truncated, _ = env.step(action)
        trace.append((observation.copy(), reward))
        if terminated or truncated:
            break
    assert len(trace) == len(alone)
    assert all(np.array_equal(a[0], b[0]) and a[1] == b[1] for a, b in zip(trace, alone, strict=True))


def test_forks_with_other_seeds_draw_other_futures():
    env = gym.make(SITUATIONS, theta=0.5).unwrapped
    env.reset(seed=12)
    keep = [KEEP] * 400
    returns = {round(sum(reward for _, reward in play(env.fork(seed), keep)), 6) for seed in range(6)}
    assert len(returns) > 1


def test_fork_needs_an_episode_and_a_valid_seed():
    env = gym.make(SITUATIONS).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.fork(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="fork seed"):
        env.fork(-1)
    with pytest.raises(ValueError, match="n_rollouts"):
        RolloutPlanner(RULES["constant_keep"], env, 0)
    with pytest.raises(ValueError, match="min_standard_errors"):
        RolloutPlanner(RULES["constant_keep"], env, 1, min_standard_errors=2.0)


def test_a_driver_who_never_complies_leaves_the_planner_the_rules_advice():
    # Common random numbers: at theta 0 every recommendation's rollouts are the same, so ties keep the rule's.
    env = gym.make(SITUATIONS, theta=0.0).unwrapped
    rule = RULES["destination_outer_lane"]
    planner = RolloutPlanner(rule, env, 2)
    env.reset(seed=5)
    for _ in range(6):
        assert len(set(planner.action_values())) == 1
        assert planner(None) == rule(env.snapshot(), env.layout)
        env.step(KEEP)


def test_the_planner_improves_on_a_rule_that_misses_the_turn():
    # A complying driver in lane 1 who must turn right: always keep misses the turn; one change right makes it.
    config = {"ego_start_lanes": [1], "ego_right_turn_probability": 1.0, "blocked_lane_probability": 0.0,
              "entrance_flood_probability": 0.0}  # fmt: skip
    env = gym.make(SITUATIONS, theta=1.0, config=config)
    planner = RolloutPlanner(RULES["constant_keep"], env, 1)
    env.reset(seed=21)
    recommended = []
    done = False
    while not done:
        action = planner(None)
        recommended.append(action)
        _, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    assert RIGHT in recommended
    assert info["reward_components"]["route"] == 0.0
    keep = run_episodes(rule_policy(RULES["constant_keep"], env), env, [21])
    assert keep[0]["route"] < 0


def test_a_planner_that_must_be_sure_leaves_the_rule_only_for_a_clear_gain(monkeypatch):
    env = gym.make(SITUATIONS, theta=0.5).unwrapped
    env.reset(seed=21)
    rule = RULES["constant_keep"]
    # Rollout returns by recommendation (left, keep, right) and seed: left gains 10 on average with a spread of 23,
    # right gains 1.05 with a spread of 0.1.
    returns = np.array([[30.0, -10.0, 30.0, -10.0], [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.2]])
    monkeypatch.setattr(RolloutPlanner, "rollout_returns", lambda self: returns)
    assert RolloutPlanner(rule, env, 4)(None) == LEFT  # the largest mean gain
    assert RolloutPlanner(rule, env, 4, min_standard_errors=2.0)(None) == RIGHT  # the sure one
    returns[2] = 0.0
    assert RolloutPlanner(rule, env, 4, min_standard_errors=2.0)(None) == KEEP  # nothing sure: the rule's
