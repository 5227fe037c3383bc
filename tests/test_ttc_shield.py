"""AdherenceDQNVariant's time-to-collision shield (benchmarks/variants.py): the best rule's check on its advice."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import sb3_adherence  # noqa: F401  (registers the envs)
from benchmarks.variants import AdherenceDQNVariant, algorithm_class
from sb3_adherence import AdherenceDQN
from sb3_adherence.envs.lane_change.kinematics import OBS_EGO_LANE
from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, RIGHT
from sb3_adherence.envs.lane_change.recommenders import change_too_close


def shielded_model(env, seconds=1.0, **kwargs):
    return AdherenceDQNVariant("MlpPolicy", env, shield_time_to_collision=seconds, learning_starts=10**6, seed=0,
                               device="cpu", **kwargs)  # fmt: skip


def too_close_states(n_states=4):
    """(env, observation) pairs of LaneChangeSituations-v0 states, and for each whether left / right is too close."""
    env = gym.make("LaneChangeSituations-v0", theta=0.5)
    rng, rows = np.random.default_rng(5), []
    observation, _ = env.reset(seed=1)
    for _ in range(2_000):
        snapshot = env.unwrapped.snapshot()
        rows.append((observation, change_too_close(snapshot, LEFT), change_too_close(snapshot, RIGHT)))
        observation, _, terminated, truncated, _ = env.step(int(rng.integers(3)))
        if terminated or truncated:
            observation, _ = env.reset(seed=int(rng.integers(10**6)))
    return env, rows


def test_the_shield_reads_the_rules_check_from_the_observation():
    env, rows = too_close_states()
    model = shielded_model(env)
    observations = np.array([row[0] for row in rows])
    lanes = np.rint(observations[:, OBS_EGO_LANE] * 3)
    # Where the change leads to a freeway lane (the rule's check also looks into the on-ramp, lane -1, left of the
    # leftmost lane, where the env masks a change anyway).
    for action, column, possible in ((LEFT, 1, lanes > 0), (RIGHT, 2, lanes >= 0)):
        expected = np.where([row[column] for row in rows], KEEP, action)[possible]
        shown = model.shielded(observations, np.full(len(rows), action))[possible]
        np.testing.assert_array_equal(shown, expected)
        assert 10 <= (expected == KEEP).sum() < len(expected) // 2  # both cases occur
    np.testing.assert_array_equal(model.shielded(observations, np.full(len(rows), KEEP)), KEEP)
    # The time is the model's: 3 s refuses every change 1 s does, and more.
    one, three = model.shielded_actions(observations), shielded_model(env, seconds=3.0).shielded_actions(observations)
    assert (three >= one).all() and three.sum() > one.sum()


def test_the_targets_next_recommendation_is_one_the_shield_allows():
    import torch as th

    env, rows = too_close_states()
    model = shielded_model(env)
    observations = np.array([row[0] for row in rows[:200]])
    refused = model.shielded_actions(observations)
    assert refused[:, LEFT].any() and not refused[:, KEEP].any()
    next_q_values = th.zeros((len(observations), 3))
    next_q_values[:, LEFT] = 10.0  # left would be the max everywhere
    batch = SimpleNamespace(next_observations=th.as_tensor(observations))
    chosen = model._selecting_q_values(batch, next_q_values).argmax(dim=1).numpy()
    np.testing.assert_array_equal(chosen == LEFT, ~refused[:, LEFT])
    plain = shielded_model(env, seconds=0.0)
    assert plain._selecting_q_values(batch, next_q_values) is next_q_values


def test_no_recommendation_of_a_shielded_model_is_a_change_too_close():
    env, rows = too_close_states()
    close = next(row[0] for row in rows if row[1] and row[0][OBS_EGO_LANE] > 0)  # left is too close here
    model = shielded_model(env, exploration_initial_eps=1.0)
    model._last_obs = close[None]
    model.num_timesteps = 0  # the warm-up: random actions, which SB3 draws without predict
    sampled = {int(model._sample_action(model.learning_starts)[0][0]) for _ in range(60)}
    assert LEFT not in sampled and KEEP in sampled
    model.exploration_rate = 1.0  # SB3 sets it from the schedule only in training
    explored = {int(model.predict(close, deterministic=False)[0]) for _ in range(60)}
    assert LEFT not in explored
    assert int(model.predict(close, deterministic=True)[0]) != LEFT
    unshielded = shielded_model(env, seconds=0.0, exploration_initial_eps=1.0)
    unshielded._last_obs = close[None]
    assert LEFT in {int(unshielded._sample_action(unshielded.learning_starts)[0][0]) for _ in range(60)}


def test_the_shield_option_chooses_the_variant_and_checks_its_value():
    kwargs = {"shield_time_to_collision": 1.0}
    assert algorithm_class("adherence_dqn", kwargs) is AdherenceDQNVariant
    assert kwargs == {"shield_time_to_collision": 1.0}  # an argument of the variant, not popped
    assert algorithm_class("adherence_dqn", {}) is AdherenceDQN
    env = gym.make("LaneChangeSituations-v0")
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="shield_time_to_collision"):
            shielded_model(env, seconds=bad)


def test_keeping_to_the_destination_refuses_exactly_the_changes_away_from_its_lanes():
    env, rows = too_close_states()
    model = shielded_model(env, seconds=0.0, keep_to_destination=True)
    assert model.shielding and model._shield_scales is None
    observations = np.array([row[0] for row in rows])
    refused = model.shielded_actions(observations)
    # By hand: the destination's lanes are the right two to turn, the left two straight on; a change off the
    # freeway (left of lane 0, right of lane 3) the env masks anyway.
    destination_lanes = {0: {0, 1}, 1: {2, 3}}
    for observation, refusal in zip(observations, refused, strict=True):
        lane, destination = round(observation[OBS_EGO_LANE] * 3), round(observation[-4])
        lanes = destination_lanes[destination]
        distance = min(abs(lane - target) for target in lanes)
        for action, step in ((LEFT, -1), (RIGHT, 1)):
            if 0 <= lane + step <= 3:
                after = min(abs(lane + step - target) for target in lanes)
                assert refusal[action] == (after > distance)
        assert not refusal[KEEP]
    assert refused[:, LEFT].any() and refused[:, RIGHT].any() and not refused.all(axis=1).any()
    layout = env.unwrapped.config.layout()
    assert (layout.n_lanes, layout.right_turn_lanes) == (4, 2)
    # With the 1 s shield too: the union of the two refusals.
    both = shielded_model(env, keep_to_destination=True).shielded_actions(observations)
    np.testing.assert_array_equal(both, refused | shielded_model(env).shielded_actions(observations))


def test_keeping_to_the_destination_needs_it_in_the_observation():
    env = gym.make("LaneChange-v0", theta=0.5)
    with pytest.raises(ValueError, match="situation_observation False: use LaneChangeSituations-v0"):
        shielded_model(env, seconds=0.0, keep_to_destination=True)
    with pytest.raises(TypeError, match="keep_to_destination must be True or False"):
        shielded_model(gym.make("LaneChangeSituations-v0", theta=0.5), keep_to_destination="yes")
