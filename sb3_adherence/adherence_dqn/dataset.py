"""Recorded drives of the driver alone as a checked dataset: :class:`OfflineDataset` and its ``.npz`` file.

Recorded by :func:`~sb3_adherence.adherence_dqn.offline.record_driver_drives` (or written by hand in the same
format) and learnt from by :func:`~sb3_adherence.adherence_dqn.offline.learn_offline`.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.lib.npyio import NpzFile

from sb3_adherence.contract import PROBS_SUM_ATOL

if TYPE_CHECKING:
    import gymnasium as gym
    from gymnasium.envs.registration import EnvSpec
    from minari import MinariDataset

#: Fields stored as float32 (as in the replay buffer), and checked after the cast: 1e39 is finite only before it.
FLOAT32_FIELDS = ("rewards", "baseline_probs", "next_baseline_probs")

class OfflineDatasetError(ValueError):
    """A recorded dataset is malformed; the message names the field."""


@dataclass(frozen=True)
class OfflineDataset:
    r"""Transitions of drives of the driver alone (every executed action is the human's own choice).

    One row per transition, ``N`` rows, episodes in contiguous rows; ``n_actions`` is the size of the
    Discrete action space (the second dimension of the probability fields). The float32 fields are cast on creation,
    then every field is checked (:class:`OfflineDatasetError` names the first bad one). Saved by :meth:`save` as an
    ``.npz`` file with one array per field, under the field's name.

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
            if name in FLOAT32_FIELDS:
                with np.errstate(over="ignore"):  # an overflow is reported below, naming the rows
                    array = array.astype(np.float32)
                object.__setattr__(self, name, array)
            bad = ~np.isfinite(array.reshape(n_rows, -1)).all(axis=1)
            if bad.any():
                raise OfflineDatasetError(f"{name} has non-finite values (NaN or inf) at rows {rows_text(bad)}.")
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
                    f"{rows_text(bad)}: values {np.unique(array[bad]).tolist()}."
                )
        differ = self.executed_actions != self.baseline_actions
        if differ.any():
            raise OfflineDatasetError(
                f"executed_actions differs from baseline_actions at rows {rows_text(differ)}: an OfflineDataset "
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
                    f"rows {rows_text(bad)}: first bad row {probs[bad][0].tolist()}."
                )
            impossible = probs[rows, actions] <= 0.0
            if impossible.any():
                action_name = "baseline_actions" if name == "baseline_probs" else "next_baseline_actions"
                raise OfflineDatasetError(
                    f"{name} gives probability 0 to the recorded {action_name} at rows {rows_text(impossible)}."
                )

    def _validate_episodes(self) -> None:
        for name in ("terminated", "truncated"):
            array = getattr(self, name)
            if array.dtype != np.bool_:
                raise OfflineDatasetError(f"{name} must be a bool array, got dtype {array.dtype}.")
        both = self.terminated & self.truncated
        if both.any():
            raise OfflineDatasetError(
                f"terminated and truncated are both true at rows {rows_text(both)}: a step that reaches a terminal "
                "state is terminated only."
            )
        starts = np.flatnonzero(np.diff(self.episode_ids) != 0) + 1
        if len(np.unique(self.episode_ids)) != len(starts) + 1:
            raise OfflineDatasetError("episode_ids must number contiguous rows: an episode's rows must be together.")
        ended_mid_episode = (self.terminated | self.truncated)[:-1].copy()
        ended_mid_episode[starts - 1] = False
        if ended_mid_episode.any():
            raise OfflineDatasetError(
                f"terminated or truncated is true at rows {rows_text(ended_mid_episode)} where their episode "
                "(episode_ids) continues: an episode's end must be its last row."
            )

    def save(self, path: str | os.PathLike) -> None:
        """Save as a compressed ``.npz`` file: one array per field, under the field's name.

        :param path: the file (numpy adds ``.npz`` when it is missing)
        """
        np.savez_compressed(path, **{name: getattr(self, name) for name in self.field_names()})

    @classmethod
    def load(cls, path: str | os.PathLike) -> OfflineDataset:
        """Load and check a dataset saved by :meth:`save` (or written by hand in the same format).

        :param path: the ``.npz`` file; as in :meth:`save`, ``.npz`` is added when the path without it is missing
        :return: the dataset
        :raises OfflineDatasetError: if the file is not an ``.npz`` archive of arrays, or a field is missing or
            malformed (the message names the file or the field)
        :raises FileNotFoundError: if there is no such file
        """
        path = os.fspath(path)
        if not os.path.exists(path) and os.path.exists(f"{path}.npz"):
            path = f"{path}.npz"
        if not os.path.exists(path):
            raise FileNotFoundError(f"No OfflineDataset file {path!r} (nor {path + '.npz'!r}).")
        try:
            arrays = np.load(path, allow_pickle=False)
            if not isinstance(arrays, NpzFile):
                raise OfflineDatasetError(
                    f"{path} holds one array (an .npy file), not an OfflineDataset: its .npz file holds one array "
                    f"per field, {list(cls.field_names())} (see OfflineDataset.save)."
                )
            with arrays:
                fields_found = {name: arrays[name] for name in cls.field_names() if name in arrays.files}
        except OfflineDatasetError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as error:
            raise OfflineDatasetError(
                f"{path} is not a readable .npz file of arrays (truncated, not numpy's, or holding pickled "
                f"objects): {error}. Write it with OfflineDataset.save."
            ) from error
        missing = [name for name in cls.field_names() if name not in fields_found]
        if missing:
            raise OfflineDatasetError(
                f"{path} lacks the field(s) {missing}: an OfflineDataset file holds {list(cls.field_names())}."
            )
        return cls(**fields_found)

    def to_minari(self, dataset_id: str, env: gym.Env | EnvSpec | str, **kwargs: Any) -> MinariDataset:
        """Write the drives as a new Minari dataset: :func:`~sb3_adherence.adherence_dqn.minari_io.to_minari`.

        :param dataset_id: the new dataset's id, e.g. ``"lane-change/driver-alone-v0"``
        :param env: the env the drives were recorded in (its spec is recorded for ``recover_environment()``)
        :param kwargs: the further arguments of :func:`~sb3_adherence.adherence_dqn.minari_io.to_minari`
        :return: the Minari dataset
        """
        from sb3_adherence.adherence_dqn.minari_io import to_minari

        return to_minari(self, dataset_id, env, **kwargs)

    @classmethod
    def from_minari(cls, dataset: MinariDataset | str) -> OfflineDataset:
        """Read drives written by :meth:`to_minari`: :func:`~sb3_adherence.adherence_dqn.minari_io.from_minari`.

        :param dataset: a ``MinariDataset`` or a local dataset's id
        :return: the drives, checked
        """
        from sb3_adherence.adherence_dqn.minari_io import from_minari

        return from_minari(dataset)


def rows_text(mask: np.ndarray, shown: int = 5) -> str:
    """The first ``shown`` rows where ``mask`` is true, for an error message (``[3, 7] and 2 more``)."""
    rows = np.flatnonzero(mask)
    more = f" and {len(rows) - shown} more" if len(rows) > shown else ""
    return f"{rows[:shown].tolist()}{more}"
