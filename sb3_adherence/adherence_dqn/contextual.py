"""AdherenceDQN with a contextual compliance: theta_hat(x, u), learnt online with the human's own p_hat(b | x).

The learner's hypothesis is that the probability of following a recommendation depends on the state and on the
recommendation. :class:`ContextualAdherenceDQN` learns it with a
:class:`~sb3_adherence.adherence_dqn.compliance_net.ComplianceNet` from its replay buffer, uses it in the target
(:func:`~sb3_adherence.adherence_dqn.targets.contextual_next_values`) and recommends
``argmax_u theta_hat(x, u) Q(x, u) + (1 - theta_hat(x, u)) B_hat(x)``, which is no longer ``argmax_a Q(x, a)``:
a slightly worse action that the human follows can be the better recommendation.
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.dqn.policies import DQNPolicy

from sb3_adherence.adherence_dqn.adherence_dqn import AdherenceDQN
from sb3_adherence.adherence_dqn.buffers import AdherenceReplayBufferSamples
from sb3_adherence.adherence_dqn.compliance_net import ComplianceNet
from sb3_adherence.adherence_dqn.targets import (
    baseline_next_q_values,
    contextual_next_values,
    recommendation_values,
    td_targets,
)

#: The ComplianceNet arguments a user may set (the spaces come from the model).
COMPLIANCE_NET_KWARGS = tuple(inspect.signature(ComplianceNet).parameters)[2:]


class ContextualAdherenceDQN(AdherenceDQN):
    """Adherence-aware DQN whose compliance level depends on the state and the recommendation, theta_hat(x, u).

    Every parameter of :class:`~sb3_adherence.AdherenceDQN` is accepted with the same meaning (by keyword), except
    ``theta``, which would fix one level for every state. The compliance net is saved with the model; its
    calibration is logged as ``train/compliance_log_loss``, ``train/compliance_brier`` and
    ``train/baseline_log_loss``. ``theta_hat`` (and ``initial_theta``, the net's start) stay the constant estimate.

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, ...)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param compliance_net_kwargs: keyword arguments of the :class:`ComplianceNet` (``learning_rate``,
        ``net_arch``, ...); the features extractor defaults to the policy's
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    :param kwargs: the keyword arguments of :class:`~sb3_adherence.AdherenceDQN`
    """

    compliance_net: ComplianceNet

    def __init__(
        self,
        policy: str | type[DQNPolicy],
        env: GymEnv | str,
        *,
        compliance_net_kwargs: dict[str, Any] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if kwargs.get("theta") is not None:
            raise ValueError(
                "theta fixes one compliance level for every state, ContextualAdherenceDQN learns theta(x, u): "
                "pass theta=None, or use AdherenceDQN."
            )
        compliance_net_kwargs = {} if compliance_net_kwargs is None else dict(compliance_net_kwargs)
        unknown = sorted(set(compliance_net_kwargs) - set(COMPLIANCE_NET_KWARGS))
        if unknown:
            raise ValueError(
                f"compliance_net_kwargs has unknown key(s) {unknown}: the ComplianceNet takes "
                f"{list(COMPLIANCE_NET_KWARGS)}."
            )
        super().__init__(policy, env, _init_setup_model=False, **kwargs)
        self.compliance_net_kwargs = compliance_net_kwargs
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        kwargs = {
            "initial_theta": self.compliance_estimator.initial_theta,
            "features_extractor_class": self.policy.features_extractor_class,
            "features_extractor_kwargs": self.policy.features_extractor_kwargs,
            "normalize_images": self.policy.normalize_images,
            **self.compliance_net_kwargs,
        }
        self.compliance_net = ComplianceNet(self.observation_space, self.action_space, **kwargs).to(self.device)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        return [*state_dicts, "compliance_net", "compliance_net.optimizer"], tensors

    def _check_parameters(self, names: set[str], exact_match: bool) -> None:
        if exact_match and "compliance_net" not in names:
            raise ValueError(
                "The parameters hold no compliance_net: they were saved by an AdherenceDQN (one constant compliance "
                "level). Load the file with AdherenceDQN.load, or pass exact_match=False to set_parameters to start "
                "this model from its Q-network."
            )
        super()._check_parameters(names, exact_match)

    def _probabilities(self, observations: np.ndarray | dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        obs_tensor = self._observation_tensor(observations)[0]
        with th.no_grad():
            theta, baseline_probs = self.compliance_net.probabilities(obs_tensor)
        return theta.cpu().numpy(), baseline_probs.cpu().numpy()

    def predict_compliance(self, observations: np.ndarray | dict[str, np.ndarray]) -> np.ndarray:
        """``theta_hat(x, u)``: the estimated probability that the human executes each recommendation.

        :param observations: a batch of observations
        :return: shape (n, n_actions)
        """
        return self._probabilities(observations)[0]

    def predict_baseline(self, observations: np.ndarray | dict[str, np.ndarray]) -> np.ndarray:
        """``p_hat(b | x)``: the estimated distribution of the human's own choice.

        :param observations: a batch of observations
        :return: probabilities of shape (n, n_actions)
        """
        return self._probabilities(observations)[1]

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The recommendation, epsilon-greedy like DQN's (see ``DQN.predict``).

        The greedy recommendation is ``argmax_u theta_hat(x, u) Q(x, u) + (1 - theta_hat(x, u)) B_hat(x)``, not
        ``argmax_a Q(x, a)`` (``model.policy.predict`` still gives the latter: the best action to EXECUTE).
        """
        obs_tensor, vectorized, n_observations = self._observation_tensor(observation)
        if not deterministic and np.random.rand() < self.exploration_rate:
            actions = np.array([self.action_space.sample() for _ in range(n_observations)])
        else:
            self.policy.set_training_mode(False)
            with th.no_grad():
                theta, baseline_probs = self.compliance_net.probabilities(obs_tensor)
                actions = recommendation_values(self.q_net(obs_tensor), theta, baseline_probs).argmax(dim=1)
            actions = actions.cpu().numpy()
        actions = actions.reshape((-1, *self.action_space.shape))
        return (actions if vectorized else actions.squeeze(axis=0)), state

    def target_q_values(self, replay_data: AdherenceReplayBufferSamples, theta: float | None = None) -> th.Tensor:
        """The contextual TD target of a minibatch, shape (batch, 1) (see :mod:`~sb3_adherence.adherence_dqn.targets`).

        :param replay_data: a minibatch from the adherence replay buffer
        :param theta: must be None: the compliance is theta_hat(x', u') of the compliance net
        :return: ``r + gamma * (1 - done) * [theta_hat(x', u') Q_target(x', u') + (1 - theta_hat(x', u')) B(x')]``
        """
        if theta is not None:
            raise ValueError("ContextualAdherenceDQN's target uses its learnt theta_hat(x, u): pass theta=None.")
        with th.no_grad():
            next_q_values = self.next_target_q_values(replay_data)
            theta_table, baseline_probs = self.compliance_net.probabilities(replay_data.next_observations)
            selecting_q_values = self._selecting_q_values(replay_data, next_q_values)
            baseline_values = baseline_next_q_values(next_q_values, replay_data, self.baseline_target)
            next_values = contextual_next_values(
                next_q_values, selecting_q_values, theta_table, baseline_probs, baseline_values
            )
            return td_targets(replay_data, next_values, self.gamma)

    def _train_compliance(self, replay_data: AdherenceReplayBufferSamples) -> dict[str, float]:
        """One step of the compliance net on the minibatch; returns its calibration before the step."""
        return self.compliance_net.train_step(replay_data)
