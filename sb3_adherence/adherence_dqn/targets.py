"""The double-Q target (van Hasselt, Guez, Silver, "Deep Reinforcement Learning with Double Q-learning", AAAI 2016).

DQN's target takes the value of the next state as ``max_a Q_target(x', a)``: the same noisy estimates pick the
action and value it, so the target is biased upwards. Double Q picks with the online network and values with the
target network::

    y = r + gamma * (1 - done) * Q_target(x', argmax_a Q(x', a))

:class:`DoubleDQN` is SB3's DQN with this target, the regular-DQN counterpart of ``AdherenceDQN(double_q=True)``,
so that the two can be compared with the same change to both.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3 import DQN
from torch.nn import functional as F


def greedy_next_q_values(
    model: DQN, next_observations: th.Tensor, next_q_values: th.Tensor, double_q: bool
) -> th.Tensor:
    """The value of acting greedily at the next state, shape (batch, 1).

    :param model: the DQN whose online network picks the action (``double_q``)
    :param next_observations: the minibatch's next observations
    :param next_q_values: ``Q_target(x', .)``, shape (batch, n_actions)
    :param double_q: ``Q_target(x', argmax_a Q(x', a))`` if True, else ``max_a Q_target(x', a)``
    """
    if not double_q:
        return next_q_values.max(dim=1, keepdim=True).values
    greedy_actions = model.q_net(next_observations).argmax(dim=1, keepdim=True)
    return th.gather(next_q_values, dim=1, index=greedy_actions)


def gradient_step(model: DQN, loss: th.Tensor) -> float:
    """One optimizer step of ``model``'s policy on ``loss``, with DQN's gradient clipping; returns the loss."""
    model.policy.optimizer.zero_grad()
    loss.backward()
    th.nn.utils.clip_grad_norm_(model.policy.parameters(), model.max_grad_norm)
    model.policy.optimizer.step()
    return loss.item()


class DoubleDQN(DQN):
    """SB3's DQN with the double-Q target; every parameter is DQN's, with the same meaning (see ``DQN``)."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """Do ``gradient_steps`` gradient steps on the double-Q target.

        :param gradient_steps: number of gradient steps
        :param batch_size: minibatch size
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        losses = []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            # gamma ** n with n-step replay (DQN's n_steps), gamma otherwise.
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            with th.no_grad():
                next_q_values = self.q_net_target(replay_data.next_observations)
                next_values = greedy_next_q_values(self, replay_data.next_observations, next_q_values, double_q=True)
                target_q_values = replay_data.rewards + (1 - replay_data.dones) * discounts * next_values
            q_values = th.gather(self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long())
            losses.append(gradient_step(self, F.smooth_l1_loss(q_values, target_q_values)))

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
