"""The simulated human's compliance models: constant (today's, bit for bit), contextual, drifting, trust."""

import numpy as np
import pytest
import torch as th
from mdps import LANE_THETA, lane_env, lane_state, shortcut_env

from sb3_adherence import (
    AdherenceDQN,
    ConstantCompliance,
    DriftingCompliance,
    HumanComplianceWrapper,
    SimulatedDriver,
    TrustCompliance,
    linear_drift,
)
from sb3_adherence.tabular import FiniteMDPEnv

SMALL = {"learning_starts": 50, "train_freq": 1, "target_update_interval": 50, "policy_kwargs": {"net_arch": [16]}}


def rollout(env, n_steps, seed=3):
    """Steps with a fixed recommendation sequence; returns (observation, reward, done, info) per step."""
    observation, _ = env.reset(seed=seed)
    steps = []
    for step in range(n_steps):
        observation, reward, terminated, truncated, info = env.step(step % 3)
        info = {key: np.asarray(value).tolist() for key, value in info.items()}  # comparable with ==
        steps.append((observation.tolist(), reward, terminated, truncated, info))
        if terminated or truncated:
            observation, _ = env.reset()
    return steps


@pytest.mark.parametrize(
    "theta", [ConstantCompliance(0.5), lambda observation, recommended: 0.5], ids=["model", "callable"]
)
def test_constant_theta_in_any_form_gives_the_same_trajectories(theta):
    reference = rollout(shortcut_env(0.5), 300)
    other = rollout(shortcut_env(theta), 300)
    assert other == reference
    assert all(info["compliance_probability"] == 0.5 for *_, info in reference)


def test_constant_theta_in_any_form_learns_the_same_weights():
    def learn(theta):
        return AdherenceDQN("MlpPolicy", shortcut_env(theta), seed=0, **SMALL).learn(300)

    reference = learn(0.5)
    for theta in (ConstantCompliance(0.5), lambda observation, recommended: 0.5):
        model = learn(theta)
        for param, reference_param in zip(model.policy.parameters(), reference.policy.parameters(), strict=True):
            assert th.equal(param, reference_param)


def test_contextual_driver_follows_each_recommendation_at_its_own_rate():
    env = lane_env()  # LANE_THETA: 0.9 everywhere but "right" in the congested lane, 0.15
    env.reset(seed=0)
    followed = {key: [] for key in np.ndindex(LANE_THETA.shape)}
    observation = env.unwrapped.one_hot(env.unwrapped.state)
    for step in range(6000):
        state, recommended = lane_state(observation), step % 3
        observation, _, _, truncated, info = env.step(recommended)
        assert info["compliance_probability"] == LANE_THETA[state, recommended]
        if info["baseline_action"] != recommended:  # only there does executing it mean complying
            followed[state, recommended].append(info["executed_action"] == recommended)
        if truncated:
            observation, _ = env.reset()
    counts = {key: len(values) for key, values in followed.items()}
    assert counts[1, 2] > 300
    for key, values in followed.items():
        if len(values) > 100:
            theta = LANE_THETA[key]
            assert abs(np.mean(values) - theta) < 4 * np.sqrt(theta * (1 - theta) / len(values)), key


@pytest.mark.parametrize(
    ("output", "message"),
    [
        (1.3, r"returned 1.3, outside \[0, 1\]"),
        (-0.1, r"returned -0.1, outside \[0, 1\]"),
        ("0.5", r"returned '0.5' \(str\)"),
        (None, r"returned None \(NoneType\)"),
        (float("nan"), r"returned nan"),
        (True, r"returned True \(bool\)"),
        (np.array([0.5]), r"\(ndarray\)"),
    ],
)
def test_bad_callable_theta_is_a_clear_error_at_the_step_where_it_happens(output, message):
    # Fine in the start state, bad in the next one: the error names the step and the recommendation.
    env = lane_env(theta=lambda observation, recommended: 0.5 if lane_state(observation) == 1 else output)
    env.reset(seed=0)
    env.step(0)  # congested lane -> left lane when followed, stays otherwise
    while env.unwrapped.state == 1:
        env.step(0)
    steps = env.driver.episode_steps
    with pytest.raises(ValueError, match=rf"At step {steps} of the episode.*recommended_action=2.*{message}"):
        env.step(2)


def test_drift_follows_its_schedule_over_steps_and_is_reported():
    schedule = linear_drift(0.8, 0.3, begin=100, duration=200)
    assert [schedule(t) for t in (0, 99, 100, 200, 300, 10_000)] == pytest.approx([0.8, 0.8, 0.8, 0.55, 0.3, 0.3])
    env = shortcut_env(DriftingCompliance(schedule))
    reported = [info["compliance_probability"] for *_, info in rollout(env, 400)]
    assert reported == pytest.approx([schedule(t) for t in range(400)])  # across resets: one clock


def test_drift_over_episodes():
    env = shortcut_env(DriftingCompliance(linear_drift(0.8, 0.3, begin=2, duration=0), unit="episode"))
    steps = rollout(env, 30)
    episode = np.cumsum([0] + [terminated or truncated for _, _, terminated, truncated, _ in steps[:-1]])
    reported = np.array([info["compliance_probability"] for *_, info in steps])
    np.testing.assert_allclose(reported, np.where(episode < 2, 0.8, 0.3))


def test_bad_schedule_output_is_an_error_at_that_time():
    env = shortcut_env(DriftingCompliance(lambda t: 0.5 if t < 5 else 2.0))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"schedule\(5\) \(steps\) returned 2.0, outside \[0, 1\]"):
        for step in range(10):
            _, _, terminated, truncated, _ = env.step(step % 3)
            if terminated or truncated:
                env.reset()


def test_trust_rises_after_followed_recommendations_that_pay_off_and_falls_otherwise():
    trust = TrustCompliance(initial_theta=0.5, learning_rate=0.1, reward_threshold=0.0)
    trust.record_step(1, complied=True, reward=1.0)
    assert trust.probability(None, 1) == pytest.approx(0.55)
    trust.record_step(1, complied=False, reward=-1.0)  # not followed: no lesson
    assert trust.probability(None, 1) == pytest.approx(0.55)
    for _ in range(100):
        trust.record_step(1, complied=True, reward=-1.0)
    assert trust.probability(None, 1) == pytest.approx(0.05)  # the floor
    with pytest.raises(ValueError, match="needs each step's reward|learns from rewards"):
        trust.record_step(1, complied=True, reward=None)


def test_trust_in_the_wrapper_learns_from_the_env_rewards():
    # One state; executing action 0 pays 1, action 1 pays -1; the human's own choice is action 2 (pays 0).
    env = HumanComplianceWrapper(
        FiniteMDPEnv(np.ones((1, 3, 1)), np.array([[1.0, -1.0, 0.0]]), max_episode_steps=50),
        lambda observation: 2,
        theta=TrustCompliance(initial_theta=0.5, learning_rate=0.05),
    )
    env.reset(seed=0)
    for _ in range(200):
        env.step(0)
    good = env.driver.compliance_probability
    for _ in range(200):
        env.step(1)
    assert good > 0.9
    assert env.driver.compliance_probability < 0.1


def test_driver_theta_is_only_defined_for_a_constant_model():
    assert SimulatedDriver(0.3, 3).theta == 0.3
    with pytest.raises(AttributeError, match="not constant.*compliance_probability"):
        _ = SimulatedDriver(lambda observation, recommended: 0.3, 3).theta
    with pytest.raises(ValueError, match="theta must be in"):
        SimulatedDriver(1.5, 3)
