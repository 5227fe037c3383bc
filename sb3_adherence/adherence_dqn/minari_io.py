"""Recorded drives as a Minari dataset (Farama's standard for offline RL, read by d3rlpy, Tianshou, CORL) and back.

Minari keeps one HDF5 group per episode: its ``n + 1`` observations (the first at reset, the last the final one),
its ``n`` actions, rewards, terminations and truncations, and per-step ``infos``, here indexed like the
observations (entry ``k`` comes with observation ``k``, the first from the reset, as Minari's ``DataCollector``
records infos). The adherence fields of an :class:`~sb3_adherence.adherence_dqn.dataset.OfflineDataset` go there:

- ``actions``: the executed actions (the driver's own: what any offline learner learns from);
- ``infos["baseline_action"][k]``: the driver's own choice at observation ``k`` (as in the contract's reset info);
- ``infos["baseline_probs"][k]``: its distribution there;
- each episode's ``episode_ids`` value as the episode's metadata ``offline_episode_id``.

Drives of the driver alone hold no recommendation, so none is stored. :func:`write_episodes` is the one writer:
:func:`to_minari` and the study's export (:func:`sb3_adherence.study.export.to_minari`, whose infos hold the
recommendation, the block, the condition and the participant) both write through it. The env spec is recorded, so
``minari.load_dataset(dataset_id).recover_environment()`` makes the env the drives were recorded in. Needs the
``offline`` extra (``pip install -e ".[offline]"``); Minari writes under ``MINARI_DATASETS_PATH`` (default
``~/.minari/datasets``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from sb3_adherence.adherence_dqn.dataset import OfflineDataset, OfflineDatasetError, rows_text
from sb3_adherence.contract import BASELINE_ACTION, BASELINE_PROBS

if TYPE_CHECKING:
    from minari import MinariDataset

#: Episode metadata key of an episode's value of :attr:`OfflineDataset.episode_ids`.
EPISODE_ID = "offline_episode_id"
#: What a Minari dataset of drives is described as, unless the caller says otherwise.
DESCRIPTION = (
    "Drives of the driver alone (no recommendation followed) recorded by sb3_adherence.record_driver_drives. "
    "actions: the executed (the driver's own) actions; infos['baseline_action'][k] and infos['baseline_probs'][k]: "
    "the driver's own choice and its distribution at observation k."
)


def _import_minari() -> Any:
    try:
        import minari
    except ImportError as error:
        raise ImportError('Minari datasets need Minari: pip install -e ".[offline]" (minari>=0.5.4).') from error
    return minari


def _episode_slices(dataset: OfflineDataset) -> list[slice]:
    """The rows of each episode, in order."""
    starts = [0, *(np.flatnonzero(np.diff(dataset.episode_ids) != 0) + 1).tolist(), len(dataset)]
    return [slice(start, end) for start, end in zip(starts[:-1], starts[1:], strict=True)]


def _check_chained(dataset: OfflineDataset) -> None:
    """Raise unless each row's next state is the state of the episode's following row (Minari stores each once)."""
    continues = dataset.episode_ids[1:] == dataset.episode_ids[:-1]
    pairs = (("next_observations", "observations"), ("next_baseline_actions", "baseline_actions"),
             ("next_baseline_probs", "baseline_probs"))  # fmt: skip
    for next_name, name in pairs:
        following, current = getattr(dataset, next_name)[:-1], getattr(dataset, name)[1:]
        differ = continues & (following != current).reshape(len(current), -1).any(axis=1)
        if differ.any():
            raise OfflineDatasetError(
                f"{next_name} differs from the next row's {name} within an episode at rows {rows_text(differ)}: a "
                "Minari dataset stores each state of an episode once, so its drives must be chained (as "
                "record_driver_drives records them)."
            )


def _env_spec(env: gym.Env | EnvSpec | str) -> EnvSpec:
    if isinstance(env, str):
        return gym.spec(env)
    if isinstance(env, EnvSpec):
        return env
    if isinstance(env, gym.Env):
        if env.spec is None:
            raise ValueError(
                "env has no spec (it was not made by gym.make): pass the env the drives were recorded in as made "
                "by gym.make, its id or its EnvSpec, so that recover_environment() can make it again."
            )
        return env.spec
    raise TypeError(f"env must be a gymnasium env, an env id or an EnvSpec, got {type(env).__name__}.")


@dataclass(frozen=True)
class MinariEpisode:
    r"""One episode as Minari stores it: ``n + 1`` observations, ``n`` steps, infos indexed like the observations.

    :param observations: (n + 1, \*obs_shape): the first at reset, the last the final one
    :param actions: (n,) int: the executed actions
    :param rewards: (n,)
    :param terminations: (n,) bool
    :param truncations: (n,) bool
    :param infos: {key: (n + 1, ...) array, or a list of n + 1 str}: entry ``k`` comes with observation ``k``
    :param metadata: the episode's metadata (JSON values)
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    infos: dict[str, Any]
    metadata: dict[str, Any]


def to_minari(
    dataset: OfflineDataset,
    dataset_id: str,
    env: gym.Env | EnvSpec | str,
    description: str = DESCRIPTION,
    algorithm_name: str = "driver alone (theta = 0)",
    **metadata: Any,
) -> MinariDataset:
    """Write ``dataset`` as a new Minari dataset (under ``MINARI_DATASETS_PATH``).

    :param dataset: the recorded drives; within an episode each row's next state must be the next row's state
    :param dataset_id: the new dataset's id, ``(namespace/)(env_name/)dataset_name-v(version)``, e.g.
        ``"lane-change/driver-alone-v0"``; Minari refuses an id that exists
    :param env: the env the drives were recorded in (as made by ``gym.make``, so that its kwargs are in its spec),
        its id or its EnvSpec: recorded, so that ``recover_environment()`` makes it; its spaces must fit the data
    :param description: the dataset's description
    :param algorithm_name: what produced the actions
    :param metadata: further keyword arguments of ``minari.create_dataset_from_buffers`` (``author``,
        ``author_email``, ``code_permalink``, ``eval_env`` (default: ``env``), ``requirements``, ...)
    :return: the Minari dataset
    :raises OfflineDatasetError: if the drives are not chained within an episode
    :raises ValueError: if the env's spaces do not fit the data
    """
    if not isinstance(dataset, OfflineDataset):
        raise TypeError(f"dataset must be an OfflineDataset, got {type(dataset).__name__}.")
    _check_chained(dataset)
    episodes = []
    for rows in _episode_slices(dataset):
        last = slice(rows.stop - 1, rows.stop)
        episodes.append(MinariEpisode(
            observations=np.concatenate([dataset.observations[rows], dataset.next_observations[last]]),
            actions=dataset.executed_actions[rows],
            rewards=dataset.rewards[rows],
            terminations=dataset.terminated[rows],
            truncations=dataset.truncated[rows],
            infos={
                BASELINE_ACTION: np.concatenate([dataset.baseline_actions[rows], dataset.next_baseline_actions[last]]),
                BASELINE_PROBS: np.concatenate([dataset.baseline_probs[rows], dataset.next_baseline_probs[last]]),
            },
            metadata={EPISODE_ID: int(dataset.episode_ids[rows.start])},
        ))  # fmt: skip
    return write_episodes(episodes, dataset_id, env, dataset.n_actions, description, algorithm_name, **metadata)


def write_episodes(
    episodes: list[MinariEpisode],
    dataset_id: str,
    env: gym.Env | EnvSpec | str,
    n_actions: int,
    description: str,
    algorithm_name: str,
    **metadata: Any,
) -> MinariDataset:
    """Write episodes as a new Minari dataset: the one writer of :func:`to_minari` and the study's export.

    :param episodes: the episodes, in order
    :param dataset_id: the new dataset's id (Minari refuses an id that exists)
    :param env: the env they were recorded in, as :func:`to_minari` takes it; its spaces must fit the data
    :param n_actions: the size of the Discrete action space the actions are in
    :param description: the dataset's description
    :param algorithm_name: what produced the actions
    :param metadata: further keyword arguments of ``minari.create_dataset_from_buffers``
    :return: the Minari dataset
    :raises ValueError: if there is no episode, or the env's spaces do not fit the data
    """
    minari = _import_minari()
    from minari.data_collector import EpisodeBuffer

    if not episodes:
        raise ValueError(f"No episode to write to Minari dataset {dataset_id}.")
    spec = _env_spec(env)
    made = env if isinstance(env, gym.Env) else gym.make(spec)
    observation_space, action_space = made.observation_space, made.action_space
    if not isinstance(action_space, spaces.Discrete) or int(action_space.n) != n_actions:
        raise ValueError(
            f"env's action space {action_space} does not fit the dataset's {n_actions} actions: pass the env "
            "the drives were recorded in."
        )
    if observation_space.shape != episodes[0].observations.shape[1:]:
        raise ValueError(
            f"env's observation space {observation_space} does not fit the dataset's observations of shape "
            f"{episodes[0].observations.shape[1:]}: pass the env the drives were recorded in."
        )
    buffers = [
        EpisodeBuffer(observations=episode.observations, actions=episode.actions, rewards=episode.rewards,
                      terminations=episode.terminations, truncations=episode.truncations, infos=episode.infos)
        for episode in episodes
    ]  # fmt: skip
    metadata.setdefault("eval_env", spec)  # the recording env unless told (Minari warns when none is given)
    minari_dataset = minari.create_dataset_from_buffers(
        dataset_id, buffers, env=spec, observation_space=observation_space, action_space=action_space,
        description=description, algorithm_name=algorithm_name, **metadata,
    )  # fmt: skip
    minari_dataset.storage.update_episode_metadata([episode.metadata for episode in episodes])
    return minari_dataset


def from_minari(minari_dataset: MinariDataset | str) -> OfflineDataset:
    """Read drives written by :func:`to_minari` (or in its layout) back as a checked :class:`OfflineDataset`.

    :param minari_dataset: a ``MinariDataset`` (e.g. ``minari.load_dataset(dataset_id)``) or a local dataset's id
    :return: the drives, field by field as they were written
    :raises OfflineDatasetError: if an episode lacks the adherence infos or their lengths do not fit (the message
        names the episode and the key), or a field is malformed
    """
    minari = _import_minari()
    if isinstance(minari_dataset, str):
        minari_dataset = minari.load_dataset(minari_dataset)
    name = minari_dataset.id
    if not isinstance(minari_dataset.action_space, spaces.Discrete):
        raise OfflineDatasetError(
            f"Minari dataset {name} has the action space {minari_dataset.action_space}: drives need a Discrete one."
        )
    metadata = minari_dataset.storage.get_episode_metadata(minari_dataset.episode_indices)
    columns: dict[str, list[np.ndarray]] = {field: [] for field in OfflineDataset.field_names()}
    for episode, episode_metadata in zip(minari_dataset.iterate_episodes(), metadata, strict=True):
        n_steps = len(episode)
        infos = episode.infos or {}
        for key in (BASELINE_ACTION, BASELINE_PROBS):
            if key not in infos:
                raise OfflineDatasetError(
                    f"Episode {episode.id} of Minari dataset {name} has no infos[{key!r}] (the driver's own choice and "
                    "its distribution at each observation): write the drives with OfflineDataset.to_minari."
                )
            if len(infos[key]) != n_steps + 1:
                raise OfflineDatasetError(
                    f"Episode {episode.id} of Minari dataset {name} has {len(infos[key])} infos[{key!r}] for "
                    f"{n_steps} steps: one per observation ({n_steps + 1}) is needed."
                )
        observations, actions = np.asarray(episode.observations), np.asarray(infos[BASELINE_ACTION])
        probs = np.asarray(infos[BASELINE_PROBS])
        episode_id = episode_metadata.get(EPISODE_ID, episode.id)
        for field, values in (
            ("observations", observations[:-1]), ("next_observations", observations[1:]),
            ("executed_actions", np.asarray(episode.actions)), ("rewards", episode.rewards),
            ("terminated", episode.terminations), ("truncated", episode.truncations),
            ("baseline_actions", actions[:-1]), ("next_baseline_actions", actions[1:]),
            ("baseline_probs", probs[:-1]), ("next_baseline_probs", probs[1:]),
            ("episode_ids", np.full(n_steps, episode_id, dtype=np.int64)),
        ):  # fmt: skip
            columns[field].append(np.asarray(values))
    if not columns["rewards"]:
        raise OfflineDatasetError(f"Minari dataset {name} has no episode.")
    return OfflineDataset(**{field: np.concatenate(values) for field, values in columns.items()})
