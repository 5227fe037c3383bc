"""Recorded drives of the driver alone: the recorder, the dataset format and its checks, offline training.

Run as a script (``python tests/test_offline.py --seeds 10``) to print the extrapolation figures of the README:
the offline learner with and without the conservative penalty against the exact solution, over training seeds.
"""

import argparse
import glob

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.env_util import make_vec_env

from sb3_adherence import (
    AdherenceDQN,
    ContextualAdherenceDQN,
    HumanComplianceWrapper,
    OfflineDataset,
    OfflineDatasetError,
    learn_offline,
    record_driver_drives,
)
from sb3_adherence.adherence_dqn.targets import conservative_penalty
from sb3_adherence.tabular import FiniteMDPEnv, solve_adherence_q

# A shortcut that pays off only with a compliant driver, and actions the driver never takes in some states.
# State 0: action 0 takes the shortcut (state 1), action 1 the safe road (state 2), action 2 stays (costly); the
# driver never stays. State 1: action 1 pays, which the driver does only 20% of the time on its own, and it never
# takes action 2 (the worst). State 2: every action is taken. Each step continues with probability 0.9.
# Rewards are small so that TD errors stay below 1, where SB3's Huber loss is a squared loss and the learner
# estimates means (with errors above 1 it estimates something closer to medians, which the exact solution is not).
GAMMA = 0.9
CONTINUATION = 0.9
TRANSITIONS = np.zeros((3, 3, 3))
TRANSITIONS[0, 0, 1] = TRANSITIONS[0, 1, 2] = TRANSITIONS[0, 2, 0] = CONTINUATION
TRANSITIONS[1, :, 0] = TRANSITIONS[2, :, 0] = CONTINUATION
REWARDS = np.array([[0.0, 0.0, -0.3], [-0.4, 0.3, -0.5], [0.0, 0.1, 0.0]])
BASELINE = np.array([[0.5, 0.5, 0.0], [0.8, 0.2, 0.0], [0.4, 0.3, 0.3]])
SUPPORTED = BASELINE > 0
MAX_EPISODE_STEPS = 30
# The shortcut is the best recommendation at state 0 for theta > 0.59 only: 0.9 takes it, 0.3 does not.
THETAS = (0.3, 0.9)
CONSERVATIVE_WEIGHT = 0.01
GRADIENT_STEPS = 1500
# The exact Q-gaps between the best and the second-best supported action are >= 0.1 at both thetas.
REGRET_TOLERANCE = 0.01
# The learnt Q on supported actions against the exact one: the sampling error of the ~2,600 recorded transitions
# (0.03: the exact solution of their empirical MDP against the true one), the penalty's bias (alpha * (softmax /
# p_b - 1) per step, ~0.02 at the driver's rare action, compounded over the 0 -> 1 -> 0 cycle: ~0.07) and SGD
# noise. The worst of ten training seeds was 0.13 (README).
VALUE_TOLERANCE = 0.15


def mdp_env(theta: float) -> HumanComplianceWrapper:
    env = FiniteMDPEnv(TRANSITIONS, REWARDS, max_episode_steps=MAX_EPISODE_STEPS)
    return HumanComplianceWrapper(env, lambda observation: BASELINE[int(np.argmax(observation))], theta)


def exact_supported_solution(theta: float) -> tuple[np.ndarray, np.ndarray]:
    """The best the recorded drives allow: recommendations restricted to the actions the driver takes.

    Returns Q on the supported actions (the adherence-aware Bellman equation with unsupported recommendations
    removed: they get a reward so low that no max picks them, and the driver never takes them) and the true value
    of executing each action, supported or not, at that optimum.
    """
    q_supported = solve_adherence_q(TRANSITIONS, np.where(SUPPORTED, REWARDS, -1e3), BASELINE, theta, GAMMA)
    greedy = np.where(SUPPORTED, q_supported, -np.inf).max(axis=1)
    state_values = theta * greedy + (1 - theta) * (BASELINE * np.where(SUPPORTED, q_supported, 0.0)).sum(axis=1)
    return q_supported, REWARDS + GAMMA * TRANSITIONS @ state_values


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """The networks here are tiny: a second thread only contends for the cores (10x slower on a loaded machine)."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="module")
def drives() -> OfflineDataset:
    return record_driver_drives(mdp_env(theta=0.0), n_episodes=300, seed=0)


def offline_model(buffer_size: int, seed: int = 0, **kwargs) -> AdherenceDQN:
    """A model for the MDP (theta estimated online unless given); the env is only its spaces offline."""
    return AdherenceDQN(
        "MlpPolicy",
        mdp_env(0.5),
        gamma=GAMMA,
        learning_rate=1e-3,
        batch_size=64,
        target_update_interval=100,
        buffer_size=buffer_size,
        policy_kwargs={"net_arch": [32]},
        seed=seed,
        **kwargs,
    )


def q_table(model: AdherenceDQN) -> np.ndarray:
    with th.no_grad():
        return model.q_net(th.eye(3)).numpy()


def measure(drives: OfflineDataset, theta: float, seed: int, conservative_weight: float) -> dict[str, float]:
    """Train offline; return the worst regret of the greedy recommendations and the worst Q error on the data."""
    model = offline_model(len(drives), seed)
    learn_offline(model, drives, GRADIENT_STEPS, theta=theta, conservative_weight=conservative_weight)
    q_supported, q_true = exact_supported_solution(theta)
    q_learnt = q_table(model)
    recommended = q_learnt.argmax(axis=1)
    best = np.where(SUPPORTED, q_supported, -np.inf).max(axis=1)
    return {
        "regret": float(np.max(best - q_true[np.arange(3), recommended])),
        "unsupported_recommendations": int(np.sum(~SUPPORTED[np.arange(3), recommended])),
        "value_error": float(np.max(np.abs(q_learnt - q_supported)[SUPPORTED])),
        "start_recommendation": int(recommended[0]),
    }


# --- the recorder ---------------------------------------------------------------------------------------------


def test_recorder_stores_drives_of_the_driver_alone(drives):
    assert drives.n_episodes == 300 and len(drives) > 2000
    assert drives.observations.dtype == np.float32 and drives.observations.shape == (len(drives), 3)
    assert drives.rewards.dtype == np.float32 and drives.executed_actions.dtype == np.int64
    np.testing.assert_array_equal(drives.executed_actions, drives.baseline_actions)
    states = drives.observations.argmax(axis=1)
    next_states = drives.next_observations.argmax(axis=1)
    np.testing.assert_allclose(drives.rewards, REWARDS[states, drives.executed_actions], rtol=1e-6)
    np.testing.assert_allclose(drives.next_baseline_probs, BASELINE[next_states], rtol=1e-6)
    # The driver never takes an unsupported action, and takes every supported one.
    assert SUPPORTED[states, drives.executed_actions].all()
    counts = np.zeros((3, 3))
    np.add.at(counts, (states, drives.executed_actions), 1)
    assert (counts[SUPPORTED] >= 50).all()
    # Within an episode, a step's next baseline action is the next step's baseline action.
    same_episode = drives.episode_ids[1:] == drives.episode_ids[:-1]
    for field, next_field in (("baseline_actions", "next_baseline_actions"), ("observations", "next_observations")):
        following = getattr(drives, field)[1:][same_episode]
        np.testing.assert_array_equal(getattr(drives, next_field)[:-1][same_episode], following)
    # The wrapper gives no probabilities at reset: an episode's first row holds the one-hot of its action.
    first = np.flatnonzero(np.r_[True, ~same_episode])
    np.testing.assert_array_equal(drives.baseline_probs[first], np.eye(3)[drives.baseline_actions[first]])
    later = np.setdiff1d(np.arange(len(drives)), first)
    np.testing.assert_allclose(drives.baseline_probs[later], BASELINE[states[later]], rtol=1e-6)


def test_recorder_separates_terminal_states_from_time_limits(drives):
    last = np.flatnonzero(np.r_[drives.episode_ids[1:] != drives.episode_ids[:-1], True])
    ended = drives.terminated | drives.truncated
    np.testing.assert_array_equal(np.flatnonzero(ended), last)
    assert drives.terminated.sum() > 200 and drives.truncated.sum() > 0  # (0.9 ** 29 = 5% of drives reach 30 steps)
    lengths = np.diff(np.r_[-1, last])
    np.testing.assert_array_equal(lengths[drives.truncated[last]], MAX_EPISODE_STEPS)


def test_recorder_refuses_a_driver_who_follows_recommendations():
    with pytest.raises(ValueError, match="theta=0"):
        record_driver_drives(mdp_env(theta=1.0), n_episodes=5, seed=0)


def test_recorder_refuses_an_env_without_the_contract():
    with pytest.raises(ValueError, match="lacks"):
        record_driver_drives(FiniteMDPEnv(TRANSITIONS, REWARDS), n_episodes=1, seed=0)


def test_recorder_on_lane_change_keeps_the_initial_baseline_distribution():
    env = gym.make("LaneChange-v0", theta=0.0)
    drives = record_driver_drives(env, n_episodes=1, seed=3)
    _, reset_info = env.reset(seed=3)
    np.testing.assert_allclose(drives.baseline_probs[0], reset_info["baseline_probs"], rtol=1e-6)
    np.testing.assert_array_equal(drives.executed_actions, drives.baseline_actions)
    assert drives.terminated[-1] or drives.truncated[-1]
    assert drives.observations.shape[1:] == env.observation_space.shape


def test_recorder_is_reproducible():
    first = record_driver_drives(mdp_env(theta=0.0), n_episodes=20, seed=5)
    second = record_driver_drives(mdp_env(theta=0.0), n_episodes=20, seed=5)
    for name in OfflineDataset.field_names():
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))


# --- the format and its checks ---------------------------------------------------------------------------------


def test_save_and_load_round_trip(drives, tmp_path):
    drives.save(tmp_path / "drives.npz")
    loaded = OfflineDataset.load(tmp_path / "drives.npz")
    with np.load(tmp_path / "drives.npz") as arrays:
        assert sorted(arrays.files) == sorted(OfflineDataset.field_names())
    for name in OfflineDataset.field_names():
        original, copy = getattr(drives, name), getattr(loaded, name)
        assert copy.dtype == original.dtype, name
        np.testing.assert_array_equal(copy, original)


def test_loading_a_file_without_a_field_names_it(drives, tmp_path):
    arrays = {name: getattr(drives, name) for name in OfflineDataset.field_names() if name != "next_baseline_probs"}
    np.savez(tmp_path / "partial.npz", **arrays)
    with pytest.raises(OfflineDatasetError, match="next_baseline_probs"):
        OfflineDataset.load(tmp_path / "partial.npz")


def corrupted(drives: OfflineDataset, name: str, change) -> dict:
    values = {field: getattr(drives, field).copy() for field in OfflineDataset.field_names()}
    values[name] = change(values[name])
    return values


def set_row(row: int, value):
    def change(array):
        array[row] = value
        return array

    return change


def n_actions_everywhere(array):
    return np.full_like(array, 3)


@pytest.mark.parametrize(
    ("name", "change", "message"),
    [
        ("rewards", lambda a: a[:-1], "rewards has"),
        ("next_observations", lambda a: a[:-1], "next_observations has"),
        ("episode_ids", lambda a: a[:, None], "episode_ids must have shape"),
        ("executed_actions", set_row(7, 3), "executed_actions has actions outside"),
        ("next_baseline_actions", set_row(0, -1), "next_baseline_actions has actions outside"),
        ("executed_actions", lambda a: a.astype(np.float32), "executed_actions must hold integers"),
        ("baseline_probs", lambda a: a * 1.2, "baseline_probs has rows that are not probability distributions"),
        ("next_baseline_probs", set_row(4, [1.5, -0.5, 0.0]), "next_baseline_probs has rows that are not"),
        ("next_baseline_probs", lambda a: a[:, :2], "next_baseline_probs has shape"),
        ("observations", set_row(2, np.nan), "observations has non-finite values"),
        ("rewards", set_row(9, np.inf), "rewards has non-finite values"),
        ("next_baseline_probs", set_row(3, np.nan), "next_baseline_probs has non-finite"),
        ("terminated", lambda a: a.astype(np.int64), "terminated must be a bool array"),
        ("truncated", lambda a: a | np.r_[True, np.zeros(len(a) - 1, dtype=bool)], "truncated is true at rows"),
        ("episode_ids", set_row(1, 299), "episode_ids must number contiguous rows"),
    ],
)
def test_malformed_dataset_is_an_error_naming_the_field(drives, name, change, message):
    with pytest.raises(OfflineDatasetError, match=message):
        OfflineDataset(**corrupted(drives, name, change))


def test_dataset_of_a_driver_who_followed_recommendations_is_refused(drives):
    def follow(actions):
        actions[10] = (actions[10] + 1) % 3
        return actions

    with pytest.raises(OfflineDatasetError, match="executed_actions differs from baseline_actions"):
        OfflineDataset(**corrupted(drives, "executed_actions", follow))


def test_empty_dataset_is_refused(drives):
    empty = {name: getattr(drives, name)[:0] for name in OfflineDataset.field_names()}
    with pytest.raises(OfflineDatasetError, match="empty"):
        OfflineDataset(**empty)


# --- training offline ------------------------------------------------------------------------------------------


class CountingEnv(gym.Wrapper):
    """Counts resets and steps, to show offline training does not touch the env."""

    def __init__(self, env):
        super().__init__(env)
        self.calls = 0

    def reset(self, **kwargs):
        self.calls += 1
        return self.env.reset(**kwargs)

    def step(self, action):
        self.calls += 1
        return self.env.step(action)


def test_offline_training_fills_the_buffer_and_never_touches_the_env(drives):
    env = CountingEnv(mdp_env(0.5))
    model = AdherenceDQN("MlpPolicy", env, buffer_size=len(drives) + 100, policy_kwargs={"net_arch": [16]}, seed=0)
    before = [parameter.clone() for parameter in model.q_net.parameters()]
    learn_offline(model, drives, gradient_steps=20, theta=0.5)
    assert env.calls == 0 and model.num_timesteps == 0 and model._n_updates == 20
    assert any(not th.equal(b, a) for b, a in zip(before, model.q_net.parameters(), strict=True))
    buffer, n = model.replay_buffer, len(drives)
    assert buffer.size() == n and buffer.pos == n
    np.testing.assert_array_equal(buffer.observations[:n, 0], drives.observations)
    # No recommendation was made: the stored recommendation is the driver's own choice.
    np.testing.assert_array_equal(buffer.actions[:n, 0, 0], drives.baseline_actions)
    np.testing.assert_array_equal(buffer.executed_actions[:n, 0], drives.executed_actions)
    # Only true terminal states stop the bootstrap; a time-limit truncation does not.
    np.testing.assert_array_equal(buffer.dones[:n, 0], drives.terminated)
    # An episode's last step that is not terminal is a time limit (so an n-step return stops there too).
    episode_ends = np.append(np.diff(drives.episode_ids) != 0, True)
    np.testing.assert_array_equal(buffer.timeouts[:n, 0], episode_ends & ~drives.terminated)
    np.random.seed(0)
    batch = buffer._get_samples(np.flatnonzero(drives.truncated))
    assert not batch.dones.any()


def test_offline_training_can_go_on_without_storing_the_dataset_twice(drives):
    model = offline_model(buffer_size=3 * len(drives), theta=0.5)
    with pytest.raises(ValueError, match="empty"):
        learn_offline(model, drives, 5, add_dataset=False)
    learn_offline(model, drives, 5)
    learn_offline(model, drives, 5, add_dataset=False)  # e.g. after an evaluation in between
    assert model.replay_buffer.size() == len(drives) and model._n_updates == 10
    learn_offline(model, drives, 5)
    assert model.replay_buffer.size() == 2 * len(drives)


def test_offline_training_with_a_vectorized_model_lays_the_transitions_over_its_envs(drives):
    vec_env = make_vec_env(lambda: mdp_env(0.5), n_envs=2)
    model = AdherenceDQN("MlpPolicy", vec_env, buffer_size=len(drives), policy_kwargs={"net_arch": [16]}, seed=0)
    even = OfflineDataset(**{name: getattr(drives, name)[:1000] for name in OfflineDataset.field_names()})
    learn_offline(model, even, 5, theta=0.5)
    buffer = model.replay_buffer
    assert buffer.pos == buffer.size() == 500  # slots of n_envs transitions each
    np.testing.assert_array_equal(buffer.executed_actions[:500].reshape(-1), even.executed_actions)
    np.testing.assert_array_equal(buffer.next_observations[:500].reshape(1000, 3), even.next_observations)
    odd = OfflineDataset(**{name: getattr(drives, name)[:999] for name in OfflineDataset.field_names()})
    with pytest.raises(ValueError, match="not a multiple"):
        learn_offline(model, odd, 5, theta=0.5)


def test_offline_training_needs_the_compliance_level(drives):
    model = offline_model(buffer_size=len(drives))
    with pytest.raises(ValueError, match="pass theta="):
        learn_offline(model, drives, 10)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        learn_offline(model, drives, 10, theta=1.5)


def test_the_given_theta_and_penalty_are_passed_to_the_offline_steps_and_the_model_keeps_its_own(drives):
    model = offline_model(buffer_size=len(drives))
    used = []
    original = model.train

    def spy(gradient_steps, batch_size, theta=None, conservative_weight=0.0):
        used.append((gradient_steps, theta, conservative_weight, model.theta))
        return original(gradient_steps, batch_size, theta=theta, conservative_weight=conservative_weight)

    model.train = spy
    learn_offline(model, drives, 5, theta=0.8, conservative_weight=0.1)
    assert used == [(5, 0.8, 0.1, None)]
    assert model.theta is None and not hasattr(model, "conservative_weight")


def test_offline_training_refuses_a_dataset_of_another_env(drives):
    model = AdherenceDQN("MlpPolicy", HumanComplianceWrapper(gym.make("CartPole-v1"), lambda o: [0.5, 0.5]),
                         buffer_size=len(drives), seed=0)
    with pytest.raises(ValueError, match="observation"):
        learn_offline(model, drives, 1, theta=0.5)
    small = offline_model(buffer_size=100, theta=0.5)
    with pytest.raises(ValueError, match="buffer_size"):
        learn_offline(small, drives, 1)
    contextual = ContextualAdherenceDQN("MlpPolicy", mdp_env(0.5), buffer_size=len(drives), seed=0)
    with pytest.raises(ValueError, match="one constant theta"):
        learn_offline(contextual, drives, 1, theta=0.5)
    with pytest.raises(TypeError, match="AdherenceDQN"):
        learn_offline(DQN("MlpPolicy", mdp_env(0.5)), drives, 1, theta=0.5)


def test_offline_training_logs_to_tensorboard(drives, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = offline_model(buffer_size=len(drives), theta=0.5, tensorboard_log=str(tmp_path))
    learn_offline(model, drives, 60, log_interval=20, conservative_weight=0.01)
    (run,) = glob.glob(str(tmp_path / "AdherenceDQN_offline_1"))
    events = EventAccumulator(run)
    events.Reload()
    tags = events.Tags()["scalars"]
    for tag in ("train/loss", "train/conservative_penalty", "offline/gradient_steps", "offline/theta"):
        assert tag in tags, tags
    assert [event.step for event in events.Scalars("offline/gradient_steps")] == [20, 40, 60]


def test_save_load_and_online_fine_tuning_continue_from_the_offline_start(drives, tmp_path):
    model = offline_model(len(drives) + 1000, theta=0.5, learning_starts=0, exploration_initial_eps=0.1)
    learn_offline(model, drives, 200)
    offline_q = q_table(model)
    model.save(tmp_path / "offline")
    loaded = AdherenceDQN.load(tmp_path / "offline", env=mdp_env(0.5))
    np.testing.assert_array_equal(q_table(loaded), offline_q)
    assert loaded._n_updates == 200
    # Without gradient steps, learn() keeps the offline network: it starts from it, not from scratch.
    model.learning_starts = 10_000
    with pytest.warns(UserWarning, match="no gradient step"):
        model.learn(50)
    np.testing.assert_array_equal(q_table(model), offline_q)
    # Fine-tuning: the online steps join the recorded drives in the buffer and train from the offline start.
    model.learning_starts = 0
    model.learn(200, reset_num_timesteps=False)
    online_steps = model.num_timesteps
    assert online_steps >= 250 and model.replay_buffer.size() == len(drives) + online_steps
    assert model._n_updates > 200 and not np.array_equal(q_table(model), offline_q)
    # Online steps only: the recorded drives say nothing about compliance.
    assert model.compliance_estimator.n_steps == online_steps


# --- the extrapolation problem and the conservative penalty -------------------------------------------------------


def test_conservative_penalty_is_cqls_logsumexp_gap(drives):
    model = offline_model(buffer_size=len(drives), theta=0.5)
    learn_offline(model, drives, 1)
    np.random.seed(1)
    batch = model.replay_buffer.sample(64)
    with th.no_grad():
        q_values = model.q_net(batch.observations)
        penalty = conservative_penalty(q_values, batch.executed_actions)
    q = q_values.numpy().astype(np.float64)
    expected = np.log(np.exp(q).sum(axis=1)) - q[np.arange(64), batch.executed_actions.numpy()[:, 0]]
    np.testing.assert_allclose(penalty.item(), expected.mean(), rtol=1e-5)


@pytest.mark.parametrize("theta", THETAS)
def test_conservative_penalty_recommends_the_best_supported_action(drives, theta):
    # One training seed here; `python tests/test_offline.py --seeds 10` runs ten (README).
    result = measure(drives, theta, seed=0, conservative_weight=CONSERVATIVE_WEIGHT)
    assert result["unsupported_recommendations"] == 0, result
    assert result["regret"] <= REGRET_TOLERANCE, result
    assert result["value_error"] <= VALUE_TOLERANCE, result
    # The given compliance level decides: the shortcut with a compliant driver, the safe road without.
    assert result["start_recommendation"] == (0 if theta > 0.59 else 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--weights", default=f"0,{CONSERVATIVE_WEIGHT},0.1")
    args = parser.parse_args()
    th.set_num_threads(1)
    drives = record_driver_drives(mdp_env(theta=0.0), n_episodes=300, seed=0)
    print(f"{len(drives)} transitions, {drives.n_episodes} drives; {GRADIENT_STEPS} gradient steps; "
          f"training seeds 0..{args.seeds - 1}")
    print("| theta | conservative_weight | seeds recommending an unsupported action | seeds with regret > "
          f"{REGRET_TOLERANCE} | mean worst regret | mean (max) worst error of Q on supported actions |")
    print("|---|---|---|---|---|---|")
    for theta in THETAS:
        for weight in (float(w) for w in args.weights.split(",")):
            results = [measure(drives, theta, seed, weight) for seed in range(args.seeds)]
            columns = {key: np.array([r[key] for r in results]) for key in results[0]}
            print(f"| {theta} | {weight} | {np.sum(columns['unsupported_recommendations'] > 0)}/{args.seeds} | "
                  f"{np.sum(columns['regret'] > REGRET_TOLERANCE)}/{args.seeds} | {columns['regret'].mean():.3f} | "
                  f"{columns['value_error'].mean():.3f} ({columns['value_error'].max():.3f}) |", flush=True)


if __name__ == "__main__":
    main()
