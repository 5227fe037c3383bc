"""LaneChange-v0's compliance models (config key ``compliance``): constant, contextual, drift, trust.

The vector env's sub-envs replaying single envs with each model: tests/test_lane_change_vector.py.
"""

import hashlib

import gymnasium as gym
import numpy as np
import pytest

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
from sb3_adherence import ContextualAdherenceDQN
from sb3_adherence.envs.lane_change import LaneChangeEnv
from sb3_adherence.envs.lane_change.config import KMH, LaneChangeConfig
from sb3_adherence.envs.lane_change.vector import LaneChangeVectorEnv

SHORT = {"time_limit_s": 12.0}
# sha256 of the default env's trajectory in ``trajectory_digest`` (recorded at b6f84c6, before the compliance key).
CONSTANT_DIGEST = "28b469501a811b1d42681bdbb60724377721b6684da9ebd98ad239192b7dfde7"


def trajectory_digest(env, seed, n_steps):
    """sha256 of the observations, rewards, ends and infos of ``n_steps`` random recommendations (resets seeded)."""
    actions = np.random.default_rng(seed).integers(0, 3, size=n_steps)
    digest = hashlib.sha256()
    obs, info = env.reset(seed=seed)
    digest.update(obs.tobytes() + repr(sorted(info.items())).encode())
    for step, action in enumerate(actions):
        obs, reward, terminated, truncated, info = env.step(int(action))
        digest.update(obs.tobytes() + repr((reward, terminated, truncated, sorted(info.items()))).encode())
        if terminated or truncated:
            obs, info = env.reset(seed=seed + step if step % 2 else None)
            digest.update(obs.tobytes() + repr(sorted(info.items())).encode())
    return digest.hexdigest()


def test_constant_compliance_is_bit_identical_to_the_env_before_the_key():
    assert trajectory_digest(LaneChangeEnv(config=SHORT), 3, 60) == CONSTANT_DIGEST
    # The other models' parameters do not touch the constant human.
    others = {"compliance_slower_lane_factor": 0.1, "compliance_high_speed_factor": 0.2, "compliance_drift_episodes": 2}
    env = LaneChangeEnv(config={**SHORT, "compliance": "constant", **others})
    assert trajectory_digest(env, 3, 60) == CONSTANT_DIGEST


def documented_contextual_theta(obs, recommended, config):
    """The README's contextual model, written out from the observation layout (one step)."""
    if recommended == 1:
        return config.theta
    ego_speed, leader_speed = obs[1], obs[4]
    target_leader_speed = obs[7] if recommended == 0 else obs[13]
    theta = config.theta
    if target_leader_speed < leader_speed:
        theta *= config.compliance_slower_lane_factor
    if ego_speed * config.speed_limit > config.compliance_high_speed_kmh * KMH:
        theta *= config.compliance_high_speed_factor
    return theta


def test_contextual_theta_is_the_documented_function_and_the_follow_rate_matches_it():
    overrides = {**SHORT, "compliance": "contextual", "theta": 0.8}
    config = LaneChangeConfig.from_dict(overrides)
    n_envs, n_steps = 16, 150
    venv = LaneChangeVectorEnv(n_envs, config=overrides)
    actions = np.random.default_rng(1).integers(0, 3, size=(n_steps, n_envs))
    obs, _ = venv.reset(seed=11)
    thetas, followed, situations = [], [], set()
    for step_actions in actions:
        next_obs, _, _, _, infos = venv.step(step_actions)
        for i in np.flatnonzero(infos.get("_compliance_probability", np.zeros(n_envs, dtype=bool))):
            recommended = int(infos["recommended_action"][i])
            expected = documented_contextual_theta(obs[i], recommended, config)
            assert infos["compliance_probability"][i] == pytest.approx(expected, rel=1e-12)
            situations.add(round(expected, 6))
            if recommended != infos["baseline_action"][i]:  # informative: following is visible
                thetas.append(expected)
                followed.append(infos["executed_action"][i] == recommended)
        obs = next_obs
    # Every branch of the model occurred: keep (0.8), slower lane (0.24), at speed (0.48), both (0.144).
    assert situations == {0.8, 0.24, 0.48, 0.144}
    thetas = np.array(thetas)
    # Followed recommendations are a sum of independent Bernoulli(theta): within 4 standard deviations.
    sd = np.sqrt((thetas * (1 - thetas)).sum())
    assert len(thetas) > 500
    assert abs(np.sum(followed) - thetas.sum()) < 4 * sd
    # The driver's own model is the same function of one observation.
    env = LaneChangeEnv(config=overrides)
    obs, _ = env.reset(seed=0)
    for u in range(3):
        assert env.driver.compliance.probability(obs, u) == documented_contextual_theta(obs, u, config)


def test_drift_follows_the_schedule_over_episodes_and_a_seeded_reset_keeps_the_clock():
    overrides = {"time_limit_s": 2.0, "compliance": "drift", "theta": 0.8}
    overrides |= {"compliance_drift_final_theta": 0.3, "compliance_drift_episodes": 4}
    env = LaneChangeEnv(config=overrides)
    reported = []
    for episode in range(7):
        env.reset(seed=episode % 2 or None)
        done, thetas = False, set()
        while not done:
            _, _, terminated, truncated, info = env.step(0)
            thetas.add(info["compliance_probability"])
            done = terminated or truncated
        assert len(thetas) == 1  # constant within an episode
        reported.append(thetas.pop())
    expected = [0.8 + (0.3 - 0.8) * min(episode / 4, 1.0) for episode in range(7)]
    np.testing.assert_allclose(reported, expected, rtol=1e-12)


def test_trust_moves_after_followed_recommendations_by_their_outcome_and_persists_across_episodes():
    overrides = {"time_limit_s": 15.0, "compliance": "trust", "theta": 0.5, "compliance_trust_learning_rate": 0.2}
    # The human's own choice is always keep and only changes are recommended: it followed iff it executed one.
    env = LaneChangeEnv(config=overrides, baseline=lambda snapshot, layout: np.array([0.0, 1.0, 0.0]))
    threshold = env.config.compliance_trust_reward_threshold
    rng = np.random.default_rng(4)
    trust, n_followed, outcomes = 0.5, 0, set()
    for episode in range(4):
        env.reset(seed=episode)  # a seeded reset keeps the trust
        done = False
        while not done:
            _, reward, terminated, truncated, info = env.step(int(rng.choice([0, 2])))
            assert info["compliance_probability"] == pytest.approx(trust, rel=1e-12)
            if info["executed_action"] == info["recommended_action"]:
                n_followed += 1
                outcomes.add(reward >= threshold)
                trust = min(max(trust + 0.2 * (float(reward >= threshold) - trust), 0.05), 0.95)
            done = terminated or truncated
    assert n_followed >= 20 and outcomes == {True, False}  # trust went both ways


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"compliance": "trusting"}, "'compliance'"),
        ({"compliance": 1}, "'compliance'"),
        ({"compliance_slower_lane_factor": 1.5}, "'compliance_slower_lane_factor'"),
        ({"compliance_high_speed_factor": -0.1}, "'compliance_high_speed_factor'"),
        ({"compliance_high_speed_kmh": -5.0}, "'compliance_high_speed_kmh'"),
        ({"compliance_drift_final_theta": 2.0}, "'compliance_drift_final_theta'"),
        ({"compliance_drift_episodes": 0}, "'compliance_drift_episodes'"),
        ({"compliance_drift_episodes": 2.5}, "'compliance_drift_episodes'"),
        ({"compliance_trust_learning_rate": 0.0}, "'compliance_trust_learning_rate'"),
        ({"compliance_trust_learning_rate": 1.5}, "'compliance_trust_learning_rate'"),
        ({"compliance_trust_reward_threshold": float("nan")}, "'compliance_trust_reward_threshold'"),
    ],
)
def test_bad_compliance_config_names_the_key(overrides, message):
    with pytest.raises(ValueError, match=message):
        LaneChangeEnv(config=overrides)


def test_contextual_adherence_dqn_learns_on_the_contextual_driver():
    env = gym.make("LaneChange-v0", config={"compliance": "contextual", "time_limit_s": 10.0})
    model = ContextualAdherenceDQN("MlpPolicy", env, learning_starts=20, seed=0)
    model.learn(60)
    observations = np.stack([env.observation_space.sample() for _ in range(5)])
    assert model.predict_compliance(observations).shape == (5, 3)
