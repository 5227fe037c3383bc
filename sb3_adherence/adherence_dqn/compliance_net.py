"""What ContextualAdherenceDQN learns about the human: theta_hat(x, u) and the human's own choice p_hat(b | x).

:class:`~sb3_adherence.adherence_dqn.contextual.ContextualAdherenceDQN` trains a :class:`ComplianceNet` on its
replay buffer:

- ``theta_hat(x, u)``, the probability that the human executes recommendation ``u`` in state ``x``, from the
  informative transitions (``recommended != baseline``), where ``executed == recommended`` exactly when the
  human complied (logistic loss);
- ``p_hat(b | x)``, the human's own action distribution, from the baseline distribution each transition
  carries for its next state (``next_baseline_probs``; the one-hot of ``next_baseline_action`` when the env gives
  no probabilities), so that the recommendation can be made from the observation alone.

Both feed :func:`~sb3_adherence.adherence_dqn.targets.recommendation_values`, the value of recommending ``u``::

    theta_hat(x, u) * Q(x, u) + (1 - theta_hat(x, u)) * B_hat(x),   B_hat(x) = sum_b p_hat(b | x) * Q(x, b)
"""

from __future__ import annotations

import math
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn
from torch.nn import functional as F

from sb3_adherence.adherence_dqn.buffers import AdherenceReplayBufferSamples
from sb3_adherence.adherence_dqn.checks import check_net_arch
from sb3_adherence.contract import check_discrete_action_space, check_theta

#: ``initial_theta`` is clipped to this distance from 0 and 1, where its logit would be infinite.
INITIAL_THETA_MARGIN = 1e-3


class ComplianceNet(BaseModel):
    """Two small heads on the observation: compliance logits (one per recommendation) and baseline logits.

    Like SB3's QNetwork it has one output per action, so ``theta_hat(x, u)`` is output ``u`` (the same as an
    input one-hot of ``u``, with fewer evaluations). Before any training ``theta_hat = initial_theta`` and the
    baseline is uniform everywhere.

    :param observation_space: the observation space
    :param action_space: the action space (Discrete)
    :param learning_rate: learning rate of its own optimizer (it is trained on its own loss, not the TD loss)
    :param net_arch: hidden layer sizes of each head
    :param activation_fn: activation function
    :param initial_theta: the compliance estimate before training
    :param features_extractor_class: features extractor (ContextualAdherenceDQN passes its policy's)
    :param features_extractor_kwargs: keyword arguments of the features extractor
    :param normalize_images: whether to divide image observations by 255
    :param optimizer_class: optimizer class
    :param optimizer_kwargs: optimizer keyword arguments, excluding the learning rate
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        learning_rate: float = 1e-3,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        initial_theta: float = 0.5,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )
        n_actions = check_discrete_action_space(action_space)
        net_arch = [64, 64] if net_arch is None else check_net_arch(net_arch, "net_arch")
        theta = min(max(check_theta(initial_theta, "initial_theta"), INITIAL_THETA_MARGIN), 1 - INITIAL_THETA_MARGIN)
        self.features_extractor = self.make_features_extractor()
        features_dim = self.features_extractor.features_dim
        self.compliance_head = nn.Sequential(*create_mlp(features_dim, n_actions, net_arch, activation_fn))
        self.baseline_head = nn.Sequential(*create_mlp(features_dim, n_actions, net_arch, activation_fn))
        for head, bias in ((self.compliance_head, math.log(theta / (1 - theta))), (self.baseline_head, 0.0)):
            nn.init.zeros_(head[-1].weight)
            nn.init.constant_(head[-1].bias, bias)
        self.optimizer = self.optimizer_class(self.parameters(), lr=learning_rate, **self.optimizer_kwargs)

    def forward(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """Compliance logits and baseline logits, each of shape (batch, n_actions).

        :param obs: a batch of observations (tensors)
        """
        features = self.extract_features(obs, self.features_extractor)
        return self.compliance_head(features), self.baseline_head(features)

    def probabilities(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """``theta_hat(x, u)`` and ``p_hat(b | x)``, each of shape (batch, n_actions).

        :param obs: a batch of observations (tensors)
        """
        compliance_logits, baseline_logits = self(obs)
        return th.sigmoid(compliance_logits), F.softmax(baseline_logits, dim=1)

    def train_step(self, replay_data: AdherenceReplayBufferSamples) -> dict[str, float]:
        """One gradient step on a minibatch; returns its calibration before the step.

        :param replay_data: a minibatch of the adherence replay buffer
        :return: ``baseline_log_loss`` (cross-entropy of p_hat against the next-state baseline distribution),
            and, when the batch has informative transitions, ``compliance_log_loss`` and ``compliance_brier``
            (log-loss and Brier score of theta_hat there) and ``informative_fraction``
        """
        recommended = replay_data.actions.long()
        if isinstance(replay_data.observations, th.Tensor):  # one pass over both halves
            compliance_logits, baseline_logits = self(th.cat([replay_data.observations, replay_data.next_observations]))
            compliance_logits, next_baseline_logits = (
                compliance_logits[: len(recommended)],
                baseline_logits[len(recommended) :],
            )
        else:
            compliance_logits, _ = self(replay_data.observations)
            _, next_baseline_logits = self(replay_data.next_observations)
        baseline_loss = -(replay_data.next_baseline_probs * F.log_softmax(next_baseline_logits, dim=1)).sum(1).mean()
        metrics = {"baseline_log_loss": baseline_loss.item()}
        loss = baseline_loss
        # Only where the recommendation differs from the human's own choice does executing it mean complying.
        informative = (recommended != replay_data.baseline_actions).reshape(-1)
        if informative.any():
            logits = th.gather(compliance_logits, dim=1, index=recommended).reshape(-1)[informative]
            complied = (replay_data.executed_actions == recommended).reshape(-1)[informative].float()
            compliance_loss = F.binary_cross_entropy_with_logits(logits, complied)
            loss = loss + compliance_loss
            metrics["compliance_log_loss"] = compliance_loss.item()
            metrics["compliance_brier"] = ((th.sigmoid(logits) - complied) ** 2).mean().item()
            metrics["informative_fraction"] = informative.float().mean().item()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return metrics
