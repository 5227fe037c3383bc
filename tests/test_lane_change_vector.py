import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
from sb3_adherence import AdherenceDQN
from sb3_adherence.envs.lane_change import LaneChangeEnv
from sb3_adherence.envs.lane_change.vector import LaneChangeVectorEnv, make_sb3_vec_env
from sb3_adherence.human.driver import sample_actions

# Short episodes, so that every sub-env resets several times within the test.
CONFIG = {"time_limit_s": 12.0}
N_ENVS, N_STEPS, SEED = 4, 40, 7


def single_env_trajectory(seed, actions, config=CONFIG):
    """What one LaneChangeEnv does with the given actions, resetting (unseeded) the step after an episode ends.

    :return: (observation, reward, terminated, truncated, (compliance probability, executed action)) per step;
        the last is None on a reset step
    """
    env = LaneChangeEnv(config=config, theta=0.5)
    obs, _ = env.reset(seed=seed)
    rows, needs_reset = [], False
    for action in actions:
        if needs_reset:
            obs, _ = env.reset()
            rows.append((obs, 0.0, False, False, None))
            needs_reset = False
            continue
        obs, reward, terminated, truncated, info = env.step(action)
        rows.append((obs, reward, terminated, truncated, (info["compliance_probability"], info["executed_action"])))
        needs_reset = terminated or truncated
    return rows


@pytest.mark.parametrize("compliance", ["constant", "contextual", "drift", "trust"])
def test_make_vec_builds_the_batched_env_and_each_sub_env_replays_a_single_env_bit_for_bit(compliance):
    # Drift over a few episodes, so that every sub-env's theta moves within the test.
    config = {**CONFIG, "compliance": compliance, "compliance_drift_episodes": 3}
    venv = gym.make_vec(
        "LaneChange-v0", num_envs=N_ENVS, vectorization_mode="vector_entry_point", config=config, theta=0.5
    )
    assert isinstance(venv, LaneChangeVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    actions = np.random.default_rng(0).integers(0, 3, size=(N_STEPS, N_ENVS))
    obs, _ = venv.reset(seed=SEED)
    batched = [venv.step(step_actions) for step_actions in actions]
    n_resets = 0
    for i in range(N_ENVS):
        expected = single_env_trajectory(SEED + i, actions[:, i], config)
        for (obs, rewards, terminations, truncations, infos), (e_obs, e_reward, e_term, e_trunc, e_human) in zip(
            batched, expected, strict=True
        ):
            np.testing.assert_array_equal(obs[i], e_obs)
            assert (rewards[i], terminations[i], truncations[i]) == (e_reward, e_term, e_trunc)
            if e_human is not None:
                assert (infos["compliance_probability"][i], infos["executed_action"][i]) == e_human
            n_resets += e_trunc or e_term
    assert n_resets >= 2 * N_ENVS


def test_next_step_autoreset_and_batched_infos():
    venv = LaneChangeVectorEnv(2, config={"time_limit_s": 1.0})
    venv.reset(seed=0)
    _, rewards, _, truncations, infos = venv.step(np.array([1, 1]))
    assert truncations.all() and rewards.shape == (2,)
    assert infos["executed_action"].shape == (2,) and infos["_executed_action"].all()
    assert infos["next_baseline_probs"].shape == (2, 3)
    obs, rewards, terminations, truncations, infos = venv.step(np.array([1, 1]))
    assert not (terminations | truncations).any() and (rewards == 0).all() and "baseline_probs" in infos
    with pytest.raises(ValueError, match="one action per sub-env"):
        venv.step(np.array([1, 1, 1]))


def test_same_step_autoreset_gives_the_final_observation():
    venv = LaneChangeVectorEnv(2, config={"time_limit_s": 1.0}, autoreset_mode="SameStep")
    venv.reset(seed=0)
    obs, _, _, truncations, infos = venv.step(np.array([1, 2]))
    assert truncations.all() and infos["final_obs"].shape == (2,) and infos["_final_obs"].all()
    assert obs[0, 0] == 0.0  # the new episode's ego at its start
    assert infos["final_obs"][0][0] > 0.0


def test_adherence_dqn_trains_on_the_sb3_vec_env_with_every_sub_envs_infos():
    venv = make_sb3_vec_env(3, seed=0, config={"time_limit_s": 20.0}, theta=0.5)
    model = AdherenceDQN(
        "MlpPolicy", venv, learning_starts=30, policy_kwargs={"net_arch": [16]}, buffer_size=2000, seed=0
    )
    model.learn(150)
    buffer = model.replay_buffer
    assert buffer.n_envs == 3 and buffer.pos * 3 == model.num_timesteps >= 150
    # Every sub-env's human recorded its own baseline distribution.
    probs = buffer.next_baseline_probs[: buffer.pos]
    np.testing.assert_allclose(probs.sum(axis=-1), 1.0, atol=1e-6)
    assert model.compliance_estimator.n_steps == model.num_timesteps
    assert len(model.ep_info_buffer) > 0  # episode statistics from VecMonitor


def single_env_infos(seed, actions, config, **kwargs):
    """The infos of one LaneChangeEnv given ``actions``, next-step autoreset (reset infos at the resets)."""
    env = LaneChangeEnv(config=config, **kwargs)
    _, info = env.reset(seed=seed)
    infos, needs_reset = [], False
    for action in actions:
        if needs_reset:
            _, info = env.reset()
            needs_reset = False
        else:
            _, _, terminated, truncated, info = env.step(action)
            needs_reset = terminated or truncated
        infos.append(info)
    return infos


def assert_same_batched_info(actual, expected, path="infos"):
    assert actual.keys() == expected.keys(), (path, actual.keys() ^ expected.keys())
    for key, value in expected.items():
        if isinstance(value, dict):
            assert_same_batched_info(actual[key], value, f"{path}.{key}")
        else:
            assert actual[key].dtype == value.dtype and actual[key].shape == value.shape, f"{path}.{key}"
            np.testing.assert_array_equal(actual[key], value, err_msg=f"{path}.{key}")


@pytest.mark.parametrize("baseline", ["mobil", lambda snapshot, layout: np.array([0.25, 0.5, 0.25])])
def test_batched_infos_are_gymnasiums_batching_of_the_single_envs_infos(baseline):
    """Each step's infos equal gymnasium's own ``_add_info`` batching of N single envs' infos: keys, masks, dtypes."""
    n_envs, n_steps, config = 3, 25, {"time_limit_s": 6.0}
    venv = LaneChangeVectorEnv(n_envs, config=config, theta=0.5, baseline=baseline)
    actions = np.random.default_rng(1).integers(0, 3, size=(n_steps, n_envs))
    venv.reset(seed=SEED)
    singles = [single_env_infos(SEED + i, actions[:, i], config, theta=0.5, baseline=baseline) for i in range(n_envs)]
    for step, step_actions in enumerate(actions):
        *_, infos = venv.step(step_actions)
        expected = {}
        for i in range(n_envs):
            expected = venv._add_info(expected, singles[i][step], i)
        assert_same_batched_info(infos, expected)


def test_same_step_infos_per_env_match_the_batched_ones():
    venv = make_sb3_vec_env(2, seed=3, config={"time_limit_s": 2.0})
    reference = LaneChangeVectorEnv(2, config={"time_limit_s": 2.0}, autoreset_mode="SameStep")
    venv.reset()
    reference.reset(seed=[3, 4])
    for _ in range(3):
        obs, _, dones, infos = venv.step(np.array([2, 0]))
        ref_obs, _, _, ref_truncations, ref_infos = reference.step(np.array([2, 0]))
        np.testing.assert_array_equal(obs, ref_obs)
        for i, info in enumerate(infos):
            assert dones[i] == ref_truncations[i]
            batched = ref_infos["final_info"] if dones[i] else ref_infos
            assert info["executed_action"] == batched["executed_action"][i]
            assert info["speed_kmh"] == batched["speed_kmh"][i]
            if dones[i]:
                np.testing.assert_array_equal(info["terminal_observation"], ref_infos["final_obs"][i])
                assert info["travel_time"] == batched["travel_time"][i] or np.isnan(info["travel_time"])


def test_sample_actions_draws_as_numpy_choice():
    probs = np.random.default_rng(0).dirichlet(np.ones(3), size=200)
    probs[:50] = [0.5, 0.0, 0.5]
    choices = [np.random.default_rng(seed).choice(3, p=p) for seed, p in enumerate(probs)]
    uniforms = [np.random.default_rng(seed).random() for seed in range(len(probs))]
    np.testing.assert_array_equal(sample_actions(probs, np.array(uniforms)), choices)


def assert_same_info(actual, expected, path="info"):
    """Equal keys in the same order, values of the same type, arrays and numbers equal (NaN equal to NaN)."""
    assert list(actual) == list(expected), path
    for key, value in expected.items():
        assert type(actual[key]) is type(value), f"{path}.{key}"
        if isinstance(value, dict):
            assert_same_info(actual[key], value, f"{path}.{key}")
        else:
            np.testing.assert_array_equal(actual[key], value, err_msg=f"{path}.{key}")


@pytest.mark.parametrize("scenario", ["paper", "situations"])
def test_the_per_env_infos_read_at_once_are_each_scenes_own_step_info(scenario):
    """What the SB3 VecEnv hands on (``step_info_list``) is each scene's ``step_info``, ends of episodes included."""
    venv = LaneChangeVectorEnv(4, config={"time_limit_s": 5.0}, scenario=scenario, autoreset_mode="SameStep")
    venv.reset(seed=SEED)
    actions = np.random.default_rng(2).integers(0, 3, size=(30, 4))
    n_ended = 0
    for step_actions in actions:
        venv._step(step_actions)
        batch = venv.batch
        for i, info in enumerate(batch.step_info_list()):
            assert_same_info(info, batch.step_info(i))
        ended = np.flatnonzero(batch.terminated | batch.truncated).tolist()
        n_ended += len(ended)
        venv._reset_scenes(ended, [None] * len(ended))
    assert n_ended >= 4  # the end keys were compared too
