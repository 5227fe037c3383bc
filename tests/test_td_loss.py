"""The squared TD error of AdherenceDQNVariant (``td_loss="mse"``): a train() step is one step of the squared error
on the adherence-aware target, the default stays DQN's Huber loss, and a bad name is refused."""

import copy

import numpy as np
import pytest
import torch as th
from mdps import shortcut_env
from stable_baselines3 import DQN
from test_adherence_dqn import fill_buffers
from test_double_q_and_exploration import TRAIN, perturb_target
from torch.nn import functional as F

from benchmarks.variants import TD_LOSSES, AdherenceDQNVariant, algorithm_class
from sb3_adherence import AdherenceDQN

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def filled_model(td_loss: str) -> AdherenceDQNVariant:
    """A variant at theta 0.5 whose target network disagrees with its online one (TD errors well above 1)."""
    model = AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), theta=0.5, td_loss=td_loss, **TRAIN)
    perturb_target(model)
    fill_buffers(model, DQN("MlpPolicy", shortcut_env(0.5), **TRAIN).replay_buffer, 300, 0.5)
    return model


def step_by_hand(model: AdherenceDQN, loss_function) -> AdherenceDQN:
    """A copy of ``model`` after one step of ``loss_function`` on its target, on the batch train() samples first."""
    by_hand = copy.deepcopy(model)
    np.random.seed(4)
    batch = by_hand.replay_buffer.sample(32)
    target = by_hand.target_q_values(batch)
    current = by_hand.q_net(batch.observations).gather(1, batch.executed_actions)
    assert (target - current).abs().max() > 1  # where the two losses' gradients differ
    by_hand.policy.optimizer.zero_grad()
    loss_function(current, target).backward()
    th.nn.utils.clip_grad_norm_(by_hand.policy.parameters(), by_hand.max_grad_norm)
    by_hand.policy.optimizer.step()
    return by_hand


def trained(model: AdherenceDQN) -> AdherenceDQN:
    np.random.seed(4)
    model._setup_learn(total_timesteps=1)
    model.train(gradient_steps=1, batch_size=32)
    return model


def same_parameters(first: AdherenceDQN, second: AdherenceDQN) -> bool:
    return all(th.equal(a, b) for a, b in zip(first.policy.parameters(), second.policy.parameters(), strict=True))


@pytest.mark.parametrize("td_loss", sorted(TD_LOSSES))
def test_a_train_step_is_one_step_of_the_named_loss_on_the_adherence_target(td_loss):
    model = filled_model(td_loss)
    expected = step_by_hand(model, TD_LOSSES[td_loss])
    other = step_by_hand(model, next(loss for name, loss in TD_LOSSES.items() if name != td_loss))
    trained(model)
    assert same_parameters(model, expected)
    assert not same_parameters(model, other)


def test_the_default_is_dqns_huber_loss_as_adherence_dqn_has():
    variant = filled_model("huber")
    plain = AdherenceDQN("MlpPolicy", shortcut_env(0.5), theta=0.5, **TRAIN)
    plain.policy.load_state_dict(variant.policy.state_dict())
    plain.replay_buffer = copy.deepcopy(variant.replay_buffer)
    assert AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), **TRAIN).td_loss == "huber"
    assert TD_LOSSES["huber"] is F.smooth_l1_loss
    assert same_parameters(trained(variant), trained(plain))


def test_an_unknown_loss_is_refused_with_the_choices():
    with pytest.raises(ValueError, match=r"td_loss must be one of \['huber', 'mse'\], got 'l1'"):
        AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), td_loss="l1", **TRAIN)


def test_the_benchmark_override_names_the_variant_and_survives_save_and_load(tmp_path):
    kwargs = {"td_loss": "mse"}
    assert algorithm_class("adherence_dqn", kwargs) is AdherenceDQNVariant and kwargs == {"td_loss": "mse"}
    model = AdherenceDQNVariant("MlpPolicy", shortcut_env(0.5), td_loss="mse", **TRAIN)
    model.save(tmp_path / "model")
    assert AdherenceDQNVariant.load(tmp_path / "model").td_loss == "mse"
