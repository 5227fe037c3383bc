"""Learning what to recommend from drives recorded without any recommendation (the driver alone).

A recorded drive of the driver alone still trains ``Q(x, executed action)``: every executed action is the
human's own choice, and the adherence-aware target needs no more than the executed action, the reward, the next
observation and the human's own choice there (see :mod:`.targets`). The compliance level the
recommender will face is not in such data; the user gives it.

- :func:`record_driver_drives` records such drives from any env that follows the info contract
  (:mod:`sb3_adherence.contract`) and whose human ignores recommendations (``theta = 0``);
- :class:`OfflineDataset` holds them, checks them and saves them as an ``.npz`` file;
- :func:`learn_offline` puts them in the model's replay buffer and runs the model's own ``train()`` with the
  given theta and conservative weight, with no env interaction.

The driver never takes some actions in some situations (the paper's driver never changes lanes above its
congestion speed): their Q-values get no data, and the ``max`` of the target and the greedy recommendation read
them anyway. ``learn_offline(..., conservative_weight=alpha)`` adds the conservative penalty of CQL
(:func:`~sb3_adherence.adherence_dqn.targets.conservative_penalty`), which pushes those values below the ones the
data supports.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.utils import configure_logger, polyak_update
from stable_baselines3.common.vec_env import VecEnv

from sb3_adherence.adherence_dqn.adherence_dqn import AdherenceDQN
from sb3_adherence.adherence_dqn.buffers import AdherenceReplayBuffer
from sb3_adherence.adherence_dqn.contextual import ContextualAdherenceDQN
from sb3_adherence.contract import (
    PROBS_SUM_ATOL,
    check_baseline_probs,
    check_discrete_action_space,
    check_theta,
    parse_step_infos,
)

#: Reset-info key of the human's baseline distribution at the initial state. The contract does not require it
#: (LaneChange-v0 gives it); without it the first row of an episode holds the one-hot of the baseline action.
RESET_BASELINE_PROBS = "baseline_probs"


class OfflineDatasetError(ValueError):
    """A recorded dataset is malformed; the message names the field."""


@dataclass(frozen=True)
class OfflineDataset:
    r"""Transitions of drives of the driver alone (every executed action is the human's own choice).

    One row per transition, ``N`` rows, episodes in contiguous rows; ``n_actions`` is the size of the
    Discrete action space (the second dimension of the probability fields). Checked on creation
    (:class:`OfflineDatasetError` names the first bad field). Saved by :meth:`save` as an ``.npz`` file
    with one array per field, under the field's name.

    :param observations: (N, \*obs_shape), the observation space's dtype: the state of each step
    :param executed_actions: (N,) int64: what the human did (its own choice: the same as ``baseline_actions``)
    :param rewards: (N,) float32: the reward of the step
    :param next_observations: (N, \*obs_shape): the observation the step returned (on the last step of an
        episode, the final observation, before any reset)
    :param terminated: (N,) bool: the episode ended in a true terminal state (no value after it). A step
        cut by a time limit is ``truncated``, not terminated, and its target bootstraps from the next observation
    :param truncated: (N,) bool: the episode was cut here (time limit) without reaching a terminal state
    :param baseline_actions: (N,) int64: the human's own choice at ``observations``
    :param baseline_probs: (N, n_actions) float32: the human's distribution at ``observations`` (the one-hot of
        ``baseline_actions`` where the env did not give it: at an episode's first step, unless the reset info has
        ``baseline_probs``; everywhere for an env without ``next_baseline_probs``)
    :param next_baseline_actions: (N,) int64: the human's own choice at ``next_observations``
    :param next_baseline_probs: (N, n_actions) float32: its distribution there (the one-hot of
        ``next_baseline_actions`` where the env gave none, as in the replay buffer)
    :param episode_ids: (N,) int64: the episode of each row (0, 1, ... in recording order)
    """

    observations: np.ndarray
    executed_actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    baseline_actions: np.ndarray
    baseline_probs: np.ndarray
    next_baseline_actions: np.ndarray
    next_baseline_probs: np.ndarray
    episode_ids: np.ndarray

    def __post_init__(self) -> None:
        for name in self.field_names():
            object.__setattr__(self, name, np.asarray(getattr(self, name)))
        self._validate()

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The names of the fields, in the order of the class (the arrays of the ``.npz`` file)."""
        return tuple(field.name for field in fields(cls))

    def __len__(self) -> int:
        return len(self.rewards)

    @property
    def n_actions(self) -> int:
        """The size of the Discrete action space."""
        return int(self.baseline_probs.shape[1])

    @property
    def n_episodes(self) -> int:
        """The number of (possibly unfinished) episodes."""
        return len(np.unique(self.episode_ids))

    def _validate(self) -> None:
        n_rows = len(self.rewards) if self.rewards.ndim else 0
        if n_rows == 0:
            raise OfflineDatasetError("rewards is empty: an OfflineDataset needs at least one transition.")
        for name in self.field_names():
            array = getattr(self, name)
            if array.ndim == 0 or len(array) != n_rows:
                length = "a scalar" if array.ndim == 0 else f"{len(array)} rows"
                raise OfflineDatasetError(
                    f"{name} has {length}, rewards has {n_rows}: every field needs one row per transition."
                )
        for name in ("rewards", "executed_actions", "terminated", "truncated", "baseline_actions",
                     "next_baseline_actions", "episode_ids"):
            if getattr(self, name).ndim != 1:
                raise OfflineDatasetError(f"{name} must have shape (N,), got {getattr(self, name).shape}.")
        if self.baseline_probs.ndim != 2 or self.baseline_probs.shape[1] < 1:
            raise OfflineDatasetError(
                f"baseline_probs must have shape (N, n_actions), got {self.baseline_probs.shape}."
            )
        for name, other in (("next_observations", "observations"), ("next_baseline_probs", "baseline_probs")):
            shape, other_shape = getattr(self, name).shape, getattr(self, other).shape
            if shape != other_shape:
                raise OfflineDatasetError(f"{name} has shape {shape}, {other} {other_shape}: they must match.")
        for name in ("observations", "next_observations", "rewards", "baseline_probs", "next_baseline_probs"):
            array = getattr(self, name)
            if not np.issubdtype(array.dtype, np.number) or np.issubdtype(array.dtype, np.complexfloating):
                raise OfflineDatasetError(f"{name} must hold real numbers, got dtype {array.dtype}.")
            bad = ~np.isfinite(array.reshape(n_rows, -1)).all(axis=1)
            if bad.any():
                raise OfflineDatasetError(f"{name} has non-finite values (NaN or inf) at rows {_rows(bad)}.")
        self._validate_actions()
        self._validate_probs()
        self._validate_episodes()

    def _validate_actions(self) -> None:
        n_actions = self.n_actions
        for name in ("executed_actions", "baseline_actions", "next_baseline_actions", "episode_ids"):
            array = getattr(self, name)
            if not np.issubdtype(array.dtype, np.integer):
                raise OfflineDatasetError(f"{name} must hold integers, got dtype {array.dtype}.")
        for name in ("executed_actions", "baseline_actions", "next_baseline_actions"):
            array = getattr(self, name)
            bad = (array < 0) | (array >= n_actions)
            if bad.any():
                raise OfflineDatasetError(
                    f"{name} has actions outside Discrete({n_actions}) (the width of baseline_probs) at rows "
                    f"{_rows(bad)}: values {np.unique(array[bad]).tolist()}."
                )
        differ = self.executed_actions != self.baseline_actions
        if differ.any():
            raise OfflineDatasetError(
                f"executed_actions differs from baseline_actions at rows {_rows(differ)}: an OfflineDataset "
                "holds drives of the driver alone, where every executed action is the human's own choice."
            )

    def _validate_probs(self) -> None:
        rows = np.arange(len(self))
        for name, actions in (("baseline_probs", self.baseline_actions),
                              ("next_baseline_probs", self.next_baseline_actions)):
            probs = getattr(self, name)
            bad = (probs < 0).any(axis=1) | (np.abs(probs.sum(axis=1) - 1.0) > PROBS_SUM_ATOL)
            if bad.any():
                raise OfflineDatasetError(
                    f"{name} has rows that are not probability distributions (non-negative, summing to 1) at "
                    f"rows {_rows(bad)}: first bad row {probs[bad][0].tolist()}."
                )
            impossible = probs[rows, actions] <= 0.0
            if impossible.any():
                action_name = "baseline_actions" if name == "baseline_probs" else "next_baseline_actions"
                raise OfflineDatasetError(
                    f"{name} gives probability 0 to the recorded {action_name} at rows {_rows(impossible)}."
                )

    def _validate_episodes(self) -> None:
        for name in ("terminated", "truncated"):
            array = getattr(self, name)
            if array.dtype != np.bool_:
                raise OfflineDatasetError(f"{name} must be a bool array, got dtype {array.dtype}.")
        both = self.terminated & self.truncated
        if both.any():
            raise OfflineDatasetError(
                f"terminated and truncated are both true at rows {_rows(both)}: a step that reaches a terminal "
                "state is terminated only."
            )
        starts = np.flatnonzero(np.diff(self.episode_ids) != 0) + 1
        if len(np.unique(self.episode_ids)) != len(starts) + 1:
            raise OfflineDatasetError("episode_ids must number contiguous rows: an episode's rows must be together.")
        ended_mid_episode = (self.terminated | self.truncated)[:-1].copy()
        ended_mid_episode[starts - 1] = False
        if ended_mid_episode.any():
            raise OfflineDatasetError(
                f"terminated or truncated is true at rows {_rows(ended_mid_episode)} where their episode (episode_ids) "
                "continues: an episode's end must be its last row."
            )

    def save(self, path: str | os.PathLike) -> None:
        """Save as a compressed ``.npz`` file: one array per field, under the field's name.

        :param path: the file (numpy adds ``.npz`` when it is missing)
        """
        np.savez_compressed(path, **{name: getattr(self, name) for name in self.field_names()})

    @classmethod
    def load(cls, path: str | os.PathLike) -> OfflineDataset:
        """Load and check a dataset saved by :meth:`save` (or written by hand in the same format).

        :param path: the ``.npz`` file
        :return: the dataset
        :raises OfflineDatasetError: naming a missing or malformed field
        """
        with np.load(path, allow_pickle=False) as arrays:
            missing = [name for name in cls.field_names() if name not in arrays.files]
            if missing:
                raise OfflineDatasetError(
                    f"{os.fspath(path)} lacks the field(s) {missing}: an OfflineDataset file holds "
                    f"{list(cls.field_names())}."
                )
            return cls(**{name: arrays[name] for name in cls.field_names()})


def _rows(mask: np.ndarray, shown: int = 5) -> str:
    rows = np.flatnonzero(mask)
    more = f" and {len(rows) - shown} more" if len(rows) > shown else ""
    return f"{rows[:shown].tolist()}{more}"


def record_driver_drives(env: gym.Env, n_episodes: int, seed: int | None = None) -> OfflineDataset:
    """Record ``n_episodes`` drives of the driver alone from an env that follows the info contract.

    The driver alone is the env's human ignoring every recommendation (``theta = 0``, as the benchmarks'
    baseline), so that every executed action is its own choice: e.g. ``gym.make("LaneChange-v0", theta=0.0)``
    or ``HumanComplianceWrapper(env, baseline_policy, theta=0.0)``. The recorder's recommendations are drawn at
    random so that a human who does follow them is caught at once; it checks every step and raises otherwise.

    :param env: a gymnasium env (not a VecEnv) with a Discrete action space whose step infos meet the contract
    :param n_episodes: the number of episodes, each played to its end (terminated or truncated)
    :param seed: episode ``i`` is reset with seed ``seed + i`` (``None``: unseeded)
    :return: the recorded drives
    """
    if isinstance(env, VecEnv):
        raise TypeError("record_driver_drives takes a gymnasium env, not a VecEnv: pass one env (e.g. gym.make(...)).")
    n_actions = check_discrete_action_space(env.action_space)
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}.")
    recommendation_rng = np.random.default_rng(seed)
    rows: dict[str, list[Any]] = {name: [] for name in OfflineDataset.field_names()}
    for episode in range(n_episodes):
        observation, reset_info = env.reset(seed=None if seed is None else seed + episode)
        probs = reset_info.get(RESET_BASELINE_PROBS)
        if probs is not None:
            probs = check_baseline_probs(probs, n_actions, where=f"reset info[{RESET_BASELINE_PROBS!r}]")
        done, step = False, 0
        while not done:
            recommendation = int(recommendation_rng.integers(n_actions))
            next_observation, reward, terminated, truncated, info = env.step(recommendation)
            steps = parse_step_infos([info], n_actions)
            executed, baseline = int(steps.executed_actions[0]), int(steps.baseline_actions[0])
            if executed != baseline:
                raise ValueError(
                    f"Step {step} of episode {episode}: the human executed {executed}, not its own choice {baseline}: "
                    "record_driver_drives needs a human who ignores recommendations; build the env with theta=0 "
                    "(gym.make('LaneChange-v0', theta=0.0), HumanComplianceWrapper(env, baseline_policy, theta=0.0))."
                )
            if probs is None:
                probs = np.eye(n_actions)[baseline]
            row = {
                "observations": observation,
                "executed_actions": executed,
                "rewards": reward,
                "next_observations": next_observation,
                "terminated": bool(terminated),
                "truncated": bool(truncated and not terminated),
                "baseline_actions": baseline,
                "baseline_probs": probs,
                "next_baseline_actions": int(steps.next_baseline_actions[0]),
                "next_baseline_probs": steps.next_baseline_probs[0],
                "episode_ids": episode,
            }
            for name, value in row.items():
                rows[name].append(value)
            probs = steps.next_baseline_probs[0] if steps.has_probs[0] else None
            observation, done, step = next_observation, bool(terminated or truncated), step + 1
    dtypes = {"rewards": np.float32, "baseline_probs": np.float32, "next_baseline_probs": np.float32,
              "terminated": np.bool_, "truncated": np.bool_}
    for name in ("executed_actions", "baseline_actions", "next_baseline_actions", "episode_ids"):
        dtypes[name] = np.int64
    for name in ("observations", "next_observations"):
        dtypes[name] = env.observation_space.dtype
    return OfflineDataset(**{name: np.asarray(column, dtype=dtypes[name]) for name, column in rows.items()})


def add_to_replay_buffer(dataset: OfflineDataset, replay_buffer: AdherenceReplayBuffer) -> None:
    """Append the dataset's transitions to an adherence replay buffer (oldest data overwritten when it wraps).

    No recommendation was made in the recorded drives; each transition is stored with a recommendation equal to
    the human's own choice, the recommendation that changes nothing (and that the informative theta estimator
    would not count). Terminated steps are stored as done; truncated ones are not, so their target bootstraps.

    :param dataset: the recorded drives
    :param replay_buffer: the buffer (the model's ``replay_buffer``)
    """
    n_envs, n_rows = replay_buffer.n_envs, len(dataset)
    if n_rows % n_envs:
        raise ValueError(
            f"The replay buffer has n_envs={n_envs} columns and the dataset {n_rows} transitions, not a multiple: "
            "train offline with a model of one env (its buffer then takes any number of transitions)."
        )
    n_slots = n_rows // n_envs
    if n_slots > replay_buffer.buffer_size:
        raise ValueError(
            f"The dataset has {n_rows} transitions and the replay buffer holds {replay_buffer.buffer_size * n_envs}: "
            "build the model with a larger buffer_size, or the buffer would drop part of the dataset."
        )
    obs_shape = replay_buffer.obs_shape
    if dataset.observations.shape[1:] != tuple(obs_shape):
        raise ValueError(
            f"The dataset's observations have shape {dataset.observations.shape[1:]}, the model's observation "
            f"space {tuple(obs_shape)}: record the drives in the env the model was built for."
        )
    if dataset.n_actions != replay_buffer.n_actions:
        raise ValueError(
            f"The dataset has {dataset.n_actions} actions, the model's action space {replay_buffer.n_actions}."
        )
    slots = (replay_buffer.pos + np.arange(n_slots)) % replay_buffer.buffer_size

    def put(buffer_array: np.ndarray, values: np.ndarray) -> None:
        buffer_array[slots] = values.reshape(n_slots, n_envs, *buffer_array.shape[2:])

    put(replay_buffer.observations, dataset.observations)
    put(replay_buffer.next_observations, dataset.next_observations)
    put(replay_buffer.actions, dataset.baseline_actions)
    put(replay_buffer.rewards, dataset.rewards)
    put(replay_buffer.dones, dataset.terminated)
    put(replay_buffer.timeouts, np.zeros(n_rows))
    put(replay_buffer.executed_actions, dataset.executed_actions)
    put(replay_buffer.baseline_actions, dataset.baseline_actions)
    put(replay_buffer.next_baseline_actions, dataset.next_baseline_actions)
    put(replay_buffer.next_baseline_probs, dataset.next_baseline_probs)
    end = replay_buffer.pos + n_slots
    replay_buffer.full = replay_buffer.full or end >= replay_buffer.buffer_size
    replay_buffer.pos = end % replay_buffer.buffer_size


def learn_offline(
    model: AdherenceDQN,
    dataset: OfflineDataset,
    gradient_steps: int,
    theta: float | None = None,
    conservative_weight: float = 0.0,
    batch_size: int | None = None,
    log_interval: int = 1000,
    tb_log_name: str = "AdherenceDQN_offline",
    add_dataset: bool = True,
) -> AdherenceDQN:
    """Train an AdherenceDQN on recorded drives of the driver alone, with no env interaction.

    The dataset is appended to the model's replay buffer (:func:`add_to_replay_buffer`; a second call adds it
    again, unless ``add_dataset=False``) and the model's own ``train()`` does the gradient steps, with the target
    network copied (``tau``) every ``model.target_update_interval`` gradient steps. The learning rate stays at its
    current value of the schedule. Afterwards ``model.learn(...)`` fine-tunes online from this start, with the
    recorded drives still in the buffer; ``save``/``load`` work as after ``learn``.

    :param model: the model, built for the env the recommender will be deployed in
    :param dataset: the recorded drives
    :param gradient_steps: number of gradient steps
    :param theta: the compliance level the recommender will face, used in the target (the recorded drives say
        nothing about it). ``None`` uses the model's fixed ``theta``; a model that estimates theta online needs it.
        It applies to these gradient steps only; the model's ``theta`` is unchanged afterwards.
    :param conservative_weight: weight ``alpha >= 0`` of the conservative penalty
        (:func:`~sb3_adherence.adherence_dqn.targets.conservative_penalty`) against the extrapolation to actions the
        driver never takes in a situation; 0 (default) is the plain adherence-aware target
    :param batch_size: minibatch size (default: the model's ``batch_size``)
    :param log_interval: write the logs (``train/...``, ``offline/...``) every this many gradient steps,
        at step ``model._n_updates``
    :param tb_log_name: the tensorboard run name (``<tb_log_name>_N`` under the model's ``tensorboard_log``)
    :param add_dataset: append the dataset to the buffer first; ``False`` trains on the buffer as it is, e.g. to go
        on after an earlier call with the same dataset (evaluating in between) without storing a second copy
    :return: the model
    """
    if not isinstance(model, AdherenceDQN):
        raise TypeError(
            f"learn_offline trains an AdherenceDQN, got {type(model).__name__}: a Q indexed by the recommendation "
            "learns nothing about recommendations from drives without any."
        )
    if isinstance(model, ContextualAdherenceDQN):
        raise ValueError(
            "learn_offline needs an AdherenceDQN with one constant theta: a ContextualAdherenceDQN learns theta(x, u) "
            "from steps where a recommendation differed from the human's own choice, and the recorded drives have none."
        )
    if theta is None:
        if model.theta is None:
            raise ValueError(
                "The recorded drives hold no information about compliance: pass theta=<the compliance level the "
                "recommender will face>, or build the model with a fixed theta."
            )
        theta = model.theta
    theta = check_theta(theta)
    if gradient_steps < 1:
        raise ValueError(f"gradient_steps must be at least 1, got {gradient_steps}.")
    if conservative_weight < 0:
        raise ValueError(f"conservative_weight must be >= 0, got {conservative_weight}.")
    conservative_weight = float(conservative_weight)
    if log_interval < 1:
        raise ValueError(f"log_interval must be at least 1, got {log_interval}.")
    if not isinstance(model.observation_space, spaces.Box):
        raise ValueError(f"learn_offline needs a Box observation space, got {model.observation_space}.")
    if add_dataset:
        add_to_replay_buffer(dataset, model.replay_buffer)
    elif model.replay_buffer.size() == 0:
        raise ValueError("add_dataset=False trains on the replay buffer, and it is empty: add the dataset first.")
    batch_size = model.batch_size if batch_size is None else batch_size
    if not model._custom_logger:  # as in learn(): a logger given by set_logger is kept
        model._logger = configure_logger(model.verbose, model.tensorboard_log, tb_log_name, reset_num_timesteps=True)
    target_interval = max(model.target_update_interval, 1)
    done = 0
    while done < gradient_steps:
        # Train up to the next target-network copy, log dump or the end, whichever comes first.
        chunk = min(target_interval - done % target_interval, log_interval - done % log_interval, gradient_steps - done)
        model.train(chunk, batch_size, theta=theta, conservative_weight=conservative_weight)
        done += chunk
        if done % target_interval == 0:
            polyak_update(model.q_net.parameters(), model.q_net_target.parameters(), model.tau)
            polyak_update(model.batch_norm_stats, model.batch_norm_stats_target, 1.0)
        if done % log_interval == 0 or done == gradient_steps:
            model.logger.record("offline/gradient_steps", done)
            model.logger.record("offline/theta", theta)
            model.logger.record("offline/conservative_weight", conservative_weight)
            model.logger.record("offline/transitions", len(dataset))
            model.logger.dump(step=model._n_updates)
    return model
