"""Bad input gets a clear error at the first step: the info contract, theta, the action space."""

import itertools

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from mdps import SHORTCUT_REWARDS, SHORTCUT_TRANSITIONS, shortcut_env

from sb3_adherence import AdherenceDQN, AdherenceInfoError, HumanComplianceWrapper, SimulatedDriver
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


# -2**63 - 1 does not fit in int64 (found by the property tests: it crashed np.isfinite).
@pytest.mark.parametrize("value", [3, -1, 1.5, "left", -(2**63) - 1, 2**70])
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
        ({"n_steps": 0}, "n_steps must be"),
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


# Issue 10: the bad inputs that crashed or passed silently.


def float32_softmaxes(n, n_actions, seed=0):
    logits = np.random.default_rng(seed).normal(scale=3.0, size=(n, n_actions)).astype(np.float32)
    exp = np.exp(logits - logits.max(axis=1, keepdims=True))
    return exp / exp.sum(axis=1, keepdims=True)  # float32: sums off 1 by up to ~1e-7


def test_float32_softmaxes_work_in_the_wrapper_and_the_contract():
    """Issue 10, item 1: 1,645 of 2,000 such softmaxes crashed numpy's sampler before."""
    softmaxes = float32_softmaxes(2000, 3)
    assert np.mean(np.abs(softmaxes.astype(np.float64).sum(axis=1) - 1.0) > 1e-8) > 0.5  # the crashing kind
    driver = SimulatedDriver(0.5, 3)
    driver.seed(0)
    for probs in softmaxes:
        driver.observe(probs)  # numpy's sampler needs the sum within ~1e-8 of 1
        assert abs(driver.baseline_probs.sum() - 1.0) < 1e-12
        parse_step_infos([{**GOOD_INFO, "next_baseline_probs": probs}], 3)
    rows = itertools.cycle(softmaxes)
    env = HumanComplianceWrapper(FiniteMDPEnv(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS), lambda o: next(rows), 0.5)
    AdherenceDQN("MlpPolicy", env, baseline_target="expected", learning_starts=10, seed=0).learn(50)


def test_probs_within_tolerance_are_renormalized_and_beyond_it_refused():
    steps = parse_step_infos([{**GOOD_INFO, "next_baseline_probs": [0.2, 0.3, 0.5 + 5e-6]}], 3)
    assert abs(steps.next_baseline_probs.astype(np.float64).sum() - 1.0) < 1e-6
    with pytest.raises(AdherenceInfoError, match=r"must sum to 1 \(within 1e-05\)"):
        parse_step_infos([{**GOOD_INFO, "next_baseline_probs": [0.2, 0.3, 0.5 + 5e-5]}], 3)


@pytest.mark.parametrize(
    "probs", [{"left": 0.2, "keep": 0.3, "right": 0.5}, ["0.2", "0.3", "0.5"], "0.2 0.3 0.5", [0.5, [0.25, 0.25]]]
)
def test_malformed_probs_name_the_key_and_the_env(probs):
    """Issue 10, item 4: a dict, strings or a ragged list gave raw numpy errors naming neither."""
    with pytest.raises(AdherenceInfoError, match=r"info\['next_baseline_probs'\] of env 1 must be"):
        parse_step_infos([GOOD_INFO, {**GOOD_INFO, "next_baseline_probs": probs}], 3)
    with pytest.raises(AdherenceInfoError, match=r"info\['next_baseline_probs'\] of env 0 must be"):
        learn_a_few_steps(InfoEditor(shortcut_env(0.5), next_baseline_probs=probs))
    named = HumanComplianceWrapper(gym.make("CartPole-v1"), lambda observation: probs, 0.5)
    with pytest.raises(AdherenceInfoError, match="The output of baseline_policy on CartPole-v1 must be"):
        named.reset(seed=0)


def test_executed_action_must_be_the_recommendation_or_the_baseline():
    """Issue 10, item 5: it was accepted, and theta_hat silently became 0."""
    info = {**GOOD_INFO, "recommended_action": 1, "baseline_action": 0, "executed_action": 2}
    with pytest.raises(AdherenceInfoError, match=r"info\['executed_action'\] of env 0 is 2, neither the recomm"):
        parse_step_infos([info], 3)
    for executed in (0, 1):  # either is possible
        parse_step_infos([{**info, "executed_action": executed}], 3)


class ExecutesSomethingElse(gym.Wrapper):
    """Reports an executed action that the human cannot have chosen (an override reported in the wrong key)."""

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        impossible = ({0, 1, 2} - {info["recommended_action"], info["baseline_action"]}).pop()
        return observation, reward, terminated, truncated, {**info, "executed_action": impossible}


def test_an_impossible_executed_action_stops_learning():
    with pytest.raises(AdherenceInfoError, match="neither the recommendation"):
        learn_a_few_steps(ExecutesSomethingElse(shortcut_env(0.5)))


@pytest.mark.parametrize("theta", ["0.5", True, np.True_, None, [0.5]])
def test_theta_must_be_a_real_number(theta):
    """Issue 10, item 6: "0.5" and True were accepted by AdherenceDQN."""
    if theta is not None:  # None means "estimate it" for AdherenceDQN
        with pytest.raises(ValueError, match="theta must be a number in \\[0, 1\\], got .* of type"):
            AdherenceDQN("MlpPolicy", shortcut_env(0.5), theta=theta)
    with pytest.raises(ValueError, match="theta must be a number"):
        shortcut_env(theta)
    AdherenceDQN("MlpPolicy", shortcut_env(np.float32(0.5)), theta=np.float64(0.5))  # numpy numbers are numbers


def test_non_discrete_action_space_gives_one_error_for_an_env_and_an_id():
    """Issue 10: ValueError for an env, AssertionError for an id string, before."""
    for env in (gym.make("Pendulum-v1"), "Pendulum-v1"):
        with pytest.raises(ValueError, match="needs a Discrete action space"):
            AdherenceDQN("MlpPolicy", env)


def test_her_is_refused_with_a_message():
    from stable_baselines3 import HerReplayBuffer

    with pytest.raises(ValueError, match="does not support HerReplayBuffer"):
        AdherenceDQN("MultiInputPolicy", shortcut_env(0.5), replay_buffer_class=HerReplayBuffer)


def test_a_dqn_file_is_refused_and_its_weights_can_warm_start(tmp_path):
    """Issue 10, item 3: AdherenceDQN.load(a DQN file).learn() failed with an AttributeError."""
    from stable_baselines3 import DQN

    dqn = DQN("MlpPolicy", shortcut_env(0.5), learning_starts=10, policy_kwargs={"net_arch": [16]}, seed=0)
    dqn.learn(30)
    dqn.save(tmp_path / "dqn")
    with pytest.raises(ValueError, match="saved by SB3's DQN cannot be loaded.*set_parameters"):
        AdherenceDQN.load(tmp_path / "dqn", env=shortcut_env(0.5))
    # The documented warm start: the same policy, then the DQN weights.
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), learning_starts=10, policy_kwargs={"net_arch": [16]})
    model.set_parameters(str(tmp_path / "dqn.zip"))
    for name, tensor in dqn.policy.state_dict().items():
        assert th.equal(model.policy.state_dict()[name], tensor)
    model.learn(30)


def test_a_dqn_replay_buffer_is_refused_and_the_own_buffer_kept(tmp_path):
    from stable_baselines3 import DQN

    dqn = DQN("MlpPolicy", shortcut_env(0.5), learning_starts=10, buffer_size=100).learn(30)
    dqn.save_replay_buffer(tmp_path / "dqn_buffer")
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), learning_starts=10, buffer_size=100).learn(30)
    own = model.replay_buffer
    with pytest.raises(ValueError, match="is a ReplayBuffer, without the executed and baseline actions"):
        model.load_replay_buffer(tmp_path / "dqn_buffer.pkl")
    assert model.replay_buffer is own
    model.learn(10, reset_num_timesteps=False)


def test_a_buffer_that_does_not_fit_the_observation_space_is_refused():
    from stable_baselines3.common.envs import SimpleMultiObsEnv

    from sb3_adherence import AdherenceDictReplayBuffer, AdherenceReplayBuffer

    dict_env = HumanComplianceWrapper(SimpleMultiObsEnv(), lambda observation: [0.25] * 4, 0.5)
    with pytest.raises(ValueError, match="does not fit the observation space.*use AdherenceDictReplayBuffer"):
        AdherenceDQN("MultiInputPolicy", dict_env, replay_buffer_class=AdherenceReplayBuffer)
    with pytest.raises(ValueError, match="does not fit the observation space.*use AdherenceReplayBuffer"):
        AdherenceDQN("MlpPolicy", shortcut_env(0.5), replay_buffer_class=AdherenceDictReplayBuffer)
