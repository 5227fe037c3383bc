"""Replay buffer that keeps, per transition, what was recommended, what the human would do, and what was done."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.her import HerReplayBuffer

from sb3_adherence.adherence_dqn.checks import check_positive_int
from sb3_adherence.contract import (
    AdherenceSteps,
    check_discrete_action_space,
    parse_reference_actions,
    parse_step_infos,
)


class AdherenceReplayBufferSamples(NamedTuple):
    """A minibatch of adherence-aware transitions (tensors, first dimension = batch).

    ``actions`` are the recommendations (what the agent chose); ``executed_actions`` what the human did.
    Observations are dicts of tensors when they come from :class:`AdherenceDictReplayBuffer`.
    """

    observations: th.Tensor | TensorDict
    actions: th.Tensor
    next_observations: th.Tensor | TensorDict
    dones: th.Tensor
    rewards: th.Tensor
    executed_actions: th.Tensor
    baseline_actions: th.Tensor
    next_baseline_actions: th.Tensor
    next_baseline_probs: th.Tensor
    #: ``gamma ** k`` of each row's bootstrap, k <= n the steps its return sums (n-step returns, as SB3's
    #: ReplayBufferSamples); None for one-step returns (the model's gamma).
    discounts: th.Tensor | None = None
    #: ``Q_target(x', .)``, when ``train()`` computed it for several minibatches at once (the target network does
    #: not change within ``train()``); None: not computed yet.
    next_target_q_values: th.Tensor | None = None
    #: A reference recommender's advice at the next states (``next_reference_action``), where the buffer keeps it.
    next_reference_actions: th.Tensor | None = None


class AdherenceReplayBuffer(ReplayBuffer):
    """SB3's ReplayBuffer plus the adherence fields of each transition, read from the step infos.

    Stored per transition (arrays of shape ``(buffer_size // n_envs, n_envs, ...)``, like SB3's): recommended
    (SB3's ``actions``), baseline, executed and next-baseline actions, and the baseline distribution at the
    next state (the one-hot of the next-baseline action when the env gives no probabilities).
    Each ``add`` checks the infos against the contract of :mod:`sb3_adherence.contract` and raises on the
    first step that breaks it.

    :param buffer_size: Max number of element in the buffer
    :param observation_space: Observation space
    :param action_space: Action space (must be Discrete)
    :param device: PyTorch device
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: Not supported (the adherence fields are per transition); must be False
    :param handle_timeout_termination: Handle timeout termination (due to timelimit)
        separately and treat the task as infinite horizon task.
    :param require_baseline_probs: raise when a step's info lacks ``next_baseline_probs``
        (set by AdherenceDQN when ``baseline_target="expected"``)
    :param require_reference_actions: keep each step's ``next_reference_action`` (and raise where it is missing),
        for a learner that values following a reference recommender
    :param n_steps: the steps each sampled return sums (as SB3's NStepReplayBuffer): rewards of up to ``n_steps``
        executed steps of one env, cut at an episode's end and at the newest step; the next-state fields
        (observation, done, baseline choice) are those of the return's last step
    :param gamma: the discount of the n-step return (the model's; used only when ``n_steps > 1``)
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        require_baseline_probs: bool = False,
        require_reference_actions: bool = False,
        n_steps: int = 1,
        gamma: float = 0.99,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("AdherenceReplayBuffer does not support optimize_memory_usage=True: set it to False.")
        self.n_actions = check_discrete_action_space(action_space)
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.require_baseline_probs = require_baseline_probs
        self.n_steps = check_positive_int(n_steps, "n_steps")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}.")
        self.gamma = float(gamma)
        shape = (self.buffer_size, self.n_envs)
        self.executed_actions = np.zeros(shape, dtype=np.int64)
        self.baseline_actions = np.zeros(shape, dtype=np.int64)
        self.next_baseline_actions = np.zeros(shape, dtype=np.int64)
        self.next_baseline_probs = np.zeros((*shape, self.n_actions), dtype=np.float32)
        self.next_reference_actions = np.zeros(shape, dtype=np.int64) if require_reference_actions else None
        #: The adherence fields of the last ``add`` (AdherenceDQN's estimator reads them instead of parsing again).
        self.last_steps: AdherenceSteps | None = None

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Add one vectorized transition; the adherence fields come from ``infos``."""
        steps = parse_step_infos(infos, self.n_actions)
        if self.require_baseline_probs and not steps.has_probs.all():
            raise ValueError(
                "baseline_target='expected' needs 'next_baseline_probs' in every step's info, and env(s) "
                f"{np.flatnonzero(~steps.has_probs).tolist()} gave none: use baseline_target='sampled' "
                "or add the probabilities."
            )
        recommended = np.asarray(action).reshape(self.n_envs)
        if (recommended != steps.recommended_actions).any():
            raise ValueError(
                f"info['recommended_action'] {steps.recommended_actions.tolist()} differs from the action given to "
                f"the env {recommended.tolist()}: the compliance wrapper must be the outermost wrapper that "
                "changes actions, and report the action it received."
            )
        self.executed_actions[self.pos] = steps.executed_actions
        self.baseline_actions[self.pos] = steps.baseline_actions
        self.next_baseline_actions[self.pos] = steps.next_baseline_actions
        self.next_baseline_probs[self.pos] = steps.next_baseline_probs
        if self.next_reference_actions is not None:
            self.next_reference_actions[self.pos] = parse_reference_actions(infos, self.n_actions)
        self.last_steps = steps
        super().add(obs, next_obs, action, reward, done, infos)

    def _rows(self, array: np.ndarray, flat_indices: np.ndarray) -> np.ndarray:
        """The entries of the sampled (step, env) pairs of a ``(buffer_size, n_envs, ...)`` array, a fresh array.

        ``take`` on the flattened (step, env) axis: the same entries as ``array[batch_inds, env_indices]``, in
        half the time.
        """
        return array.reshape(self.buffer_size * self.n_envs, *array.shape[2:]).take(flat_indices, axis=0)

    def _sample_observations(
        self, observations: np.ndarray, flat_indices: np.ndarray, env: VecNormalize | None
    ) -> th.Tensor | TensorDict:
        """The (normalized) observations of the sampled (step, env) pairs, as a tensor."""
        # The rows are a fresh array: the tensor may share it (a copy would only cost time).
        return self.to_torch(self._normalize_obs(self._rows(observations, flat_indices), env), copy=False)

    def sample_batches(
        self, n_batches: int, batch_size: int, env: VecNormalize | None = None
    ) -> list[AdherenceReplayBufferSamples]:
        """``n_batches`` minibatches, equal to those of ``n_batches`` calls of :meth:`sample`, gathered at once.

        The indices are drawn as those calls draw them (the same numpy draws in the same order), then one gather and
        one tensor per dtype serve every minibatch: what ``train()`` does for several gradient steps (e.g. on a
        vector env with ``gradient_steps=-1``) costs one sample's overhead. A subclass that overrides how a sample
        is drawn gets its own ``sample`` called ``n_batches`` times.

        :param n_batches: number of minibatches
        :param batch_size: size of each
        :param env: associated VecNormalize env, to normalize observations and rewards
        :return: the minibatches, in the order ``sample`` would give them
        """
        own_draws = type(self).sample is not ReplayBuffer.sample
        if own_draws or type(self)._get_samples is not AdherenceReplayBuffer._get_samples:
            return [self.sample(batch_size, env=env) for _ in range(n_batches)]
        upper_bound = self.buffer_size if self.full else self.pos
        flat_indices = np.empty((n_batches, batch_size), dtype=np.int64)
        for row in flat_indices:
            row[:] = self._flat_indices(np.random.randint(0, upper_bound, size=batch_size))
        samples = self._gather(flat_indices.reshape(-1), env)
        if n_batches == 1:  # one gradient step per train() (one env): nothing to cut
            return [samples]
        fields = [_split(field, batch_size, n_batches) for field in samples]
        return [AdherenceReplayBufferSamples(*batch) for batch in zip(*fields, strict=True)]

    def _flat_indices(self, batch_inds: np.ndarray) -> np.ndarray:
        """The (step, env) pairs of sampled steps as indices of the flattened axis, with env indices drawn here.

        The parent draws its env indices internally; they are drawn here (the same way) so that every field of a
        sample comes from the same (step, env) pair.
        """
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        return batch_inds * self.n_envs + env_indices

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> AdherenceReplayBufferSamples:
        return self._gather(self._flat_indices(batch_inds), env)

    def _gather(self, flat_indices: np.ndarray, env: VecNormalize | None) -> AdherenceReplayBufferSamples:
        """The transitions at ``flat_indices`` (see :meth:`_flat_indices`) as one minibatch of tensors."""
        # One array and one tensor per dtype, the fields column views of it: a tensor per field costs more.
        n_rows = len(flat_indices)
        if self.n_steps > 1:
            next_indices, rewards, discounts = self._n_step_returns(flat_indices, env)
        else:
            next_indices = flat_indices
            rewards = self._normalize_reward(self._rows(self.rewards, flat_indices).reshape(-1, 1), env)[:, 0]
        # Each field with the step it is read at: the decision's, or (next-state fields) the return's last.
        integer_fields = [
            (self.actions, flat_indices),
            (self.executed_actions, flat_indices),
            (self.baseline_actions, flat_indices),
            (self.next_baseline_actions, next_indices),
        ]
        if self.next_reference_actions is not None:
            integer_fields.append((self.next_reference_actions, next_indices))
        integers = np.empty((n_rows, len(integer_fields)), dtype=np.int64)
        for column, (field, indices) in enumerate(integer_fields):
            integers[:, column] = self._rows(field, indices).reshape(-1)
        float_widths = [1, 1, self.n_actions] + ([1] if self.n_steps > 1 else [])
        floats = np.empty((n_rows, sum(float_widths)), dtype=np.float32)
        floats[:, 0] = self._rows(self.dones, next_indices) * (1 - self._rows(self.timeouts, next_indices))
        floats[:, 1] = rewards
        floats[:, 2 : 2 + self.n_actions] = self._rows(self.next_baseline_probs, next_indices)
        if self.n_steps > 1:
            floats[:, -1] = discounts
        actions, executed, baseline, next_baseline, *reference = self.to_torch(integers, copy=False).split(1, dim=1)
        dones, rewards_tensor, next_baseline_probs, *discounts_tensor = self.to_torch(floats, copy=False).split(
            float_widths, dim=1
        )
        return AdherenceReplayBufferSamples(
            observations=self._sample_observations(self.observations, flat_indices, env),
            actions=actions,
            next_observations=self._sample_observations(self.next_observations, next_indices, env),
            dones=dones,
            rewards=rewards_tensor,
            executed_actions=executed,
            baseline_actions=baseline,
            next_baseline_actions=next_baseline,
            next_baseline_probs=next_baseline_probs,
            discounts=discounts_tensor[0] if discounts_tensor else None,
            next_reference_actions=reference[0] if reference else None,
        )

    def _n_step_returns(
        self, flat_indices: np.ndarray, env: VecNormalize | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The n-step returns from the (step, env) pairs ``flat_indices``: ``sum_{k<m} gamma^k r_{t+k}``.

        A return sums ``m <= n_steps`` steps of its env: it stops at the step that ends an episode (terminated or
        truncated) and at the newest step, whose successor is older data once the buffer has wrapped.

        :return: the flat indices of each return's last step (whose next-state fields the target uses), the
            returns, and ``gamma ** m`` (the discount of the bootstrap)
        """
        steps, env_indices = np.divmod(flat_indices, self.n_envs)
        offsets = np.arange(self.n_steps)
        sequence_steps = (steps[:, None] + offsets) % self.buffer_size
        sequences = (sequence_steps * self.n_envs + env_indices[:, None]).reshape(-1)
        shape = sequence_steps.shape
        ends = (self._rows(self.dones, sequences) > 0) | (self._rows(self.timeouts, sequences) > 0)
        ends = ends.reshape(shape) | (sequence_steps == (self.pos - 1) % self.buffer_size)
        ends[:, -1] = True
        lengths = ends.argmax(axis=1) + 1
        rewards = self._normalize_reward(self._rows(self.rewards, sequences).reshape(shape), env)
        weights = np.where(offsets < lengths[:, None], self.gamma**offsets, 0.0)
        last_indices = sequences.reshape(shape)[np.arange(len(flat_indices)), lengths - 1]
        return last_indices, (rewards * weights).sum(axis=1), self.gamma**lengths


class AdherenceDictReplayBuffer(AdherenceReplayBuffer, DictReplayBuffer):
    """SB3's DictReplayBuffer (Dict observation spaces) plus the adherence fields of :class:`AdherenceReplayBuffer`.

    AdherenceDQN chooses it by itself for a Dict observation space (with ``MultiInputPolicy``).

    :param buffer_size: Max number of element in the buffer
    :param observation_space: Observation space (a Dict space)
    :param action_space: Action space (must be Discrete)
    :param device: PyTorch device
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: Not supported; must be False
    :param handle_timeout_termination: Handle timeout termination (due to timelimit)
        separately and treat the task as infinite horizon task.
    :param require_baseline_probs: raise when a step's info lacks ``next_baseline_probs``
    """

    observation_space: spaces.Dict
    observations: dict[str, np.ndarray]  # type: ignore[assignment]
    next_observations: dict[str, np.ndarray]  # type: ignore[assignment]

    def _sample_observations(  # type: ignore[override]
        self, observations: dict[str, np.ndarray], flat_indices: np.ndarray, env: VecNormalize | None
    ) -> TensorDict:
        """The (normalized) observations of the sampled (step, env) pairs, as a dict of tensors."""
        normalized = self._normalize_obs({key: self._rows(obs, flat_indices) for key, obs in observations.items()}, env)
        return {key: self.to_torch(obs, copy=False) for key, obs in normalized.items()}  # type: ignore[union-attr]


def _split(field: Any, batch_size: int, n_batches: int) -> list[Any]:
    """A field of a gathered minibatch cut into ``n_batches`` of ``batch_size`` rows (a dict per key; None stays)."""
    if field is None:
        return [None] * n_batches
    if isinstance(field, dict):
        parts = {key: value.split(batch_size) for key, value in field.items()}
        return [{key: value[index] for key, value in parts.items()} for index in range(n_batches)]
    return list(field.split(batch_size))


def check_replay_buffer_class(buffer_class: Any, observation_space: spaces.Space | None = None) -> None:
    """Raise unless ``buffer_class`` stores the adherence fields (and Dict observations for a Dict space).

    :param buffer_class: the ``replay_buffer_class`` given to AdherenceDQN, or read from a saved file
    :param observation_space: the observation space, once known
    """
    if isinstance(buffer_class, type) and issubclass(buffer_class, HerReplayBuffer):
        raise ValueError(
            "AdherenceDQN does not support HerReplayBuffer: HER relabels stored transitions with its own "
            "sampling, which does not carry the executed and baseline actions of the adherence target. "
            "Leave replay_buffer_class unset (Dict observations work), or use SB3's DQN for HER."
        )
    if not (isinstance(buffer_class, type) and issubclass(buffer_class, AdherenceReplayBuffer)):
        raise ValueError(
            f"AdherenceDQN needs a replay buffer that stores executed and baseline actions, got {buffer_class!r}: "
            "leave replay_buffer_class unset or pass a subclass of AdherenceReplayBuffer. A model saved by SB3's "
            "DQN cannot be loaded with AdherenceDQN.load; to start from its weights, build an AdherenceDQN with "
            "the same policy and call model.set_parameters(path)."
        )
    if observation_space is not None:
        dict_observations = isinstance(observation_space, spaces.Dict)
        if dict_observations != issubclass(buffer_class, DictReplayBuffer):
            expected = AdherenceDictReplayBuffer if dict_observations else AdherenceReplayBuffer
            raise ValueError(
                f"{buffer_class.__name__} does not fit the observation space {observation_space}: use "
                f"{expected.__name__} (the default when replay_buffer_class is unset)."
            )
