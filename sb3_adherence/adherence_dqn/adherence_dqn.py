"""Adherence-aware DQN: learn what to recommend to a human who follows a recommendation only part of the time.

SB3's DQN with the adherence-aware target of :mod:`sb3_adherence.adherence_dqn.targets` (the formulas are
there): Q is learnt on the EXECUTED action, and the next state's value mixes the greedy recommendation, followed
with probability theta, with the human's own choice. theta is one constant compliance level, fixed or estimated
online (:class:`~sb3_adherence.adherence_dqn.estimator.ComplianceEstimator`); acting greedily on Q gives the best
recommendation. A compliance that depends on the state and the recommendation is
:class:`~sb3_adherence.adherence_dqn.contextual.ContextualAdherenceDQN`; learning from recorded drives of the
driver alone is :func:`~sb3_adherence.adherence_dqn.offline.learn_offline`.
"""

from __future__ import annotations

import io
import pathlib
import warnings
from collections.abc import Iterator
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, Schedule, TensorDict
from stable_baselines3.dqn.policies import CnnPolicy, DQNPolicy, MlpPolicy, MultiInputPolicy
from torch.nn import functional as F

from sb3_adherence.adherence_dqn.buffers import (
    AdherenceDictReplayBuffer,
    AdherenceReplayBuffer,
    AdherenceReplayBufferSamples,
    check_replay_buffer_class,
)
from sb3_adherence.adherence_dqn.checks import check_bool, check_net_arch, check_positive_int
from sb3_adherence.adherence_dqn.estimator import ComplianceEstimator
from sb3_adherence.adherence_dqn.targets import (
    BASELINE_TARGETS,
    adherence_next_values,
    baseline_next_q_values,
    conservative_penalty,
    gradient_step,
    td_targets,
)
from sb3_adherence.contract import AdherenceSteps, check_discrete_action_space, check_theta

SelfAdherenceDQN = TypeVar("SelfAdherenceDQN", bound="AdherenceDQN")
#: ``train()`` gathers at most this many minibatches at once (bounds the memory of a long offline ``train``).
MINIBATCHES_GATHERED = 64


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
    :param n_steps: When ``n_steps > 1``, the target sums the rewards of up to ``n_steps`` executed steps before
        the adherence-mixed bootstrap (n-step returns, see :mod:`.targets`); the adherence buffer computes them
        (``replay_buffer_kwargs`` get ``n_steps`` and ``gamma``, as SB3's DQN gives its NStepReplayBuffer).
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
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    replay_buffer: AdherenceReplayBuffer
    compliance_estimator: ComplianceEstimator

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
        _init_setup_model: bool = True,
    ) -> None:
        if isinstance(env, str):
            # Made here (as SB3 would) so that an env id gets the same error as an env for its action space.
            env = maybe_make_env(env, verbose)
        if env is not None:
            check_discrete_action_space(env.action_space)
        if replay_buffer_class is not None:
            check_replay_buffer_class(replay_buffer_class)
        check_positive_int(n_steps, "n_steps")
        if check_bool(optimize_memory_usage, "optimize_memory_usage"):
            raise ValueError("AdherenceDQN does not support optimize_memory_usage=True: set it to False.")
        if baseline_target is not None and baseline_target not in BASELINE_TARGETS:
            raise ValueError(f"baseline_target must be one of {BASELINE_TARGETS} or None, got {baseline_target!r}.")
        if exploration_decay is not None and not 0.0 < exploration_decay <= 1.0:
            raise ValueError(f"exploration_decay must be in (0, 1] (per-episode factor), got {exploration_decay!r}.")
        if policy_kwargs is not None and "net_arch" in policy_kwargs:
            check_net_arch(policy_kwargs["net_arch"], "policy_kwargs['net_arch']")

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

        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.replay_buffer_class is None:
            dict_observations = isinstance(self.observation_space, spaces.Dict)
            self.replay_buffer_class = AdherenceDictReplayBuffer if dict_observations else AdherenceReplayBuffer
        # Also reached by load(), with the buffer class stored in the file.
        check_replay_buffer_class(self.replay_buffer_class, self.observation_space)
        if self.n_steps > 1:
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "n_steps": self.n_steps, "gamma": self.gamma}
        with warnings.catch_warnings():
            # SB3 warns that n_steps is ignored with a replay_buffer_class given: the line above passes it on.
            warnings.filterwarnings("ignore", message="`n_steps=.*` is ignored", category=UserWarning)
            super()._setup_model()

    def set_parameters(
        self, load_path_or_dict: str | TensorDict, exact_match: bool = True, device: th.device | str = "auto"
    ) -> None:
        """Load the networks' parameters from a saved model or a dict (see ``BaseAlgorithm.set_parameters``).

        :param load_path_or_dict: a saved model (path or file-like), or a dict of state dicts by module name
        :param exact_match: every module of this model must be given (``False``: only some of them)
        :param device: the device to load them on
        :raises ValueError: when they hold modules this class does not have, naming the class to load them with
        """
        params = load_path_or_dict if isinstance(load_path_or_dict, dict) else (
            load_from_zip_file(load_path_or_dict, device=device, load_data=False)[1]
        )
        self._check_parameters(set(params), exact_match)
        super().set_parameters(params, exact_match=exact_match, device=device)

    def _check_parameters(self, names: set[str], exact_match: bool) -> None:
        """Raise if the saved modules ``names`` do not fit this class, naming the class to load them with.

        :param names: the module names of the saved parameters (``policy``, ``policy.optimizer``, ...)
        :param exact_match: whether every module of this model must be among them (subclasses check it)
        """
        own_modules = set(self._get_torch_save_params()[0])
        unknown = sorted(names - own_modules)
        if unknown:
            saved_by = "a ContextualAdherenceDQN" if "compliance_net" in unknown else "another algorithm"
            load_with = "ContextualAdherenceDQN.load" if "compliance_net" in unknown else "that algorithm's load"
            raise ValueError(
                f"The parameters hold {unknown}, which a {type(self).__name__} does not have: they were saved by "
                f"{saved_by}. Load the file with {load_with}, or pass only {sorted(own_modules)}."
            )

    def _observation_tensor(
        self, observations: np.ndarray | dict[str, np.ndarray]
    ) -> tuple[PyTorchObs, bool, int]:
        """The observations as tensors, whether they are a batch, and their number (see ``obs_to_tensor``).

        A Dict observation must have every key of the space (the error names the missing ones).
        """
        if isinstance(self.observation_space, spaces.Dict):
            if not isinstance(observations, dict):
                raise TypeError(f"The observation space is a Dict: pass a dict of arrays, got {type(observations)}.")
            missing = sorted(set(self.observation_space.spaces) - set(observations))
            if missing:
                raise KeyError(f"The observations lack the key(s) {missing} of the Dict observation space.")
        obs_tensor, vectorized = self.policy.obs_to_tensor(observations)
        n_observations = len(next(iter(obs_tensor.values())) if isinstance(obs_tensor, dict) else obs_tensor)
        return obs_tensor, vectorized, n_observations

    def predict_compliance(self, observations: np.ndarray | dict[str, np.ndarray]) -> np.ndarray:
        """``theta_hat(x, u)``: the estimated probability that the human executes each recommendation.

        :param observations: a batch of observations
        :return: shape (n, n_actions): here the one constant ``theta_hat`` everywhere
        """
        n_observations = self._observation_tensor(observations)[2]
        return np.full((n_observations, self.action_space.n), self.theta_hat)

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
        """Load a replay buffer saved by :meth:`save_replay_buffer` (an AdherenceReplayBuffer of the same spaces).

        :param path: Path to the pickled replay buffer.
        :param truncate_last_traj: see ``OffPolicyAlgorithm.load_replay_buffer``
        :raises ValueError: if it is not an adherence buffer or not of this model's spaces (it is then not loaded)
        """
        previous = self.replay_buffer
        super().load_replay_buffer(path, truncate_last_traj)
        loaded, problem = self.replay_buffer, None
        if not isinstance(loaded, AdherenceReplayBuffer):
            problem = (
                f"is a {type(loaded).__name__}, without the executed and baseline actions AdherenceDQN learns from "
                "(a buffer saved by SB3's DQN?)"
            )
        else:
            for name in ("observation_space", "action_space"):
                if getattr(loaded, name) != getattr(self, name):
                    problem = f"has the {name} {getattr(loaded, name)}, the model {getattr(self, name)}"
                    break
        if problem is not None:
            self.replay_buffer = previous
            raise ValueError(
                f"The replay buffer in {path!r} {problem}: it was not loaded. Load a buffer saved by "
                "save_replay_buffer of a model of the same env, or collect new transitions."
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
        self._observe_steps(replay_buffer.last_steps, dones)  # type: ignore[attr-defined]  (see _setup_model)

    def _observe_steps(self, steps: AdherenceSteps, dones: np.ndarray) -> None:
        """Take in what the last env step showed of the human (one row per env): the compliance estimate counts it.

        :param steps: the adherence fields of the step's infos
        :param dones: which envs' episodes ended with it
        """
        self.compliance_estimator.update(steps.recommended_actions, steps.baseline_actions, steps.executed_actions)
        self.n_finished_episodes += int(np.count_nonzero(dones))

    def _on_step(self) -> None:
        super()._on_step()
        if self.exploration_decay is not None:
            # Replaces the linear schedule that DQN._on_step has just applied.
            decayed = self.exploration_initial_eps * self.exploration_decay**self.n_finished_episodes
            self.exploration_rate = max(self.exploration_final_eps, decayed)
            self.logger.record("rollout/exploration_rate", self.exploration_rate)

    def _selecting_q_values(self, replay_data: AdherenceReplayBufferSamples, next_q_values: th.Tensor) -> th.Tensor:
        """``Q_select(x', .)``, whose argmax is the next state's recommendation: the target network's, as in DQN.

        :param replay_data: the minibatch
        :param next_q_values: ``Q_target(x', .)`` of its next states
        """
        return next_q_values

    def target_q_values(self, replay_data: AdherenceReplayBufferSamples, theta: float | None = None) -> th.Tensor:
        """The adherence-aware TD target of a minibatch, shape (batch, 1) (see :mod:`.targets`).

        :param replay_data: a minibatch from the adherence replay buffer
        :param theta: the compliance level; ``None``: :attr:`theta_hat`
        :return: ``r + gamma * (1 - done) * [theta * Q_target(x', u') + (1 - theta) * B(x')]``
        """
        theta = self.theta_hat if theta is None else theta
        with th.no_grad():
            next_q_values = self.next_target_q_values(replay_data)
            selecting_q_values = self._selecting_q_values(replay_data, next_q_values)
            baseline_values = baseline_next_q_values(next_q_values, replay_data, self.baseline_target)
            next_values = adherence_next_values(next_q_values, selecting_q_values, theta, baseline_values)
            return td_targets(replay_data, next_values, self.gamma)

    def _train_compliance(self, replay_data: AdherenceReplayBufferSamples) -> dict[str, float]:
        """Learn about the human from a minibatch, before the Q step; returns metrics to log (none here)."""
        return {}

    def _minibatches(self, gradient_steps: int, batch_size: int) -> Iterator[AdherenceReplayBufferSamples]:
        """The minibatches of ``gradient_steps`` steps, as many calls of ``replay_buffer.sample`` would draw them.

        Gathered :data:`MINIBATCHES_GATHERED` at a time (:meth:`AdherenceReplayBuffer.sample_batches`): the
        same data and random draws, one sample's overhead for several steps.
        """
        for start in range(0, gradient_steps, MINIBATCHES_GATHERED):
            n_batches = min(MINIBATCHES_GATHERED, gradient_steps - start)
            batches = self.replay_buffer.sample_batches(n_batches, batch_size, env=self._vec_normalize_env)
            if n_batches > 1 and isinstance(batches[0].next_observations, th.Tensor):
                # The target network is fixed within train(): one forward for all the minibatches' next states.
                with th.no_grad():
                    next_observations = th.cat([batch.next_observations for batch in batches])
                    next_q_values = self.q_net_target(next_observations).split(batch_size)
                batches = [
                    batch._replace(next_target_q_values=values)
                    for batch, values in zip(batches, next_q_values, strict=True)
                ]
            yield from batches

    def next_target_q_values(self, replay_data: AdherenceReplayBufferSamples) -> th.Tensor:
        """``Q_target(x', .)`` of a minibatch: the one ``train()`` computed for several minibatches, else now."""
        if replay_data.next_target_q_values is not None:
            return replay_data.next_target_q_values
        with th.no_grad():
            return self.q_net_target(replay_data.next_observations)

    def _td_loss(self, q_values: th.Tensor, target_q_values: th.Tensor) -> th.Tensor:
        """The loss of a minibatch's ``Q(x, a_executed)`` on its targets: DQN's Huber loss (smooth L1, beta 1)."""
        return F.smooth_l1_loss(q_values, target_q_values)

    def train(
        self, gradient_steps: int, batch_size: int = 100, theta: float | None = None, conservative_weight: float = 0.0
    ) -> None:
        """Do ``gradient_steps`` gradient steps on the adherence-aware target, Q indexed by the executed action.

        :param gradient_steps: number of gradient steps
        :param batch_size: minibatch size
        :param theta: the compliance level of the target; ``None``: :attr:`theta_hat`
            (:func:`~sb3_adherence.adherence_dqn.offline.learn_offline` passes the one the recommender will face)
        :param conservative_weight: weight of the conservative penalty (CQL; see :mod:`.targets`); 0 online
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        losses = []
        compliance_metrics: list[dict[str, float]] = []
        for replay_data in self._minibatches(gradient_steps, batch_size):
            compliance_metrics.append(self._train_compliance(replay_data))
            target_q_values = self.target_q_values(replay_data, theta)
            # The value of what the human actually did, not of what was recommended.
            q_values = self.q_net(replay_data.observations)
            current_q_values = th.gather(q_values, dim=1, index=replay_data.executed_actions)
            loss = self._td_loss(current_q_values, target_q_values)
            if conservative_weight > 0.0:
                penalty = conservative_penalty(q_values, replay_data.executed_actions)
                self.logger.record_mean("train/conservative_penalty", penalty.item())
                loss = loss + conservative_weight * penalty
            losses.append(gradient_step(self, loss))

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
        self.logger.record("train/theta_hat", self.theta_hat if theta is None else theta)
        for key in dict.fromkeys(key for metrics in compliance_metrics for key in metrics):
            # Means over the batches, each measured before its step (a key may be missing from some batches).
            values = [metrics[key] for metrics in compliance_metrics if key in metrics]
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
