"""One human: SimulatedHumans is the one implementation, the wrapper's driver and LaneChange-v0's batch use it."""

import collections.abc
import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
from sb3_adherence.contract import BASELINE_ACTION, BASELINE_PROBS, check_baseline_probs, info_values
from sb3_adherence.envs.lane_change import LaneChangeConfig, LaneChangeEnv
from sb3_adherence.envs.lane_change.human import LaneChangeContextualCompliance, contextual_theta
from sb3_adherence.envs.lane_change.logic import OBSERVATION_FIELDS, OBSERVATION_SIZE
from sb3_adherence.human import (
    ConstantCompliance,
    ContextualCompliance,
    DriftingCompliance,
    SimulatedDriver,
    SimulatedHumans,
    TrustCompliance,
    linear_drift,
)

N_HUMANS, N_ACTIONS, N_STEPS = 3, 3, 40


def models():
    """One compliance model per human of each kind (a contextual one shared, as a model without state may be)."""
    shared = ContextualCompliance(lambda situation, u: 0.9 if situation[0] > 0 else 0.2)
    return [
        [ConstantCompliance(0.4)] * N_HUMANS,
        [shared] * N_HUMANS,
        [DriftingCompliance(linear_drift(0.9, 0.1, 5, 20)) for _ in range(N_HUMANS)],
        [TrustCompliance(0.5, 0.2) for _ in range(N_HUMANS)],
    ]


@pytest.mark.parametrize("kind", range(4), ids=["constant", "contextual", "drift", "trust"])
def test_each_of_n_humans_does_what_a_driver_alone_does_with_the_same_seed_and_inputs(kind):
    rng = np.random.default_rng(0)
    situations = rng.normal(size=(N_STEPS + 1, N_HUMANS, 2))
    raw_probs = rng.dirichlet(np.ones(N_ACTIONS), (N_STEPS + 1, N_HUMANS))
    # The driver checks what it is given; the group takes distributions as checked by whoever computes them.
    probs = np.apply_along_axis(check_baseline_probs, -1, raw_probs, N_ACTIONS)
    recommended = rng.integers(0, N_ACTIONS, size=(N_STEPS, N_HUMANS))
    rewards = rng.normal(size=(N_STEPS, N_HUMANS))
    every = np.arange(N_HUMANS)
    humans = SimulatedHumans(models()[kind], N_ACTIONS)
    humans.start_episodes(every, probs[0], [10, 11, 12])
    together = []
    for t in range(N_STEPS):
        humans.respond(every, recommended[t], situations[t])
        humans.transition(every, probs[t + 1], rewards[t])
        together.append([info_values(humans.step_columns(i)) for i in range(N_HUMANS)])
    for i in range(N_HUMANS):
        driver = SimulatedDriver(models()[kind][i], N_ACTIONS)
        driver.start_episode(raw_probs[0, i], situations[0, i], seed=10 + i)
        for t in range(N_STEPS):
            driver.respond(int(recommended[t, i]))
            info = driver.transition_info(raw_probs[t + 1, i], situations[t + 1, i], float(rewards[t, i]))
            assert comparable(info) == comparable(together[t][i])


def comparable(info):
    return {key: np.asarray(value).tolist() for key, value in info.items()}


def test_a_shared_model_without_state_is_asked_once_for_all_humans():
    calls = []

    class Counting(ConstantCompliance):
        def probabilities(self, situations, recommended_actions):
            calls.append(len(recommended_actions))
            return super().probabilities(situations, recommended_actions)

    humans = SimulatedHumans([Counting(0.5)] * 4, N_ACTIONS)
    rows = np.array([0, 2, 3])
    humans.start_episodes(rows, np.full((3, N_ACTIONS), 1 / 3), [0, 1, 2])
    humans.respond(rows, np.zeros(3, dtype=np.int64), [None] * 3)
    assert calls == [3]
    assert np.isnan(humans.compliance_probabilities[1]) and (humans.compliance_probabilities[rows] == 0.5).all()


def test_humans_with_models_of_their_own_are_asked_each_with_its_own_situation():
    seen = []

    class Recording(ConstantCompliance):
        def probabilities(self, situations, recommended_actions):
            seen.append((self.theta, list(situations), recommended_actions.tolist()))
            return super().probabilities(situations, recommended_actions)

    humans = SimulatedHumans([Recording(0.1), Recording(0.2), Recording(0.3)], N_ACTIONS)
    rows = np.array([0, 2])
    humans.start_episodes(rows, np.full((2, N_ACTIONS), 1 / 3), [0, 1])
    humans.respond(rows, np.array([1, 2]), ["first", "third"])
    assert seen == [(0.1, ["first"], [1]), (0.3, ["third"], [2])]
    assert humans.compliance_probabilities[rows].tolist() == [0.1, 0.3]


def test_respond_before_any_observation_is_a_clear_error():
    with pytest.raises(RuntimeError, match="before observe"):
        SimulatedHumans([ConstantCompliance(0.5)], N_ACTIONS).respond(np.array([0]), np.zeros(1, int), [None])
    with pytest.raises(RuntimeError, match="before observe"):
        SimulatedDriver(0.5, N_ACTIONS).respond(0)


def test_the_env_contextual_model_is_one_function_for_one_observation_and_for_rows():
    config = LaneChangeConfig(compliance="contextual")
    env = LaneChangeEnv(config)
    observations = []
    obs, _ = env.reset(seed=0)
    for step in range(30):
        observations.append(obs)
        obs, _, terminated, truncated, _ = env.step(step % 3)
        if terminated or truncated:
            obs, _ = env.reset()
    observations = np.array(observations)
    recommended = np.arange(len(observations)) % 3
    model = LaneChangeContextualCompliance(config)
    rows = model.probabilities(observations, recommended)
    np.testing.assert_array_equal(rows, contextual_theta(observations, recommended, config))
    assert [model.probability(o, u) for o, u in zip(observations, recommended, strict=True)] == rows.tolist()
    assert env.driver.compliance.probabilities(observations, recommended).tolist() == rows.tolist()


def test_the_observation_layout_names_every_entry_the_observation_has():
    assert len(OBSERVATION_FIELDS) == OBSERVATION_SIZE == len(set(OBSERVATION_FIELDS))
    env = LaneChangeEnv()
    obs, _ = env.reset(seed=0)
    snapshot = env.snapshot()
    speed_limit = env.config.speed_limit
    assert obs[OBSERVATION_FIELDS.index("ego_speed")] == np.float32(snapshot.ego_speed / speed_limit)
    assert obs[OBSERVATION_FIELDS.index("lateral_offset")] == np.float32(snapshot.ego_lateral_offset)


def test_reset_info_keys_are_the_contract_ones_in_the_single_and_the_vector_env():
    _, info = LaneChangeEnv().reset(seed=0)
    assert set(info) == {BASELINE_PROBS, BASELINE_ACTION}
    venv = gym.make_vec("LaneChange-v0", num_envs=2, vectorization_mode="vector_entry_point")
    _, infos = venv.reset(seed=0)
    assert set(infos) == {BASELINE_PROBS, BASELINE_ACTION, f"_{BASELINE_PROBS}", f"_{BASELINE_ACTION}"}


def test_the_config_is_a_read_only_mapping_equal_to_a_dict_of_its_items():
    config = gym.make("LaneChange-v0").unwrapped.config
    assert isinstance(config, collections.abc.Mapping)
    assert config.get("policy_frequency") == 1 and config.get("no such key", 7) == 7
    assert "theta" in config and "no such key" not in config
    assert list(config.keys()) == list(LaneChangeConfig.names()) and len(config) == len(LaneChangeConfig.names())
    assert dict(config.items()) == config.as_dict() and config == config.as_dict() == LaneChangeConfig()
    assert config != {**config.as_dict(), "theta": 0.1}
    with pytest.raises(TypeError):
        config["theta"] = 0.1  # frozen
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.theta = 0.1
    with pytest.raises(ValueError, match="'theta' must be a probability"):
        LaneChangeConfig.from_dict({"theta": 2.0}, base=config)  # still validated
