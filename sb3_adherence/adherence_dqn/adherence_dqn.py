"""Adherence-aware DQN: learn what to recommend to a human who follows a recommendation only part of the time.

The human executes the recommendation with probability theta, otherwise its own (baseline) choice.
Q is learnt on the EXECUTED action, and the value of the next state mixes the two things the human may do there
(Faros et al. 2023; Sun, Bang, Malikopoulos 2025)::

    y = r + gamma * (1 - done) * [theta_hat * max_a Q_target(x', a) + (1 - theta_hat) * B(x')]
    B(x') = Q_target(x', next_baseline_action)                 (baseline_target="sampled", the paper's form)
          = sum_a p_b(a | x') * Q_target(x', a)                (baseline_target="expected", lower variance)

With ``double_q=True`` the greedy term is ``Q_target(x', argmax_a Q(x', a))`` (double Q, see
:mod:`sb3_adherence.adherence_dqn.targets`).

Acting greedily on this Q gives the best recommendation: recommending a gives theta * Q(x, a) + (1 - theta) * B(x),
which is maximal at argmax_a Q(x, a).

With ``compliance_model="contextual"`` theta depends on the state and the recommendation, theta(x, u), learnt
online with the human's own distribution p_hat(b | x) (see :mod:`sb3_adherence.adherence_dqn.compliance_net`)::

    y = r + gamma * (1 - done) * max_u' [theta_hat(x', u') * Q_target(x', u') + (1 - theta_hat(x', u')) * B(x')]

and the recommendation is argmax_u theta_hat(x, u) * Q(x, u) + (1 - theta_hat(x, u)) * B_hat(x), which is no longer
argmax_a Q(x, a): a slightly worse action that the human follows can be the better recommendation.
"""

from __future__ import annotations

import io
import pathlib
import warnings
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.dqn.policies import CnnPolicy, DQNPolicy, MlpPolicy, MultiInputPolicy
from torch.nn import functional as F

from sb3_adherence.adherence_dqn.buffers import (
    AdherenceDictReplayBuffer,
    AdherenceReplayBuffer,
    AdherenceReplayBufferSamples,
    check_replay_buffer_class,
)
from sb3_adherence.adherence_dqn.compliance_net import COMPLIANCE_MODELS, ComplianceNet, recommendation_values
from sb3_adherence.adherence_dqn.estimator import ComplianceEstimator
from sb3_adherence.adherence_dqn.targets import gradient_step, greedy_next_q_values
from sb3_adherence.contract import check_discrete_action_space, check_theta

if TYPE_CHECKING:
    from sb3_adherence.adherence_dqn.offline import OfflineDataset

SelfAdherenceDQN = TypeVar("SelfAdherenceDQN", bound="AdherenceDQN")

BASELINE_TARGETS = ("sampled", "expected")
EXPLORATIONS = ("uniform", "informative")


def _batch_size(obs_tensor: th.Tensor | dict[str, th.Tensor]) -> int:
    return len(next(iter(obs_tensor.values())) if isinstance(obs_tensor, dict) else obs_tensor)


class AdherenceDQN(DQN):
    """Adherence-aware Deep Q-Network.

    A drop-in DQN for environments with a partially compliant human in the loop: the agent's action is a
    recommendation, and each step's info tells what the human would have done and what was executed
    (see :mod:`sb3_adherence.contract`; :class:`sb3_adherence.HumanComplianceWrapper` adds this to any env).

    Paper: Sun, Bang, Malikopoulos, "AI Recommendation Systems for Lane-Changing Using Adherence-Aware
    Reinforcement Learning" (2025); Faros et al., "Adherence-aware Q-learning", IEEE L-CSS 2023.

    All of DQN's parameters are accepted with the same meaning; the adherence-specific ones are last.

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, ...)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: The learning rate, it can be a function of the current progress remaining (from 1 to 0)
    :param buffer_size: size of the replay buffer
    :param learning_starts: how many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size for each gradient update
    :param tau: the soft update coefficient ("Polyak update", between 0 and 1) default 1 for hard update
    :param gamma: the discount factor
    :param train_freq: Update the model every ``train_freq`` steps. Alternatively pass a tuple of frequency and unit
        like ``(5, "step")`` or ``(2, "episode")``.
    :param gradient_steps: How many gradient steps to do after each rollout (see ``train_freq``);
        ``-1`` does as many gradient steps as steps done in the environment during the rollout.
    :param replay_buffer_class: Replay buffer class; ``None`` (default) uses :class:`AdherenceReplayBuffer`
        (:class:`AdherenceDictReplayBuffer` for a Dict observation space), and any other class must subclass it.
        ``HerReplayBuffer`` is not supported.
    :param replay_buffer_kwargs: Keyword arguments to pass to the replay buffer on creation.
    :param optimize_memory_usage: Not supported by the adherence buffer; must be False.
    :param n_steps: Must be 1: the adherence-aware target is a one-step target.
    :param target_update_interval: update the target network every ``target_update_interval`` environment steps.
    :param exploration_fraction: fraction of entire training period over which the exploration rate is reduced
        (linear schedule, used when ``exploration_decay`` is None)
    :param exploration_initial_eps: initial value of random action probability
    :param exploration_final_eps: final value of random action probability
    :param max_grad_norm: The maximum value for the gradient clipping
    :param stats_window_size: Window size for the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run.
    :param theta: The compliance level used in the target. ``None`` (default) estimates it online;
        a float in [0, 1] fixes it (an oracle; 1 gives a DQN that assumes full compliance).
    :param theta_estimator: ``"informative"`` (default, unbiased: counts only steps where the recommendation
        differs from the human's own choice) or ``"paper"`` (every step counts, ``executed == recommended``).
        See :class:`sb3_adherence.ComplianceEstimator`.
    :param theta_forgetting: forgetting factor of the estimator in (0, 1]; below 1 tracks a drifting
        compliance level over about ``1 / (1 - theta_forgetting)`` counted steps.
    :param initial_theta: the estimate used before any informative step was seen.
    :param baseline_target: how the human's own choice at the next state enters the target:
        ``"sampled"`` (the paper's ``Q(x', next_baseline_action)``), ``"expected"`` (the expectation under
        ``next_baseline_probs``, which every step must then carry), or ``None`` (default): the expectation
        where the env gives probabilities, the sampled action where it does not.
    :param exploration_decay: if given, epsilon is multiplied by this factor at the end of every episode
        (the paper: 0.995), from ``exploration_initial_eps`` down to ``exploration_final_eps``, instead of
        SB3's linear schedule.
    :param compliance_model: ``"constant"`` (default): one theta for every state and recommendation (the paper);
        ``"contextual"``: learn theta_hat(x, u) and the human's own distribution p_hat(b | x) online from the replay
        buffer (a :class:`~.compliance_net.ComplianceNet`, saved with the model), use them in the
        target and recommend ``argmax_u theta_hat(x, u) Q(x, u) + (1 - theta_hat(x, u)) B_hat(x)``.
        Its calibration is logged as ``train/compliance_log_loss`` and ``train/compliance_brier``.
    :param compliance_model_kwargs: keyword arguments of the ComplianceNet (``learning_rate``, ``net_arch``, ...);
        the features extractor defaults to the policy's
    :param double_q: pick the next state's greedy action with the online network and value it with the target
        network (double Q, van Hasselt et al. 2016) instead of ``max_a Q_target(x', a)``;
        :class:`sb3_adherence.DoubleDQN` is the same change to SB3's DQN
    :param exploration: how an exploratory recommendation is drawn while collecting experience:
        ``"uniform"`` (default, DQN's epsilon-greedy) or ``"informative"``: uniformly among the actions other than
        the human's own choice at that step (the last step's ``next_baseline_action``; uniform at an episode's
        first step, where it is not known yet). Recommending the human's own choice teaches nothing about the
        compliance level, and the human executes it anyway.
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    replay_buffer: AdherenceReplayBuffer
    compliance_estimator: ComplianceEstimator
    #: Weight of :meth:`conservative_penalty` in the loss; set by :func:`sb3_adherence.learn_offline` for its
    #: gradient steps only (a class default, so models saved before it existed load unchanged).
    conservative_weight: float = 0.0
    # Class defaults too, so that models saved before these options existed load with their behaviour.
    double_q: bool = False
    exploration: str = "uniform"

    def __init__(
        self,
        policy: str | type[DQNPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 32,
        tau: float = 1.0,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 4,
        gradient_steps: int = 1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_update_interval: int = 10000,
        exploration_fraction: float = 0.1,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        max_grad_norm: float = 10,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        theta: float | None = None,
        theta_estimator: str = "informative",
        theta_forgetting: float = 1.0,
        initial_theta: float = 0.5,
        baseline_target: str | None = None,
        exploration_decay: float | None = None,
        compliance_model: str = "constant",
        compliance_model_kwargs: dict[str, Any] | None = None,
        double_q: bool = False,
        exploration: str = "uniform",
        _init_setup_model: bool = True,
    ) -> None:
        if isinstance(env, str):
            # Made here (as SB3 would) so that an env id gets the same error as an env for its action space.
            env = maybe_make_env(env, verbose)
        if env is not None:
            check_discrete_action_space(env.action_space)
        if replay_buffer_class is not None:
            check_replay_buffer_class(replay_buffer_class)
        if n_steps != 1:
            raise ValueError(f"AdherenceDQN uses a one-step target: n_steps must be 1, got {n_steps}.")
        if optimize_memory_usage:
            raise ValueError("AdherenceDQN does not support optimize_memory_usage=True: set it to False.")
        if baseline_target is not None and baseline_target not in BASELINE_TARGETS:
            raise ValueError(f"baseline_target must be one of {BASELINE_TARGETS} or None, got {baseline_target!r}.")
        if exploration_decay is not None and not 0.0 < exploration_decay <= 1.0:
            raise ValueError(f"exploration_decay must be in (0, 1] (per-episode factor), got {exploration_decay!r}.")
        if exploration not in EXPLORATIONS:
            raise ValueError(f"exploration must be one of {EXPLORATIONS}, got {exploration!r}.")
        if compliance_model not in COMPLIANCE_MODELS:
            raise ValueError(f"compliance_model must be one of {COMPLIANCE_MODELS}, got {compliance_model!r}.")
        if compliance_model == "contextual" and theta is not None:
            raise ValueError(
                "theta fixes one compliance level for every state, compliance_model='contextual' learns theta(x, u): "
                "pass theta=None, or use compliance_model='constant'."
            )

        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            target_update_interval=target_update_interval,
            exploration_fraction=exploration_fraction,
            exploration_initial_eps=exploration_initial_eps,
            exploration_final_eps=exploration_final_eps,
            max_grad_norm=max_grad_norm,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.theta = None if theta is None else check_theta(theta)
        self.baseline_target = baseline_target
        self.exploration_decay = exploration_decay
        self.compliance_estimator = ComplianceEstimator(theta_estimator, theta_forgetting, initial_theta)
        # Episodes ended since learn(reset_num_timesteps=True), for the per-episode epsilon decay (SB3's own
        # _episode_num is counted one step late, after _on_step).
        self.n_finished_episodes = 0
        if baseline_target == "expected":
            # A new dict: SB3 keeps the caller's, which may be reused for another model.
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "require_baseline_probs": True}
        self.compliance_model = compliance_model
        self.compliance_model_kwargs = {} if compliance_model_kwargs is None else dict(compliance_model_kwargs)
        self.compliance_net: ComplianceNet | None = None
        self.double_q = bool(double_q)
        self.exploration = exploration
        # The human's own choice at each env's current observation, -1 where unknown (informative exploration).
        self._next_baseline_actions: np.ndarray | None = None

        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.replay_buffer_class is None:
            dict_observations = isinstance(self.observation_space, spaces.Dict)
            self.replay_buffer_class = AdherenceDictReplayBuffer if dict_observations else AdherenceReplayBuffer
        # Also reached by load(), with the buffer class stored in the file.
        check_replay_buffer_class(self.replay_buffer_class, self.observation_space)
        super()._setup_model()
        if self.compliance_model == "contextual":
            kwargs = {
                "initial_theta": self.compliance_estimator.initial_theta,
                "features_extractor_class": self.policy.features_extractor_class,
                "features_extractor_kwargs": self.policy.features_extractor_kwargs,
                "normalize_images": self.policy.normalize_images,
                **self.compliance_model_kwargs,
            }
            self.compliance_net = ComplianceNet(self.observation_space, self.action_space, **kwargs).to(self.device)

    def _excluded_save_params(self) -> list[str]:
        # Belongs to the env's current step, not to the model.
        return [*super()._excluded_save_params(), "_next_baseline_actions"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        if self.compliance_net is not None:
            state_dicts = [*state_dicts, "compliance_net", "compliance_net.optimizer"]
        return state_dicts, tensors

    def _contextual_net(self) -> ComplianceNet:
        if self.compliance_net is None:
            raise ValueError(
                "This model has one constant compliance level (compliance_model='constant'): it learns neither "
                "theta(x, u) nor the human's own distribution. Train with compliance_model='contextual'."
            )
        return self.compliance_net

    def _probabilities(self, observations: np.ndarray | dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        net = self._contextual_net()
        obs_tensor, _ = self.policy.obs_to_tensor(observations)
        with th.no_grad():
            theta, baseline_probs = net.probabilities(obs_tensor)
        return theta.cpu().numpy(), baseline_probs.cpu().numpy()

    def predict_compliance(self, observations: np.ndarray | dict[str, np.ndarray]) -> np.ndarray:
        """``theta_hat(x, u)``: the estimated probability that the human executes each recommendation.

        :param observations: a batch of observations
        :return: shape (n, n_actions); with ``compliance_model="constant"`` the one ``theta_hat`` everywhere
        """
        if self.compliance_net is None:
            n_observations = _batch_size(self.policy.obs_to_tensor(observations)[0])
            return np.full((n_observations, self.action_space.n), self.theta_hat)
        return self._probabilities(observations)[0]

    def predict_baseline(self, observations: np.ndarray | dict[str, np.ndarray]) -> np.ndarray:
        """``p_hat(b | x)``: the estimated distribution of the human's own choice (``compliance_model="contextual"``).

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

        With ``compliance_model="contextual"`` the greedy recommendation is
        ``argmax_u theta_hat(x, u) Q(x, u) + (1 - theta_hat(x, u)) B_hat(x)``, not ``argmax_a Q(x, a)``
        (``model.policy.predict`` still gives the latter: the best action to EXECUTE).
        """
        if self.compliance_net is None:
            return super().predict(observation, state, episode_start, deterministic)
        obs_tensor, vectorized = self.policy.obs_to_tensor(observation)
        if not deterministic and np.random.rand() < self.exploration_rate:
            actions = np.array([self.action_space.sample() for _ in range(_batch_size(obs_tensor))])
        else:
            self.policy.set_training_mode(False)
            with th.no_grad():
                theta, baseline_probs = self.compliance_net.probabilities(obs_tensor)
                actions = recommendation_values(self.q_net(obs_tensor), theta, baseline_probs).argmax(dim=1)
            actions = actions.cpu().numpy()
        actions = actions.reshape((-1, *self.action_space.shape))
        return (actions if vectorized else actions.squeeze(axis=0)), state

    @property
    def theta_hat(self) -> float:
        """The compliance level used in the target: the fixed ``theta``, or the current online estimate."""
        return self.theta if self.theta is not None else self.compliance_estimator.theta_hat

    def reset_compliance_estimate(self, initial_theta: float | None = None) -> None:
        """Forget the compliance estimate, e.g. before training or acting with another human.

        The Q-network, the replay buffer and a fixed ``theta`` are kept; only the online estimate restarts
        (from ``initial_theta``) with the next stored transition.

        :param initial_theta: the estimate until an informative step is counted; ``None`` keeps the current one
        """
        self.compliance_estimator.reset(initial_theta)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        """Load a replay buffer saved by :meth:`save_replay_buffer` (an AdherenceReplayBuffer, not DQN's).

        :param path: Path to the pickled replay buffer.
        :param truncate_last_traj: see ``OffPolicyAlgorithm.load_replay_buffer``
        """
        previous = self.replay_buffer
        super().load_replay_buffer(path, truncate_last_traj)
        if not isinstance(self.replay_buffer, AdherenceReplayBuffer):
            loaded, self.replay_buffer = type(self.replay_buffer).__name__, previous
            raise ValueError(
                f"The replay buffer in {path!r} is a {loaded}, without the executed and baseline actions "
                "AdherenceDQN learns from (a buffer saved by SB3's DQN?): it was not loaded. Load a buffer "
                "saved by AdherenceDQN.save_replay_buffer, or collect new transitions."
            )

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        # The buffer checks the infos against the contract and keeps the parsed fields of this step.
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        steps = replay_buffer.last_steps  # type: ignore[attr-defined]  (an AdherenceReplayBuffer, see _setup_model)
        self.compliance_estimator.update(steps.recommended_actions, steps.baseline_actions, steps.executed_actions)
        self.n_finished_episodes += int(np.count_nonzero(dones))
        # After an episode's end, next_baseline_action refers to the terminal observation, not to the reset one.
        self._next_baseline_actions = np.where(dones, -1, steps.next_baseline_actions)

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.exploration == "uniform" or self._next_baseline_actions is None:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        # Epsilon-greedy as in DQN.predict (every action random before learning_starts, as in SB3), but a random
        # recommendation is one of the n - 1 actions the human would not take anyway, where that choice is known.
        epsilon = 1.0 if self.num_timesteps < learning_starts else self.exploration_rate
        greedy_actions, _ = self.predict(self._last_obs, deterministic=True)
        baseline_actions = self._next_baseline_actions
        n_actions = int(self.action_space.n)
        other_actions = (baseline_actions + np.random.randint(1, n_actions, size=n_envs)) % n_actions
        random_actions = np.where(baseline_actions >= 0, other_actions, np.random.randint(n_actions, size=n_envs))
        actions = np.where(np.random.rand(n_envs) < epsilon, random_actions, greedy_actions)
        return actions, actions

    def _on_step(self) -> None:
        super()._on_step()
        if self.exploration_decay is not None:
            # Replaces the linear schedule that DQN._on_step has just applied.
            decayed = self.exploration_initial_eps * self.exploration_decay**self.n_finished_episodes
            self.exploration_rate = max(self.exploration_final_eps, decayed)
            self.logger.record("rollout/exploration_rate", self.exploration_rate)

    def _baseline_next_q_values(self, next_q_values: th.Tensor, replay_data: AdherenceReplayBufferSamples) -> th.Tensor:
        """Value of the human's own choice at the next state, B(x'), shape (batch, 1)."""
        if self.baseline_target == "sampled":
            return th.gather(next_q_values, dim=1, index=replay_data.next_baseline_actions.long())
        # Rows without probabilities hold the one-hot of the sampled action, so this is the sampled value there.
        return (next_q_values * replay_data.next_baseline_probs).sum(dim=1, keepdim=True)

    def target_q_values(self, replay_data: AdherenceReplayBufferSamples) -> th.Tensor:
        """The adherence-aware TD target of a minibatch, shape (batch, 1).

        :param replay_data: a minibatch from the adherence replay buffer
        :return: ``r + gamma * (1 - done) * [theta_hat * max_a Q'(x', a) + (1 - theta_hat) * B(x')]``
        """
        if self.compliance_net is not None:
            return self._contextual_target_q_values(replay_data)
        theta_hat = self.theta_hat
        with th.no_grad():
            next_q_values = self.q_net_target(replay_data.next_observations)
            greedy_values = greedy_next_q_values(self, replay_data.next_observations, next_q_values, self.double_q)
            next_values = theta_hat * greedy_values
            if theta_hat < 1.0:
                next_values = next_values + (1.0 - theta_hat) * self._baseline_next_q_values(next_q_values, replay_data)
            return replay_data.rewards + (1 - replay_data.dones) * self.gamma * next_values

    def conservative_penalty(self, q_values: th.Tensor, replay_data: AdherenceReplayBufferSamples) -> th.Tensor:
        """The conservative (CQL) penalty of a minibatch: ``mean(logsumexp_a Q(x, a) - Q(x, executed_action))``.

        It lowers the values of actions the data does not show at a state, which are otherwise never trained
        (Kumar et al. 2020, "Conservative Q-Learning for Offline Reinforcement Learning", CQL(H)).

        :param q_values: ``Q(x, .)`` of the minibatch's observations, shape (batch, n_actions)
        :param replay_data: the minibatch
        :return: the penalty, a scalar tensor
        """
        executed_q_values = th.gather(q_values, dim=1, index=replay_data.executed_actions)
        penalty = (th.logsumexp(q_values, dim=1, keepdim=True) - executed_q_values).mean()
        self.logger.record_mean("train/conservative_penalty", penalty.item())
        return penalty

    def _contextual_target_q_values(self, replay_data: AdherenceReplayBufferSamples) -> th.Tensor:
        # u' is the recommendation the model would make at x' (from theta_hat and p_hat, as in predict); its value
        # then takes B(x') from the data like the constant target. This is max_u' [...] of the module docstring
        # when p_hat is exact, and stays unbiased with the sampled B(x') (maximizing over a sampled B would not).
        with th.no_grad():
            next_q_values = self.q_net_target(replay_data.next_observations)
            theta, baseline_probs = self.compliance_net.probabilities(replay_data.next_observations)
            # With double Q the online network picks u' and the target network values it, as in the constant case.
            selecting_q_values = self.q_net(replay_data.next_observations) if self.double_q else next_q_values
            values = recommendation_values(selecting_q_values, theta, baseline_probs)
            recommended = values.argmax(dim=1, keepdim=True)
            theta = th.gather(theta, dim=1, index=recommended)
            next_values = theta * th.gather(next_q_values, dim=1, index=recommended) + (
                1.0 - theta
            ) * self._baseline_next_q_values(next_q_values, replay_data)
            return replay_data.rewards + (1 - replay_data.dones) * self.gamma * next_values

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """Do ``gradient_steps`` gradient steps on the adherence-aware target, Q indexed by the executed action.

        :param gradient_steps: number of gradient steps
        :param batch_size: minibatch size
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        losses = []
        compliance_metrics: list[dict[str, float]] = []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            if self.compliance_net is not None:
                compliance_metrics.append(self.compliance_net.train_step(replay_data))
            target_q_values = self.target_q_values(replay_data)
            # The value of what the human actually did, not of what was recommended.
            q_values = self.q_net(replay_data.observations)
            current_q_values = th.gather(q_values, dim=1, index=replay_data.executed_actions)
            loss = F.smooth_l1_loss(current_q_values, target_q_values)
            if self.conservative_weight > 0.0:
                loss = loss + self.conservative_weight * self.conservative_penalty(q_values, replay_data)
            losses.append(gradient_step(self, loss))

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
        self.logger.record("train/theta_hat", self.theta_hat)
        for key in ("compliance_log_loss", "compliance_brier", "informative_fraction", "baseline_log_loss"):
            # Calibration of theta_hat on the informative transitions of the batches, before each step.
            values = [metrics[key] for metrics in compliance_metrics if key in metrics]
            if values:
                self.logger.record(f"train/{key}", np.mean(values))

    def dump_logs(self) -> None:
        """Write the adherence scalars (``adherence/...``) along with SB3's rollout and train scalars."""
        estimator = self.compliance_estimator
        self.logger.record("adherence/theta_hat", self.theta_hat)
        self.logger.record("adherence/theta_estimate", estimator.theta_hat)
        self.logger.record("adherence/compliance_rate", estimator.observed_compliance_rate)
        self.logger.record("adherence/disagreement_rate", estimator.disagreement_rate)
        self.logger.record("adherence/informative_steps", estimator.n_informative)
        super().dump_logs()

    def learn(
        self: SelfAdherenceDQN,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "AdherenceDQN",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAdherenceDQN:
        """Train the model; tensorboard runs are named ``AdherenceDQN_N`` by default (see ``DQN.learn``).

        As with SB3's schedules, ``reset_num_timesteps=True`` restarts the per-episode exploration decay; the
        compliance estimate is kept (see :meth:`reset_compliance_estimate`).
        """
        if reset_num_timesteps:
            self.n_finished_episodes = 0
            self._next_baseline_actions = None  # the env is reset
        final_timesteps = total_timesteps + (0 if reset_num_timesteps else self.num_timesteps)
        if final_timesteps <= self.learning_starts:
            warnings.warn(
                f"learn() ends at {final_timesteps} steps, not after learning_starts={self.learning_starts}: "
                "no gradient step will be taken. Train for more steps or lower learning_starts.",
                stacklevel=2,
            )
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def learn_offline(
        self: SelfAdherenceDQN, dataset: OfflineDataset, gradient_steps: int, **kwargs: Any
    ) -> SelfAdherenceDQN:
        """Train on recorded drives of the driver alone, with no env interaction.

        See :func:`~sb3_adherence.adherence_dqn.offline.learn_offline` for the parameters.

        :param dataset: the recorded drives
        :param gradient_steps: number of gradient steps
        :param kwargs: keyword arguments of :func:`sb3_adherence.adherence_dqn.offline.learn_offline`
        :return: the trained model
        """
        from sb3_adherence.adherence_dqn.offline import learn_offline

        return learn_offline(self, dataset, gradient_steps, **kwargs)
