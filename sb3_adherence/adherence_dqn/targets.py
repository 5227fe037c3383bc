"""The adherence-aware TD target and the gradient step: the algorithm's math in one place.

The human executes the recommendation with probability theta, otherwise its own (baseline) choice b. Q is learnt
on the EXECUTED action, and the value of the next state mixes the two things the human may do there
(Faros et al. 2023; Sun, Bang, Malikopoulos 2025)::

    y = r + gamma * (1 - done) * [theta * Q_target(x', u') + (1 - theta) * B(x')]
    u' = argmax_u Q_select(x', u)              Q_select = Q_target (DQN); the online Q with double Q
    B(x') = Q_target(x', b')                   baseline_target="sampled": the human's recorded next choice b'
          = sum_b p_b(b | x') * Q_target(x', b) baseline_target="expected": its expectation, lower variance

With ``n_steps = n > 1`` (SB3's n-step returns), r is the discounted sum of the rewards of the next m <= n
executed steps (cut at an episode's end), x' the state after them and gamma becomes gamma ** m. Those steps are the
human's executed actions under the recommendations made when the data was collected, so theta enters only at
x' and the return is the uncorrected one of Rainbow (Hessel et al. 2018): biased towards the collecting policy,
in exchange for reward that reaches back m decisions in one update.

    loss = Huber(Q(x, executed), y) + alpha * mean(logsumexp_a Q(x, a) - Q(x, executed))   (alpha: CQL, offline)

With a contextual compliance theta_hat(x, u) and the human's own distribution p_hat(b | x) (learnt by
:class:`~.contextual.ContextualAdherenceDQN`), the value of recommending u is :func:`recommendation_values`::

    V(x, u) = theta_hat(x, u) * Q(x, u) + (1 - theta_hat(x, u)) * sum_b p_hat(b | x) * Q(x, b)
    y = r + gamma * (1 - done) * [theta_hat(x', u') * Q_target(x', u') + (1 - theta_hat(x', u')) * B(x')]
    u' = argmax_u V(x', u), V computed with Q_select

Acting greedily: with a constant theta the best recommendation is ``argmax_a Q(x, a)`` (recommending a is worth
``theta * Q(x, a) + (1 - theta) * B(x)``); with a contextual one it is ``argmax_u V(x, u)``.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch as th
from stable_baselines3 import DQN

from sb3_adherence.adherence_dqn.buffers import AdherenceReplayBufferSamples

#: How the human's own choice at the next state enters the target (``None``: expected where the env gives
#: probabilities, sampled where it does not).
BASELINE_TARGETS = ("sampled", "expected")

ArrayOrTensor = TypeVar("ArrayOrTensor", np.ndarray, th.Tensor)


def recommendation_values(
    q_values: ArrayOrTensor, theta: float | ArrayOrTensor, baseline_probs: ArrayOrTensor
) -> ArrayOrTensor:
    """The value of recommending each action: ``theta * Q + (1 - theta) * B``, numpy arrays or torch tensors.

    ``B = sum_b p_b(b) * Q(b)`` is the value of the human's own choice; whether the human complies is independent
    of what its own choice would have been.

    :param q_values: ``Q(x, a)``, the value of EXECUTING ``a``, shape (batch, n_actions)
    :param theta: probability of executing each recommendation: a number or shape (batch, n_actions)
    :param baseline_probs: the human's own action distribution, shape (batch, n_actions)
    :return: the values, shape (batch, n_actions); their argmax is the best recommendation
    """
    baseline_values = (baseline_probs * q_values).sum(1, keepdims=True)
    return theta * q_values + (1.0 - theta) * baseline_values


def baseline_next_q_values(
    next_q_values: th.Tensor, replay_data: AdherenceReplayBufferSamples, baseline_target: str | None
) -> th.Tensor:
    """B(x'), the value of the human's own choice at the next state, shape (batch, 1).

    :param next_q_values: ``Q_target(x', .)``, shape (batch, n_actions)
    :param replay_data: the minibatch
    :param baseline_target: ``"sampled"``, ``"expected"`` or ``None`` (see :data:`BASELINE_TARGETS`)
    """
    if baseline_target == "sampled":
        return th.gather(next_q_values, dim=1, index=replay_data.next_baseline_actions.long())
    # Rows without probabilities hold the one-hot of the sampled action, so this is the sampled value there.
    return (next_q_values * replay_data.next_baseline_probs).sum(dim=1, keepdim=True)


def td_targets(replay_data: AdherenceReplayBufferSamples, next_values: th.Tensor, gamma: float) -> th.Tensor:
    """``r + gamma * (1 - done) * next_values``, shape (batch, 1); with n-step returns, ``gamma ** m``."""
    discounts = gamma if replay_data.discounts is None else replay_data.discounts
    return replay_data.rewards + (1 - replay_data.dones) * discounts * next_values


def adherence_next_values(
    next_q_values: th.Tensor, selecting_q_values: th.Tensor, theta: float, baseline_values: th.Tensor
) -> th.Tensor:
    """``theta * Q_target(x', u') + (1 - theta) * B(x')`` with ``u' = argmax_u Q_select(x', u)``, shape (batch, 1).

    :param next_q_values: ``Q_target(x', .)``
    :param selecting_q_values: ``Q_select(x', .)``, which picks ``u'`` (``next_q_values`` itself for DQN's max)
    :param theta: the constant compliance level
    :param baseline_values: B(x'), from :func:`baseline_next_q_values`
    """
    if selecting_q_values is next_q_values:  # DQN's max: one op instead of argmax and gather, the same value
        greedy_values = next_q_values.max(dim=1, keepdim=True).values
    else:
        greedy_values = th.gather(next_q_values, dim=1, index=selecting_q_values.argmax(dim=1, keepdim=True))
    next_values = theta * greedy_values
    if theta < 1.0:
        next_values = next_values + (1.0 - theta) * baseline_values
    return next_values


def contextual_next_values(
    next_q_values: th.Tensor,
    selecting_q_values: th.Tensor,
    theta: th.Tensor,
    baseline_probs: th.Tensor,
    baseline_values: th.Tensor,
) -> th.Tensor:
    """``theta(x', u') Q_target(x', u') + (1 - theta(x', u')) B(x')``, ``u' = argmax_u V(x', u)``, shape (batch, 1).

    ``u'`` is the recommendation the model would make at x' (:func:`recommendation_values` of ``Q_select`` with
    theta_hat and p_hat); its value then takes B(x') from the data like the constant target. This is the module's
    ``max_u V`` when p_hat is exact, and stays unbiased with the sampled B(x') (maximizing over a sampled B would
    not).

    :param next_q_values: ``Q_target(x', .)``
    :param selecting_q_values: ``Q_select(x', .)``
    :param theta: ``theta_hat(x', .)``, shape (batch, n_actions)
    :param baseline_probs: ``p_hat(. | x')``, shape (batch, n_actions)
    :param baseline_values: B(x'), from :func:`baseline_next_q_values`
    """
    recommended = recommendation_values(selecting_q_values, theta, baseline_probs).argmax(dim=1, keepdim=True)
    theta = th.gather(theta, dim=1, index=recommended)
    return theta * th.gather(next_q_values, dim=1, index=recommended) + (1.0 - theta) * baseline_values


def conservative_penalty(q_values: th.Tensor, executed_actions: th.Tensor) -> th.Tensor:
    """The conservative (CQL) penalty of a minibatch: ``mean(logsumexp_a Q(x, a) - Q(x, executed_action))``.

    It lowers the values of actions the data does not show at a state, which are otherwise never trained
    (Kumar et al. 2020, "Conservative Q-Learning for Offline Reinforcement Learning", CQL(H)).

    :param q_values: ``Q(x, .)`` of the minibatch's observations, shape (batch, n_actions)
    :param executed_actions: the executed actions, shape (batch, 1)
    :return: the penalty, a scalar tensor
    """
    executed_q_values = th.gather(q_values, dim=1, index=executed_actions)
    return (th.logsumexp(q_values, dim=1, keepdim=True) - executed_q_values).mean()


def gradient_step(model: DQN, loss: th.Tensor) -> float:
    """One optimizer step of ``model``'s policy on ``loss``, with DQN's gradient clipping; returns the loss."""
    policy = model.policy
    # The policy's parameters listed once (a rebuilt policy lists its own): clip_grad_norm_ would otherwise walk
    # the module tree at every step. The same parameters in the same order: the same norm.
    parameters = policy.__dict__.get("clipped_parameters")
    if parameters is None:
        parameters = policy.clipped_parameters = list(policy.parameters())
    policy.optimizer.zero_grad()
    loss.backward()
    th.nn.utils.clip_grad_norm_(parameters, model.max_grad_norm)
    policy.optimizer.step()
    return loss.item()
