"""SituationFeaturesExtractor (sb3_adherence/torch_layers.py): the situation relative to the ego's lane."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

import sb3_adherence  # noqa: F401  (registers the envs)
from sb3_adherence import SituationFeaturesExtractor


def test_the_features_are_the_changes_to_the_destination_and_the_blocks_offset():
    env = gym.make("LaneChangeSituations-v0", theta=0.5)
    extractor = SituationFeaturesExtractor(env.observation_space)
    layout, rng = env.unwrapped.layout, np.random.default_rng(2)
    observations, expected = [], []
    observation, _ = env.reset(seed=3)
    for _ in range(600):
        snapshot = env.unwrapped.snapshot()
        lanes = layout.destination_lanes(snapshot.ego_destination)
        nearest = min(lanes, key=lambda lane: abs(lane - snapshot.ego_lane))
        ahead = snapshot.blocked_lane is not None and snapshot.blocked_position > snapshot.ego_position
        offset = (snapshot.blocked_lane - snapshot.ego_lane) / 3 if ahead else 2.0
        observations.append(observation)
        expected.append(((nearest - snapshot.ego_lane) / 3, offset))
        observation, _, terminated, truncated, _ = env.step(int(rng.integers(3)))
        if terminated or truncated:
            observation, _ = env.reset(seed=int(rng.integers(10**6)))
    features = extractor(th.as_tensor(np.array(observations))).numpy()
    np.testing.assert_array_equal(features[:, :-2], np.array(observations))
    np.testing.assert_allclose(features[:, -2:], np.array(expected), atol=1e-6)
    changes, offsets = np.array(expected).T
    assert {-2, -1, 0, 1, 2} <= set(np.rint(changes * 3).astype(int)) and (offsets < 2).any() and (offsets == 2).any()


def test_the_extractor_refuses_another_observation():
    with pytest.raises(ValueError, match="24 entries"):
        SituationFeaturesExtractor(gym.make("LaneChange-v0").observation_space)
    with pytest.raises(ValueError, match="right_turn_lanes"):
        SituationFeaturesExtractor(spaces.Box(-2, 2, (24,)), n_lanes=4, right_turn_lanes=4)


def test_the_method_trains_with_the_extractor_and_the_shield():
    from benchmarks import scenario_selection as selection
    from benchmarks.runner import models

    spec = next(spec for spec in selection.candidate_specs(
        "long_norm_horizon", selection.BUDGETS["long_norm_horizon"], "situations_crash", (0,),
        ("adherence_dqn_shield_relative",)) if spec.definition.algo)  # fmt: skip
    model, _, _ = models.build_model(spec)
    assert isinstance(model.policy.q_net.features_extractor, SituationFeaturesExtractor)
    assert model.shield_time_to_collision == 1.0 and model.n_envs == 8 and model.gamma == 0.99
    assert model.policy.q_net.q_net[0].in_features == 26
