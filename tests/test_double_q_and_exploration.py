"""The algorithm variants of benchmarks/variants.py: the double-Q target (AdherenceDQNVariant and DoubleDQN),
informative exploration, and the class each benchmark method's overrides name."""

import copy

import numpy as np
import pytest
import torch as th
from mdps import shortcut_env
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from test_adherence_dqn import SMALL, fill_buffers
from torch.nn import functional as F

from benchmarks.variants import AdherenceDQNVariant, DoubleDQN, algorithm_class
from sb3_adherence import AdherenceDQN, ContextualAdherenceDQN

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TRAIN = {**SMALL, "gamma": 0.9, "learning_rate": 1e-2}


def perturb_target(model) -> None:
    """Make the networks disagree, as between two target updates: the online one prefers action 0 everywhere,
    the target one action 2."""
    with th.no_grad():
        model.q_net.q_net[-1].bias.add_(th.tensor([10.0, 0.0, 0.0]))
        model.q_net_target.q_net[-1].bias.add_(th.tensor([0.0, 0.0, 10.0]))


def double_q_pair(theta_env: float):
    """AdherenceDQNVariant(theta=1, double_q) and DoubleDQN with the same weights, buffers holding executed actions."""
    model = AdherenceDQNVariant("MlpPolicy", shortcut_env(theta_env), theta=1.0, double_q=True, **TRAIN)
    double_dqn = DoubleDQN("MlpPolicy", shortcut_env(theta_env), **TRAIN)
    perturb_target(model)
    double_dqn.policy.load_state_dict(model.policy.state_dict())
    fill_buffers(model, double_dqn.replay_buffer, 300, theta_env)
    return model, double_dqn


def test_double_q_target_picks_with_the_online_network_and_values_with_the_target_network():
    model, _ = double_q_pair(theta_env=0.5)
    np.random.seed(3)
    batch = model.replay_buffer.sample(64)
    with th.no_grad():
        online_greedy = model.q_net(batch.next_observations).argmax(dim=1, keepdim=True)
        target_values = model.q_net_target(batch.next_observations)
    expected = batch.rewards + (1 - batch.dones) * model.gamma * target_values.gather(1, online_greedy)
    assert th.equal(model.target_q_values(batch), expected)
    model.double_q = False  # the target network's max picks action 2, not 0: the targets differ
    assert not th.equal(model.target_q_values(batch), expected)


def test_double_dqn_step_is_a_huber_step_on_the_double_q_target():
    _, double_dqn = double_q_pair(theta_env=0.5)
    by_hand = copy.deepcopy(double_dqn.policy)
    np.random.seed(4)
    double_dqn._setup_learn(total_timesteps=1)
    double_dqn.train(gradient_steps=1, batch_size=32)

    np.random.seed(4)
    batch = double_dqn.replay_buffer.sample(32)
    with th.no_grad():
        greedy = by_hand.q_net(batch.next_observations).argmax(dim=1, keepdim=True)
        next_values = by_hand.q_net_target(batch.next_observations).gather(1, greedy)
    target = batch.rewards + (1 - batch.dones) * double_dqn.gamma * next_values
    loss = F.smooth_l1_loss(by_hand.q_net(batch.observations).gather(1, batch.actions.long()), target)
    by_hand.optimizer.zero_grad()
    loss.backward()
    th.nn.utils.clip_grad_norm_(by_hand.parameters(), double_dqn.max_grad_norm)
    by_hand.optimizer.step()
    for trained, expected in zip(double_dqn.policy.parameters(), by_hand.parameters(), strict=True):
        assert th.equal(trained, expected)


def test_full_compliance_double_q_training_equals_double_dqn_training_exactly():
    """theta = 1 with double Q on executed actions is DoubleDQN on executed actions, as without double Q."""
    model, double_dqn = double_q_pair(theta_env=0.5)
    for algorithm in (model, double_dqn):
        np.random.seed(4)
        algorithm._setup_learn(total_timesteps=1)
        algorithm.train(gradient_steps=5, batch_size=32)
    for adherence_param, double_param in zip(model.policy.parameters(), double_dqn.policy.parameters(), strict=True):
        assert th.equal(adherence_param, double_param)


def test_double_dqn_learns_and_saves_like_dqn(tmp_path):
    model = DoubleDQN("MlpPolicy", shortcut_env(0.5), **TRAIN).learn(300)
    model.save(tmp_path / "double")
    loaded = DoubleDQN.load(tmp_path / "double")
    observations = np.eye(3, dtype=np.float32)
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0],
                                  model.predict(observations, deterministic=True)[0])  # fmt: skip
    assert isinstance(loaded, DQN) and loaded._n_updates == model._n_updates > 0


class RecordRecommendations(BaseCallback):
    """The recommended and the human's own action at every training step, and whether it began an episode."""

    def _on_training_start(self) -> None:
        self.steps: list[tuple[int, int, bool]] = []
        self.episode_start = True

    def _on_step(self) -> bool:
        info, done = self.locals["infos"][0], bool(self.locals["dones"][0])
        self.steps.append((info["recommended_action"], info["baseline_action"], self.episode_start))
        self.episode_start = done
        return True


def exploring_steps(exploration: str, n_steps: int = 600) -> np.ndarray:
    """(recommended, baseline, first step of its episode) of a training that always explores."""
    model = AdherenceDQNVariant(
        "MlpPolicy", shortcut_env(0.5), exploration=exploration, exploration_initial_eps=1.0,
        exploration_final_eps=1.0, **SMALL,
    )  # fmt: skip
    recorder = RecordRecommendations()
    model.learn(n_steps, callback=recorder)
    return np.array(recorder.steps)


def test_informative_exploration_never_recommends_the_humans_own_choice_once_it_is_known():
    steps = exploring_steps("informative")
    recommended, baseline, first = steps[:, 0], steps[:, 1], steps[:, 2].astype(bool)
    assert np.all(recommended[~first] != baseline[~first])
    # Both other actions are drawn (each with probability 1/2 on each of the ~500 non-first steps).
    for action in range(3):
        assert np.any((recommended[~first] == action) & (baseline[~first] != action))
    # DQN's uniform exploration recommends the human's own choice on about a third of the steps.
    uniform = exploring_steps("uniform")
    assert np.mean(uniform[:, 0] == uniform[:, 1]) > 0.2


def test_informative_exploration_is_greedy_when_it_does_not_explore():
    model = AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), exploration="informative", exploration_final_eps=0.0,
                         exploration_fraction=0.01, **SMALL).learn(300)  # fmt: skip
    model._next_baseline_actions = np.array([0])
    for observation in np.eye(3, dtype=np.float32):
        model._last_obs = observation[None]
        actions, buffer_actions = model._sample_action(learning_starts=0)
        greedy = model.predict(observation[None], deterministic=True)[0]
        np.testing.assert_array_equal(actions, greedy)
        np.testing.assert_array_equal(buffer_actions, greedy)


def test_variant_options_are_saved_and_checked(tmp_path):
    model = AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), double_q=True, exploration="informative", **SMALL)
    model.learn(100)
    model.save(tmp_path / "model")
    loaded = AdherenceDQNVariant.load(tmp_path / "model")
    assert loaded.double_q and loaded.exploration == "informative" and loaded._next_baseline_actions is None
    with pytest.raises(ValueError, match="exploration must be one of"):
        AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), exploration="greedy")


def test_the_core_class_has_neither_variant_option():
    for option in ({"double_q": True}, {"exploration": "informative"}):
        with pytest.raises(TypeError, match=next(iter(option))):
            AdherenceDQN("MlpPolicy", shortcut_env(0.5), **option)


@pytest.mark.parametrize(
    ("algo", "overrides", "expected", "kwargs_left"),
    [
        ("dqn", {}, DQN, {}),
        ("dqn", {"double_q": True}, DoubleDQN, {}),
        ("dqn", {"double_q": False}, DQN, {}),
        ("adherence_dqn", {}, AdherenceDQN, {}),
        ("adherence_dqn", {"double_q": True}, AdherenceDQNVariant, {"double_q": True}),
        ("adherence_dqn", {"exploration": "informative"}, AdherenceDQNVariant, {"exploration": "informative"}),
        ("adherence_dqn", {"compliance_model": "constant"}, AdherenceDQN, {}),
        ("adherence_dqn", {"compliance_model": "contextual"}, ContextualAdherenceDQN, {}),
        ("adherence_dqn", {"compliance_model": "contextual", "compliance_model_kwargs": {"net_arch": [8]}},
         ContextualAdherenceDQN, {"compliance_net_kwargs": {"net_arch": [8]}}),
    ],
)  # fmt: skip
def test_the_benchmarks_override_keys_name_the_class(algo, overrides, expected, kwargs_left):
    kwargs = {"learning_starts": 10, **overrides}
    assert algorithm_class(algo, kwargs) is expected
    assert kwargs == {"learning_starts": 10, **kwargs_left}
    expected("MlpPolicy", shortcut_env(0.5), **SMALL, **{k: v for k, v in kwargs.items() if k != "learning_starts"})


@pytest.mark.parametrize(
    ("algo", "overrides", "message"),
    [
        ("ppo", {}, "algo must be"),
        ("adherence_dqn", {"compliance_model": "learned"}, "compliance_model must be"),
        ("adherence_dqn", {"compliance_model": "contextual", "double_q": True}, "not of ContextualAdherenceDQN"),
        ("adherence_dqn", {"compliance_model_kwargs": {"net_arch": [8]}}, "compliance_model='contextual'"),
        ("dqn", {"double_q": "no"}, "double_q must be True or False"),
    ],
)
def test_override_keys_that_name_no_class_are_errors(algo, overrides, message):
    with pytest.raises((ValueError, TypeError), match=message):
        algorithm_class(algo, dict(overrides))
