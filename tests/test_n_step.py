"""N-step returns: the adherence buffer's (against SB3's NStepReplayBuffer and by hand) and AdherenceDQN(n_steps=n)."""

import warnings

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_adherence import AdherenceDQN, AdherenceReplayBuffer, learn_offline, record_driver_drives
from sb3_adherence.adherence_dqn.offline import add_to_replay_buffer
from sb3_adherence.adherence_dqn.targets import adherence_next_values, baseline_next_q_values
from tests.mdps import shortcut_env

OBSERVATION_SPACE = spaces.Box(-10.0, 10.0, shape=(2,), dtype=np.float32)
ACTION_SPACE = spaces.Discrete(3)


def add_steps(buffers, n_envs: int, rewards, terminated, truncated, seed: int = 0) -> None:
    """Add the same transitions to every buffer: one row of ``rewards`` (and of the end flags) per step."""
    rng = np.random.default_rng(seed)
    for step_rewards, step_terminated, step_truncated in zip(rewards, terminated, truncated, strict=True):
        obs, next_obs = rng.normal(size=(2, n_envs, 2)).astype(np.float32)
        recommended, baseline, next_baseline = rng.integers(0, 3, size=(3, n_envs))
        executed = np.where(rng.random(n_envs) < 0.5, recommended, baseline)
        infos = [
            {
                "recommended_action": int(recommended[env]),
                "baseline_action": int(baseline[env]),
                "executed_action": int(executed[env]),
                "next_baseline_action": int(next_baseline[env]),
                "TimeLimit.truncated": bool(step_truncated[env]),
            }
            for env in range(n_envs)
        ]
        dones = np.asarray(step_terminated) | np.asarray(step_truncated)
        for buffer in buffers:
            buffer.add(obs, next_obs, recommended, np.asarray(step_rewards, dtype=np.float32), dones, infos)


def test_returns_by_hand_stop_at_terminal_states_time_limits_and_the_newest_step():
    buffer = AdherenceReplayBuffer(10, OBSERVATION_SPACE, ACTION_SPACE, n_envs=1, n_steps=3, gamma=0.5)
    rewards = [[2.0**step] for step in range(9)]  # 1, 2, 4, ...: each return names the steps it summed
    terminated = [[step == 3] for step in range(9)]
    truncated = [[step == 6] for step in range(9)]
    add_steps([buffer], 1, rewards, terminated, truncated)

    samples = buffer._get_samples(np.array([0, 2, 5, 8]))

    expected_returns = [1 + 0.5 * 2 + 0.25 * 4, 4 + 0.5 * 8, 32 + 0.5 * 64, 256]
    np.testing.assert_allclose(samples.rewards[:, 0].numpy(), expected_returns)
    np.testing.assert_allclose(samples.discounts[:, 0].numpy(), [0.125, 0.25, 0.25, 0.5])
    # Step 3 ends its episode: no value after it; step 6 is a time limit and step 8 the newest: both bootstrap.
    np.testing.assert_array_equal(samples.dones[:, 0].numpy(), [0.0, 1.0, 0.0, 0.0])
    last_steps = [2, 3, 6, 8]
    np.testing.assert_array_equal(samples.next_observations.numpy(), buffer.next_observations[last_steps, 0])
    next_baseline_actions = buffer.next_baseline_actions[last_steps, 0]
    np.testing.assert_array_equal(samples.next_baseline_actions[:, 0].numpy(), next_baseline_actions)
    # The fields of the decision itself are the first step's.
    np.testing.assert_array_equal(samples.observations.numpy(), buffer.observations[[0, 2, 5, 8], 0])
    np.testing.assert_array_equal(samples.executed_actions[:, 0].numpy(), buffer.executed_actions[[0, 2, 5, 8], 0])


@pytest.mark.parametrize("buffer_size, n_added", [(100, 20), (14, 17)], ids=["filling", "wrapped"])
def test_returns_equal_sb3_n_step_replay_buffer(buffer_size, n_added):
    n_envs, n_steps, gamma = 2, 4, 0.9
    rng = np.random.default_rng(1)
    ours = AdherenceReplayBuffer(buffer_size, OBSERVATION_SPACE, ACTION_SPACE, n_envs=n_envs, n_steps=n_steps,
                                 gamma=gamma)  # fmt: skip
    sb3 = NStepReplayBuffer(buffer_size, OBSERVATION_SPACE, ACTION_SPACE, n_envs=n_envs, n_steps=n_steps, gamma=gamma)
    ends = rng.random((n_added, n_envs)) < 0.25
    truncated = ends & (rng.random((n_added, n_envs)) < 0.5)
    add_steps([ours, sb3], n_envs, rng.normal(size=(n_added, n_envs)), ends & ~truncated, truncated)

    batch_inds = np.arange(ours.buffer_size if ours.full else ours.pos).repeat(3)  # slots per env
    np.random.seed(2)  # both draw their env indices with the same call
    our_samples = ours._get_samples(batch_inds)
    np.random.seed(2)
    sb3_samples = sb3._get_samples(batch_inds)

    for field in ("observations", "next_observations", "dones", "rewards", "discounts"):
        np.testing.assert_allclose(getattr(our_samples, field).numpy(), getattr(sb3_samples, field).numpy(),
                                   rtol=1e-6, err_msg=field)  # fmt: skip
    np.testing.assert_array_equal(our_samples.actions.numpy(), sb3_samples.actions.numpy())


def test_one_step_samples_carry_no_discounts():
    buffer = AdherenceReplayBuffer(10, OBSERVATION_SPACE, ACTION_SPACE)
    add_steps([buffer], 1, [[1.0], [2.0]], [[False], [True]], [[False], [False]])
    samples = buffer._get_samples(np.array([0, 1]))
    assert samples.discounts is None
    np.testing.assert_array_equal(samples.rewards[:, 0].numpy(), [1.0, 2.0])


@pytest.mark.parametrize("kwargs, error, message", [
    ({"n_steps": 0}, ValueError, "n_steps must be at least 1"),
    ({"n_steps": 2.0}, TypeError, "n_steps must be a positive integer"),
    ({"n_steps": 2, "gamma": 1.5}, ValueError, "gamma must be in"),
])  # fmt: skip
def test_bad_n_step_settings_are_errors(kwargs, error, message):
    with pytest.raises(error, match=message):
        AdherenceReplayBuffer(10, OBSERVATION_SPACE, ACTION_SPACE, **kwargs)


def test_adherence_dqn_passes_n_steps_to_its_buffer_and_uses_the_discounts(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3's "n_steps is ignored" warning would be wrong here
        model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), n_steps=3, gamma=0.8, theta=0.5, learning_starts=50,
                             policy_kwargs={"net_arch": [16]}, seed=0)  # fmt: skip
    assert (model.replay_buffer.n_steps, model.replay_buffer.gamma) == (3, 0.8)
    model.learn(300)

    batch = model.replay_buffer.sample(64)
    discounts = batch.discounts[:, 0].numpy()
    assert np.isclose(discounts[:, None], 0.8 ** np.arange(1, 4)).any(axis=1).all()
    assert np.isclose(discounts, 0.8**2).any()  # the shortcut's episodes end after one or two steps
    with th.no_grad():
        next_q_values = model.q_net_target(batch.next_observations)
    baseline_values = baseline_next_q_values(next_q_values, batch, model.baseline_target)
    next_values = adherence_next_values(next_q_values, next_q_values, 0.5, baseline_values)
    expected = batch.rewards + (1 - batch.dones) * batch.discounts * next_values
    th.testing.assert_close(model.target_q_values(batch), expected)

    model.save(tmp_path / "model")
    loaded = AdherenceDQN.load(tmp_path / "model", env=shortcut_env(0.5))
    assert (loaded.n_steps, loaded.replay_buffer.n_steps, loaded.replay_buffer.gamma) == (3, 3, 0.8)


def test_offline_returns_stop_at_every_recorded_episode_end():
    drives = record_driver_drives(shortcut_env(0.0), n_episodes=20, seed=0)
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), n_steps=5, buffer_size=len(drives), seed=0)
    add_to_replay_buffer(drives, model.replay_buffer)

    samples = model.replay_buffer._get_samples(np.arange(len(drives)))

    # Each return sums steps of its own episode only: as many as remain in it, at most n_steps.
    ends = np.flatnonzero(np.append(np.diff(drives.episode_ids) != 0, True))
    remaining = ends[np.searchsorted(ends, np.arange(len(drives)))] - np.arange(len(drives)) + 1
    np.testing.assert_allclose(samples.discounts[:, 0].numpy(), model.gamma ** np.minimum(remaining, 5), rtol=1e-6)
    learn_offline(model, drives, gradient_steps=20, theta=0.5)


def test_offline_n_step_returns_need_one_env():
    drives = record_driver_drives(shortcut_env(0.0), n_episodes=4, seed=0)
    model = AdherenceDQN("MlpPolicy", DummyVecEnv([lambda: shortcut_env(0.5)] * 2), n_steps=2, seed=0)
    with pytest.raises(ValueError, match="follows one env's column.*train offline with a model of one env"):
        add_to_replay_buffer(drives, model.replay_buffer)
