"""Bad input gets a clear error at the first step: the info contract, theta, the action space."""

import gymnasium as gym
import numpy as np
import pytest
from mdps import SHORTCUT_REWARDS, SHORTCUT_TRANSITIONS, shortcut_env

from sb3_adherence import AdherenceDQN, AdherenceInfoError, HumanComplianceWrapper
from sb3_adherence.contract import parse_step_infos
from sb3_adherence.tabular import FiniteMDPEnv

GOOD_INFO = {
    "recommended_action": 1,
    "baseline_action": 0,
    "executed_action": 1,
    "next_baseline_action": 2,
    "next_baseline_probs": [0.2, 0.3, 0.5],
}


class InfoEditor(gym.Wrapper):
    """Changes the step info of a compliant env, to feed AdherenceDQN bad input."""

    def __init__(self, env, **changes):
        super().__init__(env)
        self.changes = changes

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        for key, value in self.changes.items():
            if value is None:
                info.pop(key, None)
            else:
                info[key] = value
        return observation, reward, terminated, truncated, info


def learn_a_few_steps(env):
    AdherenceDQN("MlpPolicy", env, learning_starts=10, seed=0).learn(20)


def test_good_info_parses():
    steps = parse_step_infos([GOOD_INFO, {**GOOD_INFO, "next_baseline_probs": None}], 3)
    np.testing.assert_array_equal(steps.executed_actions, [1, 1])
    np.testing.assert_allclose(steps.next_baseline_probs, [[0.2, 0.3, 0.5], [0, 0, 1]])
    np.testing.assert_array_equal(steps.has_probs, [True, False])


def test_missing_keys_are_named_and_the_wrapper_is_pointed_to():
    env = FiniteMDPEnv(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS)
    with pytest.raises(AdherenceInfoError, match=r"lacks \['recommended_action'.*HumanComplianceWrapper"):
        learn_a_few_steps(env)


@pytest.mark.parametrize("key", ["baseline_action", "executed_action", "next_baseline_action"])
def test_one_missing_key_is_named(key):
    with pytest.raises(AdherenceInfoError, match=rf"lacks \['{key}'\]"):
        learn_a_few_steps(InfoEditor(shortcut_env(0.5), **{key: None}))


@pytest.mark.parametrize("value", [3, -1, 1.5, "left"])
def test_action_outside_the_action_space(value):
    with pytest.raises(AdherenceInfoError, match="executed_action"):
        learn_a_few_steps(InfoEditor(shortcut_env(0.5), executed_action=value))


def test_probs_of_the_wrong_length():
    with pytest.raises(AdherenceInfoError, match=r"one probability per action \(3 values\)"):
        learn_a_few_steps(InfoEditor(shortcut_env(0.5), next_baseline_probs=[0.5, 0.5]))


@pytest.mark.parametrize("probs", [[0.5, 0.5, 0.5], [1.2, -0.1, -0.1], [np.nan, 0.5, 0.5]])
def test_probs_that_are_not_a_distribution(probs):
    with pytest.raises(AdherenceInfoError, match="next_baseline_probs"):
        learn_a_few_steps(InfoEditor(shortcut_env(0.5), next_baseline_probs=probs))


def test_recommendation_reported_differently_from_the_action_given():
    with pytest.raises(ValueError, match="differs from the action given"):
        learn_a_few_steps(InfoEditor(shortcut_env(0.5), recommended_action=2, executed_action=2))


def test_expected_target_requires_probs():
    env = InfoEditor(shortcut_env(0.5), next_baseline_probs=None)
    with pytest.raises(ValueError, match="baseline_target='expected' needs 'next_baseline_probs'"):
        AdherenceDQN("MlpPolicy", env, baseline_target="expected", learning_starts=10).learn(20)
    # The sampled target does not need them.
    AdherenceDQN("MlpPolicy", env, baseline_target="sampled", learning_starts=10).learn(20)


@pytest.mark.parametrize("theta", [-0.1, 1.01, float("nan"), "high"])
def test_theta_outside_unit_interval(theta):
    with pytest.raises(ValueError, match="theta must"):
        AdherenceDQN("MlpPolicy", shortcut_env(0.5), theta=theta)
    with pytest.raises(ValueError, match="theta must"):
        shortcut_env(theta)


def test_non_discrete_action_space():
    env = gym.make("Pendulum-v1")
    with pytest.raises(ValueError, match="needs a Discrete action space"):
        AdherenceDQN("MlpPolicy", env)
    with pytest.raises(ValueError, match="needs a Discrete action space"):
        HumanComplianceWrapper(env, lambda observation: np.ones(1), 0.5)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_steps": 3}, "one-step target"),
        ({"optimize_memory_usage": True}, "optimize_memory_usage"),
        ({"baseline_target": "mean"}, "baseline_target must be"),
        ({"theta_estimator": "naive"}, "theta_estimator must be"),
        ({"theta_forgetting": 0.0}, "theta_forgetting must be"),
        ({"exploration_decay": 1.5}, "exploration_decay must be"),
    ],
)
def test_bad_algorithm_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        AdherenceDQN("MlpPolicy", shortcut_env(0.5), **kwargs)


def test_foreign_replay_buffer_class_is_refused():
    from stable_baselines3.common.buffers import ReplayBuffer

    with pytest.raises(ValueError, match="subclass of AdherenceReplayBuffer"):
        AdherenceDQN("MlpPolicy", shortcut_env(0.5), replay_buffer_class=ReplayBuffer)


def test_wrapper_refuses_bad_recommendations_and_bad_baselines():
    env = shortcut_env(0.5)
    env.reset(seed=0)
    for bad in (3, 1.7, [0, 1]):
        with pytest.raises(ValueError, match="recommended action"):
            env.step(bad)
    truncating = HumanComplianceWrapper(FiniteMDPEnv(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS), lambda o: 0.9)
    with pytest.raises(ValueError, match="returned by baseline_policy"):
        truncating.reset(seed=0)
    broken = HumanComplianceWrapper(FiniteMDPEnv(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS), lambda o: [0.5, 0.6, 0.0])
    with pytest.raises(AdherenceInfoError, match="must sum to 1"):
        broken.reset(seed=0)
