"""AdherenceDQN as an SB3 algorithm: the target, save/load, the buffer, vectorized envs, logging, exploration."""

import glob
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from mdps import SHORTCUT_BASELINE, SHORTCUT_REWARDS, SHORTCUT_TRANSITIONS, shortcut_env
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.env_util import make_vec_env

from sb3_adherence import AdherenceDQN, AdherenceReplayBuffer, HumanComplianceWrapper
from sb3_adherence.tabular import FiniteMDPEnv

SMALL = {"learning_starts": 50, "policy_kwargs": {"net_arch": [16]}, "buffer_size": 5000, "seed": 0}


def fill_buffers(model: AdherenceDQN, plain: ReplayBuffer, n_steps: int, theta: float) -> None:
    """Run the shortcut env with random recommendations; store each transition in both buffers.

    The plain DQN buffer gets the EXECUTED action as its action, so both learn the same Q.
    """
    env = shortcut_env(theta)
    observation, _ = env.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(n_steps):
        action = int(rng.integers(3))
        next_observation, reward, terminated, truncated, info = env.step(action)
        batch = (observation[None], next_observation[None])
        model.replay_buffer.add(*batch, np.array([action]), np.array([reward]), np.array([terminated]), [info])
        executed = np.array([info["executed_action"]])
        plain.add(*batch, executed, np.array([reward]), np.array([terminated]), [info])
        observation = env.reset()[0] if terminated or truncated else next_observation


def make_pair(theta_model: float | None, theta_env: float):
    kwargs = {**SMALL, "gamma": 0.9, "learning_rate": 1e-2}
    model = AdherenceDQN("MlpPolicy", shortcut_env(theta_env), theta=theta_model, **kwargs)
    dqn = DQN("MlpPolicy", shortcut_env(theta_env), **kwargs)
    dqn.policy.load_state_dict(model.policy.state_dict())
    fill_buffers(model, dqn.replay_buffer, 300, theta_env)
    return model, dqn


def test_full_compliance_target_equals_dqn_target_exactly():
    model, dqn = make_pair(theta_model=1.0, theta_env=0.5)
    np.random.seed(3)
    batch = model.replay_buffer.sample(64)
    with th.no_grad():
        next_q = dqn.q_net_target(batch.next_observations).max(dim=1).values.reshape(-1, 1)
    dqn_target = batch.rewards + (1 - batch.dones) * dqn.gamma * next_q
    assert th.equal(model.target_q_values(batch), dqn_target)


def test_full_compliance_training_equals_dqn_training_exactly():
    """theta = 1 on executed actions is DQN on executed actions: same batches, same updates, same weights."""
    model, dqn = make_pair(theta_model=1.0, theta_env=0.5)
    for algorithm in (model, dqn):
        np.random.seed(4)
        algorithm._setup_learn(total_timesteps=1)
        algorithm.train(gradient_steps=5, batch_size=32)
    for adherence_param, dqn_param in zip(model.policy.parameters(), dqn.policy.parameters(), strict=True):
        assert th.equal(adherence_param, dqn_param)


@pytest.mark.parametrize("baseline_target", ["sampled", "expected"])
def test_partial_compliance_target_mixes_greedy_and_baseline_values(baseline_target):
    model, _ = make_pair(theta_model=0.3, theta_env=0.3)
    model.baseline_target = baseline_target
    np.random.seed(5)
    batch = model.replay_buffer.sample(64)
    with th.no_grad():
        next_q = model.q_net_target(batch.next_observations)
    states = batch.next_observations.argmax(dim=1).numpy()
    if baseline_target == "expected":
        baseline_value = (next_q * th.as_tensor(SHORTCUT_BASELINE[states], dtype=th.float32)).sum(1, keepdim=True)
    else:
        baseline_value = next_q.gather(1, batch.next_baseline_actions)
    mixed = 0.3 * next_q.max(dim=1, keepdim=True).values + 0.7 * baseline_value
    expected = batch.rewards + (1 - batch.dones) * model.gamma * mixed
    th.testing.assert_close(model.target_q_values(batch), expected)


def test_current_q_is_indexed_by_the_executed_action():
    model, _ = make_pair(theta_model=0.5, theta_env=0.0)  # the human never complies
    buffer = model.replay_buffer
    n = buffer.size()
    assert not np.array_equal(buffer.actions[:n, 0, 0], buffer.executed_actions[:n, 0])
    # Rewards depend on state and EXECUTED action only: the stored fields line up.
    states = buffer.observations[:n, 0].argmax(axis=1)
    np.testing.assert_array_equal(buffer.rewards[:n, 0], SHORTCUT_REWARDS[states, buffer.executed_actions[:n, 0]])


def test_save_load_round_trip(tmp_path):
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), exploration_decay=0.99, **SMALL).learn(400)
    observations = np.eye(3, dtype=np.float32)
    model.save(tmp_path / "model")
    loaded = AdherenceDQN.load(tmp_path / "model", env=shortcut_env(0.5))
    np.testing.assert_array_equal(
        loaded.predict(observations, deterministic=True)[0], model.predict(observations, deterministic=True)[0]
    )
    with th.no_grad():
        assert th.equal(loaded.q_net(th.eye(3)), model.q_net(th.eye(3)))
    assert loaded.theta_hat == model.theta_hat
    assert loaded.compliance_estimator.__dict__ == model.compliance_estimator.__dict__
    assert loaded.n_finished_episodes == model.n_finished_episodes > 0
    assert loaded.exploration_decay == 0.99
    # Continued training keeps counting from where it stopped.
    steps_before = loaded.compliance_estimator.n_steps
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.compliance_estimator.n_steps == steps_before + 200
    assert loaded.num_timesteps == 600


def test_replay_buffer_save_load(tmp_path):
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL).learn(300)
    model.save_replay_buffer(tmp_path / "buffer")
    fresh = AdherenceDQN("MlpPolicy", shortcut_env(0.5), **SMALL)
    fresh.load_replay_buffer(tmp_path / "buffer")
    assert isinstance(fresh.replay_buffer, AdherenceReplayBuffer)
    for field in (
        "observations",
        "actions",
        "executed_actions",
        "baseline_actions",
        "next_baseline_actions",
        "next_baseline_probs",
        "rewards",
        "dones",
    ):
        np.testing.assert_array_equal(getattr(fresh.replay_buffer, field), getattr(model.replay_buffer, field))


def test_two_envs_keep_fields_aligned():
    env = make_vec_env(lambda: shortcut_env(0.3), n_envs=2, seed=0)
    model = AdherenceDQN("MlpPolicy", env, **SMALL).learn(600)
    assert model.compliance_estimator.n_steps == 600
    np.random.seed(0)
    batch = model.replay_buffer.sample(256)
    states = batch.observations.argmax(dim=1).numpy()
    executed = batch.executed_actions.numpy().ravel()
    # A sample mixing fields of the two envs would break reward = R[state, executed].
    np.testing.assert_allclose(batch.rewards.numpy().ravel(), SHORTCUT_REWARDS[states, executed])
    # Both envs' columns were used.
    buffer = model.replay_buffer
    assert not np.array_equal(buffer.executed_actions[:, 0], buffer.executed_actions[:, 1])


def test_timeouts_are_not_terminations_and_keep_the_next_baseline():
    looping = np.zeros((2, 3, 2))
    looping[:, :, 1] = 1.0  # never terminates: every episode ends by the time limit
    env = HumanComplianceWrapper(
        FiniteMDPEnv(looping, np.ones((2, 3)), max_episode_steps=5), lambda observation: [0.2, 0.3, 0.5], 0.5
    )
    model = AdherenceDQN("MlpPolicy", env, **SMALL).learn(200)
    buffer = model.replay_buffer
    assert buffer.dones.sum() == 40 and buffer.timeouts.sum() == 40
    np.random.seed(0)
    assert model.replay_buffer.sample(200).dones.sum() == 0
    # The final step of each episode carries the baseline distribution at its terminal observation.
    final_steps = buffer.timeouts[:200, 0] == 1
    np.testing.assert_allclose(buffer.next_baseline_probs[:200, 0][final_steps], [[0.2, 0.3, 0.5]] * 40)


def test_per_episode_exploration_decay():
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), exploration_decay=0.9, exploration_final_eps=0.01, **SMALL)
    model.learn(100)
    episodes = model.n_finished_episodes
    assert episodes >= 40  # episodes last at most 2 steps
    assert model.exploration_rate == pytest.approx(max(0.01, 0.9**episodes))
    linear = AdherenceDQN("MlpPolicy", shortcut_env(0.5), exploration_fraction=0.5, **SMALL).learn(100)
    assert linear.exploration_rate == pytest.approx(0.05)


def test_tensorboard_run_name_and_adherence_scalars(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    AdherenceDQN("MlpPolicy", shortcut_env(0.5), tensorboard_log=str(tmp_path), **SMALL).learn(300, log_interval=10)
    runs = sorted(path.name for path in tmp_path.iterdir())
    assert runs == ["AdherenceDQN_1"]
    events = EventAccumulator(glob.glob(str(tmp_path / "AdherenceDQN_1" / "events.*"))[0])
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"adherence/theta_hat", "adherence/compliance_rate", "adherence/disagreement_rate"} <= tags
    theta_values = [event.value for event in events.Scalars("adherence/theta_hat")]
    assert all(0.0 <= value <= 1.0 for value in theta_values)


def test_gym_make_env_by_id_works():
    gym.register("ShortcutTest-v0", entry_point=lambda: shortcut_env(0.5))
    model = AdherenceDQN("MlpPolicy", "ShortcutTest-v0", **SMALL).learn(100)
    assert model.compliance_estimator.n_steps == 100


def test_oracle_theta_stays_fixed_while_the_estimate_is_still_monitored():
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.2), theta=0.7, **SMALL).learn(300)
    assert model.theta_hat == 0.7
    assert model.compliance_estimator.n_informative > 0


def test_wrapper_runs_repeat_exactly_with_a_seed():
    def trajectory(seed):
        env = shortcut_env(0.5)
        env.reset(seed=seed)
        infos = []
        for step in range(200):
            _, _, terminated, truncated, info = env.step(step % 3)
            infos.append((info["executed_action"], info["baseline_action"], info["next_baseline_action"]))
            if terminated or truncated:
                env.reset()
        return infos

    assert trajectory(7) == trajectory(7)
    assert trajectory(7) != trajectory(8)


def test_wrapper_compliance_rate_is_within_binomial_error():
    env = HumanComplianceWrapper(
        FiniteMDPEnv(np.full((1, 3, 1), 1.0), np.zeros((1, 3)), max_episode_steps=100),
        lambda observation: 0,
        theta=0.35,
    )
    env.reset(seed=0)
    followed = []
    for _ in range(5000):  # recommend 1 or 2 while the human's own choice is always 0
        _, _, _, truncated, info = env.step(1 + len(followed) % 2)
        followed.append(info["executed_action"] == info["recommended_action"])
        assert info["baseline_action"] == 0 and info["next_baseline_action"] == 0
        if truncated:
            env.reset()
    assert abs(np.mean(followed) - 0.35) < 4 * np.sqrt(0.35 * 0.65 / 5000)


def test_exact_solver_matches_hand_computation():
    from sb3_adherence.tabular import solve_adherence_q

    q = solve_adherence_q(SHORTCUT_TRANSITIONS, SHORTCUT_REWARDS, SHORTCUT_BASELINE, 0.5, 0.9)
    # V(shortcut) = 0.5 * 2 + 0.5 * (0.8 * -1 + 0.1 * 2 + 0.1 * -1) = 0.65; Q(start, shortcut) = 0.9 * 0.65
    assert q[0, 1] == pytest.approx(0.585)


def test_decay_counter_restarts_with_reset_num_timesteps_like_sb3_schedules():
    """Issue 10, item 8: SB3's schedules restart with learn(reset_num_timesteps=True); so does the decay."""
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), exploration_decay=0.9, exploration_final_eps=0.01, **SMALL)
    model.learn(100)
    first = model.n_finished_episodes
    model.learn(60, reset_num_timesteps=False)
    assert model.n_finished_episodes > first  # continued
    continued = model.n_finished_episodes
    model.learn(60)  # reset_num_timesteps=True: a new run, epsilon decays from exploration_initial_eps again
    assert 0 < model.n_finished_episodes < continued
    assert model.exploration_rate == pytest.approx(max(0.01, 0.9**model.n_finished_episodes))
    # The compliance estimate describes the human, not the run: it is kept.
    assert model.compliance_estimator.n_steps == 220


def test_reset_compliance_estimate_for_another_driver():
    """Issue 10, item 8: a model moved to another driver forgets the old driver's theta_hat."""
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.95), **SMALL).learn(400)
    assert model.theta_hat > 0.8
    model.reset_compliance_estimate()
    assert model.theta_hat == 0.5 and model.compliance_estimator.n_steps == 0
    model.reset_compliance_estimate(initial_theta=0.3)
    assert model.theta_hat == 0.3
    model.set_env(shortcut_env(0.05))
    model.get_env().seed(1)  # set_env does not seed the new env
    model.learn(400, reset_num_timesteps=False)
    assert model.theta_hat < 0.2  # the new driver's level alone, not a mix with the old one
    with pytest.raises(ValueError, match="initial_theta"):
        model.reset_compliance_estimate(initial_theta=1.5)


def test_a_saved_model_meets_a_new_driver_with_its_data_and_a_fresh_estimate(tmp_path):
    """Issue 11: the transfer recipe of the README (load on the new driver, keep the buffer, re-estimate theta)."""
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.95), **SMALL).learn(400)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    moved = AdherenceDQN.load(tmp_path / "model", env=shortcut_env(0.05))
    moved.load_replay_buffer(tmp_path / "buffer")
    assert moved.theta_hat == model.theta_hat and moved.replay_buffer.size() == model.replay_buffer.size()
    moved.reset_compliance_estimate(moved.compliance_estimator.initial_theta)
    moved.learn(400, reset_num_timesteps=False)
    assert moved.num_timesteps == 800 and moved.replay_buffer.size() == 800  # the old driver's data stay
    assert moved.theta_hat < 0.2  # from the prior, on the new driver's steps only


def test_warning_when_no_gradient_step_will_be_taken():
    model = AdherenceDQN("MlpPolicy", shortcut_env(0.5), **{**SMALL, "learning_starts": 100})
    with pytest.warns(UserWarning, match="ends at 100 steps.*no gradient step will be taken"):
        model.learn(100)
    assert model._n_updates == 0  # the warning told the truth
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.learn(60, reset_num_timesteps=False)  # continues to 160 > learning_starts: no warning
    assert model._n_updates > 0


def assert_same_samples(actual, expected):
    for name, value in expected._asdict().items():
        if isinstance(value, dict):
            for key in value:
                assert th.equal(actual._asdict()[name][key], value[key]), f"{name}.{key}"
        elif value is None:
            assert actual._asdict()[name] is None, name
        else:
            assert th.equal(actual._asdict()[name], value), name


@pytest.mark.parametrize("dict_observations", [False, True])
def test_sample_batches_are_the_minibatches_of_as_many_sample_calls(dict_observations):
    """The minibatches train() gathers at once: the same data, drawn by the same numpy draws in the same order."""
    from stable_baselines3.common.envs import SimpleMultiObsEnv

    if dict_observations:
        env = make_vec_env(lambda: HumanComplianceWrapper(SimpleMultiObsEnv(), lambda obs: [0.25] * 4, 0.5), 3)
        model = AdherenceDQN("MultiInputPolicy", env, **SMALL).learn(120)
    else:
        model = AdherenceDQN("MlpPolicy", make_vec_env(lambda: shortcut_env(0.5), n_envs=3, seed=0), **SMALL)
        model.learn(300)
    buffer = model.replay_buffer
    np.random.seed(4)
    one_by_one = [buffer.sample(16) for _ in range(5)]
    next_draw = np.random.randint(1 << 30)
    np.random.seed(4)
    gathered = buffer.sample_batches(5, 16)
    assert np.random.randint(1 << 30) == next_draw  # the same draws consumed
    assert len(gathered) == 5
    for actual, expected in zip(gathered, one_by_one, strict=True):
        assert_same_samples(actual, expected)


def test_train_computes_the_target_network_once_for_its_minibatches_with_the_same_targets():
    model = AdherenceDQN("MlpPolicy", make_vec_env(lambda: shortcut_env(0.5), n_envs=2, seed=0), **SMALL).learn(300)
    np.random.seed(5)
    batches = list(model._minibatches(4, 32))
    np.random.seed(5)
    plain = [model.replay_buffer.sample(32) for _ in range(4)]
    for batch, sample in zip(batches, plain, strict=True):
        assert batch.next_target_q_values is not None and sample.next_target_q_values is None
        assert th.equal(model.target_q_values(batch), model.target_q_values(sample))
